"""Classical denoisers, run on the same meshes and scored with the same metrics as DDMP.

Each is ``(mesh, **params) -> Mesh`` and works in the mesh's own frame (all of them are
scale-invariant); :data:`BASELINES` names them for the command line and :func:`run_baseline`.
The two normal filters finish with :func:`ddmp.method.filters.vertex_update` (Sun et al. 2007, Eq. 8 of
the DDMP paper). A new baseline is a function here and one entry in :data:`BASELINES`.
"""
from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from .errors import InputError
from .io.cleanup import clean_input
from .mesh import Mesh
from .method.filters import (
    face_geometry,
    filter_normals_bnf,
    fixed_pattern,
    mean_adjacent_centroid_distance,
    vertex_ring_pairs,
    vertex_update,
)
from .method.graphs import face_edge_index
from .method.smoothing import cotangent_smooth, laplacian_smooth, uniform_operator
from .run.result import DenoiseResult, as_mesh, load_ground_truth, score
from .runtime import versions

# --------------------------------------------------------------------------- BNF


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
    c, n, area = face_geometry(V, F)
    nf = F.shape[0]
    if sigma_s is None:
        sigma_s = mean_adjacent_centroid_distance(V, F)
    i, j = vertex_ring_pairs(F, V.shape[0])
    matrix = fixed_pattern(i, j, nf)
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


#: name -> function; the command line's choices and :func:`run_baseline` read this.
BASELINES = {"bnf": bnf, "gnf": gnf, "laplacian": laplacian, "taubin": taubin}
NAMES = tuple(BASELINES)


def get(name: str):
    """The baseline function called ``name`` (a key of :data:`BASELINES`)."""
    if name not in BASELINES:
        raise InputError(f"unknown baseline '{name}' (choose from {', '.join(BASELINES)})")
    return BASELINES[name]


def run_baseline(name: str, mesh, gt=None, **params) -> DenoiseResult:
    """Run baseline ``name`` with the same inputs and outputs as :func:`ddmp.denoise`."""
    mesh = as_mesh(mesh)
    gt_mesh = load_ground_truth(gt, mesh)
    fn = get(name)
    work, input_map = clean_input(mesh)
    start = time.perf_counter()
    try:
        V = fn(work, **params).V
    except (TypeError, ValueError) as exc:
        raise InputError(f"baseline {name}: {exc}") from None
    wall = time.perf_counter() - start
    out = Mesh(input_map.positions(V), input_map.output_faces().copy(), f"{mesh.name} ({name})")
    metrics = {"input": mesh.name, "method": name, "params": params, "wall_time_s": round(wall, 3),
               "n_vertices": mesh.n_vertices, "n_faces": mesh.n_faces, "versions": versions()}
    metrics.update(score(mesh, out, gt_mesh))
    return DenoiseResult(out, {"method": name, **params}, metrics)
