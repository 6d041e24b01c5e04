"""The table of error terms (ddmp.method.objective): what a fit computes is derived from it alone."""
import dataclasses

import numpy as np
import pytest
import torch

import ddmp
from ddmp.config import Config, NonNegative
from ddmp.errors import InputError
from ddmp.method import objective


def test_active_terms_follow_the_networks_each_term_needs():
    names = {n: [t.name for t in objective.active_terms(ddmp.load_config("cad", networks=n, output=o))]
             for n, o in (("both", "posnet"), ("posnet", "posnet"), ("normnet", "vertex_update"))}
    assert names == {"both": ["pos", "lap", "nrm", "bnf", "con"], "posnet": ["pos", "lap"], "normnet": ["nrm", "bnf"]}


def test_weights_come_from_each_terms_field_and_warm_up():
    cfg = ddmp.load_config("cad", k_con=2.5, bnf_warmup=7)
    assert objective.weights(cfg, 6) == {"pos": 3.0, "lap": 0.0, "nrm": 3.0, "bnf": 0.0, "con": 2.5}
    assert objective.weights(cfg, 7)["bnf"] == cfg.k_bnf == 4.0


def test_an_unknown_term_is_an_error():
    with pytest.raises(InputError, match="unknown error term 'foo'.*known: pos, lap, nrm, bnf, con"):
        objective.term("foo")


def _toy(x, n, p, c):
    """|x|^2 averaged: pulls every vertex to the origin of the fit's frame."""
    return x.pow(2).sum(dim=1).mean()


TOY = objective.Term("toy", _toy, "k_toy", objective.POSNET)
# the one config field the new term needs
ToyConfig = dataclasses.make_dataclass("ToyConfig", [("k_toy", NonNegative, dataclasses.field(default=0.0))],
                                       bases=(Config,))


def test_a_term_without_its_weight_field_is_an_error(monkeypatch):
    monkeypatch.setattr(objective, "TERMS", (*objective.TERMS, TOY))
    with pytest.raises(InputError, match="error term 'toy' needs the config field 'k_toy'"):
        objective.active_terms(ddmp.load_config("cad"))


def test_a_new_term_is_one_table_entry_and_one_config_field(monkeypatch):
    """A toy term added to the table (and its weight to the config) is fitted, logged and weighted
    like the paper's five, with no other change."""
    from ddmp import shapes
    from ddmp.noise import gaussian_noise
    V, F = shapes.flanged_ring(8)
    noisy = (gaussian_noise(V, F, 0.2, seed=0), F)
    monkeypatch.setattr(objective, "TERMS", (*objective.TERMS, TOY))
    base = ddmp.load_config("cad", iterations=6)
    fits = {}
    for k in (0.0, 50.0):
        cfg = ToyConfig(**{**base.to_dict(), "k_toy": k})
        torch.manual_seed(0)
        fits[k] = ddmp.denoise(noisy, config=cfg, memory_check=False)
    assert "E_toy" in fits[50.0].history[-1]
    assert fits[0.0].history[0]["E_toy"] == pytest.approx(fits[50.0].history[0]["E_toy"])
    # the weight takes effect: the toy term pulls the output towards the frame's centre
    centre = 0.5 * (V.min(axis=0) + V.max(axis=0))
    spread = {k: float(np.linalg.norm(r.mesh.V - centre, axis=1).mean()) for k, r in fits.items()}
    assert spread[50.0] < 0.9 * spread[0.0], spread
    assert fits[50.0].history[-1]["E_toy"] < fits[0.0].history[-1]["E_toy"]
    # and a negative weight is refused by the annotation alone
    with pytest.raises(InputError, match="k_toy must not be negative"):
        ToyConfig(k_toy=-1.0)
