
import numpy as np
import pytest

from ddmp import shapes

pytest.importorskip("matplotlib")
from ddmp.apps.viz import plot_curves, render  # noqa: E402


def test_render_draws_the_mesh(tmp_path):
    import matplotlib.image as mpimg
    V, F = shapes.flanged_ring(24)
    errors = np.linspace(0, 30, len(F))
    path = render([dict(V=V, F=F, errors=errors, title="a"), dict(V=V, F=F)], tmp_path / "r.png", size=(3, 3))
    img = mpimg.imread(path)[:, :, :3]
    assert img.shape[:2] == (300, 600)
    for half, coloured in ((img[:, :300], True), (img[:, 300:], False)):
        drawn = (np.abs(half - 1.0).sum(axis=2) > 0.1).mean()         # measured: 0.26 and 0.28
        saturated = (half.max(axis=2) - half.min(axis=2) > 0.3).mean()  # measured: 0.25 and 0.02
        assert drawn > 0.15, "each panel shows its mesh"
        assert (saturated > 0.15) if coloured else (saturated < 0.05), "errors in colour, the plain mesh in grey"


def test_error_colours_land_where_the_error_is(tmp_path):
    """A flat grid seen face-on, error 30 deg on its left half and 0 on its right: red pixels on one
    side of the picture, blue on the other, and the grid fills the middle of the frame."""
    import matplotlib.image as mpimg

    from ddmp.apps.viz import front_view
    V, F = shapes.grid(16, 16)
    x = V[F].mean(axis=1)[:, 0]
    errors = np.where(x < 8, 30.0, 0.0)
    img = mpimg.imread(render([dict(V=V, F=F, errors=errors)], tmp_path / "e.png", views=[front_view(V, F)],
                              colorbar=False, pixels=(300, 300)))[:, :, :3]
    red = (img[:, :, 0] > 0.5) & (img[:, :, 2] < 0.3)
    blue = (img[:, :, 2] > 0.4) & (img[:, :, 0] < 0.2)
    assert red.sum() > 5000 and blue.sum() > 5000                   # about half the grid each
    cols = np.arange(img.shape[1])
    red_x, blue_x = (red.sum(0) * cols).sum() / red.sum(), (blue.sum(0) * cols).sum() / blue.sum()
    assert abs(red_x - blue_x) > 0.25 * img.shape[1]               # side by side, not mixed
    rows = np.arange(img.shape[0])
    assert abs((red.sum(1) * rows).sum() / red.sum() - img.shape[0] / 2) < 0.15 * img.shape[0]


def test_plot_curves_draws_both_lines(tmp_path):
    import matplotlib.image as mpimg
    p = plot_curves({"run": ([10, 20, 30], [9.0, 5.0, 3.0])}, tmp_path / "c.png", reference={"ref": ([20], [4.0])})
    img = mpimg.imread(p)[:, :, :3]
    width = img.shape[1]

    def columns(rgb):                       # the image columns with pixels of matplotlib's C0 / C1 colour
        return np.nonzero((np.abs(img - np.array(rgb) / 255).sum(axis=2) < 0.15).any(axis=0))[0]
    line, point = columns((0x1F, 0x77, 0xB4)), columns((0xFF, 0x7F, 0x0E))
    # the curve runs across the axes (and is in the legend); the reference point sits in the middle
    assert line.size and line.min() < 0.2 * width and line.max() > 0.8 * width
    assert ((point > 0.35 * width) & (point < 0.65 * width)).any(), "the reference point is drawn"
