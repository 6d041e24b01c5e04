"""PosNet and NormNet: the two GCNs of DDMP (Sec. 3.2, 3.3), sharing one architecture.

Each is 12 blocks ``GCNConv -> BatchNorm1d -> LeakyReLU`` (widths of the official code), then the
head ``Linear(32, 16) -> LeakyReLU -> Linear(16, 3)``. A GCNConv layer is

    H' = Â H W + b,   Â = D^-1/2 (A + I) D^-1/2,

and ``Â`` is fixed for a mesh, so it is built once (:func:`ddmp.graphs.gcn_adjacency`) and
passed as ``adj_t``; the layers run with ``normalize=False``.

The fast path (``fast=True``, the default) evaluates the same formula with the layers' own
parameters, but (1) multiplies ``Â`` on the narrower side, ``(Â H) W`` when the layer widens
and ``Â (H W)`` when it narrows, and (2) uses ``Â``'s symmetry in the backward pass
(``d/dH (Â H) = Â``), where torch would transpose the sparse matrix on every call, and (3)
propagates with :func:`ddmp.propagation.csr_product` (a compiled kernel with torch's bits, in the
activations' own dtype).
``fast=False`` calls ``GCNConv.forward`` itself; a test checks that both agree.

Every GCNConv is followed by BatchNorm in training mode, which subtracts the per-channel batch
mean, so the layer's bias ``b`` cancels exactly: ``BN(Â H W + b) = BN(Â H W)``, and its gradient
is zero. The fast path therefore skips the bias (one pass over the activations less, forward and
backward); the parameter stays, so both paths share one ``state_dict``.

Memory engineering (activation checkpointing, 16-bit saved inputs, one network's activations at
a time) is not here: :mod:`ddmp.memory` wraps these networks from outside.
"""
from __future__ import annotations

from typing import Sequence

import torch
from torch import nn
from torch_geometric.nn import GCNConv

from .config import WIDTHS
from .fused_norm import batch_norm_leaky_relu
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


def full(x: torch.Tensor) -> torch.Tensor:
    """``x`` in float32 if it is a 16-bit float (float64 stays float64)."""
    return x.float() if x.dtype in (torch.float16, torch.bfloat16) else x


def float32(x: torch.Tensor):
    """A context in which autocast is off, for the parts that stay in float32 under bf16."""
    return torch.autocast(device_type=x.device.type, enabled=False)


def plain_run(block, i: int, x: torch.Tensor, adj_t: torch.Tensor, update_stats: bool) -> torch.Tensor:
    """How a :class:`GCNStack` calls its blocks by default: ``block(i, x, adj_t, update_stats)``."""
    return block(i, x, adj_t, update_stats)


class GCNStack(nn.Module):
    """``len(widths)`` blocks of ``GCNConv -> BatchNorm1d -> LeakyReLU``, then the two-layer head.

    Args:
        in_channels: input feature size per node.
        widths: output width of each GCNConv block.
        out_channels: output size per node (3).
        negative_slope: LeakyReLU slope (PyTorch's default 0.01).
        fast: use :func:`gcn_layer` (needs a symmetric ``adj_t``) instead of ``GCNConv.forward``.
        fused_norm: batch norm + LeakyReLU by :func:`ddmp.fused_norm.batch_norm_leaky_relu` (one
            compiled operator each way; the same formula with another rounding).

    Shapes: ``x [n, in_channels]``, ``adj_t`` sparse ``[n, n]`` -> ``[n, out_channels]``.

    ``run_block`` is how :meth:`forward` calls block ``i`` (:func:`plain_run`);
    :func:`ddmp.memory.checkpoint_blocks` replaces it to recompute activations instead of keeping them.
    """

    def __init__(self, in_channels: int, widths: Sequence[int] = WIDTHS, out_channels: int = 3,
                 negative_slope: float = 0.01, fast: bool = True, fused_norm: bool = False):
        super().__init__()
        self.fast, self.fused_norm, self.run_block = fast, fused_norm, plain_run
        dims = [in_channels, *widths]
        self.convs = nn.ModuleList(GCNConv(a, b, normalize=False) for a, b in zip(dims[:-1], dims[1:]))
        self.norms = nn.ModuleList(nn.BatchNorm1d(b) for b in widths)
        self.act = nn.LeakyReLU(negative_slope)
        self.head = nn.Sequential(nn.Linear(widths[-1], 16), nn.LeakyReLU(negative_slope), nn.Linear(16, out_channels))

    def forward(self, x: torch.Tensor, adj_t: torch.Tensor, update_stats: bool = True) -> torch.Tensor:
        """``update_stats=False``: batch norm leaves its running statistics alone (an extra pass)."""
        last = len(self.convs) - 1
        for i in range(len(self.convs)):
            if i in (0, last):
                # Under bf16 autocast the first and last blocks and the head stay in float32: they
                # are narrow (cheap), and bf16 there quantizes what the losses see (measured: the
                # angle between bf16 and fp32 NormNet normals at initialization on fandisk falls
                # from 1.68 to 0.85 deg). Outside autocast this changes nothing.
                with float32(x):
                    x = self.run_block(self.block, i, full(x), adj_t, update_stats)
            else:
                x = self.run_block(self.block, i, x, adj_t, update_stats)
        with float32(x):
            return self.head(full(x))

    def block(self, i: int, x: torch.Tensor, adj_t: torch.Tensor, update_stats: bool = True) -> torch.Tensor:
        """Block ``i``: ``LeakyReLU(BN(Â x W))`` (the bias cancels in BN; see the module's docstring)."""
        conv, norm = self.convs[i], self.norms[i]
        h = gcn_layer(conv, x, adj_t, bias=False) if self.fast else conv(x, adj_t)
        if self.fused_norm:
            return batch_norm_leaky_relu(h, norm, self.act.negative_slope, update_stats)
        h = norm(h) if update_stats else nn.functional.batch_norm(h, norm.running_mean, norm.running_var, norm.weight,
                                                                    norm.bias, True, 0.0, norm.eps)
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

    def forward(self, x: torch.Tensor, adj_t: torch.Tensor, update_stats: bool = True) -> torch.Tensor:
        return nn.functional.normalize(torch.tanh(super().forward(x, adj_t, update_stats)), dim=1)
