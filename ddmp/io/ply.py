"""PLY, ASCII and binary (either byte order): vertex positions and faces, and what a denoised copy
carries over (the encoding, the coordinate type, every other vertex property)."""
from __future__ import annotations

from typing import Optional

import numpy as np

from .parsing import ReadError, Tokens, check_corners, fan, numbers, rows, text, to_float, to_index, within

#: the longest PLY header (bytes) read before giving up on finding ``end_header``
MAX_PLY_HEADER = 1 << 20
#: bytes of a binary PLY list element examined at once when its rows are found
CHUNK = 1 << 22


_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
              "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
              "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}


def _ply_header(data: bytes):
    end = data.find(b"end_header", 0, MAX_PLY_HEADER)
    if not data.startswith(b"ply") or end < 0:
        raise ReadError("not a PLY file (no 'ply' ... 'end_header' header)")
    # the header's lines end as its first does (LF, CRLF or CR); the body starts after end_header's
    newline = next((nl for nl in (b"\r\n", b"\n", b"\r") if data[3:3 + len(nl)] == nl), b"\n")
    after = data.find(newline, end, end + 64)
    body = after + len(newline) if after >= 0 else len(data)
    fmt, elements = None, []
    for no, raw in enumerate(data[:end].decode("ascii", errors="replace").splitlines()[1:], start=2):
        words = raw.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format":
            if len(words) < 2 or words[1] not in ("ascii", "binary_little_endian", "binary_big_endian"):
                raise ReadError(f"header line {no}: unknown format '{raw.strip()}'")
            fmt = words[1]
        elif words[0] == "element":
            if len(words) != 3:
                raise ReadError(f"header line {no}: malformed '{raw.strip()}'")
            try:
                count = int(words[2])
            except ValueError:
                raise ReadError(f"header line {no}: element count '{words[2]}' is not an integer") from None
            if count < 0:
                raise ReadError(f"header line {no}: negative element count {count}")
            elements.append({"name": words[1], "count": count, "props": [], "line": no})
        elif words[0] == "property":
            if not elements:
                raise ReadError(f"header line {no}: a property before any element")
            if len(words) == 5 and words[1] == "list" and _PLY_TYPES.get(words[2], "f")[0] != "f" \
                    and words[3] in _PLY_TYPES:
                elements[-1]["props"].append((words[4], ("list", _PLY_TYPES[words[2]], _PLY_TYPES[words[3]])))
            elif len(words) == 3 and words[1] in _PLY_TYPES:
                elements[-1]["props"].append((words[2], _PLY_TYPES[words[1]]))
            else:
                raise ReadError(f"header line {no}: unsupported property '{raw.strip()}'")
        else:
            raise ReadError(f"header line {no}: unknown keyword '{words[0]}'")
    if fmt is None:
        raise ReadError("PLY header has no format line")
    return fmt, elements, body


def read_ply(data: bytes, info: Optional[dict] = None):
    """PLY, ASCII or binary (either byte order): ``x y z`` of ``element vertex`` and the
    ``vertex_indices`` (or ``vertex_index``) list of ``element face``; other elements and
    properties are skipped. Where ``info`` is a dict it gets what :func:`write_ply` carries:
    ``encoding``, ``vertex`` (every vertex property, a structured array in the file's types and
    order) and ``face_types`` (the list's count and index types)."""
    data = text(data)
    fmt, elements, start = _ply_header(data)
    names = [e["name"] for e in elements]
    if "vertex" not in names:
        raise ReadError("PLY header has no 'element vertex'")
    body = data[start:]
    info = {} if info is None else info
    info["encoding"] = fmt
    face = [e for e in elements if e["name"] == "face"]
    kinds = dict(face[0]["props"]) if face else {}
    info["face_types"] = next((kinds[n][1:] for n in ("vertex_indices", "vertex_index") if n in kinds), ("u1", "i4"))
    if fmt == "ascii":
        return _ply_ascii(body, elements, len(data[:start].splitlines()), info)
    return _ply_binary(body, elements, "<" if fmt == "binary_little_endian" else ">", info)


def _face_prop(e: dict):
    for name, kind in e["props"]:
        if isinstance(kind, tuple) and name in ("vertex_indices", "vertex_index"):
            return name
    raise ReadError(f"header line {e['line']}: element face has no vertex_indices list")


def _xyz(e: dict) -> list:
    names = [n for n, _ in e["props"]]
    missing = [c for c in "xyz" if c not in names]
    if missing:
        raise ReadError(f"header line {e['line']}: element vertex has no {', '.join(missing)} property")
    return [names.index(c) for c in "xyz"]


