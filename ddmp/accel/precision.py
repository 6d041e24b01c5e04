"""The precision a fit computes in: ``auto`` resolved for the chip, once per fit (:class:`ddmp.accel.engine.Engine`)."""
from __future__ import annotations

from .. import runtime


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
    return device.type == "cpu" and "amx_bf16" in runtime.cpu_flags()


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
