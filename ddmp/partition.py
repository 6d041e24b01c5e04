"""Partitioned fitting (``parts: K``): the networks run part by part within an iteration, so that
only one part's activations are alive at a time. Memory falls with K; time does not.

What stays as in the full-graph fit, and what does not:

* **Forward pass: exact.** A part is a set of core faces (:func:`bisect` of the face centroids)
  and the vertices it owns, plus a halo: every node within the networks' depth (12 GCN layers)
  of what the part's loss terms read, so the outputs there depend only on nodes inside the part.
  Batch norm's statistics would still be the part's own; they are instead taken from one forward
  pass over the whole graph without autograd (:meth:`ddmp.nets.GCNStack.batch_stats`, two layers
  alive at a time) and handed to every part.
* **Loss: exact.** Each term is a sum over vertices or faces: a part adds its core's share with
  the whole mesh's denominators (:func:`part_loss`); the RMSE terms E_pos and E_Lap are
  differentiated through the whole mesh's value, ``d sqrt(S/N) = dS / (2 N sqrt(S/N))``; E_bnf's
  ``sigma_c`` and its filter geometry come from the whole mesh's forward pass.
* **Gradient: exact up to one lag.** Batch norm's backward pass,
  ``dh = gamma / sigma (dy - mean(dy) - h^ mean(dy h^))``, needs two means of the whole graph's
  upstream gradient per channel; given them it is node-local, and each part applies it on the
  nodes it owns (:class:`ddmp.nets.GivenStatsBatchNorm`). The means are summed over the parts
  during the backward pass and used in the next iteration (in the first, each part's own means
  stand in). At fixed weights this is exact after ``depth + 1`` passes (a layer's means depend
  on those above it; ``tests/test_partition.py``); in a fit the weights move between passes, so
  the means lag. The parts' gradients are summed and one Adam step is taken per iteration, so an
  iteration means what it means in the full fit.
* The reported loss and the output are the whole-graph forward pass's, as in the full fit.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
import scipy.sparse as sp
import torch

from .filters import bilateral_filter
from .mesh import face_areas, face_centroids, face_normals


def bisect(points: np.ndarray, parts: int) -> np.ndarray:
    """Recursive coordinate bisection: labels ``[N]`` in ``0..parts-1``, each cell cut across its
    longest side so that the part sizes differ by at most one. Shapes: ``points [N, 3]``."""
    labels = np.zeros(len(points), dtype=np.int64)
    cells = [(np.arange(len(points)), 0, parts)]          # (members, first label, number of parts)
    while cells:
        idx, first, k = cells.pop()
        if k == 1:
            labels[idx] = first
            continue
        axis = np.ptp(points[idx], axis=0).argmax()
        order = idx[np.argsort(points[idx, axis], kind="stable")]
        cut = len(order) * (k // 2) // k
        cells += [(order[:cut], first, k // 2), (order[cut:], first + k // 2, k - k // 2)]
    return labels


def grow(adjacency: sp.csr_matrix, mask: np.ndarray, rings: int) -> np.ndarray:
    """``mask`` and every node within ``rings`` edges of it. ``adjacency [N, N]``, ``mask [N]`` bool."""
    mask = mask.copy()
    for _ in range(rings):
        reached = adjacency @ mask.astype(np.float32) > 0
        if not (reached & ~mask).any():
            break
        mask |= reached
    return mask


def _scipy(csr: torch.Tensor) -> sp.csr_matrix:
    return sp.csr_matrix((csr.values().cpu().numpy(), csr.col_indices().cpu().numpy(),
                          csr.crow_indices().cpu().numpy()), shape=tuple(csr.shape))


def _restrict(matrix: sp.csr_matrix, index: np.ndarray, device) -> torch.Tensor:
    """``matrix[index][:, index]`` as a torch sparse CSR tensor (the whole mesh's weights kept)."""
    sub = matrix[index][:, index].tocsr()
    sub.sort_indices()
    return torch.sparse_csr_tensor(torch.as_tensor(sub.indptr, dtype=torch.int64),
                                   torch.as_tensor(sub.indices, dtype=torch.int64),
                                   torch.as_tensor(sub.data, dtype=torch.float32),
                                   size=sub.shape).to(device)


@dataclass
class Part:
    """One part of a partitioned fit, in local indices (``vertices``/``faces`` are the global ids)."""

    vertices: torch.Tensor      # [n_v] global vertex ids: owned, what the terms read, the halo
    faces: torch.Tensor         # [n_f] global face ids: core and halo
    own: torch.Tensor           # [n_v] bool: the vertices whose E_pos and E_Lap this part adds
    core: torch.Tensor          # [n_f] bool: the faces whose E_nrm, E_bnf and E_con this part adds
    local_faces: torch.Tensor   # [n_f, 3] the faces, indexing ``vertices``
    face_edges: torch.Tensor    # [2, E_p] face-graph edges inside the part, local
    adj_v: torch.Tensor         # the whole mesh's GCN adjacency restricted to the part (CSR)
    mean_v: torch.Tensor        # the uniform-Laplacian mean operator restricted (CSR)
    adj_f: torch.Tensor

    @property
    def size(self) -> tuple:
        return int(self.vertices.numel()), int(self.faces.numel())


def make_parts(faces: torch.Tensor, n_vertices: int, vertex_graph, face_graph, x: torch.Tensor, parts: int,
               depth: int, bnf_iterations: int) -> list:
    """Split a mesh into ``parts`` :class:`Part` s with halos deep enough for exact outputs.

    ``depth`` is the number of GCN layers; E_bnf's filter reads ``bnf_iterations`` rings of faces
    around a core face, E_Lap one ring of vertices around an owned one, E_con a core face's corners.
    """
    device = faces.device
    F = faces.cpu().numpy()
    labels = bisect(face_centroids(x, faces).cpu().numpy(), parts)
    owner = np.full(n_vertices, parts, dtype=np.int64)
    np.minimum.at(owner, F.ravel(), np.repeat(labels, 3))   # a shared vertex belongs to its lowest part
    A_v, A_f = _scipy(vertex_graph.adj_t), _scipy(face_graph.adj_t)
    M_v = _scipy(vertex_graph.mean_t)
    ring_v = (A_v != 0).astype(np.float32).tocsr()
    ring_f = (A_f != 0).astype(np.float32).tocsr()
    fe = face_graph.edge_index.cpu().numpy()
    out = []
    for k in range(parts):
        core = labels == k
        own = owner == k
        read = own | grow(ring_v, own, 1)                   # E_Lap's neighbours
        read[F[core].ravel()] = True                        # E_con's corners
        face_set = grow(ring_f, core, depth + bnf_iterations)
        vertex_set = grow(ring_v, read, depth)
        vertex_set[F[face_set].ravel()] = True              # so that every part face indexes the part
        vid, fid = np.flatnonzero(vertex_set), np.flatnonzero(face_set)
        local_v = np.full(n_vertices, -1, dtype=np.int64)
        local_v[vid] = np.arange(len(vid))
        local_f = np.full(F.shape[0], -1, dtype=np.int64)
        local_f[fid] = np.arange(len(fid))
        inside = (local_f[fe[0]] >= 0) & (local_f[fe[1]] >= 0)
        t = lambda a, dtype=torch.int64: torch.as_tensor(a, dtype=dtype, device=device)  # noqa: E731
        out.append(Part(t(vid), t(fid), t(own[vid], torch.bool), t(core[fid], torch.bool), t(local_v[F[fid]]),
                        t(local_f[fe[:, inside]]), _restrict(A_v, vid, device), _restrict(M_v, vid, device),
                        _restrict(A_f, fid, device)))
    return out


def mean_centroid_distance(x: torch.Tensor, faces: torch.Tensor, edge_index: torch.Tensor) -> torch.Tensor:
    """E_bnf's default ``sigma_c``: the mean distance between edge-adjacent face centroids."""
    c = face_centroids(x, faces)
    return (c[edge_index[0]] - c[edge_index[1]]).norm(dim=1).mean()


def part_loss(x: Optional[torch.Tensor], n: Optional[torch.Tensor], part: Part, whole: dict, k: dict,
              x_in: torch.Tensor, n_in: torch.Tensor, x_geometry: torch.Tensor, counts: tuple,
              sigma_c: Optional[torch.Tensor], config) -> torch.Tensor:
    """A part's share of Eq. (10): summed over the parts, its gradient is the whole loss's.

    ``x [n_v, 3]``, ``n [n_f, 3]``: the networks' outputs on the part; ``x_in``, ``n_in``: the
    noisy positions and normals on the part; ``whole``: the terms of the whole mesh (E_pos and
    E_Lap's values scale their gradients); ``x_geometry``: the whole forward pass's positions on
    the part (E_bnf's filter geometry, detached there anyway); ``counts = (N_v, N_f)`` of the mesh.
    """
    n_v, n_f = counts
    total = x.new_zeros(()) if x is not None else n.new_zeros(())
    for name, weight in k.items():
        if name not in whole or weight == 0:
            continue
        if name in ("pos", "lap"):
            d = x - x_in if name == "pos" else x - part.mean_v @ x
            # d sqrt(S/N) = dS / (2 N sqrt(S/N)), with the whole mesh's sqrt(S/N)
            share = d[part.own].pow(2).sum() / (2 * n_v * whole[name].detach().clamp(min=1e-12))
        elif name == "nrm":
            share = (n - n_in)[part.core].abs().sum() / n_f
        elif name == "bnf":
            geometry = x_geometry.detach()
            centroids, areas = face_centroids(geometry, part.local_faces), face_areas(geometry, part.local_faces)
            if config.bnf_source == "posnet":
                m, grad = face_normals(geometry, part.local_faces), False
            else:
                m, grad = (n if config.bnf_target_grad else n.detach()), config.bnf_target_grad
            with torch.set_grad_enabled(grad):
                target = bilateral_filter(m, centroids, areas, part.face_edges, sigma_s=config.bnf_sigma_s,
                                          sigma_c=sigma_c, iterations=config.bnf_iterations)
            share = (n - target)[part.core].abs().sum() / n_f
        else:                                                   # con
            tri = x[part.local_faces[part.core]]
            offsets = tri - tri.mean(dim=1, keepdim=True)
            share = (offsets * n[part.core][:, None, :]).sum(dim=2).abs().sum() / n_v
        total = total + weight * share
    return total
