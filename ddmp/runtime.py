"""Facts of the machine a run is on: the device, the threads, the chip, and the versions recorded
with a result. What the machine is made to do (precision, allocator, memory) is :mod:`ddmp.accel`'s."""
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


