"""PosNet and NormNet: the two GCNs of DDMP (Sec. 3.2, 3.3), sharing one architecture.

Each is 12 ``GCNConv`` layers (widths of the official code), each followed by BatchNorm1d
and LeakyReLU, then ``Linear(32, 16) -> LeakyReLU -> Linear(16, 3)``. A GCNConv layer is

    H' = Â H W + b,   Â = D^-1/2 (A + I) D^-1/2,

and ``Â`` is fixed for a mesh, so it is built once (:func:`ddmp.graphs.gcn_adjacency`) and
passed as ``adj_t``; the layers run with ``normalize=False``.

The fast path (``fast=True``, the default) evaluates the same formula with the layers' own
parameters, but (1) multiplies ``Â`` on the narrower side, ``(Â H) W`` when the layer widens
and ``Â (H W)`` when it narrows, and (2) uses ``Â``'s symmetry in the backward pass
(``d/dH (Â H) = Â``), where torch would transpose the sparse matrix on every call.
``fast=False`` calls ``GCNConv.forward`` itself; a test checks that both agree.

Every GCNConv is followed by BatchNorm in training mode, which subtracts the per-channel batch
mean, so the layer's bias ``b`` cancels exactly: ``BN(Â H W + b) = BN(Â H W)``, and its gradient
is zero. The fast path therefore skips the bias (one pass over the activations less, forward and
backward); the parameter stays, so both paths share one ``state_dict``.
"""
from __future__ import annotations

import contextlib
from typing import Optional, Sequence

import torch
import torch.utils.checkpoint
from torch import nn
from torch_geometric.nn import GCNConv

from .config import WIDTHS


