"""The network variants a fit can use: ``config.network`` names one entry of :data:`NETWORKS`.

An entry is ``"module:function"`` (or the function itself), ``build(role, in_channels, config) ->
nn.Module``, with ``role`` ``posnet`` (vertex graph; ``in_channels`` is the code size) or
``normnet`` (face graph; the face features). The module's ``forward(x, adj_t)`` returns the
displacement ``[N_v, 3]`` (PosNet) or unit normals ``[N_f, 3]`` (NormNet).

A new variant is one module with its ``build`` and one line here. A name is checked when the fit's
networks are built (:func:`builder`), before its first iteration.
"""
from __future__ import annotations

import importlib
from typing import Callable

from ..errors import InputError

#: name -> the builder of a variant's networks
NETWORKS = {
    "gcn": "ddmp.method.nets:build",     # the paper's: 12 GCNConv -> BatchNorm -> LeakyReLU blocks and a head
}


def builder(name: str) -> Callable:
    """The ``build`` function of the variant called ``name``; :class:`InputError` for an unknown name."""
    if name not in NETWORKS:
        raise InputError(f"config: network must be one of {', '.join(NETWORKS)}, got '{name}'")
    entry = NETWORKS[name]
    if callable(entry):
        return entry
    module, _, attr = entry.partition(":")
    return getattr(importlib.import_module(module), attr)
