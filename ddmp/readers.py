"""Mesh file readers for OBJ, OFF, PLY (ASCII and binary) and STL (ASCII and binary), in numpy.

Why not libigl's readers: they are C++ that aborts the whole process (SIGABRT, no message) on
some malformed files, and loops without end on a PLY header with a negative count; a research
tool is handed files from anywhere. These readers

* never trust a count read from a header: every count is checked against the bytes the file
  actually has before anything is allocated or read;
* parse text formats as one token table (numpy over the bytes; no Python loop over lines), so
  they are as fast as the file is large, and turn every failure into :class:`ReadError` with the
  line (text) or the element (binary) where it was found;
* fan-triangulate polygons (``k >= 3`` corners) and refuse faces with fewer than three corners.

Each reader returns ``(V float64 [N, 3], F int64 [M, 3])``, vertices in file order, faces in file
order (a polygon's triangles in place of it). Indices are not range-checked here; that is
:func:`ddmp.mesh.validate`'s job.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

#: the longest token a text mesh may hold (a number or an index); longer is taken as corruption
MAX_TOKEN = 64
#: the longest PLY header (bytes) read before giving up on finding ``end_header``
MAX_PLY_HEADER = 1 << 20
#: bytes of a binary PLY list element examined at once when its rows are found
CHUNK = 1 << 22


class ReadError(ValueError):
    """A file that is not a valid mesh of its format; the message says where."""


BOM = b"\xef\xbb\xbf"


def _text(data: bytes) -> bytes:
    """A text format's bytes without the UTF-8 byte-order mark some Windows tools put first."""
    return data[len(BOM):] if data.startswith(BOM) else data


# --------------------------------------------------------------------------- text: the token table


