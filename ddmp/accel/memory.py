"""The low-memory levers (``recompute: true``; part of ``ddmp denoise --low-memory``), each the same
gradients as the plain fit for more compute (bench/results/scale.md):

* :class:`Recompute`: a block's activations are recomputed in the backward pass instead of kept
  (activation checkpointing), the block's input kept in ``saved_dtype``;
* :class:`TwoPass`: the two networks' activations are never held at once. A deferred network
  (PosNet) first runs without a graph; the loss's backward pass stops at its output, and then the
  network runs again for its own half of the backward pass.

:class:`ddmp.accel.engine.Engine` applies both; nothing here knows which network it runs.
"""
from __future__ import annotations

import contextlib
from typing import Callable

import torch
import torch.utils.checkpoint
from torch import nn

SAVED_DTYPES = {"fp32": torch.float32, "fp16": torch.float16, "bf16": torch.bfloat16}


def full(x: torch.Tensor) -> torch.Tensor:
    """``x`` in float32 if it is a 16-bit float (float64 stays float64)."""
    return x.float() if x.dtype in (torch.float16, torch.bfloat16) else x


@contextlib.contextmanager
def statistics_kept(module: nn.Module):
    """Within, batch norm's running statistics in ``module`` may change; at the end they are put
    back as they were (for a pass that must not count: a recomputation, a pass without a graph)."""
    saved = [(b, b.clone()) for m in module.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)
             for b in m.buffers()]
    try:
        yield
    finally:
        with torch.no_grad():
            for b, old in saved:
                b.copy_(old)


class Recompute:
    """Runs ``fn(x)`` so that its activations are recomputed in the backward pass, ``x`` kept in
    ``saved_dtype``. ``fn(x, first)`` is told whether this is the first run, so that the
    recomputation does not update batch norm's running statistics a second time.

    Only hidden activations are rounded (``round_input=False`` for a network's own input), so the
    recomputed first block sees exactly what the forward pass saw.
    """

    def __init__(self, saved_dtype: torch.dtype = torch.float32):
        self.saved_dtype = saved_dtype

    def __call__(self, fn: Callable, x: torch.Tensor, round_input: bool = True) -> torch.Tensor:
        if not torch.is_grad_enabled():
            return fn(x, True)
        kept, first = x.dtype, True

        def run(x):
            nonlocal first
            again, first = not first, False
            return fn(full(x) if x.dtype != kept else x, not again)
        if round_input and self.saved_dtype in (torch.float16, torch.bfloat16) and x.dtype == torch.float32:
            x = x.to(self.saved_dtype)          # only the rounded copy is kept; the float32 one is freed here
        return torch.utils.checkpoint.checkpoint(run, x, use_reentrant=False)


class TwoPass:
    """A network's backward pass deferred until the loss's is done: :meth:`first` gives its output
    as a leaf of no graph, :meth:`second` runs it again and backpropagates the leaf's gradient."""

    def __init__(self):
        self.pending: list = []

    def first(self, without_graph: Callable[[], torch.Tensor], again: Callable[[], torch.Tensor]) -> torch.Tensor:
        with torch.no_grad():
            leaf = without_graph().requires_grad_()
        self.pending.append((again, leaf))
        return leaf

    def second(self) -> None:
        pending, self.pending = self.pending, []
        for again, leaf in pending:
            if leaf.grad is not None:
                again().backward(leaf.grad)