def _ply_ascii(body: bytes, elements: list, header_lines: int, info: dict):
    t = Tokens(body, comment=b"", line_offset=header_lines)
    heads = np.flatnonzero(t.first)
    counts = np.diff(np.r_[heads, t.tok.size])
    need = sum(e["count"] for e in elements)
    if heads.size < need:
        raise ReadError(f"the header announces {need} element lines, the file has {heads.size}")
    V, F, row = None, np.zeros((0, 3), dtype=np.int64), 0
    for e in elements:
        h, c = heads[row:row + e["count"]], counts[row:row + e["count"]]
        row += e["count"]
        if e["name"] == "vertex":
            if any(isinstance(k, tuple) for _, k in e["props"]):
                raise ReadError(f"header line {e['line']}: list properties on vertices are not supported")
            short = c < len(e["props"])
            if short.any():
                i = int(np.argmax(short))
                raise ReadError(f"line {t.line[h[i]]}: vertex {i} has {c[i]} values, the header {len(e['props'])}")
            cols = np.array(_xyz(e))
            at = (h[:, None] + cols).ravel()
            V = to_float(t.tok[at], t.line[at], "coordinate").reshape(-1, 3)
            info["vertex"] = _ascii_values(t, h, e["props"], V)
        elif e["name"] == "face" and e["count"]:
            face_prop, off = _face_prop(e), np.zeros(h.size, dtype=np.int64)
            for name, kind in e["props"]:                    # the properties in order, all rows at once
                short = off >= c
                if short.any():
                    i = int(np.argmax(short))
                    raise ReadError(f"line {t.line[h[i]]}: face {i} has {c[i]} values, too few for its properties")
                if not isinstance(kind, tuple):
                    off += 1
                    continue
                k = to_index(t.tok[h + off], t.line[h + off], "list count")
                over = (k < 0) | (k > c - off - 1)
                if over.any():
                    i = int(np.argmax(over))
                    what = "corners" if name == face_prop else name
                    raise ReadError(f"line {t.line[h[i]]}: face {i} announces {k[i]} {what} "
                                    f"and has {max(c[i] - off[i] - 1, 0)}")
                if name == face_prop:
                    check_corners(k, t.line[h])
                    corner = np.repeat(h + off + 1, k) + within(k)
                    F = fan(k, to_index(t.tok[corner], t.line[corner], "vertex index"))
                off += 1 + k
    return V, F


def _ascii_values(t: Tokens, h: np.ndarray, props: list, V: np.ndarray) -> Optional[np.ndarray]:
    """The vertex element's properties as a structured array in their types, ``x y z`` from ``V``
    (parsed once); ``None`` where another column does not parse: it is then not carried, and the
    file reads as it did before properties were carried."""
    out = np.zeros(h.size, dtype=[(name, kind) for name, kind in props])
    with np.errstate(over="ignore"):            # a float property beyond float32 is carried as inf
        for j, (name, kind) in enumerate(props):
            if name in ("x", "y", "z"):
                out[name] = V[:, "xyz".index(name)]
                continue
            read = to_float if np.dtype(kind).kind == "f" else to_index
            try:
                out[name] = read(t.tok[h + j], t.line[h + j], name)
            except ReadError:
                return None
    return out


def _ply_binary(body: bytes, elements: list, order: str, info: dict):
    pos, V, F = 0, None, np.zeros((0, 3), dtype=np.int64)
    for e in elements:
        lists = [i for i, (_, k) in enumerate(e["props"]) if isinstance(k, tuple)]
        if not lists:
            dt = np.dtype([(f"p{i}", order + k) for i, (_, k) in enumerate(e["props"])])
            if e["count"] * dt.itemsize > len(body) - pos:
                raise ReadError(f"element {e['name']}: the header announces {e['count']} of {dt.itemsize} bytes, "
                                f"{len(body) - pos} bytes are left (file cut short?)")
            rec = np.frombuffer(body, dtype=dt, count=e["count"], offset=pos)
            pos += e["count"] * dt.itemsize
            if e["name"] == "vertex":
                V = np.stack([rec[f"p{i}"].astype(np.float64) for i in _xyz(e)], axis=1)
                info["vertex"] = np.array(rec).astype([(name, kind) for name, kind in e["props"]])
            continue
        if e["name"] == "vertex":
            raise ReadError(f"header line {e['line']}: list properties on vertices are not supported")
        F_e, pos = _binary_lists(body, pos, e, order)
        if e["name"] == "face":
            F = F_e
    if V is None:
        raise ReadError("no vertex element")
    return V, F


