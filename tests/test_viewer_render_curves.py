"""The live viewer, `ddmp render` and `ddmp curves`."""
import json
import time
import urllib.error
import urllib.request

import numpy as np
import pytest

from ddmp import shapes
from ddmp.io.meshfile import save
from ddmp.mesh import Mesh

pytest.importorskip("matplotlib", reason="render and curves need matplotlib (ddmp[viz])")




# ------------------------------------------------------------------ viewer

def _wait(pred, timeout=10.0):
    end = time.time() + timeout
    while not pred() and time.time() < end:
        time.sleep(0.05)
    return pred()


def test_viewer_serves_on_localhost_and_stops(pair):
    pytest.importorskip("viser", reason="the viewer needs viser (ddmp[viewer])")
    from ddmp.apps.viewer import Viewer
    from ddmp.io.meshfile import load
    noisy, gt = load(pair[0]), load(pair[1])
    viewer = Viewer(noisy, gt, port=0)
    try:
        assert viewer.host == "127.0.0.1" and viewer.url.startswith("http://127.0.0.1:")
        with urllib.request.urlopen(viewer.url, timeout=10) as r:
            assert r.status == 200 and b"<html" in r.read(2000).lower()
        viewer.update(10, gt.V, {"loss": 1.5, "E_pos": 0.25})
        assert _wait(lambda: viewer.shown == 10)
        # the panel shows the AAD of the mesh on screen: the ground truth itself scores 0
        assert "iteration** 10" in viewer.status and "AAD** 0.00 deg" in viewer.status
    finally:
        viewer.close()
    viewer.close()                                   # idempotent
    with pytest.raises((urllib.error.URLError, ConnectionError, OSError)):
        urllib.request.urlopen(viewer.url, timeout=3)


def test_viewer_drops_stale_snapshots(pair):
    """update() only stores the newest snapshot: a burst of updates draws the last one."""
    pytest.importorskip("viser", reason="the viewer needs viser (ddmp[viewer])")
    from ddmp.apps.viewer import Viewer
    from ddmp.io.meshfile import load
    noisy = load(pair[0])
    with Viewer(noisy, None, port=0) as viewer:
        for it in range(1, 201):
            viewer.update(it, noisy.V, {"loss": 1.0})
        assert _wait(lambda: viewer.shown == 200)
        assert "AAD" not in viewer.status                # no ground truth, no AAD


def test_viewer_on_a_busy_port_moves_and_says_where(pair):
    """viser moves to the next free port; the URL the viewer reports is the one it serves."""
    pytest.importorskip("viser", reason="the viewer needs viser (ddmp[viewer])")
    import socket

    from ddmp.apps.viewer import Viewer
    from ddmp.io.meshfile import load
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        with Viewer(load(pair[0]), port=port) as viewer:
            assert viewer.port != port
            with urllib.request.urlopen(viewer.url, timeout=10) as r:
                assert r.status == 200


def test_denoise_hands_meshes_to_on_mesh_in_the_input_frame(pair):
    from ddmp import denoise
    from ddmp.io.meshfile import load
    from ddmp.run.hooks import OnMesh
    noisy = load(pair[0])
    shifted = Mesh(noisy.V * 7.0 + np.array([100.0, -5.0, 3.0]), noisy.F, name="shifted")
    seen = []
    denoise(shifted, preset="cad", iterations=12, hooks=[OnMesh(lambda it, V, rec: seen.append((it, V, rec)))])
    assert [it for it, _, _ in seen] == [10, 12]                 # every 10, and the last
    V = seen[-1][1]
    assert V.shape == noisy.V.shape
    assert np.abs(V.mean(0) - shifted.V.mean(0)).max() < 0.05 * np.ptp(shifted.V, 0).max()


def test_cli_denoise_with_viewer(pair, tmp_path, cli):
    pytest.importorskip("viser", reason="the viewer needs viser (ddmp[viewer])")
    noisy, gt = pair
    code, out, err = cli("denoise", noisy, "--gt", gt, "--iters", 10, "--quiet", "-o", tmp_path / "o",
                         "--viewer", "--port", 0)
    assert code == 0, err
    assert "viewer: http://127.0.0.1:" in err
    assert (tmp_path / "o" / "metrics.json").is_file()


# ------------------------------------------------------------------ render

def test_render_png_of_requested_size(pair, tmp_path, cli):
    import matplotlib.image as mpimg
    noisy, gt = pair
    code, out, _ = cli("render", noisy, "--gt", gt, "--views", 2, "--size", 500, 260, "-o", tmp_path / "r.png")
    assert code == 0 and "wrote" in out
    img = mpimg.imread(tmp_path / "r.png")
    assert img.shape[:2] == (260, 500)
    painted = np.abs(img[:, :, :3] - 1.0).sum(axis=2) > 0.1
    assert painted.mean() > 0.03
    # coloured by error: the noisy input has faces well above 0 deg, so not only grey/blue shading
    rgb = img[painted][:, :3]
    assert (rgb[:, 0] - rgb[:, 2] > 0.3).any()


