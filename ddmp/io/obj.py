"""Wavefront OBJ: vertex positions and faces, and what a denoised copy carries over (texture
coordinates with their face indices, extra numbers on vertex lines such as colours)."""
from __future__ import annotations

import re
from typing import Optional

import numpy as np

from .parsing import ReadError, Tokens, check_corners, coordinates, fan, numbers, rows, text, to_index, within

#: a ``vn`` line: the first word of a line (after spaces) is ``vn``
VN_LINE = re.compile(rb"(?:\A|[\r\n])[ \t]*vn[ \t]")


def read_obj(data: bytes, info: Optional[dict] = None):
    """Wavefront OBJ: ``v x y z [w]`` and ``f i[/t[/n]] ...`` lines (1-based, negative = relative);
    every other line is ignored. Where ``info`` is a dict it gets what :func:`write_obj` carries:
    ``v_extra`` (the tokens after x y z where every vertex line has the same number of them),
    ``uv`` (the ``vt`` lines' tokens) with ``uv_index`` (each fanned corner's ``vt``, 0-based),
    and ``normals`` (whether the file had ``vn`` lines)."""
    body = text(data)
    t = Tokens(body, keywords=(b"v", b"f", b"vt"), continuation=True)
    vs, vc = t.lines_starting(b"v")
    V = coordinates(t, vs, vc, t.line[vs - 1])
    fs, fc = t.lines_starting(b"f")
    check_corners(fc, t.line[fs - 1])
    if info is not None:
        _extras(t, vs, vc, info)
        # only whether there are normals matters (they are recomputed): no need to tokenize them
        info["normals"] = VN_LINE.search(body) is not None
    if fs.size == 0:
        return V, np.zeros((0, 3), dtype=np.int64)
    corner = np.repeat(fs, fc) + within(fc)
    parts = np.char.partition(t.tok[corner], b"/")               # i/t/n -> i, "/", t/n
    idx = _indices(parts[:, 0], corner, vs, V.shape[0], t, "vertex")
    if info is not None and info.get("uv") is not None:
        uv = np.char.partition(parts[:, 2], b"/")[:, 0]
        if (np.char.str_len(uv) > 0).all():
            vts, _ = t.lines_starting(b"vt")
            info["uv_index"] = fan(fc, _indices(uv, corner, vts, info["uv"].shape[0], t, "texture"))
    return V, fan(fc, idx)


def _indices(tokens: np.ndarray, corner: np.ndarray, defined: np.ndarray, n: int, t: Tokens, what: str):
    """0-based indices of OBJ index tokens (1-based, or negative: counting back from the lines
    ``defined`` before the corner's line); :class:`ReadError` with the line where one is out of range."""
    idx = to_index(tokens, t.line[corner], f"{what} index")
    before = np.searchsorted(defined, corner)
    zero = idx == 0
    if zero.any():
        raise ReadError(f"line {t.line[corner[np.argmax(zero)]]}: {what} index 0 (OBJ indices start at 1)")
    out = np.where(idx > 0, idx - 1, before + idx)
    bad = (out < 0) | (out >= n)
    if bad.any():
        i = int(np.argmax(bad))
        raise ReadError(f"line {t.line[corner[i]]}: {what} index {idx[i]} refers to no {what} (the file has "
                        f"{n}, numbered 1 to {n}, or -1 back to -{int(before[i])} here)")
    return out


def _extras(t: Tokens, vs: np.ndarray, vc: np.ndarray, info: dict) -> None:
    k = int(vc[0]) - 3 if vc.size else 0
    if k > 0 and (vc == vc[0]).all():
        info["v_extra"] = t.tok[(vs[:, None] + 3 + np.arange(k)).ravel()].reshape(-1, k)
    ts, tc = t.lines_starting(b"vt")
    if ts.size:
        k = int(tc.min())
        info["uv"] = t.tok[(ts[:, None] + np.arange(k)).ravel()].reshape(-1, k) if k > 0 else None


def write_obj(V: np.ndarray, F: np.ndarray, info: Optional[dict] = None) -> bytes:
    """``v`` lines at full precision (with the input's extra vertex numbers), the input's ``vt``
    lines and per-corner texture indices, ``vn`` normals recomputed from ``V`` where the input had
    normals, and ``f`` lines (1-based)."""
    from ..mesh import vertex_normals
    info = info or {}
    extra = info.get("v_extra")
    out = [b"# written by ddmp\n", rows(numbers(V), *(() if extra is None else (extra,)), prefix=b"v ")]
    corners = [numbers(F + 1)]
    if info.get("uv") is not None and info.get("uv_index") is not None and len(info["uv_index"]) == len(F):
        out.append(rows(info["uv"], prefix=b"vt "))
        corners.append(numbers(info["uv_index"] + 1))
    elif info.get("normals"):
        corners.append(np.full(F.shape, b"", dtype="S1"))
    if info.get("normals"):
        out.append(rows(numbers(vertex_normals(V, F)), prefix=b"vn "))
        corners.append(numbers(F + 1))
    cell = corners[0]
    for c in corners[1:]:
        cell = np.char.add(np.char.add(cell, b"/"), c)
    out.append(rows(cell, prefix=b"f "))
    return b"".join(out)
