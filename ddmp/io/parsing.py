"""What every mesh reader shares: :class:`ReadError`, the token table of text formats, fans.

The readers themselves are one module per format (:mod:`ddmp.io.obj`, ``off``, ``ply``, ``stl``),
registered in :data:`ddmp.io.meshfile.READERS`. They are numpy, not libigl: libigl's C++ readers
abort the whole process (SIGABRT, no message) on some malformed files and loop without end on a
PLY header with a negative count, and a research tool is handed files from anywhere. These readers

* never trust a count read from a header: every count is checked against the bytes the file
  actually has before anything is allocated or read;
* parse text formats as one token table (numpy over the bytes; no Python loop over lines), so
  they are as fast as the file is large, and turn every failure into :class:`ReadError` with the
  line (text) or the element (binary) where it was found;
* fan-triangulate polygons (``k >= 3`` corners) and refuse faces with fewer than three corners.

Each reader returns ``(V float64 [N, 3], F int64 [M, 3])``, vertices in file order, faces in file
order (a polygon's triangles in place of it). Indices are not range-checked here; that is
:func:`ddmp.io.cleanup.validate`'s job.
"""
from __future__ import annotations

import numpy as np

#: the longest token a text mesh may hold (a number or an index); longer is taken as corruption
MAX_TOKEN = 64


class ReadError(ValueError):
    """A file that is not a valid mesh of its format; the message says where."""


BOM = b"\xef\xbb\xbf"


def text(data: bytes) -> bytes:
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


def coordinates(t: Tokens, first: np.ndarray, counts: np.ndarray, lines: np.ndarray) -> np.ndarray:
    """``V [N, 3]`` from the three tokens at ``first`` of each vertex line, which has ``counts``
    tokens there and is line ``lines`` of the file; a line with fewer is a :class:`ReadError`."""
    short = counts < 3
    if short.any():
        i = int(np.argmax(short))
        raise ReadError(f"line {lines[i]}: a vertex with {counts[i]} coordinates (needs 3)")
    at = (first[:, None] + np.arange(3)).ravel()
    return to_float(t.tok[at], t.line[at], "coordinate").reshape(-1, 3)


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


def check_corners(counts: np.ndarray, lines: np.ndarray, what: str = "face") -> None:
    few = counts < 3
    if few.any():
        i = int(np.argmax(few))
        raise ReadError(f"line {lines[i]}: a {what} with {counts[i]} corner{'s' * int(counts[i] != 1)} "
                        "(a face needs at least 3)")


# --------------------------------------------------------------------------- writing text


def numbers(a: np.ndarray) -> np.ndarray:
    """``a`` as text that reads back to the same value: 17 significant digits for float64, 9 for
    float32 (each format's round-trip precision), integers as they are. Vectorized, ``S`` array."""
    a = np.asarray(a)
    if a.dtype.kind == "f":
        return np.char.mod("%.17g" if a.dtype.itemsize > 4 else "%.9g", a).astype("S")
    return np.char.mod("%d", a).astype("S")


def joined(table: np.ndarray) -> np.ndarray:
    """``[N, k]`` ``S`` cells -> ``[N]`` lines of the cells separated by spaces."""
    line = table[:, 0]
    for j in range(1, table.shape[1]):
        line = np.char.add(np.char.add(line, b" "), table[:, j])
    return line


def rows(*columns: np.ndarray, prefix: bytes = b"") -> bytes:
    """Lines ``prefix c1 c2 ...`` of ``S`` columns (each ``[N]`` or ``[N, k]``), one row a line."""
    cols = [c[:, None] if c.ndim == 1 else c for c in columns]
    if not cols or cols[0].shape[0] == 0:
        return b""
    return b"\n".join(np.char.add(prefix, joined(np.concatenate(cols, axis=1))).tolist()) + b"\n"
