
import numpy as np
import pytest

from ddmp import shapes

pytest.importorskip("matplotlib")
from ddmp.viz import plot_curves, render  # noqa: E402


def test_render_draws_the_mesh(tmp_path):
    import matplotlib.image as mpimg
    V, F = shapes.flanged_ring(24)
    errors = np.linspace(0, 30, len(F))
    path = render([dict(V=V, F=F, errors=errors, title="a"), dict(V=V, F=F)], tmp_path / "r.png", size=(3, 3))
    img = mpimg.imread(path)
    assert img.shape[:2] == (300, 600)
    left = img[:, :300, :3]
    assert (np.abs(left - 1.0).sum(axis=2) > 0.1).mean() > 0.05     # not all white background


def test_plot_curves(tmp_path):
    p = plot_curves({"run": ([10, 20, 30], [9.0, 5.0, 3.0])}, tmp_path / "c.png", reference={"ref": ([20], [4.0])})
    assert p.stat().st_size > 1000
