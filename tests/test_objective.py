"""The table of error terms (ddmp.method.objective): what a fit computes is derived from it alone."""
import numpy as np
import pytest
import torch

import ddmp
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


def _toy(x, n, p, c):
    """|x|^2 averaged: pulls every vertex to the origin of the fit's frame."""
    return x.pow(2).sum(dim=1).mean()


@pytest.fixture
def toy_term():
    """The toy term, registered from here as a researcher's own package would (no edit to ddmp)."""
    term = objective.register_term("toy", _toy, objective.POSNET, weight=0.0)
    yield term
    objective.unregister_term("toy")


def test_a_term_registered_twice_is_an_error(toy_term):
    with pytest.raises(ValueError, match="'toy' is registered already"):
        objective.register_term("toy", _toy, objective.POSNET)
    with pytest.raises(ValueError, match="'pos' is registered already"):
        objective.register_term("pos", _toy, objective.POSNET)


def test_a_registered_terms_weight_is_a_config_field_until_it_is_unregistered(toy_term, tmp_path):
    assert toy_term.weight == "k_toy" and ddmp.load_config("cad").k_toy == 0.0
    cfg = ddmp.load_config("cad", k_toy=2.5)
    assert cfg.k_toy == 2.5 and cfg.to_dict()["k_toy"] == 2.5 and cfg.replace(seed=3).k_toy == 2.5
    (tmp_path / "c.yaml").write_text("k_toy: 1.5\n")
    assert ddmp.load_config("cad", tmp_path / "c.yaml").k_toy == 1.5
    assert ddmp.config.from_dict(ddmp.load_config("cad", k_toy=4.0).to_dict()).k_toy == 4.0
    with pytest.raises(InputError, match="k_toy must not be negative"):
        ddmp.load_config("cad", k_toy=-1.0)
    objective.unregister_term("toy")
    with pytest.raises(InputError, match="unknown config field.*k_toy"):
        ddmp.load_config("cad", k_toy=2.5)
    assert "k_toy" not in ddmp.load_config("cad").to_dict() and not hasattr(ddmp.load_config("cad"), "k_toy")


def test_a_new_term_is_one_function_and_one_registration(toy_term):
    """A toy term registered from outside ddmp is fitted, logged and weighted like the paper's
    five, with no other change."""
    from ddmp import shapes
    from ddmp.noise import gaussian_noise
    V, F = shapes.flanged_ring(8)
    noisy = (gaussian_noise(V, F, 0.2, seed=0), F)
    fits = {}
    for k in (0.0, 50.0):
        cfg = ddmp.load_config("cad", iterations=6, k_toy=k)
        torch.manual_seed(0)
        fits[k] = ddmp.denoise(noisy, config=cfg, memory_check=False)
    assert "E_toy" in fits[50.0].history[-1]
    assert fits[0.0].history[0]["E_toy"] == pytest.approx(fits[50.0].history[0]["E_toy"])
    # the weight takes effect: the toy term pulls the output towards the frame's centre
    centre = 0.5 * (V.min(axis=0) + V.max(axis=0))
    spread = {k: float(np.linalg.norm(r.mesh.V - centre, axis=1).mean()) for k, r in fits.items()}
    assert spread[50.0] < 0.9 * spread[0.0], spread
    assert fits[50.0].history[-1]["E_toy"] < fits[0.0].history[-1]["E_toy"]
