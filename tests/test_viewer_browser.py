"""The live viewer as a person sees it: a short fit with ``--viewer``, opened in headless Chromium.

What is checked is what a person would look at: both meshes and the ground truth drawn beside the
panel, not under it (no mesh pixels in the strip of the view along the panel's edge); the
iteration advancing while the fit runs; the live curve drawn; the error colours present; the end
of the fit said. Run alone: ``python -m pytest tests/test_viewer_browser.py`` (Debian's
``chromium`` and the ``playwright`` package of the test extra; skipped without them).
"""
import re
import shutil
import subprocess
import sys
import time
import urllib.request

import numpy as np
import pytest

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="no Chromium here: apt-get install chromium (.ci/run does)")
sync_api = pytest.importorskip("playwright.sync_api", reason="no playwright: pip install -e '.[test]'")
pytest.importorskip("viser", reason="the viewer needs viser (ddmp[viewer])")

#: headless, software WebGL, and none of the background connections a closed network refuses
ARGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
        "--no-first-run", "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--disable-quic"]


def mesh_pixels(img: np.ndarray) -> np.ndarray:
    """Where the page is not its white background, in the rows where the meshes are (the toast of
    software WebGL and the axes gizmo at the corners left out)."""
    h, w = img.shape[:2]
    drawn = (255 - img[:, :, :3].astype(int)).max(axis=2) > 40
    drawn[: int(0.25 * h)] = False
    drawn[int(0.85 * h):] = False
    return drawn


def runs(columns: np.ndarray) -> int:
    """How many separate runs of True a boolean row has (meshes side by side, with gaps between)."""
    padded = np.concatenate([[False], columns, [False]])
    return int((np.diff(padded.astype(int)) == 1).sum())


def look(page, path):
    from PIL import Image
    page.screenshot(path=str(path))
    return np.asarray(Image.open(path).convert("RGB"))


@pytest.fixture
def fit_with_viewer(tmp_path):
    """``ddmp denoise --gt --viewer --keep-viewer`` of a 1,200-face part, 240 iterations; yields its URL."""
    from ddmp import shapes
    from ddmp.apps.viewer import free_port
    from ddmp.io.meshfile import save
    from ddmp.noise import gaussian_noise
    V, F = shapes.flanged_ring(40)
    save(tmp_path / "part_gt.obj", V, F)
    save(tmp_path / "part_noise.obj", gaussian_noise(V, F, 0.3, seed=0), F)
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "ddmp", "denoise", "part_noise.obj", "--gt", "part_gt.obj",
                             "--preset", "cad", "--iters", "240", "--viewer", "--keep-viewer", "--port", str(port),
                             "--quiet", "--threads", "1", "-o", "out"], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    url = f"http://127.0.0.1:{port}"
    try:
        for _ in range(600):
            try:
                urllib.request.urlopen(url, timeout=1)
                break
            except OSError:
                assert proc.poll() is None, proc.stdout.read()
                time.sleep(0.1)
        yield url
    finally:
        proc.terminate()
        proc.wait(timeout=20)


def look_element(locator, path):
    from PIL import Image
    locator.screenshot(path=str(path))
    return np.asarray(Image.open(path).convert("RGB"))


def check_the_view(page, tmp_path, name):
    """Three meshes left of the panel, none under it, in error colours, and the curve drawn."""
    img = look(page, tmp_path / f"{name}.png")
    panel = page.get_by_text(re.compile(r"iteration \d+ of")).bounding_box()
    edge = int(panel["x"]) - 12                      # the panel's left edge (its text's, less padding)
    drawn = mesh_pixels(img)
    # input, output and ground truth: three meshes side by side, all left of the panel ...
    assert runs(drawn[:, :edge].any(axis=0)) >= 3, f"{name}: three meshes in view"
    # ... and none running on under it: the strip of the view along the panel's edge is empty
    assert drawn[:, edge - 40:edge].sum() == 0, f"{name}: a mesh under the panel"
    # the error colours are there (jet: saturated), not only shading
    rgb = img[:, :edge, :3].astype(int)
    saturated = (rgb.max(axis=2) - rgb.min(axis=2) > 120) & drawn[:, :edge]
    assert saturated.sum() > 500, f"{name}: no error colours"
    # the live curve: its loss (blue) and AAD (red) strokes, in the plot (the legend below left out)
    curve = look_element(page.locator(".uplot").first, tmp_path / f"{name}_curve.png").astype(int)[:-40]
    for stroke in ((0x1F, 0x77, 0xB4), (0xD6, 0x27, 0x28)):
        assert (np.abs(curve - stroke).sum(axis=2) < 90).sum() > 40, f"{name}: no curve {stroke}"


#: kept in the page from its first script on: every iteration the panel showed before it said
#: "done", so that the fit going on is read from the whole fit, not from two looks that a fast
#: machine can both miss (the fit ending between them)
WATCH = """
window.__seen = [];
setInterval(() => {
  const t = document.body ? document.body.innerText : "", m = t.match(/iteration (\\d+) of/);
  if (m && !t.includes("done") && !window.__seen.includes(+m[1])) window.__seen.push(+m[1]);
}, 50);
"""


def test_the_page_shows_the_meshes_beside_the_panel_and_the_fit_going_on(fit_with_viewer, tmp_path):
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        watched = None                      # the first page: open the longest, it keeps the iterations
        for size in ((1280, 800), (1400, 900)):
            page = browser.new_page(viewport={"width": size[0], "height": size[1]})
            page.add_init_script(WATCH)
            page.goto(fit_with_viewer, wait_until="domcontentloaded")
            page.wait_for_selector("canvas", timeout=60000)
            # a few points of the curve, and the meshes drawn
            page.wait_for_function("() => { const m = document.body.innerText.match(/iteration (\\d+) of/); "
                                   "return m && +m[1] >= 40; }", timeout=60000)
            time.sleep(2)
            check_the_view(page, tmp_path, f"{size[0]}x{size[1]}")
            watched = watched or page
        # the end is said
        page.wait_for_function("() => document.body.innerText.includes('done: 240 iterations')", timeout=180000)
        look(page, tmp_path / "done.png")
        # and the iteration went on while the fit ran, not only in the last word
        seen = watched.evaluate("window.__seen")
        assert len([i for i in seen if i < 240]) >= 2, f"the iterations the page showed before the end: {seen}"
        browser.close()
