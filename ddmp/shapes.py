"""Procedural meshes the project makes itself: the demo part and small test meshes."""
from __future__ import annotations

import numpy as np


def octahedron() -> tuple[np.ndarray, np.ndarray]:
    """Regular octahedron with unit circumradius: 6 vertices, 8 outward-facing faces."""
    V = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64)
    F = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4],
                  [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]], dtype=np.int64)
    return V, F


def grid(nx: int = 8, ny: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Flat open ``nx x ny`` grid of unit squares in z = 0, each split in two (a mesh with a boundary)."""
    xs, ys = np.meshgrid(np.arange(nx + 1, dtype=np.float64), np.arange(ny + 1, dtype=np.float64), indexing="ij")
    V = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1)
    idx = np.arange((nx + 1) * (ny + 1)).reshape(nx + 1, ny + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    F = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return V, F


def _polyline(points: list, spacing: float) -> np.ndarray:
    """Resample a polyline so that consecutive points are about ``spacing`` apart; corners are kept."""
    out = []
    for p, q in zip(points[:-1], points[1:]):
        p, q = np.asarray(p, float), np.asarray(q, float)
        k = max(1, int(round(np.linalg.norm(q - p) / spacing)))
        out.append(p + (q - p) * (np.arange(k)[:, None] / k))
    return np.concatenate(out)


def flanged_ring(segments: int = 48, spacing: float = None, inner: float = 0.5, outer: float = 1.0,
                 height: float = 0.5, fillet: float = 0.25) -> tuple[np.ndarray, np.ndarray]:
    """A CAD-like part: a thick ring (closed, genus 1) with flat faces, cylinders and a rounded edge.

    Its profile in the (r, z) half-plane, a rectangle whose top-outer corner is a quarter-circle
    fillet, is revolved about z in ``segments`` steps. Three rims are sharp 90-degree edges; the
    fillet is a curved patch joining the top and the outer cylinder smoothly.
    ``2 * segments * (profile points)`` faces: 32 segments give 832, 64 give 3,200.
    """
    if spacing is None:
        spacing = 2 * np.pi * 0.5 * (inner + outer) / segments
    # the fillet runs from the outer cylinder (t = pi/2) to the top face (t = 0)
    t = np.linspace(np.pi / 2, 0.0, max(2, int(round(0.5 * np.pi * fillet / spacing))) + 1)
    arc = np.stack([outer - fillet + fillet * np.sin(t), height - fillet + fillet * np.cos(t)], axis=1)
    loop = [(inner, 0.0), (outer, 0.0), *arc, (inner, height), (inner, 0.0)]
    prof = _polyline(loop, spacing)   # closed: the last point (= the first) is not repeated
    m = prof.shape[0]
    theta = 2 * np.pi * np.arange(segments) / segments
    r, z = prof[:, 0][:, None], prof[:, 1][:, None]
    V = np.stack([r * np.cos(theta), r * np.sin(theta), np.broadcast_to(z, (m, segments))], axis=2).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(m), np.arange(segments), indexing="ij")
    a = (i * segments + j).ravel()
    b = (((i + 1) % m) * segments + j).ravel()
    c = (((i + 1) % m) * segments + (j + 1) % segments).ravel()
    d = (i * segments + (j + 1) % segments).ravel()
    F = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    if _signed_volume(V, F) < 0:
        F = F[:, ::-1].copy()
    return V, F


def _signed_volume(V: np.ndarray, F: np.ndarray) -> float:
    t = V[F]
    return float(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6.0)
