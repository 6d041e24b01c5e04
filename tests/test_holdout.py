"""The validation set inside the mesh (ddmp.method.holdout) and the validation stop."""
import dataclasses

import numpy as np
import pytest
import torch

import ddmp
from ddmp import shapes
from ddmp.config import load_config
from ddmp.errors import InputError
from ddmp.mesh import face_areas, face_centroids, face_normals
from ddmp.method.holdout import hold_out, holdout_error, holdout_normal_error, own_share, spread_centres
from ddmp.method.problem import build_problem
from ddmp.noise import gaussian_noise
from ddmp.run import loop


@pytest.fixture(scope="module")
def ring():
    V, F = shapes.flanged_ring(16)
    return gaussian_noise(V, F, 0.3, seed=0), F, V


def problem(noisy, F, cfg):
    from ddmp.mesh import Transform
    return build_problem(Transform.fit(noisy, F).apply(noisy), F, cfg, torch.device("cpu"))


@pytest.mark.parametrize("rings", [0, 1])
def test_held_out_discs_are_spread_apart_and_cover_about_the_fraction(ring, rings):
    noisy, F, _ = ring
    p = problem(noisy, F, load_config("cad"))
    n = p.x_in.shape[0]
    centres = spread_centres(p.vertex_graph.edge_index, n, 0.1, seed=3, rings=rings)
    import scipy.sparse as sp
    from scipy.sparse.csgraph import shortest_path
    i, j = p.vertex_graph.edge_index.numpy()
    # hops from every centre to every vertex
    dist = shortest_path(sp.csr_matrix((np.ones(len(i)), (i, j)), shape=(n, n)), unweighted=True, indices=centres)
    others = dist[:, centres] + np.diag(np.full(len(centres), np.inf))
    assert len(centres) > 0 and others.min() >= 2 * rings + 2      # discs neither overlap nor touch
    covered = (dist <= rings).any(axis=0).mean()
    assert 0.05 <= covered <= 0.2, covered
    assert np.array_equal(centres, spread_centres(p.vertex_graph.edge_index, n, 0.1, seed=3, rings=rings))


def test_the_held_out_error_is_the_mean_squared_distance_on_the_scored_vertices(ring):
    noisy, F, _ = ring
    p = hold_out(problem(noisy, F, load_config("cad")), 0.1, seed=0)
    x = p.x_in + 0.01 * torch.randn(p.x_in.shape, generator=torch.Generator().manual_seed(1))
    slow = np.mean([sum((float(x[i, k]) - float(p.x_in[i, k])) ** 2 for k in range(3)) for i in p.holdout.tolist()])
    assert holdout_error(x, p) == pytest.approx(slow, rel=1e-9)
    assert holdout_error(x, dataclasses.replace(p, holdout=None)) is None
    # the vertices whose noisy positions the loss reads are the others; the faces, those that use none
    held = set(p.holdout.tolist())
    assert set(p.vertex_data_rows.tolist()) == set(range(len(x))) - held
    uses = [bool(held & set(f)) for f in p.faces.tolist()]
    assert p.face_data_rows.tolist() == [k for k, u in enumerate(uses) if not u]