class SymmetricSpMM(torch.autograd.Function):
    """``Â X`` for a constant symmetric sparse ``Â``; the gradient ``Â^T G`` is ``Â G``."""

    @staticmethod
    def forward(ctx, adj: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        ctx.adj = adj
        return SymmetricSpMM._mm(adj, x)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        return None, SymmetricSpMM._mm(ctx.adj, grad)

    @staticmethod
    def _mm(adj: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        # sparse kernels have no bf16 version: under autocast, propagate in the adjacency's dtype
        with torch.autocast(device_type=x.device.type, enabled=False):
            return (adj @ x.to(adj.dtype)).to(x.dtype)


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


class WholeGraphStats:
    """One batch norm's view of the whole graph in a partitioned fit (:mod:`ddmp.partition`).

    ``mean, var [C]``: the statistics of the whole graph's activations (this iteration's, from
    :meth:`GCNStack.batch_stats`); ``grad_means``: the whole graph's ``(mean(dy), mean(dy h^))``
    over the nodes, from the last iteration's backward pass (``None`` before the first), summed
    here part by part during this one.
    """

    def __init__(self, count: int):
        self.count = count
        self.mean = self.var = self.grad_means = None
        self._sums = None

    def add(self, grad_sum: torch.Tensor, grad_xhat_sum: torch.Tensor) -> None:
        sums = torch.stack([grad_sum, grad_xhat_sum])
        self._sums = sums if self._sums is None else self._sums + sums

    def close_pass(self) -> None:
        """After the last part: this pass's sums become the next pass's ``grad_means``."""
        if self._sums is not None:
            self.grad_means, self._sums = tuple(self._sums / self.count), None


class GivenStatsBatchNorm(torch.autograd.Function):
    """Training-mode batch norm on a part of a graph whose statistics are the whole graph's.

    Forward: ``y = gamma (h - mean) / sqrt(var + eps) + beta`` with ``stats.mean, stats.var [C]``,
    exactly what batch norm computes on the whole graph. Backward: batch norm's
    ``dh = gamma / sigma (dy - mean(dy) - h^ mean(dy h^))`` needs the whole graph's two means of
    the upstream gradient. Given those, it is node-local, so each part applies the correction on
    the nodes it owns (``own [n]`` bool) and only there: summed over the parts, the gradient is the
    whole graph's. The means are the last iteration's (``stats.grad_means``); before there is one,
    the part's own means stand in (the part as the batch). Shapes: ``h [n, C]`` -> ``[n, C]``.
    """

    @staticmethod
    def forward(ctx, h, weight, bias, eps, stats: WholeGraphStats, own):
        invstd = torch.rsqrt(_full(stats.var) + eps)
        xhat = (_full(h) - _full(stats.mean)) * invstd
        ctx.save_for_backward(h, invstd, weight, own)
        ctx.stats = stats
        return (xhat * weight + bias).to(h.dtype)

    @staticmethod
    def backward(ctx, grad):
        h, invstd, weight, own = ctx.saved_tensors
        stats = ctx.stats
        xhat = (_full(h) - _full(stats.mean)) * invstd
        g = _full(grad)
        g_sum, gx_sum = g.sum(dim=0), (g * xhat).sum(dim=0)
        stats.add(g_sum, gx_sum)
        if stats.grad_means is None:
            correction = g_sum / g.shape[0] + xhat * (gx_sum / g.shape[0])
        else:
            correction = (stats.grad_means[0] + xhat * stats.grad_means[1]) * own[:, None]
        dh = (g - correction) * (weight * invstd)
        return dh.to(h.dtype), gx_sum, g_sum, None, None, None


def _full(x: torch.Tensor) -> torch.Tensor:
    """``x`` in float32 if it is a 16-bit float (float64 stays float64)."""
    return x.float() if x.dtype in (torch.float16, torch.bfloat16) else x


class GCNStack(nn.Module):
    """``len(widths)`` blocks of ``GCNConv -> BatchNorm1d -> LeakyReLU``, then the two-layer head.

    Args:
        in_channels: input feature size per node.
        widths: output width of each GCNConv block.
        out_channels: output size per node (3).
        negative_slope: LeakyReLU slope (PyTorch's default 0.01).
        fast: use :func:`gcn_layer` (needs a symmetric ``adj_t``) instead of ``GCNConv.forward``.
        checkpoint: recompute each block's activations in the backward pass instead of keeping
            them (activation checkpointing: less memory, about one more forward pass of time).
        saved_dtype: with ``checkpoint``, the dtype in which each block's input is kept for the
            recomputation (``torch.float16`` halves the largest memory of a big fit; the block then
            computes in float32 from the rounded input, in the forward and the backward pass alike).

    Shapes: ``x [n, in_channels]``, ``adj_t`` sparse ``[n, n]`` -> ``[n, out_channels]``.
    """

    def __init__(self, in_channels: int, widths: Sequence[int] = WIDTHS, out_channels: int = 3,
                 negative_slope: float = 0.01, fast: bool = True, checkpoint: bool = False,
                 saved_dtype: torch.dtype = torch.float32):
        super().__init__()
        self.fast, self.checkpoint, self.saved_dtype = fast, checkpoint, saved_dtype
        dims = [in_channels, *widths]
        self.convs = nn.ModuleList(GCNConv(a, b, normalize=False) for a, b in zip(dims[:-1], dims[1:]))
        self.norms = nn.ModuleList(nn.BatchNorm1d(b) for b in widths)
        self.act = nn.LeakyReLU(negative_slope)
        self.head = nn.Sequential(nn.Linear(widths[-1], 16), nn.LeakyReLU(negative_slope), nn.Linear(16, out_channels))

    def forward(self, x: torch.Tensor, adj_t: torch.Tensor, whole: Optional[list] = None,
                own: Optional[torch.Tensor] = None) -> torch.Tensor:
        """``whole``: in a partitioned fit, one :class:`WholeGraphStats` per block, which its batch
        norm uses instead of the part's own statistics; ``own [n]`` bool: the nodes the part owns."""
        last = len(self.convs) - 1
        for i, (conv, norm) in enumerate(zip(self.convs, self.norms)):
            stats = None if whole is None else (whole[i], own)
            if i in (0, last):
                # Under bf16 autocast the first and last blocks and the head stay in float32: they
                # are narrow (cheap), and bf16 there quantizes what the losses see (measured: the
                # angle between bf16 and fp32 NormNet normals at initialization on fandisk falls
                # from 1.68 to 0.85 deg). Outside autocast this changes nothing.
                with torch.autocast(device_type=x.device.type, enabled=False):
                    # the network's own input (7 or 16 channels) is kept unrounded in the low-memory mode
                    x = self._run_block(conv, norm, _full(x), adj_t, stats, round_saved=i != 0)
            else:
                x = self._run_block(conv, norm, x, adj_t, stats)
        with torch.autocast(device_type=x.device.type, enabled=False):
            return self.head(_full(x))

    @torch.no_grad()
    def batch_stats(self, x: torch.Tensor, adj_t: torch.Tensor, whole: list) -> torch.Tensor:
        """A forward pass without autograd that also records each block's batch-norm statistics in
        ``whole`` (one :class:`WholeGraphStats` per block). The output equals :meth:`forward`'s,
        and only two layers' activations are alive at a time."""
        last = len(self.convs) - 1
        for i, (conv, norm) in enumerate(zip(self.convs, self.norms)):
            edge = i in (0, last)                   # in float32 under autocast, as in forward
            with torch.autocast(device_type=x.device.type, enabled=False) if edge else contextlib.nullcontext():
                x = _full(x) if edge else x
                h = gcn_layer(conv, x, adj_t, bias=False) if self.fast else conv(x, adj_t)
                whole[i].var, whole[i].mean = torch.var_mean(_full(h), dim=0, unbiased=False)
                x = nn.functional.leaky_relu(GivenStatsBatchNorm.apply(h, norm.weight, norm.bias, norm.eps, whole[i],
                                                                       None), self.act.negative_slope, inplace=True)
        with torch.autocast(device_type=x.device.type, enabled=False):
            return self.head(_full(x))

    def _run_block(self, conv: GCNConv, norm: nn.BatchNorm1d, x: torch.Tensor, adj_t: torch.Tensor,
                   stats: Optional[tuple] = None, round_saved: bool = True) -> torch.Tensor:
        """One block, checkpointed in the low-memory mode (its input kept in ``saved_dtype`` if ``round_saved``)."""
        if not (self.checkpoint and torch.is_grad_enabled()):
            return self._block(conv, norm, x, adj_t, stats)
        if round_saved and self.saved_dtype in (torch.float16, torch.bfloat16) and x.dtype == torch.float32:
            # only the rounded copy is kept; the float32 output of the last block is freed here
            return torch.utils.checkpoint.checkpoint(self._block_from, conv, norm, x.to(self.saved_dtype), adj_t,
                                                     stats, use_reentrant=False)
        return torch.utils.checkpoint.checkpoint(self._block, conv, norm, x, adj_t, stats, use_reentrant=False)

    def _block_from(self, conv: GCNConv, norm: nn.BatchNorm1d, saved: torch.Tensor, adj_t: torch.Tensor,
                    stats: Optional[tuple] = None):
        return self._block(conv, norm, _full(saved), adj_t, stats)

    def _block(self, conv: GCNConv, norm: nn.BatchNorm1d, x: torch.Tensor, adj_t: torch.Tensor,
               stats: Optional[tuple] = None) -> torch.Tensor:
        h = gcn_layer(conv, x, adj_t, bias=False) if self.fast else conv(x, adj_t)
        h = norm(h) if stats is None else GivenStatsBatchNorm.apply(h, norm.weight, norm.bias, norm.eps, *stats)
        # In place: BatchNorm's backward needs its input, not its output, and LeakyReLU's (slope > 0)
        # needs only its output, which the next layer keeps anyway; one activation less per block.
        return nn.functional.leaky_relu(h, self.act.negative_slope, inplace=True)


class PosNet(GCNStack):
    """Vertex-graph GCN: fixed random code ``z [N_v, code_dim]`` -> displacement ``[N_v, 3]``.

    The output positions are ``x_out = S(x_in) + PosNet(z)`` (Eq. 2).
    """

    def __init__(self, code_dim: int = 16, widths: Sequence[int] = WIDTHS, negative_slope: float = 0.01,
                 **kwargs):
        super().__init__(code_dim, widths, 3, negative_slope, **kwargs)


class NormNet(GCNStack):
    """Face-graph GCN: face features ``[N_f, 7]`` (centroid, normal, area) -> unit normals ``[N_f, 3]``.

    ``n_out = normalize(tanh(head(...)))`` (Eq. 5).
    """

    def __init__(self, in_channels: int = 7, widths: Sequence[int] = WIDTHS, negative_slope: float = 0.01,
                 **kwargs):
        super().__init__(in_channels, widths, 3, negative_slope, **kwargs)

    def forward(self, x: torch.Tensor, adj_t: torch.Tensor, whole: Optional[list] = None,
                own: Optional[torch.Tensor] = None) -> torch.Tensor:
        return self.finish(super().forward(x, adj_t, whole, own))

    def batch_stats(self, x: torch.Tensor, adj_t: torch.Tensor, whole: list) -> torch.Tensor:
        return self.finish(super().batch_stats(x, adj_t, whole))

    @staticmethod
    def finish(out: torch.Tensor) -> torch.Tensor:
        """The head's output to unit normals: ``normalize(tanh(out))``."""
        return nn.functional.normalize(torch.tanh(out), dim=1)
