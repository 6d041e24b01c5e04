"""How a fit runs its networks, and the one door from the fit to the machinery.

The loop calls ``engine(net, x, adj_t)`` and ``engine.backward(loss)``. The engine runs the
network's **own** ``forward``, with its block runner (:class:`FastBlocks`) in force
(:func:`ddmp.seam.running`): a network that hands its blocks to :func:`ddmp.seam.blocks`, as
:class:`ddmp.method.networks.GCNStack` does, has each block ``LeakyReLU(BN(Â x W + b))`` run with
the same parameters and the same formula, but

1. ``Â`` multiplies on the narrower side, ``(Â H) W`` when the layer widens and ``Â (H W)`` when
   it narrows;
2. the backward pass uses ``Â``'s symmetry (``d/dH (Â H) = Â``), where torch would transpose the
   sparse matrix on every call;
3. the product is :func:`ddmp.accel.propagation.csr_product` (a compiled kernel with torch's bits);
4. the conv's bias is left out: training-mode batch norm subtracts the batch mean, so
   ``BN(Â H W + b) = BN(Â H W)`` and the bias's gradient is zero (the parameter stays);
5. optionally batch norm + LeakyReLU as one compiled operator (``fused_norm``);
6. under bf16, the first and last blocks and the head stay in float32;
7. under ``recompute`` (:class:`ddmp.accel.memory.Recompute`) each block's activations are
   recomputed in the backward pass.

(1)-(5) apply to a block of a ``GCNConv``, a ``BatchNorm1d`` and a ``LeakyReLU``; any other block
a network hands over runs as ``act(norm(conv(x, adj_t)))``, with (6) and (7). ``fast=False``
runs the layers' own ``GCNConv.forward`` in place of (1)-(4). A network that hands no block over
runs as it is, under bf16 autocast where asked; under ``recompute`` nothing of it is recomputed,
and the engine says so once. ``deferred`` networks run in two passes
(:class:`ddmp.accel.memory.TwoPass`), so that their activations and the others' are never held at once.

Besides the networks, :meth:`Engine.for_fit` resolves the precision once, and the fit reaches the
rest of the machinery through the engine: the memory check (:meth:`Engine.check_memory`), the
process settings and the caching allocator for the time of the fit (:meth:`Engine.fitting`), what
ran (:meth:`Engine.describe`) and what to say when memory runs out.
"""
from __future__ import annotations

import contextlib
import warnings
from typing import Iterable, Optional

import torch
from torch import nn
from torch_geometric.nn import GCNConv

from ..seam import Blocks, running
from . import allocator, footprint, fused_norm, process, propagation
from .fused_norm import batch_norm_leaky_relu
from .memory import SAVED_DTYPES, Recompute, TwoPass, full, statistics_kept
from .precision import resolve_precision, set_precision
from .propagation import csr_product


