"""Normal filters and the vertex update, shared by the losses, the smoothing, the fit and the baselines.

Low-level on purpose: it imports only numpy, scipy, torch and :mod:`ddmp.method.graphs`, never a
baseline, so that everything above can use one copy of each filter.

* :func:`bilateral_filter`: ``S_bnf`` of Eq. (7), in torch over edge-adjacent faces (the loss E_bnf);
* :func:`filter_normals_bnf`: bilateral normal filtering (Zheng et al. 2011) in numpy over faces
  sharing a vertex (the BNF baseline and Table 4's BNF base shape);
* :func:`vertex_update`: Eq. (8) (Sun et al. 2007), vertices moved to agree with face normals.
"""
from __future__ import annotations

from typing import Optional

import numpy as np
import scipy.sparse as sp
import torch

from .graphs import face_edge_index

# --------------------------------------------------------------------------- torch (differentiable)


def bilateral_filter(n: torch.Tensor, centroids: torch.Tensor, areas: torch.Tensor, edge_index: torch.Tensor,
                     sigma_s: float = 0.3, sigma_c: Optional[float] = None, iterations: int = 1) -> torch.Tensor:
    """``S_bnf^(t)``: ``t`` passes of the bilateral normal filter over edge-adjacent faces.

        n_i <- normalize( sum_{j in N(i)} A_j W_c(|c_i - c_j|) W_s(|n_i - n_j|) n_j ),
        W_c(d) = exp(-d^2 / 2 sigma_c^2),  W_s(d) = exp(-d^2 / 2 sigma_s^2),

    ``sigma_c`` defaults to the mean centroid distance over ``edge_index``. A face with no
    neighbour keeps its normal. Shapes: ``n, centroids [N_f, 3]``, ``areas [N_f]`` -> ``[N_f, 3]``.
    """
    src, dst = edge_index
    d2c = (centroids[src] - centroids[dst]).pow(2).sum(dim=1)
    if sigma_c is None:
        # floored: where every centroid coincides (a small closed mesh that the initial smoothing
        # shrank to a point) 0/0 here made a NaN that torch.where below hid from the forward pass
        # but not from the backward one
        sigma_c = d2c.sqrt().mean().clamp(min=1e-12)
    w_spatial = areas[src] * torch.exp(-d2c / (2 * sigma_c ** 2))
    for _ in range(iterations):
        w = w_spatial * torch.exp(-(n[src] - n[dst]).pow(2).sum(dim=1) / (2 * sigma_s ** 2))
        acc = torch.zeros_like(n).index_add_(0, dst, w[:, None] * n[src])
        length = acc.norm(dim=1, keepdim=True)
        n = torch.where(length > 1e-12, acc / length.clamp(min=1e-12), n)
    return n

# --------------------------------------------------------------------------- numpy geometry


def face_geometry(V: np.ndarray, F: np.ndarray):
    """``(centroids [M, 3], unit normals [M, 3], areas [M])`` in float64."""
    tri = V[F]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    dbl = np.linalg.norm(cross, axis=1)
    return tri.mean(axis=1), cross / np.maximum(dbl, 1e-300)[:, None], 0.5 * dbl


def incidence(F: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """Face-vertex incidence ``[N_f, N_v]``."""
    rows = np.repeat(np.arange(F.shape[0]), 3)
    return sp.csr_matrix((np.ones(rows.size), (rows, F.ravel())), shape=(F.shape[0], n_vertices))


def vertex_ring_pairs(F: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """All ordered pairs ``(i, j)``, ``i != j``, of faces sharing at least one vertex, sorted by
    ``(i, j)`` (CSR order, so :func:`fixed_pattern` can reuse them without sorting)."""
    M = incidence(F, n_vertices)
    A = (M @ M.T).tocsr()
    A.sort_indices()
    A = A.tocoo()
    keep = A.row != A.col
    return A.row[keep], A.col[keep]


def fixed_pattern(i: np.ndarray, j: np.ndarray, n: int):
    """``values -> sparse [n, n]`` with the fixed pattern of the row-sorted pairs ``(i, j)``."""
    indptr = np.concatenate([[0], np.cumsum(np.bincount(i, minlength=n))])
    return lambda values: sp.csr_matrix((values, j, indptr), shape=(n, n))


def mean_adjacent_centroid_distance(V: np.ndarray, F: np.ndarray) -> float:
    """Mean distance between centroids of edge-adjacent faces (BNF's default sigma_c)."""
    c = V[F].mean(axis=1)
    src, dst = face_edge_index(F)
    return float(np.linalg.norm(c[src] - c[dst], axis=1).mean())

# --------------------------------------------------------------------------- numpy filters


def filter_normals_bnf(V: np.ndarray, F: np.ndarray, sigma_s: float = 0.35, sigma_c: float = None,
                       iterations: int = 20) -> np.ndarray:
    """Bilateral normal filtering (Zheng et al. 2011) over the faces sharing a vertex.

        n_i <- normalize( sum_{j ~ i} A_j exp(-|c_i - c_j|^2 / 2 sigma_c^2) exp(-|n_i - n_j|^2 / 2 sigma_s^2) n_j )

    ``sigma_c`` defaults to :func:`mean_adjacent_centroid_distance`. ``[N_v, 3], [N_f, 3] -> [N_f, 3]``.
    """
    c, n, area = face_geometry(V, F)
    if sigma_c is None:
        sigma_c = mean_adjacent_centroid_distance(V, F)
    i, j = vertex_ring_pairs(F, V.shape[0])
    matrix = fixed_pattern(i, j, F.shape[0])
    w_spatial = area[j] * np.exp(-np.sum((c[i] - c[j]) ** 2, axis=1) / (2 * sigma_c ** 2))
    for _ in range(iterations):
        # np.take: a row gather about twice as fast as fancy indexing
        d2 = np.sum((np.take(n, i, axis=0) - np.take(n, j, axis=0)) ** 2, axis=1)
        w = w_spatial * np.exp(-d2 / (2 * sigma_s ** 2))
        acc = matrix(w) @ n
        length = np.linalg.norm(acc, axis=1, keepdims=True)
        n = np.where(length > 1e-300, acc / np.maximum(length, 1e-300), n)
    return n


def vertex_update(V: np.ndarray, F: np.ndarray, normals: np.ndarray, iterations: int = 10) -> np.ndarray:
    """Move vertices to agree with target face normals (Sun et al. 2007; Eq. 8):

        x_i <- x_i + 1/|F_v(i)| sum_{j in F_v(i)} n_j (n_j . (c_j - x_i)),

    with the centroids ``c_j`` recomputed after every step. Shapes: ``V [N_v, 3]``,
    ``normals [N_f, 3]`` -> ``[N_v, 3]``.
    """
    M = incidence(F, V.shape[0]).T.tocsr()            # [N_v, N_f]
    count = np.maximum(np.asarray(M.sum(axis=1)).ravel(), 1.0)
    nnT = normals[:, :, None] * normals[:, None, :]    # [N_f, 3, 3]
    X = V.copy()
    for _ in range(iterations):
        c = X[F].mean(axis=1)
        # sum_j n_j n_j^T (c_j - x_i) = sum_j n_j (n_j . c_j) - (sum_j n_j n_j^T) x_i
        a = M @ (normals * np.einsum("ij,ij->i", normals, c)[:, None])
        B = (M @ nnT.reshape(-1, 9)).reshape(-1, 3, 3)
        X = X + (a - np.einsum("ijk,ik->ij", B, X)) / count[:, None]
    return X
