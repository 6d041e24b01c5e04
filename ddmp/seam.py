"""The seam between a network and the machinery that runs it: the block runner.

A GCN network calls the runner in force for each of its blocks and for its head,

    x = blocks().block(conv, norm, act, x, adj_t, index, depth)     # act(norm(conv(x, adj_t)))
    h = blocks().head(head, x)                                      # head(x)

so that its own ``forward`` is what runs, in every mode. Outside a fit the runner is
:class:`Blocks`: plain torch, the paper's arithmetic and nothing else. A fit's engine
(:class:`ddmp.accel.engine.Engine`) puts its own runner in force for the time of a call
(:func:`running`): the compiled propagation, the fused batch norm, bf16 with float32 outer
blocks, recomputation. The network never knows which runner it got, as a PyG layer never knows
which kernel runs ``propagate``.

This module is neither the method's nor the machinery's: both import it, and it imports neither.
"""
from __future__ import annotations

import contextlib
import contextvars

from torch import Tensor, nn


class Blocks:
    """Runs a GCN block and a head with plain torch: ``act(norm(conv(x, adj_t)))`` and ``head(x)``.

    ``index`` is the block's place in its stack of ``depth`` blocks (0-based): a runner may treat
    the first and the last block otherwise (precision, what it keeps for the backward pass); this
    one does not. ``calls`` counts the blocks run, so that an engine can tell a network that
    bypasses the seam.
    """

    def __init__(self):
        self.calls = 0

    def block(self, conv: nn.Module, norm: nn.Module, act: nn.Module, x: Tensor, adj_t: Tensor,
              index: int, depth: int) -> Tensor:
        self.calls += 1
        return act(norm(conv(x, adj_t)))

    def head(self, head: nn.Module, x: Tensor) -> Tensor:
        return head(x)


_CURRENT: contextvars.ContextVar = contextvars.ContextVar("ddmp_blocks", default=None)


def blocks() -> Blocks:
    """The runner in force: the one an engine put there (:func:`running`), else a plain :class:`Blocks`."""
    runner = _CURRENT.get()
    return Blocks() if runner is None else runner


@contextlib.contextmanager
def running(runner: Blocks):
    """Within, :func:`blocks` is ``runner`` (in this thread and context only)."""
    token = _CURRENT.set(runner)
    try:
        yield runner
    finally:
        _CURRENT.reset(token)
