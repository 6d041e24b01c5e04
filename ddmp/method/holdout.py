"""A validation set inside the mesh (``config.holdout``): vertices whose noisy positions the fit never
reads, so that the output's error there estimates its error against the clean surface.

A fraction ``holdout`` of the vertices, spread over the surface (no two held-out vertices, or
with ``holdout_rings = k`` no two discs of ``k`` rings, touch), is left out of everything that
reads the noisy positions:

* E_pos (Eq. 3) is taken over the other vertices;
* E_nrm (Eq. 6) over the faces that use none of the held-out vertices (their noisy normals read
  the held-out positions), or with ``holdout_normals: filled`` over all faces, those that use one
  with the normal of the filled positions (below) as their target;
* NormNet's input (centroid, normal, area) is computed from the positions with each held-out
  vertex replaced by the mean of its neighbours (harmonic for discs, :func:`filled`), so that its
  noise cannot reach PosNet through NormNet and E_con.

E_Lap, E_con and E_bnf read the networks' outputs only. PosNet's base ``S(x_in)`` still holds a
share of each held-out value (:func:`own_share` measures it): a constant of the fit, so it shifts
the held-out error, not the iteration of its minimum.

With noise independent from vertex to vertex, the held-out error (:func:`holdout_error`),

    e = 1/|H| sum_{i in H} |x_out_i - x_in_i|^2,

is ``|x_out - x_clean|^2`` on ``H`` plus the noise variance, so it falls and rises with the true
error. For scans, whose noise is correlated over a few rings, the held-out vertices are discs of
``k`` rings and only their interiors (within ``k // 2`` rings of each centre) are scored, so that
noise fitted at the disc's rim does not reach the scored vertices. The faces of scored vertices
alone (discs of ``k >= 2`` rings have them) give the same estimate on normals
(:func:`holdout_normal_error`), the quantity the AAD scores.
"""
from __future__ import annotations

import dataclasses
from typing import Optional

import numpy as np
import scipy.sparse as sp
import torch

from ..mesh import face_areas, face_centroids, face_normals
from . import graphs
from .problem import Problem


def spread_centres(edge_index: torch.Tensor, n: int, fraction: float, seed: int, rings: int = 0) -> np.ndarray:
    """The sorted ids of about ``fraction * n / |disc|`` vertices, no two closer than ``2 rings + 2``
    hops (so their discs of ``rings`` rings neither overlap nor touch), drawn with ``seed``.

    One round of Luby's rule: candidates drawn at random, each kept where no candidate within the
    exclusion distance has a lower random priority; the candidate rate is raised until the discs
    cover about ``fraction`` of the vertices."""
    A = graphs.pattern(edge_index, n)
    gen = np.random.default_rng(seed)
    priority, draw = gen.permutation(n), gen.random(n)
    reach = (A + sp.identity(n, dtype=np.int64, format="csr")).astype(bool).astype(np.int64)
    near = reach
    for _ in range(2 * rings):                          # 2 rings + 1 hops: two centres that near conflict
        near = (near @ reach).astype(bool).astype(np.int64)
    rate, centres = fraction, np.zeros(0, dtype=np.int64)
    for _ in range(8):                                  # a few rounds: the kept share is below the rate
        cand = np.flatnonzero(draw < rate)
        sub = near[cand][:, cand].tocoo()
        clash = sub.row[(sub.row != sub.col) & (priority[cand][sub.col] < priority[cand][sub.row])]
        keep = np.ones(len(cand), dtype=bool)
        keep[clash] = False
        centres = cand[keep]
        covered = graphs.rings(A, np.isin(np.arange(n), centres), rings).sum()
        if covered >= 0.9 * fraction * n or rate >= 1:
            break
        rate = min(1.0, rate * fraction * n / max(covered, 1))
    return centres


