"""PosNet and NormNet, the two GCNs of DDMP (Sec. 3.2, 3.3), and the registry of architectures.

Each is 12 blocks ``GCNConv -> BatchNorm1d -> LeakyReLU`` (widths of the official code), then the
head ``Linear(32, 16) -> LeakyReLU -> Linear(16, 3)``. A GCNConv layer is

    H' = Â H W + b,   Â = D^-1/2 (A + I) D^-1/2,

and ``Â`` is fixed for a mesh, so it is built once (:func:`ddmp.method.graphs.gcn_adjacency`) and
passed as ``adj_t``; the layers run with ``normalize=False``.

This is the paper's arithmetic and nothing else. A network's own ``forward`` is what a fit runs:
it hands each block and its head to the block runner in force (:func:`ddmp.seam.blocks`), plain
torch outside a fit, the fit's engine (:mod:`ddmp.accel.engine`) inside one, which runs the same
formula faster or in less memory.

``config.architecture`` names the builder of a fit's two networks, an entry of the registry:
``build(role, in_channels, config) -> nn.Module``, with ``role`` ``posnet`` (vertex graph;
``in_channels`` is the code size) or ``normnet`` (face graph; the face features). The module's
``forward(x, adj_t)`` returns the displacement ``[N_v, 3]`` (PosNet) or unit normals ``[N_f, 3]``
(NormNet). A variant in your own package adds itself with :func:`register_network`.
"""
from __future__ import annotations

from typing import Callable, Optional, Sequence

import torch
from torch import nn
from torch_geometric.nn import GCNConv

from ..config import WIDTHS
from ..errors import InputError
from ..seam import blocks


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
        """``H_{l+1} = LeakyReLU(BN(Â H_l W_l + b_l))`` for each block, then ``finish(head(H))``."""
        run, depth = blocks(), len(self.convs)
        for i, (conv, norm) in enumerate(zip(self.convs, self.norms)):
            x = run.block(conv, norm, self.act, x, adj_t, i, depth)
        return self.finish(run.head(self.head, x))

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


def build_gcn(role: str, in_channels: int, config) -> nn.Module:
    """The paper's network for ``role`` (``posnet``: on the vertex graph, ``normnet``: on the face
    graph), with ``in_channels`` input features per node: the architecture ``gcn``."""
    net = PosNet if role == "posnet" else NormNet
    return net(in_channels, config.widths, config.negative_slope)


#: architecture name -> its ``build(role, in_channels, config)``; add to it with :func:`register_network`
_ARCHITECTURES: dict = {}


def register_network(name: str, build: Optional[Callable] = None):
    """Make ``architecture: name`` fit the networks of ``build(role, in_channels, config)``.

    Call it from your own package (``register_network("mine", build)``), or use it as a decorator
    (``@register_network("mine")``). A name taken already is an error, so that a variant never
    replaces another by accident."""
    def add(fn: Callable) -> Callable:
        if name in _ARCHITECTURES and _ARCHITECTURES[name] is not fn:
            raise ValueError(f"network architecture '{name}' is registered already")
        _ARCHITECTURES[name] = fn
        return fn
    return add if build is None else add(build)


def unregister_network(name: str) -> None:
    """Take ``name`` out of the registry (for tests and notebooks that register a variant again)."""
    _ARCHITECTURES.pop(name, None)


def architectures() -> tuple:
    """The registered architecture names, in the order they were registered."""
    return tuple(_ARCHITECTURES)


def builder(name: str) -> Callable:
    """The ``build`` function of the architecture ``name``; :class:`InputError` for an unknown name."""
    if name not in _ARCHITECTURES:
        raise InputError(f"config: architecture must be one of {', '.join(_ARCHITECTURES)}, got '{name}'")
    return _ARCHITECTURES[name]


register_network("gcn", build_gcn)
