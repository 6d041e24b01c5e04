"""The five error terms of Eq. (10), each a pure function of tensors.

Notation: ``x [N_v, 3]`` vertex positions, ``n [N_f, 3]`` unit face normals,
``faces [N_f, 3]`` vertex indices, ``edge_index [2, E]`` a graph's directed edges
(``edge_index[0]`` the neighbour, ``edge_index[1]`` the node it is a neighbour of).
"""
from __future__ import annotations

from typing import Optional

import torch

from ..mesh import face_areas, face_centroids, face_normals
from .filters import bilateral_filter


def root(s: torch.Tensor) -> torch.Tensor:
    """``sqrt(s)`` with gradient 0 at ``s = 0`` instead of ``inf * 0 = NaN`` (an RMSE that is exactly
    zero, e.g. a term with nothing to correct at the first iteration); the same value and gradient
    wherever ``s > 1e-30``."""
    return torch.where(s > 0, s.clamp(min=1e-30).sqrt(), s)


def position_loss(x_out: torch.Tensor, x_in: torch.Tensor) -> torch.Tensor:
    """E_pos (Eq. 3): ``sqrt(1/N_v sum_i |x_out_i - x_in_i|^2)``. Shapes ``[N_v, 3]`` -> scalar."""
    return root((x_out - x_in).pow(2).sum(dim=1).mean())


def laplacian_loss(x_out: torch.Tensor, mean_t: torch.Tensor, rows: Optional[torch.Tensor] = None) -> torch.Tensor:
    """E_Lap (Eq. 4): ``sqrt(1/N_v sum_i |x_i - mean_{j in N(i)} x_j|^2)``.

    ``mean_t`` is the row-normalized vertex adjacency (:func:`ddmp.method.graphs.mean_adjacency`);
    ``rows``: the sum and ``N_v`` over these vertices only (a part's own; all where ``None``).
    """
    d = x_out - mean_t @ x_out
    return root((d if rows is None else d[rows]).pow(2).sum(dim=1).mean())


def normal_loss(n_out: torch.Tensor, n_in: torch.Tensor) -> torch.Tensor:
    """E_nrm (Eq. 6): ``1/N_f sum_i |n_out_i - n_in_i|_1``. Shapes ``[N_f, 3]`` -> scalar."""
    return (n_out - n_in).abs().sum(dim=1).mean()


def bilateral_loss(n_out: torch.Tensor, x: torch.Tensor, faces: torch.Tensor, edge_index: torch.Tensor,
                   sigma_s: float = 0.3, iterations: int = 1, target_grad: bool = True,
                   source: str = "normnet", rows: Optional[torch.Tensor] = None) -> torch.Tensor:
    """E_bnf (Eq. 7): ``1/N_f sum_i |n_out_i - S_bnf^(t)(m)_i|_1`` (over the faces ``rows`` only,
    a part's own, where given; the filter still reads all of ``n_out``).

    The centroids and areas of the filter come from the positions ``x`` (PosNet's output)
    detached from the gradient. ``m`` is ``n_out`` (``source="normnet"``, Eq. 7 as printed)
    or the face normals of the detached ``x`` (``source="posnet"``). With ``target_grad=False``
    the filtered target is a constant of the step; with ``True`` (``normnet`` only) the gradient
    also flows through ``S_bnf(n_out)``. ``edge_index`` is the face graph.
    """
    if source not in ("normnet", "posnet"):
        raise ValueError(f"source must be 'normnet' or 'posnet', got '{source}'")
    x = x.detach()
    centroids, areas = face_centroids(x, faces), face_areas(x, faces)
    if source == "posnet":
        m, target_grad = face_normals(x, faces), False
    else:
        m = n_out if target_grad else n_out.detach()
    with torch.set_grad_enabled(target_grad and torch.is_grad_enabled()):
        target = bilateral_filter(m, centroids, areas, edge_index, sigma_s=sigma_s, iterations=iterations)
    return normal_loss(n_out, target) if rows is None else normal_loss(n_out[rows], target[rows])


def consistency_loss(x_out: torch.Tensor, n_out: torch.Tensor, faces: torch.Tensor,
                     n_vertices: Optional[int] = None) -> torch.Tensor:
    """E_con (Eq. 9, per face corner): ``1/N_v sum_f sum_{v in f} |n_f . (x_v - c_f)|``.

    ``c_f`` is the centroid of face ``f`` under ``x_out``; gradients flow to both networks.
    Shapes: ``x_out [N_v, 3]``, ``n_out [N_f, 3]``, ``faces [N_f, 3]`` -> scalar; ``n_vertices``
    is ``N_v`` where the faces are a part's own (by default all of ``x_out``'s vertices).
    """
    tri = x_out[faces]
    offsets = tri - tri.mean(dim=1, keepdim=True)
    return (offsets * n_out[:, None, :]).sum(dim=2).abs().sum() / (x_out.shape[0] if n_vertices is None else n_vertices)
