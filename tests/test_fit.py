import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import torch

import ddmp.method.objective
import ddmp.run.loop
from ddmp import Config, denoise, shapes
from ddmp.errors import FitError, InputError
from ddmp.io.meshfile import load
from ddmp.mesh import Mesh, mean_edge_length
from ddmp.method.objective import weights
from ddmp.noise import gaussian_noise
from ddmp.run.hooks import SaveEvery


@pytest.fixture(scope="module")
def noisy_ring():
    V, F = shapes.flanged_ring(32)
    return Mesh(gaussian_noise(V, F, 0.3, seed=1), F, "noisy"), Mesh(V, F, "gt")


@pytest.fixture(scope="module")
def fitted(noisy_ring):
    """The ring's fit at 60 iterations, seed 0, in fp32 (also the reference of the bf16 test)."""
    noisy, gt = noisy_ring
    return denoise(noisy, gt=gt, preset="cad", iterations=60, seed=0)


def test_end_to_end_halves_aad(fitted):
    m = fitted.metrics
    assert m["input_aad_deg"] > 20
    assert m["output_aad_deg"] < 0.5 * m["input_aad_deg"]
    assert m["output_ahd"] < m["input_ahd"]
    curve = [h["aad_deg"] for h in fitted.history if "aad_deg" in h]
    assert len(curve) == 6 and curve[-1] < curve[0]          # every 10 iterations
    assert curve[-1] == pytest.approx(m["output_aad_deg"], abs=1e-4)   # same mesh, other frame


def test_output_is_in_the_input_frame():
    V, F = shapes.flanged_ring(32)
    V = V * 100.0 + np.array([5.0, -300.0, 40.0])     # far from the unit frame the fit works in
    out = denoise(Mesh(V, F, "clean"), preset="cad", iterations=60).mesh
    moved = np.linalg.norm(out.V - V, axis=1) / mean_edge_length(V, F)
    assert moved.mean() < 0.3 and moved.max() < 1.0
    assert np.array_equal(out.F, F)


def test_same_seed_same_output(noisy_ring):
    noisy, _ = noisy_ring
    a = denoise(noisy, iterations=4, seed=3).mesh.V
    b = denoise(noisy, iterations=4, seed=3).mesh.V
    c = denoise(noisy, iterations=4, seed=4).mesh.V
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


def test_bnf_weight_is_zero_during_warmup():
    cfg = Config()
    assert weights(cfg, 99)["bnf"] == 0.0 and weights(cfg, 100)["bnf"] == cfg.k_bnf


def test_nan_loss_stops_with_message(noisy_ring, monkeypatch, tmp_path):
    noisy, _ = noisy_ring
    monkeypatch.setattr(ddmp.method.objective, "position_loss", lambda x, y: torch.tensor(float("nan")))
    with pytest.raises(FitError, match="loss became nan at iteration 0"):
        denoise(noisy, iterations=3, hooks=[SaveEvery(tmp_path / "it", 1)], log_path=tmp_path / "log.jsonl")
    assert not (tmp_path / "it").exists()
    # the log says why the run ended
    assert "loss became nan" in (tmp_path / "log.jsonl").read_text().splitlines()[-1]


def test_unreferenced_vertices_are_kept_unchanged(noisy_ring):
    noisy, gt = noisy_ring
    stray = np.array([[7.0, 7.0, 7.0]])
    m = Mesh(np.vstack([noisy.V, stray]), noisy.F, "stray")
    g = Mesh(np.vstack([gt.V, stray]), gt.F, "stray_gt")
    r = denoise(m, gt=g, iterations=2)
    assert r.mesh.n_vertices == m.n_vertices
    np.testing.assert_array_equal(r.mesh.V[-1], stray[0])


def test_ground_truth_must_share_faces(noisy_ring):
    noisy, _ = noisy_ring
    with pytest.raises(InputError, match="connectivity differs"):
        denoise(noisy, gt=shapes.octahedron(), iterations=1)


def test_save_writes_mesh_metrics_config_and_iterations(noisy_ring, tmp_path):
    noisy, gt = noisy_ring
    r = denoise(noisy, gt=gt, iterations=4, hooks=[SaveEvery(tmp_path / "iters", 2)])
    paths = r.save(tmp_path / "out", stem="ring_ddmp")
    assert sorted(p.name for p in (tmp_path / "iters").iterdir()) == ["iter_00002.obj", "iter_00004.obj"]
    np.testing.assert_allclose(load(tmp_path / "iters" / "iter_00004.obj").V, r.mesh.V, atol=1e-5)
    names = ["config.yaml", "curve.jsonl", "metrics.json", "ring_ddmp.obj"]
    assert sorted(p.name for p in paths.values()) == names
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == names


