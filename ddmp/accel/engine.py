"""How a fit runs its networks: the one seam between the paper's networks and the machinery.

The networks (:mod:`ddmp.method.nets`, or any variant of :data:`ddmp.method.networks.NETWORKS`)
are plain modules. The loop never calls them directly: it calls ``engine(net, x, adj_t)`` and
``engine.backward(loss)``, and the :class:`Engine` decides how that runs:

* **A stack of GCN blocks** (a module with ``convs``: GCNConv layers, ``norms``: BatchNorm1d,
  ``act``: LeakyReLU, then ``head`` and ``finish``, as :class:`ddmp.method.nets.GCNStack` has)
  runs block by block with the same parameters and the same formula ``LeakyReLU(BN(Â x W))``, but
  (1) ``Â`` multiplies on the narrower side, ``(Â H) W`` when the layer widens and ``Â (H W)``
  when it narrows; (2) the backward pass uses ``Â``'s symmetry (``d/dH (Â H) = Â``), where torch
  would transpose the sparse matrix on every call; (3) the product is
  :func:`ddmp.accel.propagation.csr_product` (a compiled kernel with torch's bits); (4) the conv's
  bias is left out: training-mode batch norm subtracts the batch mean, so ``BN(Â H W + b) = BN(Â H W)``
  and the bias's gradient is zero (the parameter stays, so ``state_dict`` is the network's own);
  (5) optionally batch norm + LeakyReLU as one compiled operator (``fused_norm``); (6) under bf16,
  the first and last blocks and the head stay in float32. ``fast=False`` calls the layers' own
  ``GCNConv.forward`` instead of (1)-(4) (a test checks both against the plain forward).
* **Any other network** runs as ``net(x, adj_t)``.

Under ``recompute`` (:class:`ddmp.accel.memory.Recompute`) a stack's blocks, or another network as
a whole, are recomputed in the backward pass; ``deferred`` networks run in two passes
(:class:`ddmp.accel.memory.TwoPass`), so that their activations and the others' are never held at once.
"""
from __future__ import annotations

import contextlib
from typing import Iterable, Optional

import torch
from torch import nn
from torch_geometric.nn import GCNConv

from ..runtime import resolve_precision
from .fused_norm import batch_norm_leaky_relu
from .memory import SAVED_DTYPES, Recompute, TwoPass, full, statistics_kept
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


def is_gcn_stack(net: nn.Module) -> bool:
    """Whether ``net`` has the block structure the engine runs block by block (see the module's docstring)."""
    convs, norms = getattr(net, "convs", None), getattr(net, "norms", None)
    return (isinstance(convs, nn.ModuleList) and isinstance(norms, nn.ModuleList) and len(convs) == len(norms) > 0
            and all(isinstance(c, GCNConv) for c in convs) and all(isinstance(n, nn.BatchNorm1d) for n in norms)
            and isinstance(getattr(net, "act", None), nn.LeakyReLU) and hasattr(net, "head") and hasattr(net, "finish"))


