"""Building this package's C++ kernels (``ddmp/*.cpp``) for this machine, on first use.

Each source is compiled once with ``$CXX`` (``c++``) against the installed torch, with
``-march=native``, into ``~/.cache/ddmp`` (or ``$DDMP_CACHE``) under a name made of the source (and
the headers beside it), the torch version, the chip's flags and the compiler flags, so a change of
any of them builds anew and a home folder shared by different machines keeps one library per chip.
The library is written under a temporary name and renamed, so a second process sees the whole
library or none. Whoever loads a library (through :func:`load_once`) falls back to torch's own operators when it
cannot be built or loaded (no compiler, a failed build).
"""
from __future__ import annotations

import hashlib
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Optional

import torch

from ..runtime import cpuinfo


def cache_dir() -> Path:
    return Path(os.environ.get("DDMP_CACHE") or Path.home() / ".cache" / "ddmp")


def flags() -> list:
    from torch.utils.cpp_extension import include_paths, library_paths
    return ["-O3", "-march=native", "-fopenmp", "-fPIC", "-shared", "-std=c++20",
            *[f"-I{p}" for p in include_paths()], *[f"-L{p}" for p in library_paths()], "-lc10", "-ltorch_cpu"]


def library(source: Path, what: str) -> Path:
    """The shared library of ``source`` (``<stem>-<key>.so`` in :func:`cache_dir`), built now if
    there is none yet; ``what`` names it in the one line said while it builds. Raises
    ``RuntimeError`` / ``OSError`` / ``subprocess.SubprocessError`` where it cannot be built."""
    headers = [h.read_bytes() for h in sorted(source.parent.glob("*.h"))]      # what the sources include
    key = hashlib.sha256(b"\0".join([source.read_bytes(), *headers, torch.__version__.encode(),
                                     march_key().encode(), " ".join(flags()).encode()])).hexdigest()[:16]
    target = cache_dir() / f"{source.stem}-{key}.so"
    if target.is_file():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    print(f"ddmp: compiling the {what} for this machine (once, about 20 s)", file=sys.stderr)
    fd, tmp = tempfile.mkstemp(dir=target.parent, suffix=".so.tmp")
    os.close(fd)
    try:
        cxx = os.environ.get("CXX", "c++")
        done = subprocess.run([cxx, str(source), "-o", tmp, *flags()], capture_output=True, text=True, timeout=600)
        if done.returncode != 0:
            raise RuntimeError(f"{cxx} failed: {done.stderr.strip()[-400:]}")
        os.replace(tmp, target)               # atomic: a second process sees the whole library or none
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return target


def load(source: Path, what: str):
    """Load ``source``'s operators into ``torch.ops``: ``None`` on success, else why not (one line)."""
    try:
        torch.ops.load_library(str(library(source, what)))
        return None
    except (OSError, RuntimeError, subprocess.SubprocessError) as exc:
        text = str(exc).strip()
        return f"it did not build or load ({text.splitlines()[-1] if text else repr(exc)})"


_LOADED: dict = {}         # source path -> None (loaded) or why not, once per process


def load_once(source: Path, what: str, instead: str, switch: str = "DDMP_KERNELS") -> Optional[str]:
    """:func:`load` at the first call per process, remembered: ``None`` where ``source``'s operators
    are in place, else why not. ``$switch=0`` says no without building (asked at every call); a
    failed build or load says so once on stderr, after ``instead`` (what runs in their place)."""
    if os.environ.get(switch) == "0":
        return f"{switch}=0"
    key = str(source)
    if key not in _LOADED:
        _LOADED[key] = load(source, what)
        if _LOADED[key] is not None:
            print(f"ddmp: {instead}: {_LOADED[key]}", file=sys.stderr)
    return _LOADED[key]


def march_key() -> str:
    """The chip's whole flags field of ``/proc/cpuinfo`` (what ``-march=native`` compiles for), as
    part of a library's cache key; :func:`ddmp.runtime.cpu_flags` is the parsed set, for decisions."""
    return cpuinfo("flags") or cpuinfo("Features") or platform.processor()  # Features: ARM's name for it