def _values_at_every_byte(buf: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """``[len(buf) - size + 1]``: the ``dtype`` value that starts at each byte of ``buf`` (in the
    machine's byte order; ``size`` bytes per byte of the file)."""
    size = dtype.itemsize
    m = buf.size - size + 1
    out = np.empty(max(m, 0), dtype=dtype.newbyteorder("="))
    for s in range(min(size, max(m, 0))):               # one strided read per alignment
        out[s::size] = np.frombuffer(buf, dtype=dtype, count=(m - 1 - s) // size + 1, offset=s)
    return out


def _binary_lists(body: bytes, pos: int, e: dict, order: str):
    """An element with list properties: ``(F, position after the element)``; ``F`` is the face
    list fan-triangulated (empty for another element).

    A row's length depends on its lists' counts, so where row ``i + 1`` starts is only known once
    row ``i`` is read. Instead of reading row by row, the row length is computed at *every* byte
    as if a row started there (vectorized), which gives the successor ``J[q]`` of every byte
    ``q``; the row starts are then the chain ``0, J[0], J[J[0]], ...``, found by pointer jumping
    (``J <- J[J]`` doubles the reach).
    """
    props, n = e["props"], e["count"]
    if n == 0:
        return np.zeros((0, 3), dtype=np.int64), pos
    face_prop = _face_prop(e) if e["name"] == "face" else None
    if len(props) == 1 and face_prop is not None:
        same = _same_size_faces(body, pos, n, props[0][1], order)
        if same is not None:
            return same
    rows = _Rows(np.frombuffer(body, dtype=np.uint8, offset=pos), props, face_prop, order)
    least = sum(np.dtype(k[1] if isinstance(k, tuple) else k).itemsize for _, k in props)
    if n * least > rows.size:                               # bounds the count before anything is allocated
        raise ReadError(f"element {e['name']}: the header announces {n} rows of at least {least} bytes, "
                        f"{rows.size} bytes are left (file cut short?)")
    starts = _chain(rows.successors(), n)
    end, ok, face_at = rows.walk(starts)
    if not (ok & (starts < rows.size)).all():
        i = int(np.argmax(~(ok & (starts < rows.size))))
        raise ReadError(f"element {e['name']} {i}: the row does not fit in the file "
                        "(file cut short, or a bad list count)")
    pos += int(end[-1])
    if face_prop is None:
        return np.zeros((0, 3), dtype=np.int64), pos
    _, ct, it = dict(props)[face_prop]
    counts = rows.at(ct, face_at)
    few = counts < 3
    if few.any():
        i = int(np.argmax(few))
        raise ReadError(f"element face {i}: a face with {counts[i]} corners (a face needs at least 3)")
    corner = np.repeat(face_at + np.dtype(ct).itemsize, counts) + within(counts) * np.dtype(it).itemsize
    return fan(counts, rows.at(it, corner)), pos


def _same_size_faces(body: bytes, pos: int, n: int, kind: tuple, order: str):
    """The fast path: a face element whose every row has the first row's corner count (a triangle
    mesh, say) as one record array; ``None`` where that is not so."""
    _, ct, it = kind
    if len(body) - pos < np.dtype(ct).itemsize:
        raise ReadError("element face: no data (file cut short?)")
    k0 = int(np.frombuffer(body, dtype=order + ct, count=1, offset=pos)[0])
    stride = np.dtype(ct).itemsize + max(k0, 0) * np.dtype(it).itemsize
    if k0 >= 3 and n * stride <= len(body) - pos:
        rec = np.frombuffer(body, dtype=np.dtype([("k", order + ct), ("i", order + it, (k0,))]), count=n, offset=pos)
        if (rec["k"] == k0).all():
            return fan(np.full(n, k0), rec["i"].astype(np.int64).ravel()), pos + n * stride
    return None


class _Rows:
    """The bytes of an element with list properties, read as if a row started at any byte ``q``."""

    def __init__(self, buf: np.ndarray, props: list, face_prop, order: str):
        self.buf, self.props, self.face_prop, self.order = buf, props, face_prop, order
        self.size, self.values = buf.size, {}

    def at(self, dtype: str, q: np.ndarray) -> np.ndarray:
        """The ``dtype`` value starting at each byte of ``q`` (as int64)."""
        dt = np.dtype(self.order + dtype)
        if dt not in self.values:
            self.values[dt] = _values_at_every_byte(self.buf, dt)
        if not self.values[dt].size:
            return np.zeros(q.size, np.int64)
        return self.values[dt][np.minimum(q, self.values[dt].size - 1)].astype(np.int64)

    def walk(self, q: np.ndarray):
        """For rows starting at bytes ``q``: where each ends, whether it fits, and where its face list starts."""
        off, ok, face_at = np.zeros_like(q), np.ones(q.size, dtype=bool), None
        for name, kind in self.props:
            if not isinstance(kind, tuple):
                off += np.dtype(kind).itemsize
                continue
            _, ct, it = kind
            p = q + off
            k = self.at(ct, p)
            ok &= (p + np.dtype(ct).itemsize <= self.size) & (k >= 0)
            if name == self.face_prop:
                face_at = p
            off += np.dtype(ct).itemsize + np.maximum(k, 0) * np.dtype(it).itemsize
        return q + off, ok & (q + off <= self.size), face_at

    def successors(self) -> np.ndarray:
        """``J [R + 2]``: where the row starting at each byte ends; ``R + 1`` is "no row": a row
        does not fit there (or starts at the end)."""
        R = self.size
        J = np.full(R + 2, R + 1, dtype=np.int32 if R + 2 < 2 ** 31 else np.int64)
        for lo in range(0, R, CHUNK):                           # in chunks: walk's arrays stay small
            end, ok, _ = self.walk(np.arange(lo, min(lo + CHUNK, R), dtype=np.int64))
            J[lo:lo + end.size] = np.where(ok, end, R + 1)
        return J


def _chain(J: np.ndarray, n: int) -> np.ndarray:
    """The first ``n`` row starts ``0, J[0], J[J[0]], ...`` by pointer jumping. Doubles until the
    chain from byte 0 has m >= sqrt(n) rows (J then jumps m rows), then goes on a block of m rows at
    a time: about log2(n) / 2 passes over the bytes and sqrt(n) small steps."""
    block = np.zeros(1, dtype=J.dtype)
    while block.size ** 2 < n:
        block = np.concatenate([block, J[block]])       # rows [0, m) and, m rows further on, [m, 2m)
        J = J[J]
    blocks = [block]
    while len(blocks) * block.size < n:
        blocks.append(J[blocks[-1]])
    return np.concatenate(blocks)[:n].astype(np.int64)


_TYPE_NAMES = {"i1": "char", "u1": "uchar", "i2": "short", "u2": "ushort", "i4": "int", "u4": "uint",
               "f4": "float", "f8": "double"}
NORMALS = ("nx", "ny", "nz")


def write_ply(V: np.ndarray, F: np.ndarray, info: Optional[dict] = None) -> bytes:
    """The input's encoding and vertex properties in their types and order, ``x y z`` replaced by
    ``V`` (rounded only where the input's type is float) and ``nx ny nz`` recomputed from ``V``;
    triangles as ``vertex_indices`` lists. Without ``info``: binary little-endian, double coordinates."""
    from ..mesh import vertex_normals
    info = info or {}
    encoding = info.get("encoding", "binary_little_endian")
    vertex = info.get("vertex")
    if vertex is None or len(vertex) != len(V) or not {"x", "y", "z"} <= set(vertex.dtype.names):
        vertex = np.zeros(len(V), dtype=[("x", "f8"), ("y", "f8"), ("z", "f8")])
    vertex = vertex.copy()
    for j, c in enumerate("xyz"):
        vertex[c] = V[:, j]
    if set(NORMALS) <= set(vertex.dtype.names):
        N = vertex_normals(V, F)
        for j, c in enumerate(NORMALS):
            vertex[c] = N[:, j]
    ct, it = info.get("face_types", ("u1", "i4"))
    head = [b"ply", f"format {encoding} 1.0".encode(), b"comment written by ddmp", f"element vertex {len(V)}".encode()]
    head += [f"property {_TYPE_NAMES[vertex.dtype[n].str[1:]]} {n}".encode() for n in vertex.dtype.names]
    head += [f"element face {len(F)}".encode(),
             f"property list {_TYPE_NAMES[ct]} {_TYPE_NAMES[it]} vertex_indices".encode(), b"end_header"]
    header = b"\n".join(head) + b"\n"
    if encoding == "ascii":
        # x y z at full double precision even where the header says float: the text can hold it
        cols = [numbers(V[:, "xyz".index(n)]) if n in ("x", "y", "z") else numbers(vertex[n])
                for n in vertex.dtype.names]
        return header + rows(*cols) + rows(np.full(len(F), b"3"), numbers(F))
    order = "<" if encoding == "binary_little_endian" else ">"
    vdt = np.dtype([(n, order + vertex.dtype[n].str[1:]) for n in vertex.dtype.names])
    faces = np.zeros(len(F), dtype=[("k", order + ct), ("i", order + it, (3,))])
    faces["k"], faces["i"] = 3, F
    return header + vertex.astype(vdt).tobytes() + faces.tobytes()
