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

A :class:`Part` keeps only its node ids; its problem is built from the whole one when its step (or
its output pass) comes (:meth:`Part.problem`), by slicing the whole graphs' row-major operators and
edges by row, and dropped after it: together the parts' problems hold more than the whole mesh's
(their halos overlap), so they are never all alive at once.

The parts come from recursive coordinate bisection of the face centroids: each cut halves a set
of faces (in proportion to the parts it is to hold) across its longest extent, so parts are
compact and of equal size to one face. Or (``part_method: metis``) from METIS on the face graph
(:func:`metis`, through pymetis): with its parts a round steps 1-13 % fewer faces (own and halo)
on grayloc and carter at 2-16 parts (``studies/subgraph/results/cost.md``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
import scipy.sparse as sp
import torch
from torch_geometric.data import Data

from ..errors import InputError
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


def metis(adjacency: sp.csr_matrix, n_parts: int, seed: int = 0) -> np.ndarray:
    """Labels ``[M]`` in ``0..n_parts-1`` from METIS's k-way partition of the graph of ``adjacency``
    (symmetric, no self loops), balanced to METIS's default tolerance; the same for the same seed."""
    try:
        import pymetis
    except ImportError:
        raise InputError("part_method: metis needs pymetis (pip install pymetis)") from None
    graph = pymetis.CSRAdjacency(adjacency.indptr.astype(np.int64), adjacency.indices.astype(np.int64))
    return np.asarray(pymetis.part_graph(n_parts, graph, options=pymetis.Options(seed=seed)).vertex_part,
                      dtype=np.int64)


def _local(n: int, nodes: torch.Tensor) -> torch.Tensor:
    """``[n]``: each of ``n`` nodes' index among ``nodes``, ``-1`` where it is not one of them."""
    where = torch.full((n,), -1, dtype=torch.long, device=nodes.device)
    where[nodes] = torch.arange(len(nodes), device=nodes.device)
    return where


def _row_entries(start: torch.Tensor, end: torch.Tensor) -> tuple:
    """In a row-major structure whose row ``r`` holds the entries ``start[r] <= e < end[r]``: the
    positions of all of them, row after row, and the row (``0..len(start)-1``) of each."""
    count = end - start
    row = torch.repeat_interleave(torch.arange(len(start), device=start.device), count)
    first = torch.cumsum(count, 0) - count                  # each row's first place in the result
    return torch.arange(len(row), device=start.device) + (start - first)[row], row


def _restricted(op: torch.Tensor, nodes: torch.Tensor, where: torch.Tensor) -> torch.Tensor:
    """The sparse CSR ``op [n, n]`` restricted to the rows and columns of ``nodes`` (ascending;
    ``where`` is :func:`_local` of them), its entries in their own order."""
    crow, col = op.crow_indices(), op.col_indices()
    pos, row = _row_entries(crow[nodes], crow[nodes + 1])
    c = where[col[pos]]
    keep = c >= 0
    crow_part = torch.zeros(len(nodes) + 1, dtype=crow.dtype, device=crow.device)
    crow_part[1:] = torch.cumsum(torch.bincount(row[keep], minlength=len(nodes)), 0)
    return torch.sparse_csr_tensor(crow_part, c[keep], op.values()[pos[keep]], (len(nodes), len(nodes)))


def _subgraph(graph: Data, nodes: torch.Tensor, where: torch.Tensor) -> Data:
    """``graph`` on ``nodes`` (ascending; ``where`` is :func:`_local` of them). Its edges are sorted
    by target (``graphs._graph``), so a node's incoming edges are one run of them, found by
    bisection; they keep their order."""
    src, dst = graph.edge_index
    pos, row = _row_entries(torch.searchsorted(dst, nodes), torch.searchsorted(dst, nodes, right=True))
    s = where[src[pos]]
    keep = s >= 0
    out = Data(edge_index=torch.stack([s[keep], row[keep]]), num_nodes=len(nodes),
               adj_t=_restricted(graph.adj_t, nodes, where))
    if "mean_t" in graph:
        out.mean_t = _restricted(graph.mean_t, nodes, where)
    return out


@dataclass
class Part:
    """One part: the whole mesh's ids of the vertices and faces it runs on (its own and its halo's,
    ascending), where among them are the ones it owns (every node is owned by one part), and the
    rows whose loss counts (``None``: all of them)."""

    vertices: torch.Tensor         # [n_v] the whole mesh's vertex of each of the part's
    faces: torch.Tensor            # [n_f] the whole mesh's face of each of the part's
    own_vertex_rows: torch.Tensor  # the local ids of the vertices it owns, whatever rows its loss reads
    own_face_rows: torch.Tensor    # ... and of its own faces
    vertex_rows: Optional[torch.Tensor] = None   # the local ids whose loss counts (Problem.vertex_rows)
    face_rows: Optional[torch.Tensor] = None

    def problem(self, p: Problem) -> Problem:
        """The part's :class:`Problem` (local ids), built anew from the whole mesh's ``p`` at each call."""
        v, f = self.vertices, self.faces
        where_v = _local(p.x_in.shape[0], v)          # also the faces' corners' local ids
        return Problem(p.x_in[v], p.x_smooth[v], where_v[p.faces[f]], p.n_in[f], p.features[f],
                       _subgraph(p.vertex_graph, v, where_v), _subgraph(p.face_graph, f, _local(p.faces.shape[0], f)),
                       vertex_rows=self.vertex_rows, face_rows=self.face_rows)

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


def make_parts(p: Problem, n_parts: int, halo: int, own_loss: bool = True, spread: int = 1,
               method: str = "bisection") -> list:
    """The mesh of ``p`` cut into ``n_parts`` parts (:func:`bisection` of the face centroids, or
    ``method="metis"``: :func:`metis` of the face graph), each with its own nodes and a halo of
    ``halo`` rings (see the module's docstring). ``own_loss=False``: the loss is taken on all of a
    part's nodes, its halo's included (``part_loss: part``). ``spread > 1`` (bisection only): each
    part is ``spread`` clusters spread over the surface (the mesh is cut into ``n_parts * spread``
    clusters, and neighbouring clusters go to different parts)."""
    F = p.faces.cpu().numpy()
    M, N = F.shape[0], p.x_in.shape[0]
    adj_v = pattern(p.vertex_graph.edge_index, N)
    adj_f = pattern(p.face_graph.edge_index, M)
    if method == "metis":
        labels = metis(adj_f, n_parts)
    else:
        # bisection numbers its clusters so that neighbours have nearby labels: label mod n_parts spreads them
        labels = bisection(p.features[:, :3].cpu().numpy(), n_parts * spread) % n_parts
    first_face = np.full(N, M, dtype=np.int64)
    np.minimum.at(first_face, F.ravel(), np.repeat(np.arange(M), 3))
    vertex_labels = labels[first_face]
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
    rows_v, rows_f = (torch.from_numpy(np.flatnonzero(m)).to(device) for m in (own_v, own_f))
    return Part(vertices.to(device), faces.to(device), rows_v, rows_f, rows_v if own_loss else None,
                rows_f if own_loss else None)
