"""The early stop (ddmp.stopping): the rule against hand-computed cases, and a stopped fit is the
first part of the fixed-length one."""
import json

import numpy as np
import pytest

from ddmp import denoise, shapes
from ddmp.config import EARLY_STOP, load_config
from ddmp.errors import InputError
from ddmp.mesh import Mesh
from ddmp.noise import gaussian_noise
from ddmp.stopping import plateau, should_stop


def history(losses, every=10):
    """Records of iterations every, 2 every, ... with these losses (others in between at 99)."""
    out = []
    for i in range(1, every * len(losses) + 1):
        out.append({"iteration": i, "loss": losses[i // every - 1] if i % every == 0 else 99.0})
    return out


def test_plateau_by_hand():
    assert plateau([10, 10, 9.9, 9.9], 2, 0.02)            # (10 - 9.9) / 10 = 1 % < 2 %
    assert not plateau([10, 10, 9.0, 9.0], 2, 0.02)        # 10 % fall
    assert plateau([10, 10, 10.5, 10.5], 2, 0.02)          # a rise is no fall
    assert not plateau([10, 9.9, 9.9], 2, 0.02)            # fewer than two windows
    assert plateau([4.0, 2.0, 3.0, 2.9], 2, 0.02) is True  # means 3.0 -> 2.95: 1.7 %


def test_should_stop_samples_every_tenth_iteration_after_the_warmup():
    losses = [10, 10, 10, 9.99]
    assert should_stop(history(losses), 20, 0.02, warmup=0)
    assert not should_stop(history(losses), 20, 0.02, warmup=1)     # the first window would start in the warm-up
    assert not should_stop(history(losses)[:-1], 20, 0.02, warmup=0)  # iteration 39: no sample
    assert not should_stop(history(losses), 0, 0.02, warmup=0)       # off
    assert not should_stop(history([10, 10, 8, 8]), 20, 0.02, warmup=0)
    gap = [r for r in history(losses) if r["iteration"] != 20]
    assert not should_stop(gap, 20, 0.02, warmup=0)                 # a missing sample: no decision


def test_stop_window_is_validated():
    with pytest.raises(InputError, match="stop_window must be a multiple of 10"):
        load_config("cad", stop_window=25)
    with pytest.raises(InputError, match="stop_tol"):
        load_config("cad", stop_window=20, stop_tol=2.0)


@pytest.fixture(scope="module")
def noisy():
    V, F = shapes.flanged_ring(12)
    return Mesh(gaussian_noise(V, F, 0.3, seed=0), F, "noisy"), Mesh(V, F, "gt")


def test_a_stopped_fit_is_the_first_part_of_the_full_one(noisy, tmp_path):
    mesh, gt = noisy
    kw = dict(gt=gt, preset="cad", seed=0, bnf_warmup=5, iterations=60)
    full = denoise(mesh, **kw)
    stopped = denoise(mesh, stop_window=10, stop_tol=0.5, **kw)  # a 50 % fall is not reached: stops at once
    first = 2 * 10 + 10                                            # the first sample whose windows miss the warm-up
    assert stopped.metrics["stopped_at"] == first and stopped.metrics["iterations"] == 60
    assert len(stopped.history) == first
    assert [h["loss"] for h in stopped.history] == [h["loss"] for h in full.history[:first]]
    # with the constant rate of the cad preset, the same as a fit of that length
    short = denoise(mesh, **{**kw, "iterations": first})
    assert np.array_equal(stopped.mesh.V, short.mesh.V)
    assert "stopped_at" not in full.metrics
    # the saved curve replays to the same stop (what experiments.early_stop relies on)
    from experiments.early_stop import stop_iteration
    stopped.save(tmp_path)
    curve = [json.loads(line) for line in (tmp_path / "curve.jsonl").read_text().splitlines()]
    assert stop_iteration(curve, 10, 0.5, 5) == first


def test_early_stop_flag(cli, tmp_path):
    V, F = shapes.flanged_ring(8)
    from ddmp.io.meshfile import save
    path = save(tmp_path / "part.obj", gaussian_noise(V, F, 0.3, seed=0), F)
    code, out, err = cli("denoise", path, "-o", tmp_path / "out.obj", "--preset", "cad", "--iters", "30",
                         "--early-stop", "--quiet")
    assert code == 0, err
    cfg = (tmp_path / "out_run" / "config.yaml").read_text()
    assert f"stop_window: {EARLY_STOP['stop_window']}" in cfg and f"stop_tol: {EARLY_STOP['stop_tol']}" in cfg


def test_the_two_studies_read_the_curves(tmp_path):
    """experiments.first_reach and experiments.early_stop on a made-up fandisk curve: the loss falls
    by 0.01 per iteration to 6.0 at iteration 400, then stays; the AAD falls by 0.01 from 5.0."""
    from experiments import early_stop, first_reach
    run = tmp_path / "quality" / "fandisk" / "cosine-ema-s0"
    run.mkdir(parents=True)
    its = [1] + list(range(10, 1001, 10))
    (run / "curve.jsonl").write_text("".join(json.dumps(
        {"iteration": i, "loss": max(10 - 0.01 * i, 6.0), "aad_deg": round(max(5 - 0.01 * i, 1.0), 4)}) + "\n"
        for i in its))
    (run / "metrics.json").write_text(json.dumps({"iterations": 1000, "s_per_iteration": 2.0, "setup_time_s": 1.0,
                                                  "output_aad_deg": 1.0, "precision": "fp32", "threads": 1}))
    assert first_reach.main(["--results", str(tmp_path)]) == 0
    table = (tmp_path / "time_to_result" / "first_reach.md").read_text()
    # paper 1.93: first at iteration 310 (AAD 1.90), 621 s there
    assert "| fandisk | 1.93 | quality (cad-hq) | 1 | 1000 | 310 | 31 % | 621 | 1.00 |" in table
    assert early_stop.main(["--results", str(tmp_path)]) == 0
    table = (tmp_path / "time_to_result" / "early_stop.md").read_text()
    # window 200, tol 0.02: at 720 the windows' means are 6.14 and 6.0 (2.3 %), at 730 6.105 and 6.0 (1.7 %)
    assert "| fandisk | cad-hq | 0 | 1.93 | 730 | 27 % | 1.00 | 1.00 | +0.00 |" in table
