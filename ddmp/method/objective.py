"""The loss of Eq. (10), ``E = sum_t k_t E_t``, from one table of error terms.

Each :class:`Term` says which function computes it (:mod:`ddmp.method.losses`), which config field
holds its weight, which networks it needs and, optionally, which config field holds the number
of iterations during which it is switched off. Everything else is derived from :data:`TERMS`:
the terms a variant fits (:func:`active_terms`), their weights at an iteration (:func:`weights`),
their values (:func:`loss_terms`) and the names in the log (``E_<name>``).

Adding a term is one entry here and one weight field in :class:`ddmp.config.Config`
(``k_<name>: NonNegative = ...``); a term whose weight field is missing is an error.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import torch

from ..errors import InputError
from .losses import bilateral_loss, consistency_loss, laplacian_loss, normal_loss, position_loss


@dataclass(frozen=True)
class Term:
    """One error term of Eq. (10).

    ``fn(x_out [N_v, 3], n_out [N_f, 3] or None, problem, config) -> scalar``, where ``problem``
    is the fit's :class:`ddmp.method.problem.Problem` (``x_in``, ``n_in``, ``faces``, both graphs).
    """

    name: str                       # "pos": logged as E_pos
    fn: Callable
    weight: str                     # the config field of its weight k
    needs: frozenset                # the networks it needs: {"posnet"}, {"normnet"} or both
    warmup: Optional[str] = None    # a config field: the weight is 0 for that many first iterations


POSNET, NORMNET = frozenset({"posnet"}), frozenset({"normnet"})

#: the five terms of the paper, in the order they are summed and logged
TERMS = (
    Term("pos", lambda x, n, p, c: position_loss(x, p.x_in), "k_pos", POSNET),
    Term("lap", lambda x, n, p, c: laplacian_loss(x, p.vertex_graph.mean_t), "k_lap", POSNET),
    Term("nrm", lambda x, n, p, c: normal_loss(n, p.n_in), "k_nrm", NORMNET),
    Term("bnf", lambda x, n, p, c: bilateral_loss(n, x, p.faces, p.face_graph.edge_index, sigma_s=c.bnf_sigma_s,
                                                  iterations=c.bnf_iterations, target_grad=c.bnf_target_grad,
                                                  source=c.bnf_source),
         "k_bnf", NORMNET, warmup="bnf_warmup"),
    Term("con", lambda x, n, p, c: consistency_loss(x, n, p.faces), "k_con", POSNET | NORMNET),
)

#: which networks each value of ``config.networks`` fits
FITTED = {"both": POSNET | NORMNET, "posnet": POSNET, "normnet": NORMNET}


def term(name: str) -> Term:
    """The term called ``name``; :class:`InputError` for a name that is not in the table."""
    for t in TERMS:
        if t.name == name:
            return t
    raise InputError(f"unknown error term '{name}' (known: {', '.join(t.name for t in TERMS)})")


def active_terms(config) -> tuple:
    """The terms a variant fits: those whose networks are all fitted (E_con only with both).
    Raises :class:`InputError` where a term's weight field is not a field of ``config``."""
    fitted = FITTED[config.networks]
    active = tuple(t for t in TERMS if t.needs <= fitted)
    for t in active:
        for field in (t.weight, t.warmup):
            if field is not None and not hasattr(config, field):
                raise InputError(f"error term '{t.name}' needs the config field '{field}', which "
                                 f"{type(config).__name__} does not have")
    return active


def weights(config, iteration: int) -> dict:
    """``{name: k}`` of the active terms at ``iteration`` (0-based); 0 during a term's warm-up."""
    return {t.name: getattr(config, t.weight) if t.warmup is None or iteration >= getattr(config, t.warmup)
            else 0.0 for t in active_terms(config)}


def loss_terms(x_out: torch.Tensor, n_out: Optional[torch.Tensor], problem, config) -> dict:
    """``{name: E_name}`` for one forward pass, in the order of :data:`TERMS`."""
    return {t.name: t.fn(x_out, n_out, problem, config) for t in active_terms(config)}


def total(values: dict, k: dict) -> torch.Tensor:
    """``E = sum_t k_t E_t`` (Eq. 10)."""
    return sum(k[name] * value for name, value in values.items())