def test_the_held_out_normal_error_is_over_the_faces_of_scored_vertices_alone(ring):
    """Against a slow version: the squared distance between the output's and the noisy unit normals,
    per face whose three vertices are scored; none for single held-out vertices, which share no face."""
    noisy, F, _ = ring
    base = problem(noisy, F, load_config("cad"))
    assert hold_out(base, 0.1, seed=0).holdout_faces is None
    p = hold_out(base, 0.2, seed=0, rings=2)
    scored = set(p.holdout.tolist())
    inner = [k for k, f in enumerate(p.faces.tolist()) if set(f) <= scored]
    assert len(inner) > 0 and p.holdout_faces.tolist() == inner
    x = p.x_in + 0.01 * torch.randn(p.x_in.shape, generator=torch.Generator().manual_seed(1))

    def unit_normal(v, f):
        a, b, c = (np.array(v[i].tolist()) for i in f)
        n = np.cross(b - a, c - a)
        return n / np.linalg.norm(n)
    slow = np.mean([np.sum((unit_normal(x, F[k]) - unit_normal(p.x_in, F[k])) ** 2) for k in inner])
    assert holdout_normal_error(x, p) == pytest.approx(slow, rel=1e-9)
    assert holdout_normal_error(x, dataclasses.replace(p, holdout_faces=None)) is None
    # a fit with discs records it in every sample beside the positions' error
    fit = ddmp.denoise((noisy, F), preset="cad", iterations=20, seed=0, holdout=0.2, holdout_rings=2,
                       memory_check=False)
    sampled = [h for h in fit.history if "holdout_error" in h]
    assert sampled and all(h["holdout_normal_error"] > 0 for h in sampled)
    assert fit.metrics["holdout_scored"] == len(scored) and fit.metrics["holdout_unread_faces"] > 0


def test_a_fit_with_filled_normals_reads_every_face_and_says_so(ring):
    noisy, F, _ = ring
    fit = ddmp.denoise((noisy, F), preset="cad", iterations=10, seed=0, holdout=0.1, holdout_normals="filled",
                       memory_check=False)
    assert fit.metrics["holdout_unread_faces"] == 0 and fit.metrics["holdout_scored"] > 0


@pytest.mark.parametrize("fraction, normals", [(0.1, "dropped"), (0.1, "filled"), (0.0, "dropped")])
def test_a_held_out_vertex_is_unseen_perturb_it_and_the_first_steps_are_unchanged(ring, fraction, normals):
    """With the base S(x_in) held fixed, no term and no network input reads the held-out noisy
    positions: moving them leaves the first steps bit for bit as they were. Without a hold-out the
    same move changes the first loss (so the test can fail)."""
    noisy, F, _ = ring
    cfg = load_config("cad", iterations=5, seed=0, holdout=0.1, holdout_normals=normals)
    base = problem(noisy, F, cfg)
    held = hold_out(base, 0.1, cfg.seed).holdout
    x2 = base.x_in.clone()
    x2[held] += 0.05 * torch.randn(len(held), 3, generator=torch.Generator().manual_seed(2))
    moved = dataclasses.replace(base, x_in=x2, n_in=face_normals(x2, base.faces),
                                features=torch.cat([face_centroids(x2, base.faces), face_normals(x2, base.faces),
                                                    face_areas(x2, base.faces)[:, None]], dim=1))
    run = cfg.replace(holdout=fraction)
    losses = []
    for p in (base, moved):
        torch.manual_seed(cfg.seed)
        state = loop.build_state(p, run, frame=None)
        losses.append([loop.step(state, it)[0].item() for it in range(3)])
        losses[-1].append([t.detach().clone() for t in state.model.posnet.parameters()][-1])
    if fraction:
        assert losses[0][:3] == losses[1][:3] and torch.equal(losses[0][3], losses[1][3])
    else:
        assert losses[0][0] != losses[1][0]


def test_filled_normals_keep_every_face_with_the_filled_positions_normal_where_it_uses_a_held_out_vertex(ring):
    noisy, F, _ = ring
    base = problem(noisy, F, load_config("cad"))
    dropped, filled = (hold_out(base, 0.1, seed=0, normals=n) for n in ("dropped", "filled"))
    assert filled.face_data_rows is None and torch.equal(filled.holdout, dropped.holdout)
    touched = torch.ones(len(F), dtype=torch.bool)
    touched[dropped.face_data_rows] = False
    assert 0 < touched.sum() < len(F)
    assert torch.equal(filled.n_in[~touched], base.n_in[~touched])          # the noisy normals, where unread
    assert torch.equal(filled.n_in, filled.features[:, 3:6])                 # NormNet's input normals
    assert (filled.n_in[touched] - base.n_in[touched]).norm(dim=1).min() > 0


