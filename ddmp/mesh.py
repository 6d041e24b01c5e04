"""Triangle meshes: I/O through libigl, validation, geometry, and the normalizing transform.

Arrays on the numpy side are ``V: float64 [N, 3]`` and ``F: int64 [M, 3]``; the geometry
functions below take torch tensors (``x: [N, 3]``, ``faces: [M, 3]``) because the fitting
loop and the losses need them differentiable, and the metrics reuse them.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Union

import igl
import numpy as np
import torch

from .errors import InputError
from .files import atomic_path

MESH_SUFFIXES = (".obj", ".ply", ".off", ".stl")
PathLike = Union[str, os.PathLike]

@dataclass
class Mesh:
    """A triangle mesh. ``name`` is what error messages call it (usually its path)."""

    V: np.ndarray
    F: np.ndarray
    name: str = "<mesh>"

    @property
    def n_vertices(self) -> int:
        return int(self.V.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.F.shape[0])

# --------------------------------------------------------------------------- I/O

def load(path: PathLike, validate_mesh: bool = True) -> Mesh:
    """Read an OBJ, PLY, OFF or STL file (:mod:`ddmp.readers`; polygons are fan-triangulated)
    and check it (:func:`validate`). The vertices and faces are the file's, in its order."""
    from .readers import ReadError, read
    path = Path(path)
    name = str(path)
    if not path.is_file():
        raise InputError(f"{name}: no such file")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise InputError(f"{name}: unsupported format '{path.suffix}' (use one of {', '.join(MESH_SUFFIXES)})")
    try:
        V, F = read(path)
    except ReadError as exc:
        raise InputError(f"{name}: {exc}") from None
    except MemoryError:
        raise InputError(f"{name}: too large to read into memory") from None
    except OSError as exc:
        raise InputError(f"{name}: cannot be read ({exc.strerror or exc})") from None
    mesh = Mesh(np.ascontiguousarray(V, dtype=np.float64), np.ascontiguousarray(F, dtype=np.int64), name)
    if validate_mesh:
        validate(mesh)
    return mesh

def save(path: PathLike, V: np.ndarray, F: np.ndarray) -> Path:
    """Write a mesh atomically (:func:`ddmp.files.atomic_path`): never a half-written file at ``path``."""
    path = Path(path)
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise InputError(f"{path}: unsupported output format '{path.suffix}' (use one of {', '.join(MESH_SUFFIXES)})")
    with atomic_path(path) as tmp:
        igl.write_triangle_mesh(tmp, np.ascontiguousarray(V, dtype=np.float64), np.ascontiguousarray(F, dtype=np.int64))
    return path

# --------------------------------------------------------------------------- validation

def edge_face_counts(F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique undirected edges ``[E, 2]`` (sorted pairs) and how many faces use each ``[E]``."""
    half = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]], axis=0)
    half.sort(axis=1)
    edges, counts = np.unique(half, axis=0, return_counts=True)
    return edges, counts

#: BatchNorm in training mode needs more than one node per channel: at least 2 faces and 2 vertices
MIN_FACES = 2
#: coordinates beyond this overflow float32 arithmetic in the fit (and squares overflow float64)
MAX_COORDINATE = 1e30


def validate(mesh: Mesh, repair_hint: bool = True) -> None:
    """Refuse what DDMP cannot fit, each case with a one-line message naming the mesh:
    :func:`check_arrays`, then :func:`check_topology` of the mesh with duplicate vertices welded.

    Accepted as they are: boundaries, several connected components, unreferenced vertices (the
    fit ignores them and writes them back unchanged), duplicate vertices (welded).
    """
    check_arrays(mesh)
    from .cleanup import weld
    V, F, _, _ = weld(mesh.V, mesh.F)
    check_topology(Mesh(V, F, mesh.name), hint=repair_hint)


def check_arrays(mesh: Mesh) -> None:
    """Shapes, index ranges, finite coordinates of a sane magnitude."""
    V, F, name = mesh.V, mesh.F, mesh.name
    if V.ndim != 2 or V.shape[0] == 0 or F.ndim != 2 or F.shape[0] == 0:
        raise InputError(f"{name}: empty mesh (no vertices or no faces)")
    if V.shape[1] != 3:
        raise InputError(f"{name}: vertices must be 3-D, got {V.shape[1]} coordinates")
    if F.shape[1] != 3:
        raise InputError(f"{name}: faces must be triangles, got {F.shape[1]} corners")
    if F.min() < 0 or F.max() >= V.shape[0]:
        bad = int(np.argmax((F < 0).any(axis=1) | (F >= V.shape[0]).any(axis=1)))
        raise InputError(f"{name}: face {bad} has a vertex index outside [0, {V.shape[0]}) "
                         f"({', '.join(str(i) for i in F[bad])})")
    used = V[referenced(F, V.shape[0])]
    bad = ~np.isfinite(used).all(axis=1)
    if bad.any():
        raise InputError(f"{name}: {int(bad.sum())} vertices of its faces have NaN or infinite coordinates")
    big = float(np.abs(used).max())
    if big > MAX_COORDINATE:
        raise InputError(f"{name}: coordinates up to {big:.3g}, beyond what the fit can compute with "
                         f"(|x| <= {MAX_COORDINATE:g}); rescale the mesh")


def referenced(F: np.ndarray, n_vertices: int) -> np.ndarray:
    """The vertex indices that faces use, sorted (``np.unique(F)``, in linear time)."""
    return np.flatnonzero(np.bincount(F.ravel(), minlength=n_vertices))


def check_topology(mesh: Mesh, hint: bool = True) -> None:
    """What the fit needs of a mesh whose duplicate vertices are welded: proper triangles of
    non-zero area, every edge shared by at most two faces, and enough faces for BatchNorm.
    ``hint``: name ``--repair`` where it would fix the problem."""
    V, F, name = mesh.V, mesh.F, mesh.name
    fix = "; --repair removes them" if hint else ""
    degenerate = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 2] == F[:, 0])
    if degenerate.any():
        raise InputError(f"{name}: {int(degenerate.sum())} faces with a repeated vertex (degenerate triangles; "
                         f"first: face {int(np.argmax(degenerate))}){fix}")
    used = referenced(F, V.shape[0])
    scale = float(np.ptp(V[used], axis=0).max())
    if not scale > 0:
        raise InputError(f"{name}: all vertices of its faces are at one point")
    dbl = igl.doublearea(V, F)
    zero = dbl <= 1e-12 * scale * scale
    if zero.any():
        raise InputError(f"{name}: {int(zero.sum())} zero-area faces (first: face {int(np.argmax(zero))}){fix}")
    if not igl.is_edge_manifold(F)[0]:
        _, counts = edge_face_counts(F)
        raise InputError(f"{name}: {int((counts > 2).sum())} non-manifold edges (shared by more than two faces)"
                         + ("; --repair cuts them apart" if hint else ""))
    if F.shape[0] < MIN_FACES or used.size < MIN_FACES:
        raise InputError(f"{name}: {F.shape[0]} face(s): too small to fit; the networks' batch normalization "
                         f"needs at least {MIN_FACES} faces and {MIN_FACES} vertices")
    pairs = used.size * (used.size - 1) // 2
    if pairs <= 3 * F.shape[0] and edge_face_counts(F)[0].shape[0] == pairs:
        # Â = 1/n everywhere: every GCN layer gives all vertices the same row, so PosNet cannot move
        # them apart, and the initial smoothing shrinks such a closed mesh to a point
        raise InputError(f"{name}: every vertex is joined to every other ({used.size} vertices, as in a "
                         "tetrahedron): too small to fit; PosNet would give all of them one position")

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