def test_open_mesh_with_two_components_fits():
    V, F = shapes.grid(6, 6)
    V2 = np.vstack([V, V + [20.0, 0.0, 0.0]])
    F2 = np.vstack([F, F + V.shape[0]])
    noisy = gaussian_noise(V2, F2, 0.2, seed=0)
    r = denoise(Mesh(noisy, F2, "two-grids"), gt=Mesh(V2, F2, "gt"), iterations=30)
    assert np.isfinite(r.mesh.V).all() and r.mesh.n_vertices == V2.shape[0]
    # it denoised, and each grid stayed where it was (the second one 20 units along x)
    assert r.metrics["output_aad_deg"] < 0.8 * r.metrics["input_aad_deg"], r.metrics
    n = V.shape[0]
    shift = r.mesh.V[n:].mean(axis=0) - r.mesh.V[:n].mean(axis=0)
    np.testing.assert_allclose(shift, [20.0, 0.0, 0.0], atol=0.5)


@pytest.mark.parametrize("variant,terms", [
    (dict(networks="posnet"), {"E_pos", "E_lap"}),
    (dict(networks="normnet", output="vertex_update"), {"E_nrm", "E_bnf"}),
    (dict(k_con=0.0, output="vertex_update"), {"E_pos", "E_lap", "E_nrm", "E_bnf", "E_con"}),
])
def test_ablation_variants_fit_and_denoise(noisy_ring, variant, terms):
    noisy, gt = noisy_ring
    r = denoise(noisy, gt=gt, preset="cad", iterations=30, **variant)
    assert {k for k in r.history[-1] if k.startswith("E_")} == terms
    assert r.metrics["output_aad_deg"] < 0.7 * r.metrics["input_aad_deg"]


def test_invalid_variant_combinations():
    with pytest.raises(InputError, match="needs output: vertex_update"):
        Config(networks="normnet")
    with pytest.raises(InputError, match="needs NormNet"):
        Config(networks="posnet", output="vertex_update")


def test_recomputation_gives_the_default_fit_bit_for_bit():
    """Recomputing the activations (saved in fp32) and running PosNet's backward in a second pass
    repeat the default mode's arithmetic exactly: every loss and the output are the same bits, for
    12 iterations with every term on (so any change of what is computed shows; the same-seed
    recordings of both modes agree on both recorded chips)."""
    V, F = shapes.flanged_ring(12)
    noisy = (gaussian_noise(V, F, 0.3, seed=0), F)
    a, b = (denoise(noisy, preset="cad", iterations=12, seed=2, bnf_warmup=5, recompute=r) for r in (False, True))
    assert [h["loss"] for h in a.history] == [h["loss"] for h in b.history]
    assert np.array_equal(a.mesh.V, b.mesh.V)


@pytest.mark.parametrize("old", ["checkpoint", "low_memory"])
def test_the_old_names_of_recompute_still_work_with_a_warning(old):
    with pytest.warns(FutureWarning, match=f"'{old}' is now called 'recompute'"):
        cfg = ddmp.load_config("cad", **{old: True})
    assert cfg.recompute is True and old not in cfg.to_dict()
    with pytest.raises(InputError, match=f"both '{old}'"):
        with pytest.warns(FutureWarning):
            ddmp.config.from_dict({old: True, "recompute": False})


def test_bf16_rounds_the_networks_outputs_by_its_precision_only(noisy_ring):
    """Under bf16 autocast (first and last blocks and the heads in float32) the networks' first
    outputs are fp32's to bf16 rounding carried through 12 blocks. Measured on the AMD EPYC,
    seeds 0-2: NormNet 0.77, 1.16 and 0.46 deg from fp32's normals (mean 0.80; 1.73 with every
    block in bf16), PosNet 0.9-1.4 % of its displacement. A fit's AAD is no measure of this: at 60
    iterations it is still falling fast, and any change of rounding moves it by about a degree."""
    from ddmp.accel.engine import Engine
    from ddmp.config import load_config
    from ddmp.run.entry import build_fit
    noisy, _ = noisy_ring
    angles, errors = [], []
    for seed in (0, 1, 2):
        state = build_fit(noisy, load_config("cad", seed=seed), torch.device("cpu"))
        p, m = state.problem, state.model
        out = {}
        for precision in ("fp32", "bf16"):
            engine = Engine(precision)
            with torch.no_grad(), engine.autocast():
                out[precision] = (engine.forward(m.normnet, p.features, p.face_graph.adj_t, update_stats=False),
                                  engine.forward(m.posnet, m.z, p.vertex_graph.adj_t, update_stats=False))
        (n32, d32), (n16, d16) = out["fp32"], out["bf16"]
        angles.append(torch.rad2deg(torch.acos((n32 * n16).sum(1).clamp(-1, 1))).mean().item())
        errors.append(((d16 - d32).norm() / d32.norm()).item())
    assert 0 < np.mean(angles) < 1.2 and max(angles) < 2.0, angles
    assert 0 < max(errors) < 0.025, errors


