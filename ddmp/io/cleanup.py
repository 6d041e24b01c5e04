"""From the mesh in a file to the mesh the networks fit, and back.

* :func:`weld` merges vertices closer than a tolerance relative to the bounding box (STL, and
  meshes exported with unwelded corners, store every corner on its own; the fit needs the
  connectivity). Always on; a mesh without duplicates is left exactly as it is.
* :func:`repair` (``ddmp denoise --repair``) removes degenerate, zero-area and duplicate faces,
  cuts non-manifold edges and vertices apart and drops unreferenced vertices.
* :func:`clean_input` does all of it and returns, beside the mesh to fit, the
  :class:`ddmp.io.frame.InputMap` of its vertices to the input's.
"""
from __future__ import annotations

from typing import Optional

import igl
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..checks import check_arrays, check_topology, edge_face_counts, referenced
from ..mesh import Mesh
from .frame import InputMap

#: vertices closer than this times the bounding-box diagonal (per coordinate) are one vertex
WELD_TOLERANCE = 1e-9


def weld(V: np.ndarray, F: np.ndarray, tolerance: float = WELD_TOLERANCE):
    """Merge duplicate vertices (libigl's ``remove_duplicate_vertices``), keeping input order.

    Returns ``(V_w [K, 3], F_w [M, 3], index [N], first [K])``: ``index[i]`` is the welded vertex
    of input vertex ``i``; welded vertex ``k`` is input vertex ``first[k]``, the first of its
    group, and the groups are in the order of their first vertex, so a mesh without duplicates
    gives ``index = first = arange(N)``.
    """
    n = V.shape[0]
    diag = float(np.linalg.norm(np.ptp(V, axis=0))) if n else 0.0
    _, _, group = igl.remove_duplicate_vertices(np.ascontiguousarray(V), tolerance * diag)
    group = np.asarray(group, dtype=np.int64).ravel()
    first = np.full(int(group.max()) + 1 if n else 0, n, dtype=np.int64)
    np.minimum.at(first, group, np.arange(n))
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    index = rank[group]
    return V[first[order]], index[F], index, first[order]


def repair(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """Make ``(V, F)`` something DDMP can fit: an edge-manifold mesh of proper triangles.

    In order: faces with a repeated index, zero-area faces and repeated faces (the same three
    vertices, in any order; the first is kept) are removed; every vertex whose faces form more
    than one fan across manifold edges gets one copy per fan (this cuts non-manifold edges and
    non-manifold vertices apart); unreferenced vertices are dropped.

    Returns ``(V_r, F_r, origin [K], report)``: ``origin[k]`` is the vertex of ``V`` that
    repaired vertex ``k`` came from (in increasing order), ``report`` the counts of each change.
    """
    report = {}
    F = _drop_bad_faces(V, F, report)
    comp, n_comp = _fans(F, report)
    m = F.shape[0]
    vertex_of_comp = np.zeros(n_comp, dtype=np.int64)
    vertex_of_comp[comp] = F.ravel()
    # new vertices ordered by the vertex they came from: the input order is kept, copies follow
    order = np.lexsort((np.arange(n_comp), vertex_of_comp))
    rank = np.empty_like(order)
    rank[order] = np.arange(n_comp)
    F_r = rank[comp].reshape(m, 3)
    origin = vertex_of_comp[order]
    used = referenced(F, V.shape[0]) if F.size else np.zeros(0, dtype=np.int64)
    report["vertices_split"] = int(n_comp - used.size)
    report["unreferenced_vertices_dropped"] = int(V.shape[0] - used.size)
    V_r = V[origin]
    # a fan joined to itself around a non-manifold edge (rare) leaves that edge: drop its extra faces
    _, counts = edge_face_counts(F_r)
    if (counts > 2).any():
        F_r, extra = _drop_extra_faces(F_r)
        report["faces_dropped_at_non_manifold_edges"] = extra
        V_r, F_r, kept, _ = drop_unreferenced(V_r, F_r)
        origin = origin[kept]
    report = {k: v for k, v in report.items() if v}
    return V_r, F_r, origin, report


def _drop_bad_faces(V: np.ndarray, F: np.ndarray, report: dict) -> np.ndarray:
    """``F`` without faces with a repeated index, zero-area faces and repeated faces (counted in ``report``)."""
    keep = (F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 2] != F[:, 0])
    report["faces_with_a_repeated_vertex"] = int((~keep).sum())
    F = F[keep]
    scale = float(np.ptp(V[referenced(F, V.shape[0])], axis=0).max()) if F.size else 1.0
    area = igl.doublearea(V, F) if F.size else np.zeros(0)
    keep = area > 1e-12 * scale * scale
    report["zero_area_faces"] = int((~keep).sum())
    F = F[keep]
    _, first = np.unique(np.sort(F, axis=1), axis=0, return_index=True)
    report["repeated_faces"] = int(F.shape[0] - first.size)
    return F[np.sort(first)]


