"""Initial smoothing: the base shape ``S(x_in)`` to which PosNet adds its displacement (Eq. 2)."""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..checks import edge_face_counts
from ..config import SMOOTHING_METHODS as METHODS
from .filters import filter_normals_bnf, vertex_update


def _row_normalize(W: sp.spmatrix) -> sp.csr_matrix:
    W = sp.csr_matrix(W)
    rs = np.asarray(W.sum(axis=1)).ravel()
    lonely = rs <= 0
    inv = np.where(lonely, 0.0, 1.0 / np.where(lonely, 1.0, rs))
    # a vertex with no usable neighbour stays where it is
    return sp.diags(inv) @ W + sp.diags(lonely.astype(np.float64))


def _border_rule(edges: np.ndarray, counts: np.ndarray, n: int, i: np.ndarray, j: np.ndarray, w: np.ndarray):
    """MeshLab's rule at open borders: a border vertex averages only its border neighbours (the
    edges with one face), weight 1 each. Drops the entries ``(i, j, w)`` of border-vertex rows and
    adds those of the border edges."""
    border = edges[counts == 1]
    on_border = np.zeros(n, dtype=bool)
    on_border[border.ravel()] = True
    keep = ~on_border[i]
    bi = np.concatenate([border[:, 0], border[:, 1]])
    bj = np.concatenate([border[:, 1], border[:, 0]])
    return (np.concatenate([i[keep], bi]), np.concatenate([j[keep], bj]),
            np.concatenate([w[keep], np.ones(len(bi))]))


def uniform_operator(F: np.ndarray, n: int) -> sp.csr_matrix:
    """One step of MeshLab's uniform ``laplacian_smooth`` (VCG ``VertexCoordLaplacian``).

    Every face adds each of its edges' far ends to a vertex, so an interior neighbour counts
    once per face on the shared edge (twice); the vertex itself counts once:
    ``x_i <- (x_i + sum_j w_ij x_j) / (1 + sum_j w_ij)``. As in MeshLab, a boundary vertex uses
    only its boundary edges (weight 1 each), so open borders do not shrink inwards.
    """
    edges, counts = edge_face_counts(F)
    i = np.concatenate([edges[:, 0], edges[:, 1]])
    j = np.concatenate([edges[:, 1], edges[:, 0]])
    w = np.concatenate([counts, counts]).astype(np.float64)
    i, j, w = _border_rule(edges, counts, n, i, j, w)
    W = sp.coo_matrix((w, (i, j)), shape=(n, n)) + sp.identity(n)
    return _row_normalize(W)


def laplacian_smooth(V: np.ndarray, F: np.ndarray, iterations: int = 30) -> np.ndarray:
    """Uniform Laplacian smoothing, ``iterations`` steps (paper default: 30)."""
    W = uniform_operator(F, V.shape[0])
    X = V.copy()
    for _ in range(iterations):
        X = W @ X
    return X


def cotangent_operator(V: np.ndarray, F: np.ndarray) -> sp.csr_matrix:
    """One step of MeshLab's ``laplacian_smooth`` with cotangent weights (VCG ``VertexCoordLaplacian``).

    Each face gives each of its edges ``(i, j)`` the cotangent of the angle opposite it, so an
    interior edge weighs ``w_ij = cot(alpha_ij) + cot(beta_ij)`` (no 1/2), and the vertex itself
    weighs 1: ``x_i <- (x_i + sum_j w_ij x_j) / (1 + sum_j w_ij)``. As in MeshLab, obtuse angles
    give negative weights that are kept, a vertex whose ``sum_j w_ij <= 0`` stays where it is, and
    a border vertex averages only its border neighbours (weight 1 each; :func:`uniform_operator`).
    A degenerate face (zero area) contributes nothing. ``[N_v, 3], [N_f, 3] -> [N_v, N_v]``.
    """
    n = V.shape[0]
    rows, cols, weights = [], [], []
    for k in range(3):
        a, b, c = F[:, k], F[:, (k + 1) % 3], F[:, (k + 2) % 3]
        u, v = V[a] - V[c], V[b] - V[c]
        sin_area = np.linalg.norm(np.cross(u, v), axis=1)
        cot = np.divide(np.einsum("ij,ij->i", u, v), sin_area, out=np.zeros(len(F)), where=sin_area > 0)
        rows += [a, b]
        cols += [b, a]
        weights += [cot, cot]
    edges, counts = edge_face_counts(F)
    i, j, w = _border_rule(edges, counts, n, np.concatenate(rows), np.concatenate(cols), np.concatenate(weights))
    W = sp.csr_matrix((w, (i, j)), shape=(n, n))
    moves = np.asarray(W.sum(axis=1)).ravel() > 0
    # rows of I + W sum to 1 + sum_j w_ij >= 1 where the vertex moves, to 1 where it stays
    return _row_normalize(sp.identity(n) + sp.diags(moves.astype(np.float64)) @ W)


def cotangent_smooth(V: np.ndarray, F: np.ndarray, iterations: int = 3) -> np.ndarray:
    """Table 4's LS-CW: ``iterations`` steps of :func:`cotangent_operator`, weights recomputed each step
    from the current positions (paper: 3 steps)."""
    X = V.copy()
    for _ in range(iterations):
        X = cotangent_operator(X, F) @ X
    return X


def smooth(V: np.ndarray, F: np.ndarray, method: str = "uniform", iterations: int = 30) -> np.ndarray:
    """Dispatch on ``method`` in :data:`METHODS` (``iterations`` is unused by ``bnf`` and ``none``)."""
    if method == "uniform":
        return laplacian_smooth(V, F, iterations)
    if method == "cotangent":
        return cotangent_smooth(V, F, iterations)
    if method == "bnf":
        # Table 4's "BNF" base shape: bilateral normal filtering with the BNF baseline's defaults
        return vertex_update(V, F, filter_normals_bnf(V, F, sigma_s=0.35, iterations=20), 10)
    if method == "none":
        return V.copy()
    raise ValueError(f"unknown smoothing '{method}' (choose from {', '.join(METHODS)})")
