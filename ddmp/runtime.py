"""What a run needs from the machine, apart from the fit: the device, threads, precision
switches, the allocator setting of the low-memory mode, and the versions recorded with a result."""
from __future__ import annotations

import functools
import platform
from importlib import metadata
from typing import Optional, Union

from .errors import InputError

PACKAGES = {"ddmp": "ddmp", "torch": "torch", "torch_geometric": "torch-geometric", "libigl": "libigl",
            "numpy": "numpy"}


def versions() -> dict:
    """Installed versions of ddmp and what it runs on (from the package metadata)."""
    out = {}
    for key, dist in PACKAGES.items():
        try:
            out[key] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[key] = "not installed"
    out["python"] = platform.python_version()
    return out


def set_threads(threads: Optional[int]) -> None:
    """``torch.set_num_threads(threads)`` when given; the one place the ``--threads`` options go."""
    if threads:
        if threads < 1:
            raise InputError(f"--threads must be at least 1, got {threads}")
        import torch
        torch.set_num_threads(threads)


def resolve_device(device: Optional[Union[str, "torch.device"]]):  # noqa: F821
    """``None``/``"auto"``: CUDA when available, else the CPU; a named CUDA device must exist."""
    import torch
    if device is None or str(device) == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(device)
    except RuntimeError:
        raise InputError(f"unknown device '{device}' (use cpu, cuda or cuda:N)") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise InputError("device 'cuda' requested but CUDA is not available (use --device cpu)")
    return device


@functools.lru_cache(maxsize=None)
def cpu_flags() -> frozenset:
    """The CPU's feature flags (``/proc/cpuinfo``; empty where that file is missing)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    return frozenset(line.split(":", 1)[1].split())
    except OSError:
        pass
    return frozenset()


def has_fast_bf16(device) -> bool:
    """Whether bf16 matrix products run faster than fp32 here: a CPU with AMX-BF16 (Intel Xeon
    since Sapphire Rapids), or a CUDA GPU of compute capability 8.0 or more (Ampere and later).
    Without AMX a CPU emulates them, slower than fp32 (measured on an AMD EPYC with AVX2)."""
    import torch
    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.get_device_capability(device)[0] >= 8
    return device.type == "cpu" and "amx_bf16" in cpu_flags()


def resolve_precision(precision: str, device) -> str:
    """``auto``: ``bf16`` where :func:`has_fast_bf16`, else ``fp32``; any other value as it is."""
    if precision != "auto":
        return precision
    return "bf16" if has_fast_bf16(device) else "fp32"


def set_precision(precision: str, device) -> None:
    """Once per fit: ``tf32`` lets CUDA matmuls use TF32; other precisions turn it off."""
    import torch
    if device.type == "cuda":
        torch.backends.cuda.matmul.allow_tf32 = precision == "tf32"


def release_freed_memory_promptly() -> bool:
    """Make glibc hand every freed block of 1 MiB or more back to the OS at once (Linux only).

    By default glibc raises its mmap threshold each time a large block is freed, after which blocks
    of that size come from the heap, whose free space is kept by the process; over a fit, whose
    activations come in many sizes, that held about 0.7-1 GB more at 50k faces (bench/NOTES.md).
    A fixed threshold turns the adjustment off: each activation gets its own mapping, unmapped when
    freed. The price is a page fault on every first touch (10-20 % per iteration), so this is part
    of the opt-in low-memory mode (``low_memory: true``). Process-wide, and not undone.
    """
    import ctypes
    try:
        libc = ctypes.CDLL(None)
        return bool(libc.mallopt(-3, 1 << 20))     # M_MMAP_THRESHOLD
    except (OSError, AttributeError):
        return False