def _fans(F: np.ndarray, report: dict) -> tuple[np.ndarray, int]:
    """The fan of each face corner: one vertex per corner, corners joined across manifold edges,
    the connected components are the fans. Returns ``(component [3 M], count)``."""
    m = F.shape[0]
    corner = np.arange(3 * m).reshape(m, 3)                      # corner (f, j) of vertex F[f, j]
    a, b = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]).T
    ca = np.concatenate([corner[:, 0], corner[:, 1], corner[:, 2]])
    cb = np.concatenate([corner[:, 1], corner[:, 2], corner[:, 0]])
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    _, inverse, count = np.unique(np.stack([lo, hi], 1), axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    report["non_manifold_edges"] = int((count > 2).sum())
    manifold = count[inverse] == 2
    # the two half-edges of each manifold edge, side by side
    order = np.argsort(inverse[manifold], kind="stable")
    h = np.flatnonzero(manifold)[order].reshape(-1, 2)
    h0, h1 = h[:, 0], h[:, 1]
    # corner of vertex lo on each side, then of vertex hi
    c_lo0 = np.where(a[h0] == lo[h0], ca[h0], cb[h0])
    c_lo1 = np.where(a[h1] == lo[h1], ca[h1], cb[h1])
    c_hi0 = np.where(a[h0] == hi[h0], ca[h0], cb[h0])
    c_hi1 = np.where(a[h1] == hi[h1], ca[h1], cb[h1])
    rows, cols = np.r_[c_lo0, c_hi0], np.r_[c_lo1, c_hi1]
    graph = sp.coo_matrix((np.ones(rows.size), (rows, cols)), shape=(3 * m, 3 * m))
    n_comp, comp = connected_components(graph, directed=False)
    return comp, n_comp


def _drop_extra_faces(F: np.ndarray) -> tuple[np.ndarray, int]:
    """Remove the faces beyond the first two on each edge shared by more than two."""
    half = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    face = np.tile(np.arange(F.shape[0]), 3)
    _, inverse = np.unique(half, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    order = np.lexsort((face, inverse))
    rank_in_edge = np.arange(order.size) - np.searchsorted(inverse[order], inverse[order])
    drop = np.zeros(F.shape[0], dtype=bool)
    drop[face[order][rank_in_edge >= 2]] = True
    return F[~drop], int(drop.sum())


def drop_unreferenced(V: np.ndarray, F: np.ndarray):
    """``(V_c, F_c, kept, remap)`` without the vertices no face uses (libigl's
    ``remove_unreferenced``; order kept): ``V_c = V[kept]``, ``remap[i]`` the new index or -1."""
    V_c, F_c, remap, kept = igl.remove_unreferenced(np.ascontiguousarray(V), np.ascontiguousarray(F))
    return V_c, F_c, kept.ravel(), remap.ravel()


def clean_input(mesh: Mesh, repair_mesh: bool = False) -> tuple[Mesh, InputMap]:
    """Weld, repair (if asked), check and compact ``mesh``: the mesh to fit and its map back.

    Raises :class:`ddmp.InputError` where the mesh cannot be fitted (naming ``--repair`` where
    that would help).
    """
    V_w, F_w, index, first = weld(mesh.V, mesh.F)
    welded = mesh.n_vertices - V_w.shape[0]
    report = {"duplicate_vertices_welded": int(welded)} if welded else {}
    if repair_mesh:
        V_r, F_r, origin, changes = repair(V_w, F_w)
        if changes:
            report.update(changes)
            work = Mesh(V_r, F_r, mesh.name)
            check_topology(work)
            return work, InputMap(mesh, first[origin], np.full(mesh.n_vertices, -1), F_r, True, report)
    check_topology(Mesh(V_w, F_w, mesh.name), hint=True)
    # unreferenced vertices take no part in the fit and are written back unchanged
    V_c, F_c, kept, remap = drop_unreferenced(V_w, F_w)
    work = Mesh(V_c, F_c, mesh.name)
    return work, InputMap(mesh, first[kept], remap[index], work.F, False, report)


def describe(report: dict) -> Optional[str]:
    """One line for the command line: what welding and repair changed."""
    if not report:
        return None
    return ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in report.items())


def validate(mesh: Mesh, repair_hint: bool = True) -> None:
    """Refuse what DDMP cannot fit, each case with a one-line message naming the mesh:
    :func:`check_arrays`, then :func:`check_topology` of the mesh with duplicate vertices welded.

    Accepted as they are: boundaries, several connected components, unreferenced vertices (the
    fit ignores them and writes them back unchanged), duplicate vertices (welded).
    """
    check_arrays(mesh)
    V, F, _, _ = weld(mesh.V, mesh.F)
    check_topology(Mesh(V, F, mesh.name), hint=repair_hint)
