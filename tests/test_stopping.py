"""The early stop (ddmp.run.stopping): the rule against hand-computed cases, and a stopped fit is the
first part of the fixed-length one."""
import json

import numpy as np
import pytest
import torch
from test_resume import StopAt

from ddmp import denoise, shapes
from ddmp.config import EARLY_STOP, load_config
from ddmp.errors import InputError
from ddmp.mesh import Mesh
from ddmp.noise import gaussian_noise
from ddmp.run.stopping import movement, plateau, settled, should_stop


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


def test_movement_by_hand():
    then = torch.zeros(4, 3)
    now = torch.tensor([[3.0, 4.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    # distances 5, 1, 0, 2: mean 2, over 10 steps of edge 0.5 -> 0.4 edges per iteration
    assert movement(now, then, 0.5, 10) == pytest.approx(0.4)
    assert settled([9.0, 1e-3, 1e-3], 2, 2e-3) and not settled([9.0, 1e-3, 3e-3], 2, 2e-3)
    assert not settled([1e-4], 2, 1.0)                                # fewer than one window


def moves(values, every=10, first=20):
    """Records 1..N with ``move`` at every sample from ``first`` on (as ddmp.run.loop records them)."""
    last = first + every * (len(values) - 1)
    out = [{"iteration": i, "loss": 1.0} for i in range(1, last + 1)]
    for k, v in enumerate(values):
        out[first + every * k - 1]["move"] = v
    return out


def test_the_movement_rule_by_hand():
    h = moves([0.1, 0.01, 1e-3, 1e-3])                              # samples 20, 30, 40, 50
    assert should_stop(h, 20, 2e-3, warmup=0, rule="movement")       # mean(1e-3, 1e-3) at 50
    assert not should_stop(h[:40], 20, 2e-3, warmup=0, rule="movement")  # mean(0.01, 1e-3) at 40
    assert not should_stop(h, 20, 2e-3, warmup=31, rule="movement")  # the window would start in the warm-up
    assert should_stop(h, 20, 2e-3, warmup=30, rule="movement")
    assert not should_stop(h, 20, 1e-3, warmup=0, rule="movement")   # not below
    assert not should_stop(h[:-1], 20, 2e-3, warmup=0, rule="movement")  # 49: no sample
    assert not should_stop(h, 0, 2e-3, warmup=0, rule="movement")    # off
    # the loss rule on the same records: a flat loss stops it (two windows of 20 back from 50)
    assert should_stop(h, 20, 2e-3, warmup=0)


def test_stop_window_is_validated():
    with pytest.raises(InputError, match="stop_window must be a multiple of 10"):
        load_config("cad", stop_window=25)
    with pytest.raises(InputError, match="stop_tol"):
        load_config("cad", stop_window=20, stop_tol=2.0)
    with pytest.raises(InputError, match="stop_tol must not be negative for stop_rule: loss"):
        load_config("cad", stop_window=20, stop_tol=-0.05)
    assert load_config("cad", stop_window=20, stop_tol=-0.05, stop_rule="whiteness").stop_tol == -0.05
    with pytest.raises(InputError, match="stop_rule must be one of off, loss, movement"):
        load_config("cad", stop_rule="moves")
    with pytest.raises(InputError, match="stop_window must not be negative|stop_window must be"):
        load_config("cad", stop_rule="loss", stop_window=-10)


def test_off_is_the_rule_of_no_stop_and_a_zero_window_still_reads_as_it(tmp_path):
    assert load_config("cad").stop_rule == "off" and load_config("cad", early_stop=True).stop_rule == "loss"
    assert load_config("non-cad-hq", early_stop=False).stop_rule == "off"
    old = tmp_path / "old.yaml"
    old.write_text("stop_window: 0\nstop_rule: whiteness\n")
    with pytest.warns(FutureWarning, match="'stop_window: 0' is now 'stop_rule: off'"):
        assert load_config("non-cad-hq", old).stop_rule == "off"
    old.write_text("stop_window: 300\n")            # a window alone meant the loss plateau, and still does
    cfg = load_config("cad", old)
    assert (cfg.stop_rule, cfg.stop_window) == ("loss", 300)


def test_base_names_the_preset_in_a_config_file_as_in_a_preset_file(tmp_path):
    mine = tmp_path / "mine.yaml"
    mine.write_text("base: cad\nseed: 3\n")
    cfg = load_config(None, mine)
    assert cfg.preset == "cad" and cfg.bnf_iterations == load_config("cad").bnf_iterations and cfg.seed == 3
    # a run's config.yaml is such a file: it reads back to the same config
    again = tmp_path / "again.yaml"
    again.write_text(cfg.to_yaml())
    assert "base: cad" in cfg.to_yaml() and "preset:" not in cfg.to_yaml()
    assert load_config(None, again) == cfg
    mine.write_text("preset: cad\n")
    with pytest.warns(FutureWarning, match="'preset:' is now 'base:'"):
        assert load_config(None, mine).preset == "cad"
    with pytest.raises(InputError, match="stop_rule: movement needs PosNet"):
        load_config("cad", stop_window=20, stop_rule="movement", networks="normnet", output="vertex_update")


@pytest.fixture(scope="module")
def noisy():
    V, F = shapes.flanged_ring(12)
    return Mesh(gaussian_noise(V, F, 0.3, seed=0), F, "noisy"), Mesh(V, F, "gt")


def test_a_fit_its_stop_ends_early_says_so_in_the_end_line_and_the_metrics(noisy, tmp_path, cli):
    """"30 of 60 iterations, stopped: loss plateau", with iterations_run and the rule in metrics.json;
    a fit run to its end says its length alone, and a metrics file from before iterations_run reads."""
    from ddmp.apps.args import summary
    from ddmp.io.meshfile import save
    mesh, gt = noisy
    path, gt_path = save(tmp_path / "noisy.obj", mesh.V, mesh.F), save(tmp_path / "gt.obj", gt.V, gt.F)
    (tmp_path / "stop.yaml").write_text("base: cad\nbnf_warmup: 5\nstop_rule: loss\nstop_window: 10\nstop_tol: 0.5\n")
    code, out, err = cli("denoise", path, "--gt", gt_path, "--config", tmp_path / "stop.yaml", "--iters", 60,
                         "--quiet", "-o", tmp_path / "o")
    assert code == 0, err
    line = [x for x in (out + err).splitlines() if x.startswith("AAD ")][-1]
    assert "(30 of 60 iterations, stopped: loss plateau; " in line and " s on cpu)" in line, line
    m = json.loads(next(tmp_path.glob("**/metrics.json")).read_text())
    assert (m["iterations"], m["iterations_run"], m["stop_rule"], m["stopped_by"]) == (60, 30, "loss", "loss plateau")
    full = {"iterations": 60, "iterations_run": 60, "wall_time_s": 1.0, "device": "cpu"}
    assert summary(full) == "60 iterations, 1.0 s on cpu"
    old = {"iterations": 60, "stopped_at": 30, "wall_time_s": 1.0, "device": "cpu"}
    assert summary(old) == "30 of 60 iterations, stopped early; 1.0 s on cpu"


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
    # the saved curve replays to the same stop (what studies.early_stop relies on)
    from studies.shared import stop_iteration
    stopped.save(tmp_path)
    curve = [json.loads(line) for line in (tmp_path / "curve.jsonl").read_text().splitlines()]
    assert stop_iteration(curve, 10, 0.5, 5) == first


class Positions:
    """Keeps a copy of the output positions (fit frame) of every tenth iteration."""

    def __init__(self):
        self.x = {}

    def __call__(self, iteration, record, state):
        if iteration % 10 == 0:
            self.x[iteration] = state.output().clone()
        self.problem = state.problem


def test_a_fit_records_how_far_its_output_moved(noisy, tmp_path):
    mesh, gt = noisy
    kw = dict(preset="cad", seed=0, bnf_warmup=5, iterations=40, output_ema=0.8)
    seen = Positions()
    full = denoise(mesh, hooks=[seen], **kw)
    # against the positions themselves: mean vertex distance per iteration over the mean edge length
    edges, x_in = seen.problem.vertex_graph.edge_index, seen.problem.x_in
    edge = (x_in[edges[0]] - x_in[edges[1]]).norm(dim=1).mean()
    for it in (20, 30, 40):
        want = (seen.x[it] - seen.x[it - 10]).norm(dim=1).mean() / (10 * edge)
        assert full.history[it - 1]["move"] == pytest.approx(float(want), rel=1e-5)
    assert [r["iteration"] for r in full.history if "move" in r] == [20, 30, 40]
    # a fit resumed between two samples records the same moves (the last sample's positions are checkpointed)
    ckpt = tmp_path / "checkpoint.pt"
    with pytest.raises(KeyboardInterrupt):
        denoise(mesh, checkpoint=ckpt, checkpoint_every=25, hooks=[StopAt(28)], **kw)
    resumed = denoise(mesh, checkpoint=ckpt, checkpoint_every=25, **kw)
    assert resumed.history == full.history
    # the movement stop: with a tolerance no fit is above, at the first sample whose window misses the warm-up
    stopped = denoise(mesh, stop_window=10, stop_tol=0.99, stop_rule="movement", **kw)
    assert stopped.metrics["stopped_at"] == 20 and stopped.history == full.history[:20]


def test_early_stop_flag(cli, tmp_path):
    V, F = shapes.flanged_ring(8)
    from ddmp.io.meshfile import save
    path = save(tmp_path / "part.obj", gaussian_noise(V, F, 0.3, seed=0), F)

    def run(*flags):
        out = tmp_path / f"out{len(list(tmp_path.iterdir()))}.obj"
        code, _, err = cli("denoise", path, "-o", out, "--iters", "30", "--quiet", *flags)
        assert code == 0, err
        return load_config(None, out.with_name(out.stem + "_run") / "config.yaml")
    stop = {k: getattr(run("--preset", "cad", "--early-stop"), k) for k in EARLY_STOP}
    assert stop == EARLY_STOP                               # a preset without a stop of its own: the loss plateau
    own = tmp_path / "own.yaml"
    own.write_text("base: non-cad\nstop_rule: whiteness\nstop_window: 30\nstop_tol: 0.0\n")
    cfg = run("--config", own, "--early-stop")              # a config with its own rule keeps it
    assert (cfg.stop_rule, cfg.stop_window, cfg.stop_tol) == ("whiteness", 30, 0.0)
    assert run("--config", own, "--no-early-stop").stop_rule == "off"    # and can be fitted at fixed length
    assert run("--config", own).stop_window == 30


def test_every_sample_records_the_shipped_rules_statistics_and_a_resumed_fit_records_the_same(tmp_path):
    """residual_corr at every sample, move from the second on, nothing a study alone reads; the
    checkpoint keeps only the last sample's output; a fit stopped and resumed between samples
    records what the fit never stopped records."""
    V, F = shapes.flanged_ring(8)
    noisy = (gaussian_noise(V, F, 0.3, seed=0), F)
    kw = dict(preset="non-cad-hq", iterations=70, precision="fp32", bnf_warmup=5, early_stop=False)
    whole = denoise(noisy, **kw)
    samples = [r for r in whole.history if r["iteration"] % 10 == 0]
    assert "move" not in samples[0] and all("move" in r and r["move"] > 0 for r in samples[1:])
    assert all("residual_corr" in r for r in samples)
    assert not {"face_turn", "normal_turn", "wmv"} & {k for r in whole.history for k in r}
    ckpt = tmp_path / "c.pt"
    with pytest.raises(KeyboardInterrupt):
        denoise(noisy, checkpoint=ckpt, checkpoint_every=45, hooks=[StopAt(47)], **kw)
    saved = torch.load(ckpt, weights_only=True)
    assert saved["x_sampled"] is not None and not {"n_sampled", "x_window"} & set(saved)
    resumed = denoise(noisy, checkpoint=ckpt, **kw)
    assert resumed.metrics["resumed_at"] == [45] and resumed.history == whole.history


def slow_residual_correlation(x, x_in, F, edges):
    """The definition, vertex by vertex: area-weighted normals, the residual along them, the mean
    product over the (directed) edges over the mean square."""
    n = np.zeros_like(x)
    for f in F:
        a, b, c = x[f]
        n[f] += np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    r = np.array([np.dot(n[i], x_in[i] - x[i]) for i in range(len(x))])
    return sum(r[i] * r[j] for i, j in edges.T) / edges.shape[1] / np.mean(r ** 2)


def test_the_residual_correlation_against_its_definition_and_what_it_tells():
    from ddmp.method.graphs import vertex_graph
    from ddmp.run.stopping import residual_correlation
    V, F = shapes.flanged_ring(16)
    edges = vertex_graph(F, V.shape[0]).edge_index.numpy()
    rng = np.random.default_rng(0)
    normals = np.nan_to_num(__import__("igl").per_vertex_normals(V, F))
    t = lambda a: torch.as_tensor(a)                                                   # noqa: E731
    e = rng.normal(0, 0.01, len(V))
    white = V + normals * e[:, None]
    rho = residual_correlation(t(V), t(white), t(F), t(edges))
    assert rho == pytest.approx(slow_residual_correlation(V, white, F, edges), rel=1e-9)
    assert abs(rho) < 0.1                                          # independent noise: white
    # the same noise on a shape shrunk along its normals: the residual holds the shape, correlated
    assert residual_correlation(t(V - 0.02 * normals), t(white), t(F), t(edges)) > 0.5
    # an output that took up the noise's local mean (fitted its low frequencies): the residual left is
    # high-passed, negatively correlated
    local = np.bincount(edges[0], weights=e[edges[1]], minlength=len(V)) / np.bincount(edges[0], minlength=len(V))
    fitted = V + normals * local[:, None]
    assert residual_correlation(t(fitted), t(white), t(F), t(edges)) < -0.05
    # scale-free: the same number for the mesh and its noise ten times larger
    assert residual_correlation(t(10 * V), t(10 * white), t(F), t(edges)) == pytest.approx(rho, rel=1e-9)


def test_the_whiteness_rule_stops_where_the_residual_is_white_and_is_the_first_part_of_the_fit(noisy):
    mesh, gt = noisy
    kw = dict(gt=gt, preset="non-cad-hq", precision="fp32", seed=0, bnf_warmup=5, iterations=60)
    full = denoise(mesh, **kw)
    rho = {r["iteration"]: r["residual_corr"] for r in full.history if "residual_corr" in r}
    assert sorted(rho) == list(range(10, 61, 10)) and all(-1 <= v <= 1 for v in rho.values())
    # the rule decides from 20 on (its window of one sample after the warm-up of 5)
    tol = sorted(v for i, v in rho.items() if i >= 20)[1]
    want = min(i for i in rho if i >= 20 and rho[i] <= tol)
    stopped = denoise(mesh, stop_window=10, stop_tol=tol, stop_rule="whiteness", **kw)
    assert stopped.metrics["stopped_at"] == want and stopped.history == full.history[:want]
    below = max(min(rho.values()) - 0.01, 0.0)          # a residual never that white: the whole fit
    if below < min(rho.values()):
        never = denoise(mesh, stop_window=10, stop_tol=below, stop_rule="whiteness", **kw)
        assert "stopped_at" not in never.metrics and never.history == full.history
    with pytest.raises(InputError, match="stop_rule: whiteness needs PosNet"):
        load_config("cad", stop_window=20, stop_rule="whiteness", networks="normnet", output="vertex_update")


def test_the_progress_bar_of_a_fit_its_stop_ends_early_says_so(noisy, capsys):
    mesh, gt = noisy
    denoise(mesh, preset="cad", seed=0, bnf_warmup=5, iterations=60, stop_window=10, stop_tol=0.5, progress=True)
    bar = capsys.readouterr().err.replace("\r", "\n").strip().splitlines()[-1]
    assert "30/60" in bar and "stopped=loss plateau" in bar, bar
    denoise(mesh, preset="cad", seed=0, iterations=3, progress=True)
    assert "stopped" not in capsys.readouterr().err
