"""Classical denoisers, run on the same meshes and scored with the same metrics as DDMP.

Each is ``(mesh, **params) -> Mesh`` and works in the mesh's own frame (all of them are
scale-invariant). The two normal filters finish with :func:`vertex_update` (Sun et al. 2007,
Eq. 8 of the DDMP paper), which the fit's ablation variants use too.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .graphs import face_edge_index
from .mesh import Mesh
from .smoothing import cotangent_smooth, laplacian_smooth, uniform_operator

NAMES = ("bnf", "gnf", "laplacian", "taubin")


# --------------------------------------------------------------------------- geometry (numpy)


def _face_geometry(V: np.ndarray, F: np.ndarray):
    tri = V[F]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    dbl = np.linalg.norm(cross, axis=1)
    return tri.mean(axis=1), cross / np.maximum(dbl, 1e-300)[:, None], 0.5 * dbl


def _incidence(F: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """Face-vertex incidence ``[N_f, N_v]``."""
    rows = np.repeat(np.arange(F.shape[0]), 3)
    return sp.csr_matrix((np.ones(rows.size), (rows, F.ravel())), shape=(F.shape[0], n_vertices))


def vertex_ring_pairs(F: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """All ordered pairs ``(i, j)``, ``i != j``, of faces sharing at least one vertex, sorted by
    ``(i, j)`` (CSR order, so :func:`_pattern` can reuse them without sorting)."""
    M = _incidence(F, n_vertices)
    A = (M @ M.T).tocsr()
    A.sort_indices()
    A = A.tocoo()
    keep = A.row != A.col
    return A.row[keep], A.col[keep]


def _pattern(i: np.ndarray, j: np.ndarray, n: int):
    """``values -> sparse [n, n]`` with the fixed pattern of the row-sorted pairs ``(i, j)``."""
    indptr = np.concatenate([[0], np.cumsum(np.bincount(i, minlength=n))])
    return lambda values: sp.csr_matrix((values, j, indptr), shape=(n, n))


def mean_adjacent_centroid_distance(V: np.ndarray, F: np.ndarray) -> float:
    """Mean distance between centroids of edge-adjacent faces (BNF's default sigma_c)."""
    c = V[F].mean(axis=1)
    src, dst = face_edge_index(F)
    return float(np.linalg.norm(c[src] - c[dst], axis=1).mean())


# --------------------------------------------------------------------------- vertex update


def vertex_update(V: np.ndarray, F: np.ndarray, normals: np.ndarray, iterations: int = 10) -> np.ndarray:
    """Move vertices to agree with target face normals (Sun et al. 2007; Eq. 8):

        x_i <- x_i + 1/|F_v(i)| sum_{j in F_v(i)} n_j (n_j . (c_j - x_i)),

    with the centroids ``c_j`` recomputed after every step. Shapes: ``V [N_v, 3]``,
    ``normals [N_f, 3]`` -> ``[N_v, 3]``.
    """
    M = _incidence(F, V.shape[0]).T.tocsr()            # [N_v, N_f]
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


# --------------------------------------------------------------------------- BNF


def filter_normals_bnf(V: np.ndarray, F: np.ndarray, sigma_s: float = 0.35, sigma_c: float = None,
                       iterations: int = 20) -> np.ndarray:
    """Bilateral normal filtering (Zheng et al. 2011) over the faces sharing a vertex.

        n_i <- normalize( sum_{j ~ i} A_j exp(-|c_i - c_j|^2 / 2 sigma_c^2) exp(-|n_i - n_j|^2 / 2 sigma_s^2) n_j )

    ``sigma_c`` defaults to :func:`mean_adjacent_centroid_distance`.
    """
    c, n, area = _face_geometry(V, F)
    if sigma_c is None:
        sigma_c = mean_adjacent_centroid_distance(V, F)
    i, j = vertex_ring_pairs(F, V.shape[0])
    matrix = _pattern(i, j, F.shape[0])
    w_spatial = area[j] * np.exp(-np.sum((c[i] - c[j]) ** 2, axis=1) / (2 * sigma_c ** 2))
    for _ in range(iterations):
        # np.take: a row gather about twice as fast as fancy indexing
        w = w_spatial * np.exp(-np.sum((np.take(n, i, axis=0) - np.take(n, j, axis=0)) ** 2, axis=1) / (2 * sigma_s ** 2))
        acc = matrix(w) @ n
        length = np.linalg.norm(acc, axis=1, keepdims=True)
        n = np.where(length > 1e-300, acc / np.maximum(length, 1e-300), n)
    return n


def bnf(mesh: Mesh, sigma_s: float = 0.35, sigma_c: float = None, normal_iterations: int = 20,
        vertex_iterations: int = 10) -> Mesh:
    """Bilateral normal filtering, then the vertex update. Defaults reproduce the paper's BNF column."""
    n = filter_normals_bnf(mesh.V, mesh.F, sigma_s, sigma_c, normal_iterations)
    return Mesh(vertex_update(mesh.V, mesh.F, n, vertex_iterations), mesh.F.copy(), f"{mesh.name} (bnf)")


# --------------------------------------------------------------------------- GNF


def _padded_rows(P: sp.csr_matrix) -> np.ndarray:
    """The column indices of each row of ``P`` as ``[n, K_max]``, padded with the row's first entry."""
    counts = np.diff(P.indptr)
    k = int(counts.max())
    pos = np.minimum(np.arange(k)[None, :], counts[:, None] - 1)
    return P.indices[P.indptr[:-1, None] + pos]


def filter_normals_gnf(V: np.ndarray, F: np.ndarray, sigma_r: float = 0.35, sigma_s: float = None,
                       iterations: int = 20, eps: float = 1e-3) -> np.ndarray:
    """Guided normal filtering (Zhang et al. 2015), with 1-ring patches.

    Patch ``P_j``: face ``j`` and the faces sharing a vertex with it. Its consistency
    ``H(P) = D(P) R(P)``: ``D`` the largest normal difference of two faces in ``P``,
    ``R = max_e phi(e) / (eps + sum_e phi(e))`` over the patch's inner edges, ``phi(e)`` the
    normal difference across edge ``e``. The guidance normal of face ``i`` is the area-weighted
    mean normal of the most consistent patch containing ``i``; the normals are then filtered by
    a joint bilateral filter whose range kernel compares guidance normals:

        n_i <- normalize( sum_{j in P_i} A_j exp(-|c_i - c_j|^2 / 2 sigma_s^2) exp(-|g_i - g_j|^2 / 2 sigma_r^2) n_j )

    ``sigma_s`` defaults to the mean distance between centroids of edge-adjacent faces.
    """
    c, n, area = _face_geometry(V, F)
    nf = F.shape[0]
    if sigma_s is None:
        sigma_s = mean_adjacent_centroid_distance(V, F)
    i, j = vertex_ring_pairs(F, V.shape[0])
    matrix = _pattern(i, j, nf)
    P = sp.csr_matrix((np.ones(i.size + nf), (np.r_[i, np.arange(nf)], np.r_[j, np.arange(nf)])), shape=(nf, nf))
    P.sort_indices()
    rows = _padded_rows(P)                                       # [N_f, K] members of each patch
    ea, eb = face_edge_index(F)
    inner = ea < eb                                              # each undirected face-graph edge once
    ea, eb = ea[inner], eb[inner]
    # which patches contain both faces of an edge: column-wise product of memberships
    both = P[:, ea].multiply(P[:, eb]).tocsr()                   # [N_f patches, N_edges]
    both.sort_indices()
    w_spatial = area[j] * np.exp(-np.sum((c[i] - c[j]) ** 2, axis=1) / (2 * sigma_s ** 2))
    w_self = area                                                # the face itself: distance 0
    for _ in range(iterations):
        phi = np.linalg.norm(np.take(n, ea, axis=0) - np.take(n, eb, axis=0), axis=1)
        inner_phi = sp.csr_matrix((phi[both.indices], both.indices, both.indptr), shape=both.shape)
        total = np.asarray(inner_phi.sum(axis=1)).ravel()
        peak = inner_phi.max(axis=1).toarray().ravel()
        # largest |n_k - n_l| in a patch, from the smallest dot product: |a - b|^2 = 2 - 2 a.b
        min_dot = np.empty(nf)
        n32 = n.astype(np.float32)
        for start in range(0, nf, 8192):                         # chunks bound the [chunk, K, K] memory
            nn = np.take(n32, rows[start:start + 8192], axis=0)
            min_dot[start:start + 8192] = np.matmul(nn, nn.transpose(0, 2, 1)).min(axis=(1, 2))
        D = np.sqrt(np.maximum(2.0 - 2.0 * min_dot, 0.0))
        H = D * peak / (eps + total)
        best = rows[np.arange(nf), np.argmin(np.take(H, rows), axis=1)]   # most consistent patch containing each face
        g_patch = P @ (area[:, None] * n)
        g_patch /= np.maximum(np.linalg.norm(g_patch, axis=1, keepdims=True), 1e-300)
        g = np.take(g_patch, best, axis=0).astype(np.float32)
        # |g_i - g_j|^2 = 2 - 2 g_i.g_j for unit vectors; float32 halves the memory traffic of the gathers
        dist2 = np.maximum(2.0 - 2.0 * np.einsum("ij,ij->i", np.take(g, i, axis=0), np.take(g, j, axis=0)), 0.0)
        w = w_spatial * np.exp(-dist2 / (2 * sigma_r ** 2))
        acc = matrix(w) @ n + w_self[:, None] * n
        n = acc / np.maximum(np.linalg.norm(acc, axis=1, keepdims=True), 1e-300)
    return n


def gnf(mesh: Mesh, sigma_r: float = 0.35, sigma_s: float = None, normal_iterations: int = 30,
        vertex_iterations: int = 20) -> Mesh:
    """Guided normal filtering, then the vertex update.

    The iteration counts were chosen on the paper's fandisk and block inputs (the paper tuned
    its GNF column by hand per mesh); sigma_r and sigma_s follow the GNF paper.
    """
    n = filter_normals_gnf(mesh.V, mesh.F, sigma_r, sigma_s, normal_iterations)
    return Mesh(vertex_update(mesh.V, mesh.F, n, vertex_iterations), mesh.F.copy(), f"{mesh.name} (gnf)")


# --------------------------------------------------------------------------- Laplacian, Taubin


def laplacian(mesh: Mesh, iterations: int = 10, weights: str = "uniform") -> Mesh:
    """Laplacian smoothing: ``uniform`` (MeshLab's rule at borders) or ``cotangent`` weights."""
    if weights not in ("uniform", "cotangent"):
        raise ValueError(f"weights must be 'uniform' or 'cotangent', got '{weights}'")
    smooth = laplacian_smooth if weights == "uniform" else cotangent_smooth
    return Mesh(smooth(mesh.V, mesh.F, iterations), mesh.F.copy(), f"{mesh.name} (laplacian)")


def taubin(mesh: Mesh, lam: float = 0.5, mu: float = -0.53, iterations: int = 10) -> Mesh:
    """Taubin's lambda|mu smoothing (1995): ``iterations`` pairs of uniform Laplacian steps,
    ``x <- x + lam (W x - x)`` then ``x <- x + mu (W x - x)``; ``mu < -lam`` undoes the shrinkage."""
    W = uniform_operator(mesh.F, mesh.n_vertices)
    X = mesh.V.copy()
    for _ in range(iterations):
        X = X + lam * (W @ X - X)
        X = X + mu * (W @ X - X)
    return Mesh(X, mesh.F.copy(), f"{mesh.name} (taubin)")


def get(name: str):
    """The baseline function called ``name`` (one of :data:`NAMES`)."""
    if name not in NAMES:
        raise ValueError(f"unknown baseline '{name}' (choose from {', '.join(NAMES)})")
    return globals()[name]