def test_render_plain_is_grey(pair, tmp_path, cli):
    import matplotlib.image as mpimg
    code, _, _ = cli("render", pair[1], "--views", 1, "-o", tmp_path / "g.png")
    img = mpimg.imread(tmp_path / "g.png")[:, :, :3]
    assert img.shape[:2] == (400, 400)
    painted = img[np.abs(img - 1.0).sum(axis=2) > 0.1]
    assert len(painted) > 1000 and np.abs(painted - painted.mean(axis=1, keepdims=True)).max() < 0.02


def test_render_rejects_other_connectivity(pair, tmp_path, cli):
    V, F = shapes.octahedron()
    other = save(tmp_path / "octa.obj", V, F)
    code, _, err = cli("render", pair[0], "--gt", other, "-o", tmp_path / "x.png")
    assert code == 2 and "connectivity differs" in err and not (tmp_path / "x.png").exists()


# ------------------------------------------------------------------ curves

def test_curves_from_a_real_log(pair, tmp_path, cli):
    noisy, gt = pair
    assert cli("denoise", noisy, "--gt", gt, "--iters", 12, "--quiet", "-o", tmp_path / "o")[0] == 0
    lines = (tmp_path / "o" / "log.jsonl").read_text().splitlines()
    records = [json.loads(line) for line in lines]
    assert [r["iteration"] for r in records] == list(range(1, 13))
    assert [r["iteration"] for r in records if "aad_deg" in r] == [10, 12]
    assert {"loss", "E_pos", "E_nrm", "E_bnf", "E_con"} <= set(records[0])
    code, out, _ = cli("curves", tmp_path / "o", "-o", tmp_path / "c.png")
    assert code == 0 and "(12 iterations)" in out
    assert (tmp_path / "c.png").stat().st_size > 5000


def test_curves_tolerates_a_log_being_written(tmp_path, cli):
    log = tmp_path / "log.jsonl"
    log.write_text('{"iteration": 1, "loss": 2.0, "E_pos": 1.0}\n{"iteration": 2, "loss": 1.5, "E_pos": 0.8}\n{"itera')
    code, out, _ = cli("curves", log, "-o", tmp_path / "c.png")
    assert code == 0 and "(2 iterations)" in out


def test_curves_without_a_log_is_a_clear_error(tmp_path, cli):
    code, _, err = cli("curves", tmp_path, "-o", tmp_path / "c.png")
    assert code == 2 and "no log.jsonl, curve.jsonl or metrics.json" in err


def test_render_front_looks_at_a_scan_face_on(tmp_path, cli):
    """--front puts the eye where the faces point: a flat patch fills the frame face-on."""
    import matplotlib.image as mpimg

    from ddmp.apps.viz import front_view, view_toward
    V, F = shapes.grid(8, 8)
    assert front_view(V, F)[1] == pytest.approx(90.0)           # normals +z: the eye straight above
    assert view_toward([0.0, -1.0, 0.0], up=(0, 0, 1)) == pytest.approx((0.0, 0.0, 0.0))   # the renderer's own eye
    grid = save(tmp_path / "grid.obj", V, F)
    painted = {}
    for flag in ("--front", "--views"):
        args = ["render", grid, "-o", tmp_path / f"{flag}.png"] + (["--front"] if flag == "--front" else ["--views", 1])
        assert cli(*args)[0] == 0
        img = mpimg.imread(tmp_path / f"{flag}.png")[:, :, :3]
        painted[flag] = (np.abs(img - 1.0).sum(axis=2) > 0.1).mean()
    assert painted["--front"] > 0.4 and painted["--front"] > 1.5 * painted["--views"]


def test_the_viewer_says_how_a_fit_ended(pair):
    """Done, stopped early by its rule, interrupted, or failed with the message: after the last snapshot."""
    pytest.importorskip("viser", reason="the viewer needs viser (ddmp[viewer])")
    from ddmp.apps.viewer import Viewer
    from ddmp.io.meshfile import load
    noisy = load(pair[0])
    cases = [(None, 20, "loss", "**stopped early** at iteration 20 of 40, by the loss rule"),
             (None, 40, None, "**done**: 40 iterations"),
             (KeyboardInterrupt(), 30, None, "**interrupted** at iteration 30"),
             (RuntimeError("loss became nan\nmore"), 30, None, "**failed** at iteration 30: loss became nan")]
    for error, last, rule, said in cases:
        with Viewer(noisy, None, port=0) as viewer:
            viewer.total, viewer.rule = 40, rule
            viewer.update(last, noisy.V, {"loss": 1.0})
            viewer.finish(last, error)
            assert _wait(lambda: viewer.ended is not None)
            assert viewer.ended == said and said in viewer.status
            assert f"iteration** {last} of 40" in viewer.status and "left" not in viewer.status


def test_a_denoise_with_the_viewer_hook_ends_with_done(pair):
    pytest.importorskip("viser", reason="the viewer needs viser (ddmp[viewer])")
    from ddmp import denoise
    from ddmp.apps.viewer import Viewer
    from ddmp.io.meshfile import load
    noisy = load(pair[0])
    with Viewer(noisy, None, port=0) as viewer:
        denoise(noisy, preset="cad", iterations=20, hooks=[viewer.hook()])
        assert _wait(lambda: viewer.ended is not None) and viewer.ended == "**done**: 20 iterations"
        assert viewer.total == 20 and viewer.shown == 20