def test_the_validation_stop_returns_the_sample_of_least_held_out_error(ring, tmp_path):
    noisy, F, V = ring
    kw = dict(preset="cad", iterations=120, seed=0, holdout=0.1, stop_window=30, eval_every=10, bnf_warmup=20)
    r = ddmp.denoise((noisy, F), gt=(V, F), stop_rule="validation", **kw)
    sampled = [h for h in r.history if "holdout_error" in h]
    best = min(sampled, key=lambda h: h["holdout_error"])
    m = r.metrics
    assert m["returned_iteration"] == best["iteration"] and m["stopped_by"] == "held-out error past its minimum"
    # stopped at the first sample 30 past both the minimum and E_bnf's warm-up (20)
    assert m["iterations_run"] == max(best["iteration"], 20) + 30 < 120
    # the mesh returned is the one of that sample, scored as it was then
    assert m["output_aad_deg"] == pytest.approx(best["aad_deg"], abs=1e-9)
    assert m["holdout_scored"] > 0 and 0 < m["holdout_unread_faces"] < F.shape[0]
    # a fixed-length fit with the same hold-out is the same fit up to the stop
    fixed = ddmp.denoise((noisy, F), gt=(V, F), stop_rule="off", **{**kw, "iterations": m["iterations_run"]})
    assert [h["loss"] for h in fixed.history] == [h["loss"] for h in r.history]
    # the saved curve keeps the held-out error as the rule read it, so a replay stops where the fit did
    import json

    from ddmp.run.stopping import past_minimum
    r.save(tmp_path)
    curve = [json.loads(line) for line in (tmp_path / "curve.jsonl").read_text().splitlines()]
    assert [c["holdout_error"] for c in curve if "holdout_error" in c] == [h["holdout_error"] for h in sampled]
    assert next(c["iteration"] for k, c in enumerate(curve) if past_minimum(curve[:k + 1], 30, 20)) == \
        m["iterations_run"]


def test_the_validation_stop_needs_a_hold_out_and_the_part_mode_none():
    with pytest.raises(InputError, match="needs a hold-out"):
        load_config("cad", stop_rule="validation")
    with pytest.raises(InputError, match="do not go together"):
        load_config("cad", holdout=0.05, part_faces=100)


def test_the_base_keeps_a_measured_share_of_each_held_out_value(ring):
    from ddmp.method.smoothing import smooth
    noisy, F, _ = ring
    cfg = load_config("cad")
    p = hold_out(problem(noisy, F, cfg), 0.1, seed=0)
    share = own_share(p, p.holdout, lambda x: torch.as_tensor(smooth(x.numpy(), F, "uniform", 30)))
    assert 0 < share < 0.2, share


REFIT = dict(preset="cad", iterations=120, seed=0, holdout=0.1, stop_rule="validation", stop_window=30,
             eval_every=10, bnf_warmup=20)


def test_a_refit_returns_the_fit_without_a_hold_out_run_to_the_length_the_hold_out_fit_found(ring, tmp_path):
    noisy, F, V = ring
    r = ddmp.denoise((noisy, F), gt=(V, F), holdout_refit=True, **REFIT)
    finder, length = r.metrics["holdout_fit"], r.metrics["holdout_fit"]["returned_iteration"]
    # the first fit is the validation stop's own fit, bit for bit, and found the length there
    alone = ddmp.denoise((noisy, F), gt=(V, F), **REFIT)
    assert [h["loss"] for h in r.holdout_history] == [h["loss"] for h in alone.history]
    assert finder["iterations_run"] == alone.metrics["iterations_run"] < 120
    assert length == alone.metrics["returned_iteration"] and finder["returned_aad_deg"] == pytest.approx(
        alone.metrics["output_aad_deg"], abs=1e-9)
    # the mesh returned is the fit without a hold-out (same seed, same schedule) after `length` steps
    kept = {}
    plain = ddmp.denoise((noisy, F), gt=(V, F), preset="cad", iterations=120, seed=0, bnf_warmup=20,
                         hooks=[lambda it, rec, st: kept.update(V=st.output_in_input_frame().copy())
                                if it == length else None])
    assert [h["loss"] for h in r.history] == [h["loss"] for h in plain.history[:length]]
    assert np.array_equal(r.mesh.V, kept["V"]) and "holdout_error" not in r.history[-1]
    m = r.metrics
    assert m["iterations_run"] == m["stopped_at"] == length and m["stop_rule"] == "validation"
    assert r.config.holdout_refit and r.config.holdout == 0.1          # the config asked for, to rerun it
    paths = r.save(tmp_path)
    assert "holdout_curve" in paths and "holdout_error" in (tmp_path / "holdout_curve.jsonl").read_text()