def _ranges(n: int, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Bool ``[n]``, True on each ``[starts[i], ends[i])``; the ranges must not overlap or touch."""
    mark = np.zeros(n + 1, dtype=np.int8)
    mark[starts] = 1
    mark[ends] = -1
    return np.cumsum(mark[:-1], dtype=np.int8) > 0


class Tokens:
    """The whitespace-separated tokens of a text, with the 1-based line of each.

    ``text`` bytes; comments from ``comment`` to the end of the line are dropped; with
    ``continuation`` a backslash at the end of a line joins the next line to it (OBJ).
    ``tok``: ``S`` array ``[T]``; ``line``: ``int64 [T]``, the line in the file; ``first``: bool
    ``[T]``, the first token of its (joined) line.
    """

    def __init__(self, text: bytes, comment: bytes = b"#", line_offset: int = 0, keywords=None,
                 continuation: bool = False):
        # Linear passes over the bytes, none of them a cumulative sum in 64 bits (those made
        # reading a 1M-face OBJ grow faster than the file); lines are found by binary search.
        b = np.frombuffer(text, dtype=np.uint8)
        # a line ends at LF, or at a CR not followed by LF (files from classic Mac OS)
        newlines = np.flatnonzero((b == 10) | ((b == 13) & (np.r_[b[1:], 0] != 10)))
        space = np.isin(b, (9, 10, 11, 12, 13, 32))
        if comment and b.size:
            hashes = np.flatnonzero(b == ord(comment))
            if hashes.size:
                # a byte is in a comment from its line's first '#' to the end of that line
                line_of = np.searchsorted(newlines, hashes)
                firsts = hashes[np.r_[True, line_of[1:] != line_of[:-1]]]
                line_end = np.r_[newlines, b.size][np.searchsorted(newlines, firsts)]
                space |= _ranges(b.size, firsts, line_end)
        joined_newlines = newlines
        if continuation and newlines.size:
            crlf = (newlines >= 1) & (b[np.maximum(newlines - 1, 0)] == 13) & (b[newlines] == 10)
            slash = newlines - 1 - crlf                              # the byte before the line end
            # (not in a comment: a comment ends its line)
            joined = (slash >= 0) & (b[np.maximum(slash, 0)] == ord("\\")) & ~space[np.maximum(slash, 0)]
            space[slash[joined]] = True
            joined_newlines = newlines[~joined]
        flags = np.r_[True, space, True].astype(np.int8)
        d = np.diff(flags)
        starts, ends = np.flatnonzero(d == -1), np.flatnonzero(d == 1)
        line = np.searchsorted(newlines, starts)                # 0-based: the newlines before a token
        logical = np.searchsorted(joined_newlines, starts) if joined_newlines is not newlines else line
        first = np.r_[True, logical[1:] != logical[:-1]] if line.size else np.zeros(0, dtype=bool)
        if keywords is not None and starts.size:
            # only the lines whose first token is a keyword (OBJ's v and f, STL's vertex): names,
            # groups and materials may be of any length and are never read
            heads = np.flatnonzero(first)
            line_wanted = np.zeros(heads.size, dtype=bool)
            for kw in keywords:
                hit = ends[heads] - starts[heads] == len(kw)
                for j, ch in enumerate(kw):
                    hit &= b[np.minimum(starts[heads] + j, b.size - 1)] == ch
                line_wanted |= hit
            wanted = line_wanted[np.cumsum(first) - 1]           # a line's tokens follow its first
            space = space | _ranges(b.size, starts[~wanted], ends[~wanted])
            starts, ends, line, first = starts[wanted], ends[wanted], line[wanted], first[wanted]
        self.line = line + 1 + line_offset
        lengths = ends - starts
        if lengths.size and lengths.max() > MAX_TOKEN:
            i = int(np.argmax(lengths > MAX_TOKEN))
            raise ReadError(f"line {self.line[i]}: a token of {lengths[i]} characters (corrupt file?)")
        clean = b.copy()
        clean[space] = 32
        self.tok = np.array(clean.tobytes().split(), dtype=f"S{int(lengths.max()) if lengths.size else 1}")
        self.first = first

    def lines_starting(self, keyword: bytes) -> tuple[np.ndarray, np.ndarray]:
        """``(start, count)``: for each line whose first token is ``keyword``, the index of the
        token after it and how many tokens follow on that line."""
        heads = np.flatnonzero(self.first)
        counts = np.diff(np.r_[heads, self.tok.size]) - 1
        mine = self.tok[heads] == keyword
        return heads[mine] + 1, counts[mine]


def to_float(tokens: np.ndarray, lines: np.ndarray, what: str) -> np.ndarray:
    try:
        return tokens.astype(np.float64)
    except ValueError:
        bad = _first_bad(tokens, float)
        raise ReadError(f"line {lines[bad]}: {what} '{_show(tokens[bad])}' is not a number") from None


def to_index(tokens: np.ndarray, lines: np.ndarray, what: str) -> np.ndarray:
    try:
        return tokens.astype(np.int64)
    except (ValueError, OverflowError):
        bad = _first_bad(tokens, int)
        raise ReadError(f"line {lines[bad]}: {what} '{_show(tokens[bad])}' is not an integer") from None


def _show(token: bytes) -> str:
    """A token as printable ASCII (control bytes escaped), for an error message of one line."""
    return repr(bytes(token))[2:-1]


def _first_bad(tokens: np.ndarray, kind) -> int:
    """The first token that ``kind`` cannot parse (only called once a bulk conversion failed)."""
    lo, hi = 0, tokens.size                                     # bisect on chunks: O(T log T) at worst
    while hi - lo > 1:
        mid = (lo + hi) // 2
        try:
            tokens[lo:mid].astype(np.float64 if kind is float else np.int64)
            lo = mid
        except (ValueError, OverflowError):
            hi = mid
    return lo


def within(counts: np.ndarray) -> np.ndarray:
    """``[sum(counts)]``: each item's index inside its group, groups of ``counts`` items in a row
    (``[2, 3] -> [0, 1, 0, 1, 2]``)."""
    return np.arange(counts.sum()) - np.repeat(np.r_[0, np.cumsum(counts)[:-1]], counts)


def fan(counts: np.ndarray, flat: np.ndarray) -> np.ndarray:
    """Fan-triangulate polygons given as ``counts [P]`` (each >= 3) and their corners ``flat``
    concatenated: ``(c0, c1, c2), (c0, c2, c3), ...`` per polygon -> ``[sum(k - 2), 3]``."""
    offsets = np.r_[0, np.cumsum(counts)[:-1]]
    n_tri = counts - 2
    poly = np.repeat(np.arange(counts.size), n_tri)
    j = within(n_tri) + 1
    base = offsets[poly]
    return np.stack([flat[base], flat[base + j], flat[base + j + 1]], axis=1)


def _check_corners(counts: np.ndarray, lines: np.ndarray, what: str = "face") -> None:
    few = counts < 3
    if few.any():
        i = int(np.argmax(few))
        raise ReadError(f"line {lines[i]}: a {what} with {counts[i]} corner{'s' * int(counts[i] != 1)} "
                        "(a face needs at least 3)")


# --------------------------------------------------------------------------- OBJ


def read_obj(data: bytes):
    """Wavefront OBJ: ``v x y z [w]`` and ``f i[/t[/n]] ...`` lines (1-based, negative = relative);
    every other line is ignored."""
    t = Tokens(_text(data), keywords=(b"v", b"f"), continuation=True)
    vs, vc = t.lines_starting(b"v")
    short = vc < 3
    if short.any():
        i = int(np.argmax(short))
        raise ReadError(f"line {t.line[vs[i] - 1]}: a vertex with {vc[i]} coordinates (needs 3)")
    rows = vs[:, None] + np.arange(3)
    V = to_float(t.tok[rows.ravel()], t.line[rows.ravel()], "coordinate").reshape(-1, 3)
    fs, fc = t.lines_starting(b"f")
    _check_corners(fc, t.line[fs - 1])
    if fs.size == 0:
        return V, np.zeros((0, 3), dtype=np.int64)
    corner = np.repeat(fs, fc) + within(fc)
    raw = t.tok[corner]
    heads = np.char.partition(raw, b"/")[:, 0]                   # i/t/n -> i
    idx = to_index(heads, t.line[corner], "vertex index")
    # a negative index counts back from the vertices defined before its line
    v_before = np.searchsorted(vs, corner)
    zero = idx == 0
    if zero.any():
        raise ReadError(f"line {t.line[corner[np.argmax(zero)]]}: vertex index 0 (OBJ indices start at 1)")
    idx = np.where(idx > 0, idx - 1, v_before + idx)
    return V, fan(fc, idx)


# --------------------------------------------------------------------------- OFF


def read_off(data: bytes):
    """OFF: ``OFF`` (also ``COFF``, ``NOFF``), ``n_v n_f n_e``, one vertex a line, then one face a
    line, ``k i_1 .. i_k`` (0-based); what follows a vertex's coordinates or a face's indices
    (colours) is ignored."""
    t = Tokens(_text(data))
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
    vh, vcount = body[:nv], (ends - body)[:nv]
    short = vcount < 3
    if short.any():
        i = int(np.argmax(short))
        raise ReadError(f"line {t.line[vh[i]]}: a vertex with {vcount[i]} numbers (needs 3)")
    rows = (vh[:, None] + np.arange(3)).ravel()
    V = to_float(t.tok[rows], t.line[rows], "coordinate").reshape(-1, 3)
    if nf == 0:
        return V, np.zeros((0, 3), dtype=np.int64)
    fh, avail = body[nv:nv + nf], (ends - body)[nv:nv + nf] - 1
    k = to_index(t.tok[fh], t.line[fh], "corner count")
    over = k > avail
    if over.any():
        i = int(np.argmax(over))
        raise ReadError(f"line {t.line[fh[i]]}: a face announces {k[i]} corners and has {avail[i]}")
    _check_corners(k, t.line[fh])
    corner = np.repeat(fh + 1, k) + within(k)
    idx = to_index(t.tok[corner], t.line[corner], "vertex index")
    return V, fan(k, idx)


# --------------------------------------------------------------------------- STL


def read_stl(data: bytes):
    """STL, binary (80-byte header, ``uint32`` count, 50 bytes a triangle) or ASCII
    (``vertex x y z`` lines, three a facet). Every triangle gets three vertices of its own; the
    loader welds them (:func:`ddmp.mesh.weld`)."""
    if len(data) >= 84:
        n = int(np.frombuffer(data, dtype="<u4", count=1, offset=80)[0])
        if len(data) == 84 + 50 * n:
            rec = np.frombuffer(data, dtype=np.dtype([("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")]),
                                count=n, offset=84)
            V = rec["v"].reshape(-1, 3).astype(np.float64)
            return V, np.arange(3 * n, dtype=np.int64).reshape(-1, 3)
    data = _text(data)
    if not data.lstrip()[:5].lower() == b"solid":
        if len(data) >= 84:
            n = int(np.frombuffer(data, dtype="<u4", count=1, offset=80)[0])
            raise ReadError(f"binary STL: the header announces {n} triangles ({84 + 50 * n} bytes), "
                            f"the file has {len(data)} bytes")
        raise ReadError("neither a binary STL (under 84 bytes) nor an ASCII one (no 'solid')")
    t = Tokens(data, comment=b"", keywords=(b"vertex",))
    vs, vc = t.lines_starting(b"vertex")
    short = vc < 3
    if short.any():
        i = int(np.argmax(short))
        raise ReadError(f"line {t.line[vs[i] - 1]}: a vertex with {vc[i]} coordinates (needs 3)")
    if vs.size % 3:
        raise ReadError(f"{vs.size} vertex lines: not three per facet (file cut short?)")
    rows = (vs[:, None] + np.arange(3)).ravel()
    V = to_float(t.tok[rows], t.line[rows], "coordinate").reshape(-1, 3)
    return V, np.arange(V.shape[0], dtype=np.int64).reshape(-1, 3)


# --------------------------------------------------------------------------- PLY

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


def read_ply(data: bytes):
    """PLY, ASCII or binary (either byte order): ``x y z`` of ``element vertex`` and the
    ``vertex_indices`` (or ``vertex_index``) list of ``element face``; other elements and
    properties are skipped."""
    data = _text(data)
    fmt, elements, start = _ply_header(data)
    names = [e["name"] for e in elements]
    if "vertex" not in names:
        raise ReadError("PLY header has no 'element vertex'")
    body = data[start:]
    if fmt == "ascii":
        return _ply_ascii(body, elements, len(data[:start].splitlines()))
    return _ply_binary(body, elements, "<" if fmt == "binary_little_endian" else ">")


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


def _ply_ascii(body: bytes, elements: list, header_lines: int):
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
            rows = (h[:, None] + cols).ravel()
            V = to_float(t.tok[rows], t.line[rows], "coordinate").reshape(-1, 3)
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
                    _check_corners(k, t.line[h])
                    corner = np.repeat(h + off + 1, k) + within(k)
                    F = fan(k, to_index(t.tok[corner], t.line[corner], "vertex index"))
                off += 1 + k
    return V, F


def _ply_binary(body: bytes, elements: list, order: str):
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
        # fast path: every face with the first face's corner count (a triangle mesh, say)
        _, (_, ct, it) = props[0]
        if len(body) - pos < np.dtype(ct).itemsize:
            raise ReadError("element face: no data (file cut short?)")
        k0 = int(np.frombuffer(body, dtype=order + ct, count=1, offset=pos)[0])
        stride = np.dtype(ct).itemsize + max(k0, 0) * np.dtype(it).itemsize
        if k0 >= 3 and n * stride <= len(body) - pos:
            dt = np.dtype([("k", order + ct), ("i", order + it, (k0,))])
            rec = np.frombuffer(body, dtype=dt, count=n, offset=pos)
            if (rec["k"] == k0).all():
                return fan(np.full(n, k0), rec["i"].astype(np.int64).ravel()), pos + n * stride
    buf = np.frombuffer(body, dtype=np.uint8, offset=pos)
    R = buf.size
    values = {}

    def at(dtype: str, q: np.ndarray) -> np.ndarray:
        dt = np.dtype(order + dtype)
        if dt not in values:
            values[dt] = _values_at_every_byte(buf, dt)
        if not values[dt].size:
            return np.zeros(q.size, np.int64)
        return values[dt][np.minimum(q, values[dt].size - 1)].astype(np.int64)

    def walk(q: np.ndarray):
        """For rows starting at bytes ``q``: where each ends, whether it fits, and where its face list starts."""
        off, ok, face_at = np.zeros_like(q), np.ones(q.size, dtype=bool), None
        for name, kind in props:
            if not isinstance(kind, tuple):
                off += np.dtype(kind).itemsize
                continue
            _, ct, it = kind
            p = q + off
            k = at(ct, p)
            ok &= (p + np.dtype(ct).itemsize <= R) & (k >= 0)
            if name == face_prop:
                face_at = p
            off += np.dtype(ct).itemsize + np.maximum(k, 0) * np.dtype(it).itemsize
        return q + off, ok & (q + off <= R), face_at

    least = sum(np.dtype(k[1] if isinstance(k, tuple) else k).itemsize for _, k in props)
    if n * least > R:                                       # bounds the count before anything is allocated
        raise ReadError(f"element {e['name']}: the header announces {n} rows of at least {least} bytes, "
                        f"{R} bytes are left (file cut short?)")
    # successors of every byte; R + 1 is "no row": a row does not fit there (or starts at the end)
    index = np.int32 if R + 2 < 2 ** 31 else np.int64
    J = np.full(R + 2, R + 1, dtype=index)
    for lo in range(0, R, CHUNK):                           # in chunks: walk's arrays stay small
        end, ok, _ = walk(np.arange(lo, min(lo + CHUNK, R), dtype=np.int64))
        J[lo:lo + end.size] = np.where(ok, end, R + 1)
    # Double until the chain from byte 0 has m >= sqrt(n) rows (J then jumps m rows), then go on a
    # block of m rows at a time: about log2(n) / 2 passes over the bytes and sqrt(n) small steps.
    block = np.zeros(1, dtype=index)
    while block.size ** 2 < n:
        block = np.concatenate([block, J[block]])       # rows [0, m) and, m rows further on, [m, 2m)
        J = J[J]
    blocks = [block]
    while len(blocks) * block.size < n:
        blocks.append(J[blocks[-1]])
    del J
    starts = np.concatenate(blocks)[:n].astype(np.int64)
    end, ok, face_at = walk(starts)
    if not (ok & (starts < R)).all():
        i = int(np.argmax(~(ok & (starts < R))))
        raise ReadError(f"element {e['name']} {i}: the row does not fit in the file "
                        "(file cut short, or a bad list count)")
    pos += int(end[-1])
    if face_prop is None:
        return np.zeros((0, 3), dtype=np.int64), pos
    _, ct, it = dict(props)[face_prop]
    counts = at(ct, face_at)
    few = counts < 3
    if few.any():
        i = int(np.argmax(few))
        raise ReadError(f"element face {i}: a face with {counts[i]} corners (a face needs at least 3)")
    corner = np.repeat(face_at + np.dtype(ct).itemsize, counts) + within(counts) * np.dtype(it).itemsize
    return fan(counts, at(it, corner)), pos


READERS = {".obj": read_obj, ".off": read_off, ".ply": read_ply, ".stl": read_stl}


def read(path) -> tuple[np.ndarray, np.ndarray]:
    """``(V, F)`` of the mesh file at ``path`` (by its suffix); :class:`ReadError` if it is malformed."""
    path = Path(path)
    data = path.read_bytes()
    return READERS[path.suffix.lower()](data)
