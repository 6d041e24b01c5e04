"""The picture of the live viewer in the README: a finished fit of the demo part, with its ground truth.

    python docs/viewer_screenshot.py          # writes docs/viewer.png (Debian's chromium and playwright)

A 1,200-face procedural part with Gaussian noise (0.3 mean edge lengths), the cad preset for 300
iterations with ``--viewer --keep-viewer``; once the panel says the fit is done, headless Chromium
(software WebGL) takes the page at 1280 x 800.
"""
import shutil
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

from ddmp import shapes
from ddmp.apps.viewer import free_port
from ddmp.io.meshfile import save
from ddmp.noise import gaussian_noise

HERE = Path(__file__).resolve().parent
BROWSER = ["--headless=new", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
           "--no-first-run", "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def main() -> int:
    from playwright.sync_api import sync_playwright
    with tempfile.TemporaryDirectory() as tmp:
        V, F = shapes.flanged_ring(40)
        save(Path(tmp) / "part_gt.obj", V, F)
        save(Path(tmp) / "part_noise.obj", gaussian_noise(V, F, 0.3, seed=0), F)
        port = free_port()
        fit = subprocess.Popen([sys.executable, "-m", "ddmp", "denoise", "part_noise.obj", "--gt", "part_gt.obj",
                                "--preset", "cad", "--iters", "300", "--viewer", "--keep-viewer", "--port", str(port),
                                "--quiet", "-o", "out"], cwd=tmp)
        url = f"http://127.0.0.1:{port}"
        try:
            while True:
                try:
                    urllib.request.urlopen(url, timeout=1)
                    break
                except OSError:
                    time.sleep(0.2)
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=shutil.which("chromium"), args=BROWSER)
                page = browser.new_page(viewport={"width": 1280, "height": 800})
                page.goto(url)
                page.wait_for_function("() => document.body.innerText.includes('done:')", timeout=600000)
                notice = page.locator("[class*=closeButton]")   # the software-WebGL notice, away
                if notice.count():
                    notice.first.click()
                time.sleep(2)
                page.screenshot(path=str(HERE / "viewer.png"))
                browser.close()
        finally:
            fit.terminate()
    print(f"wrote {HERE / 'viewer.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