class Engine:
    """Runs networks for a fit: ``engine(net, x, adj_t) -> output`` (16-bit made float32) inside
    ``engine.precision()``, and ``engine.backward(loss)``.

    Args:
        precision: ``fp32``, ``tf32``, ``bf16`` or ``auto`` (bf16 where the chip has it): bf16 is autocast.
        fast: the fast GCN path (see the module's docstring); ``False``: the layers' own forward.
        fused_norm: batch norm + LeakyReLU by :func:`ddmp.accel.fused_norm.batch_norm_leaky_relu`.
        recompute: recompute activations in the backward pass, block inputs kept in ``saved_precision``.
        deferred: networks whose backward pass runs after the loss's (:class:`~ddmp.accel.memory.TwoPass`).
    """

    def __init__(self, precision: str = "fp32", fast: bool = True, fused_norm: bool = False,
                 recompute: bool = False, saved_precision: str = "fp32", deferred: Iterable[nn.Module] = ()):
        self.precision_name, self.fast, self.fused_norm = precision, fast, fused_norm
        self.recompute = Recompute(SAVED_DTYPES.get(saved_precision, saved_precision)) if recompute else None
        self.deferred = [id(n) for n in deferred]
        self.two_pass = TwoPass()

    @classmethod
    def for_fit(cls, config, nets: Iterable[Optional[nn.Module]]) -> "Engine":
        """The engine of ``config``'s engine fields; under ``recompute`` with both networks the
        first of them (PosNet) is deferred, so the two networks' activations are never held at once."""
        nets = [n for n in nets if n is not None]
        deferred = nets[:1] if config.recompute and len(nets) == 2 else []
        return cls(config.precision, fused_norm=config.fused_norm, recompute=config.recompute,
                   saved_precision=config.saved_precision, deferred=deferred)

    def precision(self, device: torch.device):
        """Autocast for ``bf16`` (and ``auto`` where it means bf16); nothing for ``fp32`` and ``tf32``
        (set once by :func:`ddmp.runtime.set_precision`). The losses run in float32, outside it."""
        if resolve_precision(self.precision_name, device) == "bf16":
            return torch.autocast(device_type=device.type, dtype=torch.bfloat16)
        return contextlib.nullcontext()

    def __call__(self, net: nn.Module, x: torch.Tensor, adj_t: torch.Tensor) -> torch.Tensor:
        if id(net) in self.deferred and torch.is_grad_enabled():
            def again():
                with self.precision(x.device):
                    return full(self.forward(net, x, adj_t))
            return self.two_pass.first(lambda: full(self.forward(net, x, adj_t, update_stats=False)), again)
        return full(self.forward(net, x, adj_t))

    def backward(self, loss: torch.Tensor) -> None:
        """``loss.backward()``, then the deferred networks' own backward passes."""
        loss.backward()
        self.two_pass.second()

    def forward(self, net: nn.Module, x: torch.Tensor, adj_t: torch.Tensor, update_stats: bool = True) -> torch.Tensor:
        """``net``'s output; ``update_stats=False``: batch norm's running statistics are left as they are."""
        if is_gcn_stack(net):
            return self._stack(net, x, adj_t, update_stats)
        if self.recompute is not None:
            def whole(x, first):
                with contextlib.nullcontext() if first and update_stats else statistics_kept(net):
                    return net(x, adj_t)
            return self.recompute(whole, x, round_input=False)
        with contextlib.nullcontext() if update_stats else statistics_kept(net):
            return net(x, adj_t)

    def _stack(self, net: nn.Module, x: torch.Tensor, adj_t: torch.Tensor, update_stats: bool) -> torch.Tensor:
        last = len(net.convs) - 1
        for i in range(len(net.convs)):
            if i in (0, last):
                # Under bf16 autocast the first and last blocks and the head stay in float32: they
                # are narrow (cheap), and bf16 there quantizes what the losses see (measured: the
                # angle between bf16 and fp32 NormNet normals at initialization on fandisk falls
                # from 1.68 to 0.85 deg). Outside autocast this changes nothing.
                with autocast_off(x):
                    x = self._block(net, i, full(x), adj_t, update_stats)
            else:
                x = self._block(net, i, x, adj_t, update_stats)
        with autocast_off(x):
            h = net.head(full(x))
        return net.finish(h)

    def _block(self, net: nn.Module, i: int, x: torch.Tensor, adj_t: torch.Tensor, update_stats: bool) -> torch.Tensor:
        if self.recompute is None:
            return self.block(net, i, x, adj_t, update_stats)
        return self.recompute(lambda x, first: self.block(net, i, x, adj_t, update_stats and first), x,
                              round_input=i != 0)

    def block(self, net: nn.Module, i: int, x: torch.Tensor, adj_t: torch.Tensor, update_stats: bool = True):
        """Block ``i`` of a GCN stack: ``LeakyReLU(BN(Â x W))`` (the bias cancels in BN)."""
        conv, norm, slope = net.convs[i], net.norms[i], net.act.negative_slope
        h = gcn_layer(conv, x, adj_t, bias=False) if self.fast else conv(x, adj_t)
        if self.fused_norm:
            return batch_norm_leaky_relu(h, norm, slope, update_stats)
        h = norm(h) if update_stats else nn.functional.batch_norm(h, norm.running_mean, norm.running_var, norm.weight,
                                                                    norm.bias, True, 0.0, norm.eps)
        # In place: BatchNorm's backward needs its input, not its output, and LeakyReLU's (slope > 0)
        # needs only its output, which the next layer keeps anyway; one activation less per block.
        return nn.functional.leaky_relu(h, slope, inplace=True)
