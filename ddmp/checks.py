"""What DDMP needs of a mesh's arrays and connectivity, in numpy (and libigl): each failure one line.

No torch, and nothing of :mod:`ddmp.io`: the readers' loader and the input cleanup call these checks
(:func:`ddmp.io.cleanup.validate`), and the mesh geometry does not need them.
"""
from __future__ import annotations

import igl
import numpy as np

from .errors import InputError
from .mesh import Mesh


def edge_face_counts(F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique undirected edges ``[E, 2]`` (sorted pairs) and how many faces use each ``[E]``."""
    half = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]], axis=0)
    half.sort(axis=1)
    edges, counts = np.unique(half, axis=0, return_counts=True)
    return edges, counts

#: BatchNorm in training mode needs more than one node per channel: at least 2 faces and 2 vertices
MIN_FACES = 2
#: coordinates beyond this overflow float32 arithmetic in the fit (and squares overflow float64)
MAX_COORDINATE = 1e30


def check_arrays(mesh: Mesh) -> None:
    """Shapes, index ranges, finite coordinates of a sane magnitude."""
    V, F, name = mesh.V, mesh.F, mesh.name
    if V.ndim != 2 or V.shape[0] == 0 or F.ndim != 2 or F.shape[0] == 0:
        raise InputError(f"{name}: empty mesh (no vertices or no faces)")
    if V.shape[1] != 3:
        raise InputError(f"{name}: vertices must be 3-D, got {V.shape[1]} coordinates")
    if F.shape[1] != 3:
        raise InputError(f"{name}: faces must be triangles, got {F.shape[1]} corners")
    if F.min() < 0 or F.max() >= V.shape[0]:
        bad = int(np.argmax((F < 0).any(axis=1) | (F >= V.shape[0]).any(axis=1)))
        raise InputError(f"{name}: face {bad} has a vertex index outside [0, {V.shape[0]}) "
                         f"({', '.join(str(i) for i in F[bad])})")
    used = V[referenced(F, V.shape[0])]
    bad = ~np.isfinite(used).all(axis=1)
    if bad.any():
        raise InputError(f"{name}: {int(bad.sum())} vertices of its faces have NaN or infinite coordinates")
    big = float(np.abs(used).max())
    if big > MAX_COORDINATE:
        raise InputError(f"{name}: coordinates up to {big:.3g}, beyond what the fit can compute with "
                         f"(|x| <= {MAX_COORDINATE:g}); rescale the mesh")


def referenced(F: np.ndarray, n_vertices: int) -> np.ndarray:
    """The vertex indices that faces use, sorted (``np.unique(F)``, in linear time)."""
    return np.flatnonzero(np.bincount(F.ravel(), minlength=n_vertices))


def check_topology(mesh: Mesh, hint: bool = True) -> None:
    """What the fit needs of a mesh whose duplicate vertices are welded: proper triangles of
    non-zero area, every edge shared by at most two faces, and enough faces for BatchNorm.
    ``hint``: name ``--repair`` where it would fix the problem."""
    V, F, name = mesh.V, mesh.F, mesh.name
    fix = "; --repair removes them" if hint else ""
    degenerate = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 2] == F[:, 0])
    if degenerate.any():
        raise InputError(f"{name}: {int(degenerate.sum())} faces with a repeated vertex (degenerate triangles; "
                         f"first: face {int(np.argmax(degenerate))}){fix}")
    used = referenced(F, V.shape[0])
    scale = float(np.ptp(V[used], axis=0).max())
    if not scale > 0:
        raise InputError(f"{name}: all vertices of its faces are at one point")
    dbl = igl.doublearea(V, F)
    zero = dbl <= 1e-12 * scale * scale
    if zero.any():
        raise InputError(f"{name}: {int(zero.sum())} zero-area faces (first: face {int(np.argmax(zero))}){fix}")
    if not igl.is_edge_manifold(F)[0]:
        _, counts = edge_face_counts(F)
        raise InputError(f"{name}: {int((counts > 2).sum())} non-manifold edges (shared by more than two faces)"
                         + ("; --repair cuts them apart" if hint else ""))
    if F.shape[0] < MIN_FACES or used.size < MIN_FACES:
        raise InputError(f"{name}: {F.shape[0]} face(s): too small to fit; the networks' batch normalization "
                         f"needs at least {MIN_FACES} faces and {MIN_FACES} vertices")
    pairs = used.size * (used.size - 1) // 2
    if pairs <= 3 * F.shape[0] and edge_face_counts(F)[0].shape[0] == pairs:
        # Â = 1/n everywhere: every GCN layer gives all vertices the same row, so PosNet cannot move
        # them apart, and the initial smoothing shrinks such a closed mesh to a point
        raise InputError(f"{name}: every vertex is joined to every other ({used.size} vertices, as in a "
                         "tetrahedron): too small to fit; PosNet would give all of them one position")

