"""A caching CPU allocator for every CPU fit: freed large blocks are reused, not faulted in again.

The low-memory mode returns every freed block of 1 MiB or more to the OS at once
(:func:`ddmp.accel.process.release_freed_memory_promptly`), which keeps its peak at what is live but makes
every new activation fault its pages in afresh: at 250k faces 66 of 193 CPU seconds were the
kernel's (bench/NOTES.md, "Memory"). The default mode meets the
same from about 16k faces on, where the 512-wide layers' activations pass glibc's highest mmap
threshold (32 MiB) and each is mapped afresh (bench/NOTES.md,
"Memory"). A fit allocates the same sizes in every iteration, so ``allocator.cpp`` keeps a freed block
(up to ``cap`` bytes in all) for the next allocation of its size. Before it takes a new block, it
frees kept ones as far as live + kept + new would pass the most bytes live so far, a mark that rises
only where nothing is kept any more, to what is live: so the resident memory never exceeds the
peak of the mode without it (tested). Blocks under 1 MiB go to torch's allocator. It changes where
tensors live, not what is computed (the same bits). Installed process-wide at the first
:func:`enable`; :func:`disable` frees what is kept and keeps nothing more, so after a fit
(:func:`keeping`) a freed block goes back to the OS as before. ``DDMP_ALLOC_CACHE=0`` leaves
torch's allocator in place.
"""
from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Optional

import torch

from . import build

SOURCE = Path(__file__).with_name("allocator.cpp")
#: the most bytes kept at once, by default
CAP = 4 << 30
_STATE: dict = {}


def enable(cap: int = CAP) -> Optional[str]:
    """Keep up to ``cap`` bytes of freed blocks (the allocator installed at the first call):
    ``None`` where it is in place, else why not (one line; torch's allocator stays)."""
    _STATE["why"] = build.load_once(SOURCE, "caching allocator", "allocator: torch's", switch="DDMP_ALLOC_CACHE")
    if _STATE["why"] is None and not torch.ops.ddmp_alloc.enable(int(cap)):
        _STATE["why"] = "another CPU allocator has the slot"
    return _STATE["why"]


def enabled() -> bool:
    return _STATE.get("why", "not asked") is None


def trim() -> int:
    """Free every kept block; the bytes freed (0 where the allocator is not in place)."""
    return int(torch.ops.ddmp_alloc.trim()) if enabled() else 0


def disable() -> int:
    """Keep no more freed blocks and free the kept ones (the bytes freed). The allocator stays
    installed (blocks it handed out may still be live), passing large blocks straight through."""
    if not enabled():
        return 0
    torch.ops.ddmp_alloc.enable(0)
    return trim()


def stats() -> dict:
    """``hits``, ``misses`` (allocations of 1 MiB or more served from what is kept, or not),
    ``evicted`` (kept blocks freed to make room), ``kept_bytes``, ``bytes`` (ours, live or kept)."""
    if not enabled():
        return {}
    return dict(zip(("hits", "misses", "evicted", "kept_bytes", "bytes"), torch.ops.ddmp_alloc.stats()))


@contextlib.contextmanager
def keeping(on: bool, cap: int = CAP):
    """Within, keep freed large blocks for reuse where ``on`` (:func:`enable`); at the end (also on
    an error), free them and keep no more (:func:`disable`). Yields a dict that is then given the
    ``hits``, ``misses`` and ``evicted`` of what ran within (empty where nothing was kept)."""
    counts: dict = {}
    before = stats() if on and enable(cap) is None else None
    try:
        yield counts
    finally:
        if before is not None:
            after = stats()
            counts.update({k: after[k] - before[k] for k in ("hits", "misses", "evicted")})
        disable()