def filled(x: torch.Tensor, held: torch.Tensor, mean_t: torch.Tensor, sweeps: int = 1) -> torch.Tensor:
    """``x`` with the held-out vertices (mask ``held [N_v]``) replaced by the mean of their neighbours,
    ``sweeps`` Jacobi sweeps of it (one is exact where no two held-out vertices touch)."""
    out = x.clone()
    out[held] = 0
    for _ in range(sweeps):
        out = torch.where(held[:, None], mean_t @ out, x)
    return out


def own_share(problem: Problem, vertices: torch.Tensor, smooth) -> float:
    """The mean weight of each held-out vertex's own noisy position in its smoothed base ``S(x_in)``:
    the change of ``S`` at a vertex per unit change of its input there, measured by moving the
    held-out vertices' inputs along one axis (``smooth(x) -> S(x)``, linear smoothers exact)."""
    x = problem.x_in.double()
    step = 1e-3 * float((x.max(dim=0).values - x.min(dim=0).values).norm())
    moved = x.clone()
    moved[vertices, 0] += step
    return float(((smooth(moved) - smooth(x))[vertices, 0] / step).mean())


def hold_out(p: Problem, fraction: float, seed: int, rings: int = 0, normals: str = "dropped") -> Problem:
    """``p`` with a held-out set (the module's docstring): its ``holdout`` (the scored vertices),
    ``vertex_data_rows`` / ``face_data_rows`` (the vertices and faces whose noisy data the loss
    reads) and NormNet's ``features`` from the filled positions. ``normals="filled"``: every face
    stays in E_nrm, the faces that use a held-out vertex with ``n_in`` from the filled positions."""
    n_v, device = p.x_in.shape[0], p.x_in.device
    centres = spread_centres(p.vertex_graph.edge_index, n_v, fraction, seed, rings)
    A = graphs.pattern(p.vertex_graph.edge_index, n_v)
    at_centres = np.isin(np.arange(n_v), centres)
    held_np = graphs.rings(A, at_centres, rings)
    is_scored = torch.from_numpy(graphs.rings(A, at_centres, rings // 2)).to(device)
    held = torch.from_numpy(held_np).to(device)
    F = p.faces
    touched = held[F].any(dim=1)
    x_fill = filled(p.x_in, held, p.vertex_graph.mean_t, sweeps=1 if rings == 0 else 4 * (rings + 1) ** 2)
    n_fill = face_normals(x_fill, F)              # the untouched faces' are their noisy normals
    features = torch.cat([face_centroids(x_fill, F), n_fill, face_areas(x_fill, F)[:, None]], dim=1)
    faces = dict(n_in=n_fill) if normals == "filled" else dict(face_data_rows=torch.nonzero(~touched).squeeze(1))
    inner = torch.nonzero(is_scored[F].all(dim=1)).squeeze(1)
    return dataclasses.replace(p, features=features, holdout=torch.nonzero(is_scored).squeeze(1),
                               holdout_faces=inner if len(inner) else None,
                               vertex_data_rows=torch.nonzero(~held).squeeze(1), **faces)


def holdout_error(x: torch.Tensor, p: Problem) -> Optional[float]:
    """``1/|H| sum_{i in H} |x_i - x_in_i|^2`` over the scored held-out vertices ``H`` (``None``
    without a hold-out), in the fit's frame."""
    if p.holdout is None:
        return None
    h = p.holdout
    return float((x[h].double() - p.x_in[h].double()).pow(2).sum(dim=1).mean())


def holdout_normal_error(x: torch.Tensor, p: Problem) -> Optional[float]:
    """``1/|H_f| sum_{f in H_f} |n_f(x) - n_f(x_in)|^2`` over the faces ``H_f`` whose vertices are all
    scored (``None`` where there are none: single held-out vertices share no face): the output's
    normals against the noisy ones that no term read."""
    if p.holdout_faces is None:
        return None
    tri = p.faces[p.holdout_faces]
    return float((face_normals(x.double(), tri) - face_normals(p.x_in.double(), tri)).pow(2).sum(dim=1).mean())