def test_a_bf16_fit_fits(noisy_ring, fitted):
    noisy, gt = noisy_ring
    # 20 iterations: bf16 is emulated, slower than fp32, on a chip without AMX (measured: 27.7 -> 17.1 deg)
    bf16 = denoise(noisy, gt=gt, preset="cad", iterations=20, seed=0, precision="bf16")
    assert bf16.metrics["precision"] == "bf16" and np.isfinite(bf16.mesh.V).all()
    assert bf16.metrics["output_aad_deg"] < 0.75 * bf16.metrics["input_aad_deg"]
    # the first loss is the same forward pass in another rounding (measured: 13.532 and 13.537)
    assert bf16.history[0]["loss"] == pytest.approx(fitted.history[0]["loss"], rel=5e-3)
    assert bf16.history[0]["loss"] != fitted.history[0]["loss"]


def test_cosine_schedule_ends_at_lr_final():
    cfg = Config(iterations=11, lr_schedule="cosine", lr_final=0.1)
    opt = torch.optim.Adam([torch.nn.Parameter(torch.zeros(1))], lr=0.01)
    sched = ddmp.run.loop.lr_scheduler(opt, cfg)
    lrs = []
    for _ in range(11):
        lrs.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    assert lrs[0] == pytest.approx(0.01) and lrs[5] == pytest.approx(0.0055) and lrs[10] == pytest.approx(0.001)


def _lrs(cfg, steps):
    opt = torch.optim.Adam([torch.nn.Parameter(torch.zeros(1))], lr=0.01)
    sched = ddmp.run.loop.lr_scheduler(opt, cfg)
    lrs = []
    for _ in range(steps):
        lrs.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    return lrs


def test_warmup_rises_linearly_then_follows_the_schedule():
    assert _lrs(Config(iterations=6, lr_warmup=4), 6) == pytest.approx([0.0025, 0.005, 0.0075, 0.01, 0.01, 0.01])
    # cosine over 11 iterations (n = 10) with a 2-iteration warm-up: 0.01 * min(1, (i+1)/2) * cos factor
    lrs = _lrs(Config(iterations=11, lr_schedule="cosine", lr_final=0.1, lr_warmup=2), 11)
    assert lrs[0] == pytest.approx(0.005) and lrs[5] == pytest.approx(0.0055) and lrs[10] == pytest.approx(0.001)
    # without a warm-up the cosine schedule is torch's own, as before
    assert _lrs(Config(iterations=11, lr_schedule="cosine", lr_final=0.1), 11)[5] == pytest.approx(0.0055)


def test_output_ema_is_the_moving_average_of_posnets_positions(noisy_ring):
    """d = 0.5 over 3 steps, started at the first positions: 0.25 x1 + 0.25 x2 + 0.5 x3."""
    noisy, gt = noisy_ring
    seen = []

    def keep(iteration, record, state):
        seen.append(state.progress.x_out.clone())
        if iteration == 3:
            want = 0.25 * seen[0] + 0.25 * seen[1] + 0.5 * seen[2]
            torch.testing.assert_close(state.output(), want, rtol=1e-6, atol=1e-7)
    r = denoise(noisy, gt=gt, preset="cad", iterations=3, output_ema=0.5, hooks=[keep])
    plain = denoise(noisy, gt=gt, preset="cad", iterations=3)
    assert len(seen) == 3 and not np.array_equal(r.mesh.V, plain.mesh.V)
    np.testing.assert_array_equal(r.positions, plain.positions)     # the networks' fit itself is unchanged
    with pytest.raises(InputError, match="output_ema must be in"):
        Config(output_ema=1.0)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_low_memory_mode_returns_freed_memory():
    """recompute: true also fixes glibc's mmap threshold: a freed 16 MiB activation leaves the
    process at once; by default, or with DDMP_MALLOC=glibc, the second one of that size stays
    resident (in a subprocess, since the setting is process-wide)."""
    script = textwrap.dedent("""
        import sys, torch
        from ddmp.accel.process import release_freed_memory_promptly
        def rss():
            return int(open("/proc/self/statm").read().split()[1]) * 4096 / 2 ** 20
        if sys.argv[1] != "off":
            assert release_freed_memory_promptly() == (sys.argv[1] == "on")
        for _ in range(2):
            before = rss()
            t = torch.ones(4 * 2 ** 20)
            del t
            kept = rss() - before
        print(kept)
    """)
    env = {k: v for k, v in os.environ.items() if k != "DDMP_MALLOC"}
    kept = {mode: float(subprocess.run([sys.executable, "-c", script, mode], capture_output=True, text=True,
                                       check=True, env={**env, **({"DDMP_MALLOC": "glibc"} if mode == "glibc" else {})}
                                       ).stdout) for mode in ("off", "on", "glibc")}
    # DDMP_MALLOC=glibc (bench.huge_pages --malloc) leaves glibc's own behaviour
    assert kept["off"] > 8 and kept["on"] < 2 and kept["glibc"] > 8, kept