class SymmetricSpMM(torch.autograd.Function):
    """``Â X`` for a constant symmetric sparse ``Â``; the gradient ``Â^T G`` is ``Â G``."""

    @staticmethod
    def forward(ctx, adj: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        ctx.adj = adj
        return csr_product(adj, x)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        return None, csr_product(ctx.adj, grad)


def gcn_layer(conv: GCNConv, x: torch.Tensor, adj_t: torch.Tensor, bias: bool = True) -> torch.Tensor:
    """``Â x W + b`` with ``conv``'s parameters, propagating on the narrower side.

    ``bias=False`` leaves ``b`` out (for a layer followed by batch normalization, where it cancels).
    """
    weight = conv.lin.weight                  # [out, in]
    if conv.in_channels < conv.out_channels:
        h = SymmetricSpMM.apply(adj_t, x) @ weight.t()
    else:
        h = SymmetricSpMM.apply(adj_t, x @ weight.t())
    return h + conv.bias if bias and conv.bias is not None else h


def autocast_off(x: torch.Tensor):
    """A context in which autocast is off, for the parts that stay in float32 under bf16."""
    return torch.autocast(device_type=x.device.type, enabled=False)


def known_block(conv: nn.Module, norm: nn.Module, act: nn.Module) -> bool:
    """Whether (1)-(5) of the module's docstring apply: the paper's block of GCNConv, BatchNorm1d, LeakyReLU."""
    return isinstance(conv, GCNConv) and isinstance(norm, nn.BatchNorm1d) and norm.training \
        and isinstance(act, nn.LeakyReLU)


class FastBlocks(Blocks):
    """The engine's block runner (:mod:`ddmp.seam`): the module docstring's (1)-(7)."""

    def __init__(self, fast: bool, fused_norm: bool, recompute: Optional[Recompute]):
        super().__init__()
        self.fast, self.fused_norm, self.recompute = fast, fused_norm, recompute

    def block(self, conv, norm, act, x, adj_t, index, depth):
        self.calls += 1
        if index in (0, depth - 1):
            # Under bf16 autocast the first and last blocks stay in float32: they are narrow
            # (cheap), and bf16 there quantizes what the losses see (measured: the angle between
            # bf16 and fp32 NormNet normals at initialization on fandisk falls from 1.68 to 0.85
            # deg). Outside autocast this changes nothing.
            with autocast_off(x):
                return self._recomputed(conv, norm, act, full(x), adj_t, index)
        return self._recomputed(conv, norm, act, x, adj_t, index)

    def head(self, head, x):
        with autocast_off(x):
            return head(full(x))

    def _recomputed(self, conv, norm, act, x, adj_t, index):
        if self.recompute is None:
            return self._block(conv, norm, act, x, adj_t)

        def again(x, first):
            # the recomputation must not count in batch norm's running statistics a second time
            with contextlib.nullcontext() if first else statistics_kept(norm):
                return self._block(conv, norm, act, x, adj_t)
        # a network's own input is kept as it is, so the recomputed first block sees what the forward saw
        return self.recompute(again, x, round_input=index != 0)

    def _block(self, conv, norm, act, x, adj_t):
        if not known_block(conv, norm, act):
            return act(norm(conv(x, adj_t)))
        h = gcn_layer(conv, x, adj_t, bias=False) if self.fast else conv(x, adj_t)
        if self.fused_norm:
            return batch_norm_leaky_relu(h, norm, act.negative_slope)
        # In place: BatchNorm's backward needs its input, not its output, and LeakyReLU's (slope > 0)
        # needs only its output, which the next layer keeps anyway; one activation less per block.
        return nn.functional.leaky_relu(norm(h), act.negative_slope, inplace=True)


class Engine:
    """Runs networks for a fit: ``engine(net, x, adj_t) -> output`` (16-bit made float32) inside
    ``engine.autocast()``, and ``engine.backward(loss)``.

    Args:
        precision: ``fp32``, ``tf32``, ``bf16`` or ``auto`` (bf16 where the chip has fast bf16),
            resolved here once for ``device`` (:attr:`precision`); bf16 is autocast.
        fast: the fast GCN path (see the module's docstring); ``False``: the layers' own forward.
        fused_norm: batch norm + LeakyReLU by :func:`ddmp.accel.fused_norm.batch_norm_leaky_relu`.
        recompute: recompute activations in the backward pass, block inputs kept in ``saved_precision``.
        deferred: networks whose backward pass runs after the loss's (:class:`~ddmp.accel.memory.TwoPass`).
        device: where the fit runs (the CPU by default).
    """

    def __init__(self, precision: str = "fp32", fast: bool = True, fused_norm: bool = False,
                 recompute: bool = False, saved_precision: str = "fp32", deferred: Iterable[nn.Module] = (),
                 device=None):
        self.device = torch.device("cpu" if device is None else device)
        self.precision = resolve_precision(precision, self.device)
        self.saved_precision = saved_precision
        self.recompute = Recompute(SAVED_DTYPES.get(saved_precision, saved_precision)) if recompute else None
        self.blocks = FastBlocks(fast, fused_norm, self.recompute)
        self.deferred = [id(n) for n in deferred]
        self.two_pass = TwoPass()
        self._bypassed: set = set()

    @property
    def fused_norm(self) -> bool:
        """Whether blocks run batch norm + LeakyReLU fused (settable: ``bench.kernels`` switches it)."""
        return self.blocks.fused_norm

    @fused_norm.setter
    def fused_norm(self, on: bool) -> None:
        self.blocks.fused_norm = on

    @classmethod
    def for_fit(cls, config, device=None) -> "Engine":
        """The engine of ``config``'s engine fields on ``device``, its precision set for the process
        (:func:`ddmp.accel.precision.set_precision`)."""
        engine = cls(config.precision, fused_norm=config.fused_norm, recompute=config.recompute,
                     saved_precision=config.saved_precision, device=device)
        set_precision(engine.precision, engine.device)
        return engine

    def keep_apart(self, nets: Iterable[Optional[nn.Module]]) -> None:
        """The fit's networks: under ``recompute`` with two of them the first (PosNet) is deferred,
        so that the two networks' activations are never held at once."""
        nets = [n for n in nets if n is not None]
        self.deferred = [id(nets[0])] if self.recompute is not None and len(nets) == 2 else []

    # ---- the networks
    def autocast(self):
        """Autocast for ``bf16``; nothing for ``fp32`` and ``tf32`` (set once for the process by
        :meth:`for_fit`). The losses run in float32, outside it."""
        if self.precision == "bf16":
            return torch.autocast(device_type=self.device.type, dtype=torch.bfloat16)
        return contextlib.nullcontext()

    def __call__(self, net: nn.Module, x: torch.Tensor, adj_t: torch.Tensor) -> torch.Tensor:
        if id(net) in self.deferred and torch.is_grad_enabled():
            def again():
                with self.autocast():
                    return full(self.forward(net, x, adj_t))
            return self.two_pass.first(lambda: full(self.forward(net, x, adj_t, update_stats=False)), again)
        return full(self.forward(net, x, adj_t))

    def backward(self, loss: torch.Tensor) -> None:
        """``loss.backward()``, then the deferred networks' own backward passes."""
        loss.backward()
        self.two_pass.second()

    def forward(self, net: nn.Module, x: torch.Tensor, adj_t: torch.Tensor, update_stats: bool = True) -> torch.Tensor:
        """``net(x, adj_t)`` with this engine's block runner in force; ``update_stats=False``:
        batch norm's running statistics are left as they are."""
        before = self.blocks.calls
        with running(self.blocks), contextlib.nullcontext() if update_stats else statistics_kept(net):
            out = net(x, adj_t)
        if self.recompute is not None and self.blocks.calls == before and id(net) not in self._bypassed:
            self._bypassed.add(id(net))
            warnings.warn(f"{type(net).__name__} runs no block through ddmp.seam.blocks(), so recompute: true "
                          "recomputes nothing of it (its activations are kept as in the default mode)",
                          RuntimeWarning, stacklevel=2)
        return out

    # ---- the rest of the machinery, for the fit
    def check_memory(self, name: str, n_faces: int, whole_faces: int = 0, part_output: str = "whole") -> None:
        """On the CPU, refuse a fit whose expected peak (:func:`ddmp.accel.footprint.estimated_peak_bytes`)
        passes what is available, with the low-memory mode's estimate (:class:`ddmp.errors.InputError`).
        In the subgraph mode ``n_faces`` is the largest part's with its halo, ``whole_faces`` the mesh's,
        ``part_output`` how a round's output is read (``config.part_output``)."""
        if self.device.type == "cpu":
            footprint.check_memory(name, n_faces, self.recompute is not None, self.saved_precision, whole_faces,
                                   part_output)

    @contextlib.contextmanager
    def fitting(self):
        """For the time of a fit: under ``recompute``, freed blocks go back to the OS at once (so the
        peak is what is live; process-wide and not undone); on the CPU, large freed blocks are
        reused (:func:`ddmp.accel.allocator.keeping`). Yields the allocator's counts (a dict)."""
        if self.recompute is not None:
            process.release_freed_memory_promptly()
        with allocator.keeping(self.device.type == "cpu") as kept:
            yield kept

    def describe(self) -> dict:
        """What ran, for a fit's metrics: the precision, and on the CPU the propagation kernel, the
        fused norm (where asked) and, under ``recompute``, whether the huge pages were on."""
        cpu = self.device.type == "cpu"
        return {"precision": self.precision,
                **({"huge_pages": process.huge_pages_on()} if self.recompute is not None else {}),
                **({"propagation": propagation.status()} if cpu else {}),
                **({"fused_norm": "compiled" if fused_norm.available() else "torch"}
                   if self.fused_norm and cpu else {})}

    def out_of_memory_hint(self) -> str:
        """What to try when memory ran out in this mode."""
        return footprint.out_of_memory_hint(self.recompute is not None)
