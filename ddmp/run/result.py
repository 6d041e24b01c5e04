"""What a run returns and writes: the denoised mesh in the input's frame, its scores and its curve.

Shared by :func:`ddmp.denoise` and the baselines (:func:`ddmp.baselines.run_baseline`), so that
both give the same files and the same metrics.
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Union

import numpy as np
import yaml

from ..checks import check_arrays
from ..errors import InputError
from ..io.cleanup import validate
from ..io.files import write_text_atomic
from ..io.meshfile import load, save
from ..mesh import Mesh
from ..metrics import check_same_connectivity, evaluate
from .stopping import EXACT_KEYS

MeshLike = Union[str, os.PathLike, Mesh, tuple, list, object]
#: the saved curve keeps every CURVE_EVERY-th record (the AAD is scored every 10) and the last
CURVE_EVERY = 10
ACCEPTED = ("a path, a ddmp.Mesh, a (V, F) pair (tuple, list or arrays), an object with vertices and faces "
            "(trimesh, Open3D), or a PyTorch3D Meshes holding one mesh")


def as_mesh(mesh: MeshLike, topology: bool = True) -> Mesh:
    """Any mesh as a checked :class:`Mesh` (float64 ``V [N, 3]``, int64 ``F [M, 3]``):

    * a path (loaded and checked), or a :class:`Mesh`;
    * a ``(V, F)`` pair: a tuple or list of arrays, lists or tensors of any float or integer dtype;
    * any object with ``vertices`` and ``faces`` (trimesh's ``Trimesh``; Open3D's ``TriangleMesh``,
      whose vectors ``np.asarray`` reads);
    * an object with ``verts_list()`` and ``faces_list()`` holding one mesh (PyTorch3D's ``Meshes``).

    None of those libraries is imported. ``topology=False`` checks only the arrays (shapes,
    indices, coordinates), for a mesh that is about to be repaired. Raises :class:`TypeError` for
    anything else, :class:`InputError` for a mesh that cannot be fitted.
    """
    if isinstance(mesh, Mesh):
        return mesh
    if isinstance(mesh, (str, os.PathLike)):
        m = load(mesh, validate_mesh=False)
    else:
        V, F, name = _arrays_of(mesh)
        m = Mesh(_vertices(V, name), _faces(F, name), name)
    validate(m) if topology else check_arrays(m)
    return m


def _arrays_of(obj) -> tuple:
    """``(V, F, name)`` of an in-memory mesh object, as given (arrays, lists or tensors)."""
    if isinstance(obj, (tuple, list)) and len(obj) == 2:
        return obj[0], obj[1], "<array mesh>"
    kind = f"<{type(obj).__module__.split('.')[0]}.{type(obj).__name__}>"
    if hasattr(obj, "verts_list") and hasattr(obj, "faces_list"):
        verts, faces = obj.verts_list(), obj.faces_list()
        if len(verts) != 1:
            raise TypeError(f"{kind} holds {len(verts)} meshes; denoise takes one (index it: meshes[i])")
        return verts[0], faces[0], kind
    if hasattr(obj, "vertices") and hasattr(obj, "faces"):
        return obj.vertices, obj.faces, kind
    raise TypeError(f"cannot denoise a {type(obj).__name__}: expected {ACCEPTED}")


def _numpy(x) -> np.ndarray:
    if hasattr(x, "detach"):                    # a torch tensor, on any device
        x = x.detach().cpu().numpy()
    return np.asarray(x)


def _vertices(V, name: str) -> np.ndarray:
    V = _numpy(V)
    if V.dtype.kind not in "fiu":
        raise InputError(f"{name}: vertices must be numbers, got dtype {V.dtype}")
    return np.ascontiguousarray(V, dtype=np.float64)


def _faces(F, name: str) -> np.ndarray:
    F = _numpy(F)
    if F.dtype.kind == "f" and F.size and not np.array_equal(F, np.round(F)):
        raise InputError(f"{name}: face indices must be whole numbers")
    if F.dtype.kind not in "fiu":
        raise InputError(f"{name}: face indices must be integers, got dtype {F.dtype}")
    return np.ascontiguousarray(F, dtype=np.int64)


def load_ground_truth(gt: Optional[MeshLike], mesh: Mesh) -> Optional[Mesh]:
    """``gt`` as a :class:`Mesh` with ``mesh``'s faces (checked), or ``None``."""
    if gt is None:
        return None
    gt_mesh = as_mesh(gt)
    check_same_connectivity(mesh.F, gt_mesh.F, gt_mesh.name)
    return gt_mesh


def score(noisy: Mesh, out: Mesh, gt: Optional[Mesh]) -> dict:
    """Input and output AAD/AHD against ``gt`` (empty without one)."""
    if gt is None:
        return {}
    before = evaluate(noisy.V, noisy.F, gt.V, gt.F)
    after = evaluate(out.V, out.F, gt.V, gt.F)
    return {"ground_truth": gt.name, "input_aad_deg": before["aad_deg"], "output_aad_deg": after["aad_deg"],
            "input_ahd": before["ahd"], "output_ahd": after["ahd"]}


def _round(value, digits: int = 4):
    """Floats to ``digits`` significant digits: enough for a plot (17 digits made files 250 KB)."""
    if isinstance(value, float) and math.isfinite(value) and value != 0.0:
        return round(value, digits - 1 - int(math.floor(math.log10(abs(value)))))
    return value


def compact_curve(history: list, every: int = CURVE_EVERY) -> list:
    """The records of iterations 1, every, 2 every, ... and the last, floats rounded but for what the
    stop rules read (``stopping.EXACT_KEYS``), so that a saved curve replays a stop as the fit made it."""
    last = len(history)
    keep = [h for h in history if h.get("iteration") in (1, last) or h.get("iteration", 0) % every == 0]
    return [{k: v if k in EXACT_KEYS else _round(v) for k, v in h.items()} for h in keep]


@dataclass
class DenoiseResult:
    """A denoised mesh in the input's own frame, with what it took to get it.

    ``config`` is a :class:`ddmp.Config` for DDMP, a plain dict of parameters for a baseline.
    ``history`` has one record per iteration (loss, each E_ term, AAD where scored). From the last
    forward pass: ``normals``, NormNet's unit face normals ``[N_f, 3]``, and ``positions``, PosNet's
    vertex positions ``[N_v, 3]`` in the input's frame (each ``None`` where that network was not
    fitted); with ``output: posnet`` the mesh's positions are ``positions``, with
    ``output: vertex_update`` they are ``normals`` applied to ``positions`` by Eq. (8).
    """

    mesh: Mesh
    config: object
    metrics: dict
    history: list = field(default_factory=list)
    normals: Optional[np.ndarray] = None
    positions: Optional[np.ndarray] = None
    source: Optional[np.ndarray] = None       # repaired: the input vertex of each output vertex
    holdout_history: Optional[list] = None     # holdout_refit: the records of the fit that found the length

    def save(self, out_dir: Union[str, Path], stem: str = "denoised", suffix: str = ".obj",
             mesh_path: Optional[Union[str, Path]] = None) -> dict:
        """Write ``<stem><suffix>`` (or the mesh at ``mesh_path``), ``metrics.json`` (the summary),
        ``curve.jsonl`` (every :data:`CURVE_EVERY`-th record, for ``ddmp curves``; with
        ``holdout_refit``, ``holdout_curve.jsonl`` beside it, the fit that found the length) and
        ``config.yaml`` in ``out_dir``, each atomically."""
        out_dir = Path(out_dir)
        paths = {"mesh": save(mesh_path or out_dir / f"{stem}{suffix}", self.mesh.V, self.mesh.F, self.mesh.info)}
        paths["metrics"] = write_text_atomic(out_dir / "metrics.json", json.dumps(self.metrics, indent=1) + "\n")
        for key, history in (("curve", self.history), ("holdout_curve", self.holdout_history)):
            if history:
                lines = "".join(json.dumps(r) + "\n" for r in compact_curve(history))
                paths[key] = write_text_atomic(out_dir / f"{key}.jsonl", lines)
        if self.source is not None:
            text = "# the input vertex (0-based) of each vertex of the repaired output, one a line\n"
            paths["source"] = write_text_atomic(out_dir / "input_vertices.txt",
                                                text + "\n".join(map(str, self.source.tolist())) + "\n")
        text = (self.config.to_yaml() if hasattr(self.config, "to_yaml")
                else yaml.safe_dump(self.config, sort_keys=False))
        paths["config"] = write_text_atomic(out_dir / "config.yaml", text)
        return paths
