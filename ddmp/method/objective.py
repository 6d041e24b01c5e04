"""The loss of Eq. (10), ``E = sum_t k_t E_t``, from one registry of error terms.

Each :class:`Term` says which function computes it (:mod:`ddmp.method.losses`), which networks it
needs and, optionally, which config field holds the number of iterations during which it is
switched off; its weight is the config field ``k_<name>``. Everything else is derived from the
registry (:func:`terms`): the terms a variant fits (:func:`active_terms`), their weights at an
iteration (:func:`weights`), their values (:func:`loss_terms`) and the names in the log
(``E_<name>``).

A new term is one function and one :func:`register_term` call, from your own package too: its
weight ``k_<name>`` becomes a config field by the registration (with the default given there)
where :class:`ddmp.config.Config` has no such field, so nothing of ddmp is edited.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import torch

from ..config import TERM_WEIGHTS, Config
from ..errors import InputError
from .losses import bilateral_loss, consistency_loss, laplacian_loss, normal_loss, position_loss


@dataclass(frozen=True)
class Term:
    """One error term of Eq. (10).

    ``fn(x_out [N_v, 3], n_out [N_f, 3] or None, problem, config) -> scalar``, where ``problem``
    is the fit's :class:`ddmp.method.problem.Problem` (``x_in``, ``n_in``, ``faces``, both graphs).
    """

    name: str                       # "pos": logged as E_pos, weighted by k_pos
    fn: Callable
    needs: frozenset                # the networks it needs: {"posnet"}, {"normnet"} or both
    warmup: Optional[str] = None    # a config field: the weight is 0 for that many first iterations

    @property
    def weight(self) -> str:
        """The config field of its weight ``k``."""
        return f"k_{self.name}"


POSNET, NORMNET = frozenset({"posnet"}), frozenset({"normnet"})

_TERMS: dict = {}       # name -> Term, in the order they are summed and logged


def register_term(name: str, fn: Callable, needs: frozenset, weight: float = 1.0,
                  warmup: Optional[str] = None) -> Term:
    """Add the error term ``name``, ``fn(x_out, n_out, problem, config) -> scalar``, which needs the
    networks ``needs`` (:data:`POSNET`, :data:`NORMNET` or both). Its weight is the config field
    ``k_<name>``: where :class:`ddmp.config.Config` has no such field it is made one, of default
    ``weight`` (non-negative, like the paper's). A name taken already is an error."""
    if name in _TERMS:
        raise ValueError(f"error term '{name}' is registered already")
    term = Term(name, fn, frozenset(needs), warmup)
    if term.weight not in Config.__dataclass_fields__:
        TERM_WEIGHTS[term.weight] = float(weight)
    _TERMS[name] = term
    return term


def unregister_term(name: str) -> None:
    """Take a registered term out (for tests and notebooks); its weight field goes with it."""
    term = _TERMS.pop(name, None)
    if term is not None:
        TERM_WEIGHTS.pop(term.weight, None)


def terms() -> tuple:
    """The registered terms, the paper's five first, in the order they are summed and logged."""
    return tuple(_TERMS.values())


# the five terms of the paper (Eq. 10), their weights k1..k5 the Config fields k_pos..k_con
# (each over the problem's own vertices and faces: all of them, or a part's own in the subgraph mode;
# E_pos and E_nrm, which read the noisy input, less a hold-out's, ddmp.method.holdout)
register_term("pos", lambda x, n, p, c: position_loss(p.at_data_vertices(x), p.at_data_vertices(p.x_in)), POSNET)
register_term("lap", lambda x, n, p, c: laplacian_loss(x, p.vertex_graph.mean_t, p.vertex_rows), POSNET)
register_term("nrm", lambda x, n, p, c: normal_loss(p.at_data_faces(n), p.at_data_faces(p.n_in)), NORMNET)
register_term("bnf", lambda x, n, p, c: bilateral_loss(n, x, p.faces, p.face_graph.edge_index, sigma_s=c.bnf_sigma_s,
                                                       iterations=c.bnf_iterations, target_grad=c.bnf_target_grad,
                                                       source=c.bnf_source, rows=p.face_rows),
              NORMNET, warmup="bnf_warmup")
register_term("con", lambda x, n, p, c: consistency_loss(x, p.at_own_faces(n), p.at_own_faces(p.faces),
                                                         None if p.vertex_rows is None else len(p.vertex_rows)),
              POSNET | NORMNET)

#: which networks each value of ``config.networks`` fits
FITTED = {"both": POSNET | NORMNET, "posnet": POSNET, "normnet": NORMNET}


def active_terms(config) -> tuple:
    """The terms a variant fits: those whose networks are all fitted (E_con only with both).
    Raises :class:`InputError` where a term's weight field is not a field of ``config``."""
    fitted = FITTED[config.networks]
    active = tuple(t for t in terms() if t.needs <= fitted)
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
    """``{name: E_name}`` for one forward pass, in the order of :func:`terms`."""
    return {t.name: t.fn(x_out, n_out, problem, config) for t in active_terms(config)}


def total(values: dict, k: dict) -> torch.Tensor:
    """``E = sum_t k_t E_t`` (Eq. 10)."""
    return sum(k[name] * value for name, value in values.items())
