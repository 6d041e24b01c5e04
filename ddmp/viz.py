"""Pictures: flat-shaded offscreen renders (faces optionally coloured by angular error) and
AAD curves. Needs matplotlib (``pip install ddmp[viz]``); nothing here is on the fitting path."""
from __future__ import annotations

from pathlib import Path
from typing import Optional, Sequence

import numpy as np

ERROR_RANGE_DEG = (0.0, 30.0)
# (azimuth, elevation) in degrees of the standard views
VIEWS = ((35.0, 25.0), (215.0, 25.0), (125.0, -30.0))


def _matplotlib():
    try:
        import matplotlib
    except ImportError:
        from .errors import InputError
        raise InputError("pictures need matplotlib: pip install 'ddmp[viz]'") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _rotation(azimuth: float, elevation: float) -> np.ndarray:
    a, e = np.radians(azimuth), np.radians(elevation)
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    Rx = np.array([[1, 0, 0], [0, np.cos(e), -np.sin(e)], [0, np.sin(e), np.cos(e)]])
    # looking down -y after the rotation: x right, z up
    return Rx @ Rz


def draw_mesh(ax, V: np.ndarray, F: np.ndarray, errors: Optional[np.ndarray] = None, view=VIEWS[0],
              cmap: str = "jet", frame: Optional[tuple] = None):
    """Orthographic painter's-algorithm render of ``(V, F)`` into a matplotlib axis.

    ``errors`` (degrees per face) colour the faces on ``ERROR_RANGE_DEG``; otherwise grey.
    Lambert shading from a light at the eye. ``frame = (center, radius)`` fixes the framing.
    """
    import matplotlib
    from matplotlib.collections import PolyCollection
    R = _rotation(*view)
    center, radius = frame if frame is not None else (0.5 * (V.max(0) + V.min(0)), 0.6 * np.ptp(V, 0).max())
    X = (V - center) @ R.T / radius
    tri = X[F]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    facing = -n[:, 1]                       # the eye looks along +y
    shade = 0.25 + 0.75 * np.abs(facing)
    if errors is None:
        rgb = np.full((len(F), 3), 0.75)
    else:
        lo, hi = ERROR_RANGE_DEG
        rgb = matplotlib.colormaps[cmap](np.clip((np.asarray(errors) - lo) / (hi - lo), 0, 1))[:, :3]
    colors = np.clip(rgb * shade[:, None], 0, 1)
    order = np.argsort(-tri[:, :, 1].mean(axis=1))   # far to near
    ax.add_collection(PolyCollection(tri[order][:, :, [0, 2]], facecolors=colors[order], edgecolors="none",
                                     antialiased=False))
    ax.set_xlim(-1, 1)
    ax.set_ylim(-1, 1)
    ax.set_aspect("equal")
    ax.axis("off")


def render(panels: Sequence[dict], path, views: Sequence = VIEWS[:1], size: tuple = (4.0, 4.0),
           colorbar: bool = True, dpi: int = 100) -> Path:
    """Render ``panels`` (dicts with ``V``, ``F``, optional ``errors``, ``title``) side by side,
    one row per view, to a PNG at ``path``."""
    plt = _matplotlib()
    fig, axes = plt.subplots(len(views), len(panels), figsize=(size[0] * len(panels), size[1] * len(views)),
                             squeeze=False)
    all_V = np.concatenate([p["V"] for p in panels])
    frame = (0.5 * (all_V.max(0) + all_V.min(0)), 0.6 * np.ptp(all_V, 0).max())
    for r, view in enumerate(views):
        for c, p in enumerate(panels):
            draw_mesh(axes[r][c], p["V"], p["F"], p.get("errors"), view, frame=frame)
            if r == 0 and p.get("title"):
                axes[r][c].set_title(p["title"], fontsize=11)
    if colorbar and any(p.get("errors") is not None for p in panels):
        import matplotlib.cm as cm
        from matplotlib.colors import Normalize
        sm = cm.ScalarMappable(norm=Normalize(*ERROR_RANGE_DEG), cmap="jet")
        fig.colorbar(sm, ax=axes.ravel().tolist(), shrink=0.6, label="angular error (deg)")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def plot_curves(curves: dict, path, reference: Optional[dict] = None, title: str = "") -> Path:
    """AAD against iteration: ``curves`` maps a label to ``(iterations, aad)``; ``reference``
    (label -> ``(iterations, aad)``) is drawn as points."""
    plt = _matplotlib()
    fig, ax = plt.subplots(figsize=(6, 4))
    for label, (x, y) in curves.items():
        ax.plot(x, y, label=label)
    for label, (x, y) in (reference or {}).items():
        ax.plot(x, y, "o", label=label)
    ax.set_xlabel("iteration")
    ax.set_ylabel("AAD (deg)")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    ax.set_title(title)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
