"""The two dual graphs of a mesh as PyG ``Data``, and the fixed operators derived from them.

* vertex graph ``G_v``: one node per vertex, an edge per mesh edge in both directions
  (``2E`` directed edges);
* face graph ``G_f``: one node per face, an edge per pair of faces sharing a mesh edge, in
  both directions (``3F`` directed edges on a closed manifold mesh; boundary edges add none).

Both graphs are fixed during fitting, so everything GCNConv would recompute each call is
computed here once: ``adj_t``, the GCN-normalized adjacency ``D^-1/2 (A + I) D^-1/2`` as a
sparse CSR tensor, which ``GCNConv(normalize=False)`` consumes directly.
"""
from __future__ import annotations

import warnings

import igl
import numpy as np
import scipy.sparse as sp
import torch
from torch_geometric.data import Data

# torch warns that sparse CSR is "beta" on first use; the operations used here are stable.
warnings.filterwarnings("ignore", message="Sparse CSR tensor support is in beta state")
warnings.filterwarnings("ignore", message="Sparse invariant checks are implicitly disabled")


def pattern(edge_index: torch.Tensor, n: int) -> sp.csr_matrix:
    """The 0/1 pattern of a graph's ``edge_index [2, E]`` over ``n`` nodes, as a scipy CSR matrix."""
    i, j = edge_index.cpu().numpy()
    return sp.csr_matrix((np.ones(len(i), dtype=np.int8), (i, j)), shape=(n, n))


def rings(adjacency: sp.csr_matrix, seed: np.ndarray, depth: int) -> np.ndarray:
    """The nodes within ``depth`` hops of the boolean mask ``seed`` (itself included), as a mask."""
    mask = seed.copy()
    for _ in range(depth):
        # counted in int64: a count of marked neighbours in the pattern's own (small) dtype could wrap
        mask = mask | (adjacency @ mask.astype(np.int64) > 0)
    return mask


def _sparse_csr(row: torch.Tensor, col: torch.Tensor, val: torch.Tensor, n: int) -> torch.Tensor:
    return torch.sparse_coo_tensor(torch.stack([row, col]), val, (n, n)).coalesce().to_sparse_csr()


def gcn_adjacency(edge_index: torch.Tensor, num_nodes: int) -> torch.Tensor:
    """``D^-1/2 (A + I) D^-1/2`` as sparse CSR ``[n, n]``, with ``D`` the degree of ``A + I``.

    PyG's own ``gcn_norm`` (what ``GCNConv(normalize=True)`` computes on every call), converted to
    CSR once; ``adj_t[i, j]`` is the weight of the message from ``j`` to ``i``.
    """
    from torch_geometric.nn.conv.gcn_conv import gcn_norm
    (src, dst), weight = gcn_norm(edge_index, None, num_nodes, add_self_loops=True)
    return _sparse_csr(dst, src, weight, num_nodes)


def mean_adjacency(edge_index: torch.Tensor, num_nodes: int) -> torch.Tensor:
    """Row-normalized adjacency ``D^-1 A`` as sparse CSR: ``(M x)_i`` is the mean of ``i``'s neighbours.

    An isolated node's row is empty, so ``x - M x`` is ``x`` there; callers that care drop such nodes.
    """
    src, dst = edge_index
    deg = torch.bincount(dst, minlength=num_nodes).clamp(min=1).to(torch.float32)
    return _sparse_csr(dst, src, 1.0 / deg[dst], num_nodes)


def _graph(edge_index: np.ndarray, num_nodes: int) -> Data:
    ei = torch.from_numpy(np.ascontiguousarray(edge_index, dtype=np.int64))
    # sort by (target, source) so that scatter-based code sees a deterministic order
    order = np.lexsort((edge_index[0], edge_index[1]))
    ei = ei[:, torch.from_numpy(order)]
    return Data(edge_index=ei, num_nodes=num_nodes, adj_t=gcn_adjacency(ei, num_nodes))


def vertex_graph(F: np.ndarray, num_vertices: int) -> Data:
    """``G_v`` from ``igl.edges``: ``edge_index [2, 2E]``, ``adj_t`` (GCN), ``mean_t`` (uniform Laplacian)."""
    E = igl.edges(np.ascontiguousarray(F, dtype=np.int64))
    edge_index = np.concatenate([E.T, E[:, ::-1].T], axis=1)
    data = _graph(edge_index, num_vertices)
    data.mean_t = mean_adjacency(data.edge_index, num_vertices)
    return data


def face_edge_index(F: np.ndarray) -> np.ndarray:
    """Directed pairs ``[2, <=3F]`` of faces sharing an edge, from ``igl.triangle_triangle_adjacency``.

    libigl marks a boundary edge's missing neighbour with -1; those entries are dropped
    (the official code lets them index face -1, i.e. the last face).
    """
    F = np.ascontiguousarray(F, dtype=np.int64)
    TT = igl.triangle_triangle_adjacency(F)[0]
    src = TT.ravel()
    dst = np.repeat(np.arange(F.shape[0], dtype=np.int64), 3)
    keep = src >= 0
    return np.stack([src[keep], dst[keep]])


def face_graph(F: np.ndarray) -> Data:
    """``G_f``: ``edge_index [2, <=3F]`` (:func:`face_edge_index`) and ``adj_t`` (GCN)."""
    return _graph(face_edge_index(F), F.shape[0])
