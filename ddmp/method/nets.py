"""PosNet and NormNet: the two GCNs of DDMP (Sec. 3.2, 3.3), sharing one architecture.

Each is 12 blocks ``GCNConv -> BatchNorm1d -> LeakyReLU`` (widths of the official code), then the
head ``Linear(32, 16) -> LeakyReLU -> Linear(16, 3)``. A GCNConv layer is

    H' = Â H W + b,   Â = D^-1/2 (A + I) D^-1/2,

and ``Â`` is fixed for a mesh, so it is built once (:func:`ddmp.method.graphs.gcn_adjacency`) and
passed as ``adj_t``; the layers run with ``normalize=False``.

This is the paper's arithmetic and nothing else. How a fit runs these networks fast or in little
memory (the propagation kernel, the fused batch norm, bf16, recomputation) is decided from outside,
by :class:`ddmp.accel.engine.Engine`, which runs the same blocks with the same parameters.
"""
from __future__ import annotations

from typing import Sequence

import torch
from torch import nn
from torch_geometric.nn import GCNConv

from ..config import WIDTHS


class GCNStack(nn.Module):
    """``len(widths)`` blocks of ``GCNConv -> BatchNorm1d -> LeakyReLU``, then the two-layer head.

    Args:
        in_channels: input feature size per node.
        widths: output width of each GCNConv block.
        out_channels: output size per node (3).
        negative_slope: LeakyReLU slope (PyTorch's default 0.01).

    Shapes: ``x [n, in_channels]``, ``adj_t`` sparse ``[n, n]`` -> ``[n, out_channels]``.
    """

    def __init__(self, in_channels: int, widths: Sequence[int] = WIDTHS, out_channels: int = 3,
                 negative_slope: float = 0.01):
        super().__init__()
        dims = [in_channels, *widths]
        self.convs = nn.ModuleList(GCNConv(a, b, normalize=False) for a, b in zip(dims[:-1], dims[1:]))
        self.norms = nn.ModuleList(nn.BatchNorm1d(b) for b in widths)
        self.act = nn.LeakyReLU(negative_slope)
        self.head = nn.Sequential(nn.Linear(widths[-1], 16), nn.LeakyReLU(negative_slope), nn.Linear(16, out_channels))

    def forward(self, x: torch.Tensor, adj_t: torch.Tensor) -> torch.Tensor:
        for conv, norm in zip(self.convs, self.norms):
            x = self.act(norm(conv(x, adj_t)))
        return self.finish(self.head(x))

    def finish(self, h: torch.Tensor) -> torch.Tensor:
        """What the network makes of its head's output ``[n, out_channels]`` (nothing here)."""
        return h


class PosNet(GCNStack):
    """Vertex-graph GCN: fixed random code ``z [N_v, code_dim]`` -> displacement ``[N_v, 3]``.

    The output positions are ``x_out = S(x_in) + PosNet(z)`` (Eq. 2).
    """

    def __init__(self, code_dim: int = 16, widths: Sequence[int] = WIDTHS, negative_slope: float = 0.01):
        super().__init__(code_dim, widths, 3, negative_slope)


class NormNet(GCNStack):
    """Face-graph GCN: face features ``[N_f, 7]`` (centroid, normal, area) -> unit normals ``[N_f, 3]``.

    ``n_out = normalize(tanh(head(...)))`` (Eq. 5).
    """

    def __init__(self, in_channels: int = 7, widths: Sequence[int] = WIDTHS, negative_slope: float = 0.01):
        super().__init__(in_channels, widths, 3, negative_slope)

    def finish(self, h: torch.Tensor) -> torch.Tensor:
        return nn.functional.normalize(torch.tanh(h), dim=1)


def build(role: str, in_channels: int, config) -> nn.Module:
    """The paper's network for ``role`` (``posnet``: on the vertex graph, ``normnet``: on the face
    graph), with ``in_channels`` input features per node; the entry ``gcn`` of
    :data:`ddmp.method.networks.NETWORKS`."""
    net = PosNet if role == "posnet" else NormNet
    return net(in_channels, config.widths, config.negative_slope)
