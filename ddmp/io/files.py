"""Writing files so that a failure never leaves a half-written one: a temporary name in the same
folder, renamed into place only once it is complete."""
from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Iterator, Union

PathLike = Union[str, os.PathLike]


@contextlib.contextmanager
def atomic_path(path: PathLike) -> Iterator[str]:
    """Yield a temporary file name beside ``path``; on success rename it to ``path``, on any
    error remove it. The folder is created; the file gets the permissions a plain ``open`` gives
    (``mkstemp`` makes it owner-only, which would hide results from the rest of a shared group)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        yield tmp
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def write_text_atomic(path: PathLike, text: str) -> Path:
    """Write a text file through :func:`atomic_path`."""
    with atomic_path(path) as tmp:
        Path(tmp).write_text(text)
    return Path(path)


def check_writable(folder: PathLike) -> Path:
    """Check, leaving nothing behind, that ``folder`` exists as a writable folder or can be
    created, so that a bad output path is reported before a fit starts, not after it: a folder
    the permissions allow but the file system refuses (``/proc/x``) included.
    Raises :class:`ddmp.InputError`."""
    from ..errors import InputError
    folder = Path(folder)
    existing = folder.absolute()
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise InputError(f"{folder}: cannot write the output there ({existing} is a file, not a folder)")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise InputError(f"{folder}: cannot write the output there (no permission to write in {existing})")
    # a probe, removed at once: some file systems refuse what access() allows (/proc for root)
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".ddmp-probe-", dir=existing))
    except OSError as exc:
        raise InputError(f"{folder}: cannot write the output there ({exc.strerror or exc} in {existing})") from None
    return folder


def write_csv_atomic(path: PathLike, rows, columns) -> Path:
    """``rows`` (dicts) as CSV with ``columns`` in order (missing or ``None`` cells empty; extra keys ignored)."""
    import csv
    import io
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({k: "" if r.get(k) is None else r[k] for k in columns})
    return write_text_atomic(path, buf.getvalue())


def markdown_table(head, rows) -> str:
    """A GitHub markdown table: ``head`` a list of column titles, ``rows`` lists of cell strings."""
    lines = ["| " + " | ".join(map(str, head)) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(map(str, r)) + " |" for r in rows]
    return "\n".join(lines) + "\n"
