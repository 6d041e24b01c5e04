"""What a run needs from the machine, apart from the fit: the device, threads, precision
switches, the allocator setting of the low-memory mode, and the versions recorded with a result."""
from __future__ import annotations

import functools
import os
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
    if device.type == "cuda" and device.index is not None and device.index >= torch.cuda.device_count():
        raise InputError(f"device '{device}' requested but this machine has {torch.cuda.device_count()} CUDA "
                         f"device(s), cuda:0 to cuda:{torch.cuda.device_count() - 1}")
    if device.type not in ("cpu", "cuda"):
        # torch knows the name (mps, xpu, ...), but the fit is written and tested for these two
        raise InputError(f"device '{device}' is not supported (use cpu, cuda or cuda:N)")
    return device


def cpuinfo(field: str) -> str:
    """The first processor's ``field`` in ``/proc/cpuinfo`` (``""`` where it or the file is missing)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, sep, value = line.partition(":")
                if sep and key.strip() == field:
                    return value.strip()
    except OSError:
        pass
    return ""


@functools.lru_cache(maxsize=None)
def cpu_flags() -> frozenset:
    """The CPU's feature flags (``/proc/cpuinfo``; empty where that file is missing)."""
    return frozenset(cpuinfo("flags").split())


def cpu_model() -> str:
    """The CPU's model name (Linux) and its widest matrix/vector unit, since the shared machines of
    one kind are not all the same chip, and two of them (with and without AMX) share one name."""
    flags = cpu_flags()
    unit = next((label for flag, label in (("amx_bf16", "AMX-BF16"), ("avx512_bf16", "AVX512-BF16, no AMX"),
                                           ("avx512f", "AVX-512, no AMX"), ("avx2", "AVX2")) if flag in flags), "")
    name = cpuinfo("model name") or platform.processor() or platform.machine()
    return f"{name} [{unit}]" if unit else name


def machine(device) -> str:
    """What a fit's timings were taken on: the GPU's name for a CUDA device, else :func:`cpu_model`."""
    import torch
    device = torch.device(device)
    return torch.cuda.get_device_name(device) if device.type == "cuda" else cpu_model()


def has_fast_bf16(device) -> bool:
    """Whether ``auto`` takes bf16 here: a CPU with AMX-BF16 (Intel Xeon since Sapphire Rapids),
    or a CUDA GPU of compute capability 8.0 or more (Ampere and later). Without bf16 units a CPU
    emulates it, slower than fp32 (measured on an AMD EPYC with AVX2). AVX512-BF16 without AMX
    (AMD EPYC since Zen 4) is 1.6-1.7x faster in bf16, but there fandisk's ``cad-fast`` fit ended
    0.07 deg worse than fp32 on the same chip over three seeds, over the 0.05 of ``studies/bf16``."""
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
    mapping, and with 4 KB pages every one of its pages faults in (bench/NOTES.md, "Huge pages for
    the low-memory mode")."""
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


#: Peak resident memory of a CPU fit, about ``BASE + per face x faces``, measured on this project's
#: machine: the default mode 0.81 / 1.72 / 3.06 GB at 5k / 20k / 50k faces (bench/results/results.md; 44 KB
#: per face between the two largest, rounded up to 45), the low-memory mode with the block inputs
#: in fp32 5.0 GB at 250k (bench/NOTES.md), and in 16 bits 1.05-11.4 GB over 50k-1M (bench/results/scale.md;
#: 10.7-10.9 KB per face between neighbouring sizes, rounded up). Above 50k faces the default mode is
#: extrapolated.
MEMORY_BASE = 0.6e9
MEMORY_PER_FACE = {"default": 45e3, "low_memory": 18e3, "low_memory_16bit": 11.5e3}


def memory_mode(low_memory: bool, saved_precision: str) -> str:
    if not low_memory:
        return "default"
    return "low_memory_16bit" if saved_precision in ("fp16", "bf16") else "low_memory"


def estimated_peak_bytes(n_faces: int, low_memory: bool = False, saved_precision: str = "fp32") -> float:
    """What a CPU fit of ``n_faces`` faces is expected to hold at its peak (see ``MEMORY_PER_FACE``)."""
    return MEMORY_BASE + MEMORY_PER_FACE[memory_mode(low_memory, saved_precision)] * n_faces


def available_memory_bytes(meminfo: str = "/proc/meminfo", cgroup: str = "/sys/fs/cgroup") -> Optional[float]:
    """Memory a new allocation can still get: ``MemAvailable``, or less where a cgroup (v2) limit
    leaves less (a container); ``None`` where neither can be read (not Linux)."""
    found = []
    try:
        with open(meminfo) as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    found.append(float(line.split()[1]) * 1024)
    except (OSError, ValueError, IndexError):
        pass
    try:
        with open(f"{cgroup}/memory.max") as f:
            limit = f.read().strip()
        with open(f"{cgroup}/memory.current") as f:
            current = float(f.read().strip())
        if limit != "max":
            found.append(float(limit) - current)
    except (OSError, ValueError):
        pass
    return min(found) if found else None


def check_memory(name: str, n_faces: int, low_memory: bool, saved_precision: str) -> None:
    """Refuse a CPU fit that cannot fit in the memory left, before it is killed for it part-way
    (the kernel's out-of-memory kill ends a process with no message)."""
    available = available_memory_bytes()
    need = estimated_peak_bytes(n_faces, low_memory, saved_precision)
    if available is None or need <= available:
        return
    gb = 1e9
    if not low_memory:
        low = estimated_peak_bytes(n_faces, True, "bf16")
        hint = f"--low-memory needs about {low / gb:.1f} GB"
    else:
        hint = "this is the low-memory mode already: the mesh needs a machine with more memory"
    raise InputError(f"{name}: {n_faces:,} faces need about {need / gb:.1f} GB in this mode and "
                     f"{available / gb:.1f} GB are available; {hint} (--no-memory-check tries anyway)")
