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


def icosahedron() -> tuple[np.ndarray, np.ndarray]:
    """Regular icosahedron with unit circumradius: 12 vertices, 20 outward-facing faces."""
    p = (1 + 5 ** 0.5) / 2
    V = np.array([[-1, p, 0], [1, p, 0], [-1, -p, 0], [1, -p, 0], [0, -1, p], [0, 1, p],
                  [0, -1, -p], [0, 1, -p], [p, 0, -1], [p, 0, 1], [-p, 0, -1], [-p, 0, 1]], dtype=np.float64)
    F = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
                  [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
                  [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]], dtype=np.int64)
    return V / np.linalg.norm(V, axis=1, keepdims=True), F


def lumpy_sphere(subdivisions: int = 5, bumps: int = 64, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """An organic closed shape with a ground truth: a sphere pushed in and out by ``bumps`` smooth
    lumps of random place, width and height (fixed by ``seed``).

    The icosahedron is cut ``subdivisions`` times by edge midpoints (``20 * 4**subdivisions``
    faces: 5 give 20,480) and projected on the unit sphere; each vertex of direction ``n`` then
    lies at radius

        r(n) = 1 + sum_i a_i exp((n . c_i - 1) / w_i)

    for centres ``c_i`` on the sphere, widths ``w_i`` log-uniform in [0.003, 0.3] (lumps of about 4
    to 45 degrees) and heights ``a_i = +-h_i sqrt(w_i) / 2`` with ``h_i`` in [0.5, 1.5], so that
    narrow lumps are low and none is a spike. Since ``r > 0`` everywhere the surface is a radial
    graph, so it never meets itself, and its curvature ranges from broad swellings to small knobs
    and dents a few edges across."""
    import igl
    V, F = icosahedron()
    for _ in range(subdivisions):
        V, F = igl.upsample(V, F)
        V = V / np.linalg.norm(V, axis=1, keepdims=True)
    rng = np.random.default_rng(seed)
    c = rng.normal(size=(bumps, 3))
    c /= np.linalg.norm(c, axis=1, keepdims=True)
    w = np.exp(rng.uniform(np.log(0.003), np.log(0.3), bumps))
    a = rng.uniform(0.5, 1.5, bumps) * np.sqrt(w) / 2 * rng.choice([-1.0, 1.0], bumps)
    r = 1 + (a * np.exp((V @ c.T - 1) / w)).sum(axis=1)
    assert r.min() > 0, "the lumps must leave the radius positive"
    return V * r[:, None], np.ascontiguousarray(F, dtype=np.int64)
