"""The parts of a mesh for the subgraph mode (``config.part_faces``): each step of a fit on one part.

A part is a set of faces, its **own**, and the vertices it owns (each vertex belongs to the part of
the first face that uses it). Its step runs the networks over the part and its **halo**: the
vertices within ``halo`` rings of its own vertices on the vertex graph (PosNet) and the faces within
``halo`` rings of its own faces on the face graph (NormNet), with the vertices those faces use. A
GCN of ``L`` layers reads ``L`` rings, so with ``halo >= L`` and fixed batch statistics a part's
outputs on its own nodes are the whole mesh's exactly (``tests/test_parts.py``).

The part's :class:`~ddmp.method.problem.Problem` is the whole one restricted to those nodes: the
positions, normals and features of the whole mesh, and the whole graphs' operators restricted to
its rows and columns (not normalized anew), so that every node's row is the whole mesh's wherever
all its neighbours are in the part. Its ``vertex_rows`` and ``face_rows`` are the own nodes: the
loss of Eq. (10) is taken on them alone, each term normalized as the paper's over the part's own
vertices (E_pos, E_Lap, E_con) or own faces (E_nrm, E_bnf).

The parts come from recursive coordinate bisection of the face centroids: each cut halves a set
of faces (in proportion to the parts it is to hold) across its longest extent, so parts are
compact and of equal size to one face.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch_geometric.data import Data

from .graphs import pattern, rings
from .problem import Problem


def bisection(points: np.ndarray, n_parts: int) -> np.ndarray:
    """Labels ``[M]`` in ``0..n_parts-1`` from recursive coordinate bisection of ``points [M, d]``:
    a set meant for ``k`` parts is cut across its longest extent at the ``floor(k/2)/k`` quantile."""
    labels = np.zeros(len(points), dtype=np.int64)
    todo = [(np.arange(len(points)), n_parts, 0)]          # (members, parts to make of them, first label)
    while todo:                                            # one pass per part, not per point
        members, k, first = todo.pop()
        if k == 1:
            labels[members] = first
            continue
        p = points[members]
        axis = int(np.argmax(p.max(axis=0) - p.min(axis=0)))
        left = k // 2
        cut = int(round(len(members) * left / k))
        order = np.argsort(p[:, axis], kind="stable")
        todo += [(members[order[:cut]], left, first), (members[order[cut:]], k - left, first + left)]
    return labels


def _local(n: int, nodes: torch.Tensor) -> torch.Tensor:
    """``[n]``: each of ``n`` nodes' index among ``nodes``, ``-1`` where it is not one of them."""
    where = torch.full((n,), -1, dtype=torch.long)
    where[nodes] = torch.arange(len(nodes))
    return where


def _restricted(op: torch.Tensor, where: torch.Tensor) -> torch.Tensor:
    """The sparse CSR ``op [n, n]`` restricted to the rows and columns that ``where`` (:func:`_local`) keeps."""
    coo = op.to_sparse_coo().coalesce()
    (r, c), v = coo.indices(), coo.values()
    keep = (where[r] >= 0) & (where[c] >= 0)
    n = int((where >= 0).sum())
    return torch.sparse_coo_tensor(torch.stack([where[r[keep]], where[c[keep]]]), v[keep], (n, n)) \
        .coalesce().to_sparse_csr()


def _subgraph(graph: Data, nodes: torch.Tensor) -> Data:
    where = _local(graph.num_nodes, nodes)
    e = where[graph.edge_index]
    out = Data(edge_index=e[:, (e >= 0).all(dim=0)], num_nodes=len(nodes), adj_t=_restricted(graph.adj_t, where))
    if "mean_t" in graph:
        out.mean_t = _restricted(graph.mean_t, where)
    return out


@dataclass
class Part:
    """One part: its :class:`Problem` over the part and its halo (local indices; the rows whose
    loss counts set), the whole mesh's ids of that problem's vertices and faces, and where among
    them are the vertices and faces the part owns (every node is owned by one part)."""

    problem: Problem
    vertices: torch.Tensor         # [n_v] the whole mesh's vertex of each of the part's
    faces: torch.Tensor            # [n_f] the whole mesh's face of each of the part's
    own_vertex_rows: torch.Tensor  # the local ids of the vertices it owns, whatever rows its loss reads
    own_face_rows: torch.Tensor    # ... and of its own faces

    @property
    def own_vertices(self) -> torch.Tensor:
        """The whole mesh's ids of the vertices it owns."""
        return self.vertices[self.own_vertex_rows]

    @property
    def own_faces(self) -> torch.Tensor:
        """The whole mesh's ids of the faces it owns."""
        return self.faces[self.own_face_rows]


