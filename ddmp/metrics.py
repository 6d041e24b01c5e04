"""Scores against a ground truth: AAD (degrees) and AHD (fraction of the GT bounding-box diagonal)."""
from __future__ import annotations

import igl
import numpy as np
import torch

from .errors import InputError
from .mesh import bbox_diagonal, face_normals


def check_same_connectivity(F: np.ndarray, F_gt: np.ndarray, name: str = "ground truth") -> None:
    """AAD compares face ``i`` with face ``i``: the two meshes must share their face list."""
    if F.shape != F_gt.shape or not np.array_equal(F, F_gt):
        raise InputError(f"{name}: connectivity differs from the input mesh "
                         f"({F_gt.shape[0]} vs {F.shape[0]} faces"
                         f"{'' if F.shape != F_gt.shape else ', same count but different indices'}); "
                         "AAD needs identical faces")


def face_angle_errors(V, V_gt, F) -> torch.Tensor:
    """Angle in degrees between each face normal of ``(V, F)`` and of ``(V_gt, F)``, ``[M]``.

    Takes numpy arrays or tensors (on any device); invariant to a common similarity transform.
    """
    V = torch.as_tensor(V, dtype=torch.float64)
    V_gt = torch.as_tensor(V_gt, dtype=torch.float64, device=V.device)
    F = torch.as_tensor(F, dtype=torch.long, device=V.device)
    cos = (face_normals(V, F) * face_normals(V_gt, F)).sum(dim=1).clamp(-1.0, 1.0)
    return torch.rad2deg(torch.arccos(cos))


def aad(V, V_gt, F) -> float:
    """AAD: the mean of :func:`face_angle_errors`, in degrees."""
    return float(face_angle_errors(V, V_gt, F).mean())


def mean_surface_distance(V_a: np.ndarray, F_a: np.ndarray, V_b: np.ndarray, F_b: np.ndarray,
                          seed: int = 0) -> float:
    """Mean distance from ``3 |F_a|`` area-uniform samples of surface A to surface B."""
    _, _, X = igl.random_points_on_mesh(3 * F_a.shape[0], V_a, F_a, seed)
    sqr_d, _, _ = igl.point_mesh_squared_distance(X, V_b, F_b)
    return float(np.sqrt(sqr_d).mean())


def ahd(V: np.ndarray, F: np.ndarray, V_gt: np.ndarray, F_gt: np.ndarray, seed: int = 0) -> float:
    """Average of both one-sided mean surface distances, over the GT bounding-box diagonal.

    Multiply by 1e3 for the paper's unit.
    """
    V, V_gt = np.asarray(V, dtype=np.float64), np.asarray(V_gt, dtype=np.float64)
    F, F_gt = np.asarray(F, dtype=np.int64), np.asarray(F_gt, dtype=np.int64)
    d = 0.5 * (mean_surface_distance(V, F, V_gt, F_gt, seed) + mean_surface_distance(V_gt, F_gt, V, F, seed))
    return d / bbox_diagonal(V_gt[np.unique(F_gt)])


def evaluate(V: np.ndarray, F: np.ndarray, V_gt: np.ndarray, F_gt: np.ndarray, seed: int = 0) -> dict:
    """``{"aad_deg": ..., "ahd": ...}``; AAD needs identical connectivity, AHD does not."""
    check_same_connectivity(F, F_gt)
    return {"aad_deg": aad(V, V_gt, F), "ahd": ahd(V, F, V_gt, F_gt, seed)}