def test_a_refit_stopped_in_either_fit_resumes_to_the_same_mesh(ring, tmp_path):
    noisy, F, _ = ring
    ckpt, whole = tmp_path / "fit.pt", ddmp.denoise((noisy, F), holdout_refit=True, **REFIT)
    length = whole.metrics["holdout_fit"]["returned_iteration"]

    def interrupt(it, rec, st):              # the caller's hooks watch the second fit only
        if it == length - 5:
            raise KeyboardInterrupt
    with pytest.raises(KeyboardInterrupt):
        ddmp.denoise((noisy, F), holdout_refit=True, checkpoint=ckpt, checkpoint_every=20, hooks=[interrupt],
                     **REFIT)
    assert (tmp_path / "fit.holdout.pt").is_file() and ckpt.is_file()
    again = ddmp.denoise((noisy, F), holdout_refit=True, checkpoint=ckpt, checkpoint_every=20, **REFIT)
    assert np.array_equal(again.mesh.V, whole.mesh.V)
    assert again.metrics["holdout_fit"]["iterations_run"] == whole.metrics["holdout_fit"]["iterations_run"]


def test_a_fit_resumed_from_a_checkpoint_written_at_its_stop_takes_no_more_steps(ring, tmp_path):
    noisy, F, _ = ring
    ckpt = tmp_path / "fit.pt"
    first = ddmp.denoise((noisy, F), checkpoint=ckpt, checkpoint_every=10, **REFIT)
    again = ddmp.denoise((noisy, F), checkpoint=ckpt, checkpoint_every=10, **REFIT)
    assert again.metrics["iterations_run"] == first.metrics["iterations_run"] < 120
    assert np.array_equal(again.mesh.V, first.mesh.V)


def test_a_refit_needs_the_validation_stop_and_no_early_stop_turns_both_off():
    with pytest.raises(InputError, match="holdout_refit needs stop_rule: validation"):
        load_config("cad", holdout=0.1, holdout_refit=True)
    off = load_config("cad", early_stop=False, holdout=0.1, stop_rule="validation", holdout_refit=True)
    assert off.stop_rule == "off" and not off.holdout_refit


def test_the_hooks_see_the_last_step_of_a_fit_that_its_stop_or_a_refit_ends_early(ring, tmp_path):
    """"At the last" is the step a fit ends at: where its stop fell, or a refit's found length, not
    only the config's length; the viewer and the snapshots show that step."""
    from ddmp.run.hooks import OnMesh, SaveEvery
    noisy, F, _ = ring
    for name, kw in (("stop", REFIT), ("refit", {**REFIT, "holdout_refit": True})):
        seen = []
        hooks = [OnMesh(lambda it, V, rec: seen.append((it, V.copy())), every=1000),
                 SaveEvery(tmp_path / name, every=1000)]
        r = ddmp.denoise((noisy, F), hooks=hooks, **kw)
        end = r.metrics["iterations_run"]
        assert end < REFIT["iterations"] and [it for it, _ in seen] == [end], name
        assert [p.name for p in (tmp_path / name).iterdir()] == [f"iter_{end:05d}.obj"]
    assert np.array_equal(seen[-1][1], r.mesh.V)          # the refit returns its last step
