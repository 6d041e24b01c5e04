"""OFF (also COFF, NOFF, CNOFF): vertex positions and faces."""
from __future__ import annotations

import numpy as np

from .parsing import ReadError, Tokens, check_corners, coordinates, fan, numbers, rows, text, to_index, within


def read_off(data: bytes, info=None):
    """OFF: ``OFF`` (also ``COFF``, ``NOFF``), ``n_v n_f n_e``, one vertex a line, then one face a
    line, ``k i_1 .. i_k`` (0-based); what follows a vertex's coordinates or a face's indices
    (colours) is ignored."""
    t = Tokens(text(data))
    if t.tok.size == 0 or t.tok[0].upper() not in (b"OFF", b"COFF", b"NOFF", b"CNOFF"):
        raise ReadError("line 1: no OFF header")
    if t.tok.size < 3:
        raise ReadError("the counts line (vertices faces edges) is missing")
    nv, nf = (int(x) for x in to_index(t.tok[1:3], t.line[1:3], "count"))
    if nv < 0 or nf < 0:
        raise ReadError(f"line {t.line[1]}: negative count ({nv} vertices, {nf} faces)")
    heads = np.flatnonzero(t.first)
    body = heads[t.line[heads] > t.line[2]]                  # the lines after the counts
    if body.size < nv + nf:                                   # bounds both counts by the file
        raise ReadError(f"the header announces {nv} vertices and {nf} faces, the file has {body.size} lines after it")
    ends = np.r_[body[1:], t.tok.size]
    vh = body[:nv]
    V = coordinates(t, vh, (ends - body)[:nv], t.line[vh])
    if nf == 0:
        return V, np.zeros((0, 3), dtype=np.int64)
    fh, avail = body[nv:nv + nf], (ends - body)[nv:nv + nf] - 1
    k = to_index(t.tok[fh], t.line[fh], "corner count")
    over = k > avail
    if over.any():
        i = int(np.argmax(over))
        raise ReadError(f"line {t.line[fh[i]]}: a face announces {k[i]} corners and has {avail[i]}")
    check_corners(k, t.line[fh])
    corner = np.repeat(fh + 1, k) + within(k)
    idx = to_index(t.tok[corner], t.line[corner], "vertex index")
    return V, fan(k, idx)


def write_off(V: np.ndarray, F: np.ndarray, info=None) -> bytes:
    """``OFF``, the counts, vertices at full precision, triangles as ``3 i j k`` (0-based)."""
    return f"OFF\n{len(V)} {len(F)} 0\n".encode() + rows(numbers(V)) + rows(np.full(len(F), b"3"), numbers(F))