@pytest.mark.parametrize("saved,tol", [(torch.float16, 2e-3), (torch.bfloat16, 2e-2)])
def test_low_memory_with_16_bit_saved_inputs_rounds_only_the_saved_inputs(ring, saved, tol):
    """Keeping each checkpointed block's input in 16 bits changes a network's output by about that
    format's rounding carried through 12 blocks (measured here: fp16 7e-4, bf16 6e-3 relative) and
    its gradients by a few percent (fp16 3e-2, bf16 4e-2: batch norm's backward amplifies it)."""
    from ddmp.accel.engine import Engine
    from ddmp.method.graphs import vertex_graph
    from ddmp.method.networks import PosNet
    V, F = ring
    adj = vertex_graph(F, len(V)).adj_t
    z = torch.randn(len(V), 16, generator=torch.Generator().manual_seed(0))
    out = {}
    for name, kw in (("fp32", {}), ("saved", {"saved_precision": saved})):
        torch.manual_seed(0)
        net = PosNet()
        y = Engine(recompute=True, **kw)(net, z, adj)
        y.pow(2).sum().backward()
        out[name] = (y.detach(), torch.cat([p.grad.ravel() for p in net.parameters() if p.grad is not None]))
    (y0, g0), (y1, g1) = out["fp32"], out["saved"]
    assert not torch.equal(y0, y1)                                   # the rounding is in effect
    assert (y1 - y0).norm() / y0.norm() < tol and (g1 - g0).norm() / g0.norm() < 0.1


@pytest.mark.parametrize("saved", [torch.float16, torch.bfloat16])
def test_low_memory_keeps_the_network_input_unrounded(ring, saved):
    """Only hidden activations are kept in 16 bits: the input (here PosNet's code) is saved as it is,
    so the recomputed first block sees exactly what the forward pass saw."""
    from ddmp.accel.engine import Engine
    from ddmp.method.graphs import vertex_graph
    from ddmp.method.networks import PosNet
    V, F = ring
    adj = vertex_graph(F, len(V)).adj_t
    z = torch.randn(len(V), 16, generator=torch.Generator().manual_seed(0))
    kept = []
    with torch.autograd.graph.saved_tensors_hooks(lambda t: kept.append(t) or t, lambda t: t):
        Engine(recompute=True, saved_precision=saved)(PosNet(), z, adj)
    hidden = [t for t in kept if t.dim() == 2 and t.shape[0] == len(V) and t.shape[1] in (64, 128, 256, 512)]
    assert any(t is z for t in kept)
    assert not any(t.shape == z.shape and t.dtype == saved for t in kept)
    assert hidden and all(t.dtype == saved for t in hidden)


def test_low_memory_step_has_the_default_steps_gradients_and_batch_norm_state(ring):
    """The low-memory step runs PosNet twice (once without autograd); the gradients, and the
    running statistics and batch counts of its batch norms, are those of the default step."""
    from ddmp.config import load_config
    from ddmp.mesh import Transform
    from ddmp.method.problem import build_problem
    from ddmp.noise import gaussian_noise
    from ddmp.run import loop as fitting
    V, F = ring
    Vn = Transform.fit(V, F).apply(gaussian_noise(V, F, 0.3, seed=0))
    out = {}
    for low in (False, True):
        cfg = load_config("cad", iterations=1, recompute=low)
        p = build_problem(Vn, F, cfg, torch.device("cpu"))
        torch.manual_seed(0)
        state = fitting.build_state(p, cfg, None)
        fitting.step(state, 200)
        out[low] = {k: v.clone() for k, v in state.model.posnet.state_dict().items()}
    assert out[False].keys() == out[True].keys()
    for k in out[False]:
        assert torch.allclose(out[False][k].double(), out[True][k].double(), rtol=1e-4, atol=1e-6), k
