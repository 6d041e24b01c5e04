"""Batch norm + LeakyReLU as one operator each way (``fused_norm: true``; opt-in).

Every GCN block ends in ``LeakyReLU(BN(h))`` with batch statistics (training mode). torch runs it
as two operators, four to five passes over the ``[n, C]`` activation forward and backward;
``fused_norm.cpp`` does each direction in two passes (column sums, then the elementwise pass) and
does not keep the normalized ``z`` for the backward pass (it recomputes it from ``h``). The formula:

    y = LeakyReLU((h - mean) / sqrt(var + eps) * w + b),   mean, var over the n rows (biased var)

and the running statistics are updated as ``nn.BatchNorm1d`` does (momentum, unbiased var).

It is **opt-in**: the column sums are taken in a fixed order of row blocks (float within a block,
double across), not in torch's order, so the fit's bits differ from the default path (same math; tested against torch's
operators to rounding, the gradients included). Off the CPU, without a compiler, or with
``DDMP_KERNELS=0``, :func:`batch_norm_leaky_relu` is torch's two operators. The measured effect is in
bench/NOTES.md ("Fusing batch norm and LeakyReLU").
"""
from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from . import build

SOURCE = Path(__file__).with_name("fused_norm.cpp")
_KERNEL: dict = {}          # "ok": whether the operators are loaded, "why": why not


def available() -> bool:
    """Whether ``torch.ops.ddmp_norm`` is loaded (built now if needed)."""
    if "ok" not in _KERNEL:
        why = build.load_once(SOURCE, "fused batch norm", "fused_norm: batch norm and LeakyReLU by torch")
        _KERNEL.update(ok=why is None, why=why)
    return _KERNEL["ok"]


class BatchNormLeakyReLU(torch.autograd.Function):
    """``(h [n, C], w [C], b [C]) -> (y [n, C], mean [C], var [C])``; mean and var (biased) are
    outputs without a gradient, for the running statistics."""

    @staticmethod
    def forward(ctx, h, weight, bias, eps: float, slope: float):
        y, mean, invstd, var = torch.ops.ddmp_norm.forward(h, weight, bias, eps, slope)
        ctx.save_for_backward(h, weight, bias, mean, invstd)
        ctx.slope = slope
        ctx.mark_non_differentiable(mean, var)
        return y, mean, var

    @staticmethod
    def backward(ctx, grad, _mean, _var):
        h, weight, bias, mean, invstd = ctx.saved_tensors
        dh, dw, db = torch.ops.ddmp_norm.backward(grad.to(h.dtype).contiguous(), h, weight, bias, mean, invstd,
                                                  ctx.slope)
        return dh, dw, db, None, None


def batch_norm_leaky_relu(h: torch.Tensor, norm: nn.BatchNorm1d, negative_slope: float = 0.01,
                          update_stats: bool = True) -> torch.Tensor:
    """``LeakyReLU(norm(h))`` with batch statistics, by the fused operators where they run.

    ``h [n, C]``; ``update_stats=False`` leaves ``norm``'s running statistics alone."""
    usable = h.device.type == "cpu" and h.dim() == 2 and h.dtype in (torch.float32, torch.bfloat16) \
        and norm.affine and h.shape[0] > 1 and available()
    if not usable:
        z = norm(h) if update_stats else nn.functional.batch_norm(h, norm.running_mean, norm.running_var,
                                                                  norm.weight, norm.bias, True, 0.0, norm.eps)
        return nn.functional.leaky_relu(z, negative_slope, inplace=True)
    y, mean, var = BatchNormLeakyReLU.apply(h.contiguous(), norm.weight, norm.bias, norm.eps, negative_slope)
    if update_stats and norm.track_running_stats:
        with torch.no_grad():
            norm.num_batches_tracked += 1
            m = 1.0 / float(norm.num_batches_tracked) if norm.momentum is None else norm.momentum
            n = h.shape[0]
            norm.running_mean.mul_(1 - m).add_(mean, alpha=m)
            norm.running_var.mul_(1 - m).add_(var * (n / (n - 1)), alpha=m)
    return y
