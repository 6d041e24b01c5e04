"""Triangle meshes: the :class:`Mesh` arrays, geometry, and the normalizing transform.

Reading and writing files is :mod:`ddmp.io`; what a mesh must be to be fitted, :mod:`ddmp.checks`.

Arrays on the numpy side are ``V: float64 [N, 3]`` and ``F: int64 [M, 3]``; the geometry
functions below take torch tensors (``x: [N, 3]``, ``faces: [M, 3]``) because the fitting
loop and the losses need them differentiable, and the metrics reuse them.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import igl
import numpy as np
import torch

from .errors import InputError


@dataclass
class Mesh:
    """A triangle mesh. ``name`` is what error messages call it (usually its path); ``info`` is
    what its file had besides positions and faces (format, encoding, other vertex properties,
    texture coordinates; :mod:`ddmp.io`), so that a denoised copy is written as it came in."""

    V: np.ndarray
    F: np.ndarray
    name: str = "<mesh>"
    info: Optional[dict] = field(default=None, repr=False)

    @property
    def n_vertices(self) -> int:
        return int(self.V.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.F.shape[0])

# --------------------------------------------------------------------------- geometry (torch)

def face_centroids(x: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """Barycentres ``[M, 3]`` of the faces."""
    return x[faces].mean(dim=1)

def face_cross(x: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """Un-normalized face normals ``(x1 - x0) x (x2 - x0)``, ``[M, 3]``; their length is twice the area."""
    tri = x[faces]
    return torch.linalg.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0], dim=1)

def face_normals(x: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """Unit face normals ``[M, 3]`` (counter-clockwise orientation)."""
    return torch.nn.functional.normalize(face_cross(x, faces), dim=1)

def area_vertex_normals(x: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """Area-weighted unit vertex normals ``[N, 3]`` (the sum of the adjacent faces' :func:`face_cross`)."""
    cross, n = face_cross(x, faces), torch.zeros_like(x)
    for k in range(3):
        n.index_add_(0, faces[:, k], cross)
    return torch.nn.functional.normalize(n, dim=1)

def face_areas(x: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """Face areas ``[M]``."""
    return 0.5 * face_cross(x, faces).norm(dim=1)

def vertex_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Unit vertex normals ``[N, 3]`` (libigl's default weighting); zero for unreferenced vertices."""
    N = igl.per_vertex_normals(V, F)
    return np.nan_to_num(N)

def mean_edge_length(V: np.ndarray, F: np.ndarray) -> float:
    """Mean length of the unique undirected edges."""
    E = igl.edges(F)
    return float(np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1).mean())

def bbox_diagonal(V: np.ndarray) -> float:
    return float(igl.bounding_box_diagonal(np.ascontiguousarray(V, dtype=np.float64)))

# --------------------------------------------------------------------------- normalization

@dataclass(frozen=True)
class Transform:
    """``x_unit = (x - center) / scale``, the official preprocessing in one affine map.

    The official code centres on the bounding-box centre, scales to a unit bounding box
    (largest side 1) and then divides by the mean edge length of the noisy mesh; the
    product of the two divisions is ``scale``.
    """

    center: np.ndarray = field(default_factory=lambda: np.zeros(3))
    scale: float = 1.0

    @classmethod
    def fit(cls, V: np.ndarray, F: np.ndarray) -> "Transform":
        lo, hi = V.min(axis=0), V.max(axis=0)
        center = 0.5 * (lo + hi)
        box = float((hi - lo).max())
        if box <= 0:
            raise InputError("mesh has a zero-size bounding box")
        le_unit = mean_edge_length((V - center) / box, F)
        return cls(center=center, scale=box * le_unit)

    def apply(self, V: np.ndarray) -> np.ndarray:
        return (V - self.center) / self.scale

    def invert(self, V: np.ndarray) -> np.ndarray:
        return V * self.scale + self.center