def n_parts_for(n_faces: int, part_faces: int) -> int:
    """How many parts of about ``part_faces`` faces; 1 (the whole mesh) at or above the mesh's size."""
    return max(1, math.ceil(n_faces / part_faces)) if part_faces else 1


def make_parts(p: Problem, n_parts: int, halo: int, own_loss: bool = True, spread: int = 1) -> list:
    """The mesh of ``p`` cut into ``n_parts`` parts (:func:`bisection` of the face centroids), each
    with its own nodes and a halo of ``halo`` rings (see the module's docstring). ``own_loss=False``:
    the loss is taken on all of a part's nodes, its halo's included (``part_loss: part``).
    ``spread > 1``: each part is ``spread`` clusters spread over the surface (the mesh is cut into
    ``n_parts * spread`` clusters, and neighbouring clusters go to different parts)."""
    F = p.faces.cpu().numpy()
    M, N = F.shape[0], p.x_in.shape[0]
    # bisection numbers its clusters so that neighbours have nearby labels: label mod n_parts spreads them
    labels = bisection(p.features[:, :3].cpu().numpy(), n_parts * spread) % n_parts
    first_face = np.full(N, M, dtype=np.int64)
    np.minimum.at(first_face, F.ravel(), np.repeat(np.arange(M), 3))
    vertex_labels = labels[first_face]
    adj_v = pattern(p.vertex_graph.edge_index, N)
    adj_f = pattern(p.face_graph.edge_index, M)
    parts = []
    for k in range(n_parts):                        # one pass per part; each is vectorized
        faces = np.flatnonzero(rings(adj_f, labels == k, halo))
        used = np.zeros(N, dtype=bool)
        used[F[faces].ravel()] = True
        vertices = np.flatnonzero(rings(adj_v, vertex_labels == k, halo) | used)
        parts.append(_part(p, torch.from_numpy(vertices), torch.from_numpy(faces), vertex_labels[vertices] == k,
                           labels[faces] == k, own_loss))
    return parts


def seam_faces(parts: list, p: Problem, depth: int = 3) -> np.ndarray:
    """A mask ``[M]`` of the faces within ``depth`` rings of a part boundary (a face with a
    neighbour owned by another part): where the parts meet, for the study's seam score."""
    owner = np.empty(p.faces.shape[0], dtype=np.int64)
    for k, part in enumerate(parts):
        owner[part.own_faces.cpu().numpy()] = k
    i, j = p.face_graph.edge_index.cpu().numpy()
    boundary = np.zeros(len(owner), dtype=bool)
    boundary[j[owner[i] != owner[j]]] = True
    return rings(pattern(p.face_graph.edge_index, len(owner)), boundary, depth)


def _part(p: Problem, vertices: torch.Tensor, faces: torch.Tensor, own_v: np.ndarray, own_f: np.ndarray,
          own_loss: bool) -> Part:
    """The part of ``vertices`` and ``faces`` (whole-mesh ids, ascending) that owns the nodes of the
    masks ``own_v``, ``own_f``; its loss on those alone where ``own_loss``, else on all."""
    device = p.x_in.device
    where = _local(p.x_in.shape[0], vertices)
    v, f = vertices.to(device), faces.to(device)
    rows_v, rows_f = (torch.from_numpy(np.flatnonzero(m)).to(device) for m in (own_v, own_f))
    sub = Problem(p.x_in[v], p.x_smooth[v], where[p.faces.cpu()[faces]].to(device), p.n_in[f], p.features[f],
                  _subgraph(p.vertex_graph.cpu(), vertices).to(device), _subgraph(p.face_graph.cpu(), faces).to(device),
                  vertex_rows=rows_v if own_loss else None, face_rows=rows_f if own_loss else None)
    return Part(sub, v, f, rows_v, rows_f)
