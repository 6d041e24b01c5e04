"""Mesh files in and out: the reader of each format, :func:`load` and :func:`save`.

A new format is one module ``ddmp/io/<fmt>.py`` with ``read_<fmt>(data: bytes, info) -> (V [N, 3],
F [M, 3])`` and ``write_<fmt>(V, F, info) -> bytes`` (see :mod:`ddmp.io.obj`) and one line in
:data:`ddmp.io.formats.FORMATS`; :data:`READERS` and :data:`WRITERS` are made from it.
"""
from __future__ import annotations

import importlib
import os
from pathlib import Path
from typing import Optional, Union

import numpy as np

from ..errors import InputError
from ..mesh import Mesh
from .cleanup import validate
from .files import atomic_path
from .formats import FORMATS
from .parsing import ReadError

#: file suffix -> reader: ``(bytes, info dict) -> (V float64 [N, 3], F int64 [M, 3])``; the reader
#: puts into ``info`` what its writer needs to write a denoised copy as the file came in
_MODULES = {suffix: importlib.import_module(f".{name}", __package__) for suffix, name in FORMATS.items()}
READERS = {suffix: getattr(m, f"read_{FORMATS[suffix]}") for suffix, m in _MODULES.items()}
#: file suffix -> writer: ``(V, F, info or None) -> bytes``
WRITERS = {suffix: getattr(m, f"write_{FORMATS[suffix]}") for suffix, m in _MODULES.items()}
MESH_SUFFIXES = tuple(READERS)
PathLike = Union[str, os.PathLike]


def read(path, info: Optional[dict] = None) -> tuple[np.ndarray, np.ndarray]:
    """``(V, F)`` of the mesh file at ``path`` (by its suffix); :class:`ReadError` if it is malformed.
    ``info`` (a dict) gets the file's ``format`` and what its reader keeps for writing."""
    path = Path(path)
    info = {} if info is None else info
    info["format"] = path.suffix.lower()
    return READERS[info["format"]](path.read_bytes(), info)


def load(path: PathLike, validate_mesh: bool = True) -> Mesh:
    """Read a mesh file of any format of :data:`READERS` (polygons are fan-triangulated)
    and check it (:func:`ddmp.io.cleanup.validate`). The vertices and faces are the file's, in its order."""
    path = Path(path)
    name = str(path)
    if not path.is_file():
        raise InputError(f"{name}: no such file")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise InputError(f"{name}: unsupported format '{path.suffix}' (use one of {', '.join(MESH_SUFFIXES)})")
    info = {}
    try:
        # a signalling NaN or an overflowing number in the file would warn in numpy's casts; the
        # check below reports such coordinates in one line
        with np.errstate(invalid="ignore", over="ignore"):
            V, F = read(path, info)
    except ReadError as exc:
        raise InputError(f"{name}: {exc}") from None
    except MemoryError:
        raise InputError(f"{name}: too large to read into memory") from None
    except OSError as exc:
        raise InputError(f"{name}: cannot be read ({exc.strerror or exc})") from None
    mesh = Mesh(np.ascontiguousarray(V, dtype=np.float64), np.ascontiguousarray(F, dtype=np.int64), name, info)
    if validate_mesh:
        validate(mesh)
    return mesh

def save(path: PathLike, V: np.ndarray, F: np.ndarray, info: Optional[dict] = None) -> Path:
    """Write a mesh atomically (:func:`ddmp.io.files.atomic_path`): never a half-written file at
    ``path``. Coordinates keep their full precision in text formats; where ``info`` is a loaded
    file's (:attr:`Mesh.info`) and ``path`` has its format, the encoding, coordinate type and the
    properties it carried are the input's (normals recomputed from ``V``)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in WRITERS:
        raise InputError(f"{path}: unsupported output format '{path.suffix}' (use one of {', '.join(MESH_SUFFIXES)})")
    same = info if info is not None and info.get("format") == suffix else None
    data = WRITERS[suffix](np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64), same)
    with atomic_path(path) as tmp:
        _write(tmp, data)
    return path


def _write(tmp: str, data: bytes) -> None:
    with open(tmp, "wb") as fh:
        fh.write(data)

