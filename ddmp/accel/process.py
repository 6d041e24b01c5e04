"""Process-wide settings of glibc's allocator for the low-memory mode: freed blocks returned to the
OS at once, and large blocks on transparent huge pages (read at start-up, so the ``ddmp`` command
runs itself again with them: :func:`huge_pages_env`). Nothing here imports torch, so the command
can decide before it loads anything heavy."""
from __future__ import annotations

import os
from typing import Optional


def release_freed_memory_promptly() -> bool:
    """Make glibc hand every freed block of 1 MiB or more back to the OS at once (Linux only).

    By default glibc raises its mmap threshold each time a large block is freed, after which blocks
    of that size come from the heap, whose free space is kept by the process; over a fit, whose
    activations come in many sizes, that held about 0.7-1 GB more at 50k faces (bench/NOTES.md).
    A fixed threshold turns the adjustment off: each activation gets its own mapping, unmapped when
    freed. The price is a page fault on every first touch (10-20 % per iteration), so this is part
    of the opt-in low-memory mode (``recompute: true``). Process-wide, and not undone.
    ``DDMP_MALLOC=glibc`` leaves glibc's settings alone (those of ``GLIBC_TUNABLES``: for
    ``bench.huge_pages --malloc``, which compares them).
    """
    if os.environ.get("DDMP_MALLOC") == "glibc":
        return False
    import ctypes
    try:
        libc = ctypes.CDLL(None)
        return bool(libc.mallopt(-3, 1 << 20))     # M_MMAP_THRESHOLD
    except (OSError, AttributeError):
        return False


#: glibc's tunable that backs large allocations with transparent huge pages (glibc 2.35+; ignored before)
HUGE_PAGES = "glibc.malloc.hugetlb=1"


def huge_pages_env(environ: dict, thp_mode: Optional[str] = None) -> Optional[dict]:
    """The environment to run the process again in, with glibc's large blocks on transparent huge
    pages; ``None`` where that is set already, opted out (``DDMP_HUGE_PAGES=0``) or the kernel's
    THP mode is ``never``. Against the low-memory mode's page faults: each activation is a fresh
    mapping, and with 4 KB pages every one of its pages faults in (bench/NOTES.md, "Memory")."""
    tunables = environ.get("GLIBC_TUNABLES", "")
    if environ.get("DDMP_HUGE_PAGES") == "0" or "glibc.malloc.hugetlb" in tunables:
        return None
    mode = thp_mode if thp_mode is not None else _thp_mode()
    if mode not in ("always", "madvise"):
        return None
    return {**environ, "GLIBC_TUNABLES": f"{tunables}:{HUGE_PAGES}" if tunables else HUGE_PAGES}


def _thp_mode() -> Optional[str]:
    """The kernel's transparent-huge-page mode (the bracketed word of the sysfs file), or None."""
    try:
        text = open("/sys/kernel/mm/transparent_hugepage/enabled").read()
    except OSError:
        return None
    return text.split("[", 1)[1].split("]", 1)[0] if "[" in text else None


def huge_pages_on() -> bool:
    """Whether this process started with glibc's huge-page tunable."""
    return HUGE_PAGES in os.environ.get("GLIBC_TUNABLES", "")
