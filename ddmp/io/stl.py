"""STL, binary and ASCII: a triangle soup."""
from __future__ import annotations

from typing import Optional

import numpy as np

from .parsing import ReadError, Tokens, coordinates, joined, numbers, text

RECORD = np.dtype([("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])


def read_stl(data: bytes, info: Optional[dict] = None):
    """STL, binary (80-byte header, ``uint32`` count, 50 bytes a triangle) or ASCII
    (``vertex x y z`` lines, three a facet). Every triangle gets three vertices of its own; the
    loader welds them (:func:`ddmp.io.cleanup.weld`). ``info`` (a dict) gets the ``encoding``."""
    info = {} if info is None else info
    if len(data) >= 84:
        n = int(np.frombuffer(data, dtype="<u4", count=1, offset=80)[0])
        if len(data) == 84 + 50 * n:
            info["encoding"] = "binary"
            rec = np.frombuffer(data, dtype=RECORD, count=n, offset=84)
            V = rec["v"].reshape(-1, 3).astype(np.float64)
            return V, np.arange(3 * n, dtype=np.int64).reshape(-1, 3)
    data = text(data)
    if not data.lstrip()[:5].lower() == b"solid":
        if len(data) >= 84:
            n = int(np.frombuffer(data, dtype="<u4", count=1, offset=80)[0])
            raise ReadError(f"binary STL: the header announces {n} triangles ({84 + 50 * n} bytes), "
                            f"the file has {len(data)} bytes")
        raise ReadError("neither a binary STL (under 84 bytes) nor an ASCII one (no 'solid')")
    info["encoding"] = "ascii"
    t = Tokens(data, comment=b"", keywords=(b"vertex",) + FACET_LINES)
    _check_facets(t, data)
    vs, vc = t.lines_starting(b"vertex")
    V = coordinates(t, vs, vc, t.line[vs - 1])
    return V, np.arange(V.shape[0], dtype=np.int64).reshape(-1, 3)


#: the lines of an ASCII facet that are checked besides its vertices ("outer loop" is not read)
FACET_LINES = (b"facet", b"endloop", b"endfacet")
FACET = np.array([b"facet", b"vertex", b"vertex", b"vertex", b"endloop", b"endfacet"])


def _check_facets(t: Tokens, data: bytes) -> None:
    """Every facet is ``facet, 3 x vertex, endloop, endfacet``, and the file ends with ``endsolid``:
    a file cut short is refused with the line where it stops making sense, not read up to the cut."""
    heads = np.flatnonzero(t.first)
    seq = t.tok[heads]
    n = -(-seq.size // FACET.size)                           # facets, the last one maybe incomplete
    want = np.tile(FACET, n)[:seq.size]
    bad = np.flatnonzero(seq != want)
    if bad.size:
        i = int(bad[0])
        raise ReadError(f"line {t.line[heads[i]]}: '{seq[i].decode('ascii', 'replace')}' where '{want[i].decode()}' "
                        "belongs (a facet is: facet, outer loop, three vertex lines, endloop, endfacet)")
    if seq.size % FACET.size:
        raise ReadError(f"line {t.line[heads[-1]]}: the file ends inside a facet, before its "
                        f"'{FACET[seq.size % FACET.size].decode()}' (file cut short?)")
    last = data.rstrip().rsplit(b"\n", 1)[-1].rsplit(b"\r", 1)[-1].strip()
    if not last[:8].lower() == b"endsolid":
        lines = data.rstrip().count(b"\n") + 1
        raise ReadError(f"line {lines}: the file ends without 'endsolid' (file cut short?)")


def write_stl(V: np.ndarray, F: np.ndarray, info: Optional[dict] = None) -> bytes:
    """A triangle soup in the input's encoding (binary without ``info``): each face's corners and
    its normal from ``V``; ASCII at full precision, binary in the format's float32."""
    import torch

    from ..mesh import face_normals
    N = face_normals(torch.as_tensor(V), torch.as_tensor(F)).numpy()
    if (info or {}).get("encoding", "binary") == "binary":
        rec = np.zeros(len(F), dtype=RECORD)
        rec["normal"], rec["v"] = N, V[F]
        return b"ddmp".ljust(80, b" ") + np.uint32(len(F)).astype("<u4").tobytes() + rec.tobytes()
    corners = numbers(V[F].reshape(-1, 3)).reshape(len(F), 3, 3)
    facet = np.char.add(np.char.add(b"facet normal ", joined(numbers(N))), b"\nouter loop\n")
    for j in range(3):
        facet = np.char.add(np.char.add(np.char.add(facet, b"vertex "), joined(corners[:, j])), b"\n")
    facet = np.char.add(facet, b"endloop\nendfacet\n")
    return b"solid ddmp\n" + b"".join(facet.tolist()) + b"endsolid ddmp\n"
