"""studies.subgraph"""
import json

from studies.subgraph import study as subgraph


def test_small_fits_each_variant_time_boxed_and_collect_tabulates_and_plots_them(results, out, data):
    assert subgraph.main(["small", "--mesh", "twelve", "--preset", "cad", "--budget", "3", "--only", "full",
                          "parts2-own", "--out", str(out), "--results", str(results)]) == 0
    full = json.loads((out / "small" / "twelve" / "full.json").read_text())
    parts = json.loads((out / "small" / "twelve" / "parts2-own.json").read_text())
    assert full["parts"] == 1 and parts["parts"] == 2
    for r in (full, parts):
        walls = [s["wall_s"] for s in r["samples"]]
        assert walls == sorted(walls) and r["samples"][0]["iteration"] == 1 and r["machine"] and r["threads"] == 1
        # stopped by its budget: the last iteration began before it ran out
        assert r["iterations"] >= 1 and all(s["aad_deg"] > 0 for s in r["samples"])
    assert subgraph.main(["collect", "--out", str(out)]) == 0
    table = (out / "small.md").read_text()
    assert "| twelve | full | 1 |" in table and "| twelve | parts2-own | 2 |" in table
    assert (out / "small_twelve.png").stat().st_size > 1000


def test_a_mesh_made_large_is_subdivided_fitted_and_tabulated_with_seams_and_memory(results, out, data, monkeypatch):
    from ddmp.io.data import find_mesh
    from ddmp.io.meshfile import load
    from studies.subgraph import common
    monkeypatch.setattr(common, "MADE", {"twelve-x4": ("twelve", 0.2, 1, "loop")})
    monkeypatch.setattr(subgraph, "SEAM_PARTS", 200)
    assert subgraph.main(["large", "--mesh", "twelve-x4", "--preset", "cad", "--budget", "3", "--only", "full",
                          "parts2-own", "--out", str(out), "--results", str(results)]) == 0
    base, gt = load(find_mesh("twelve", "gt")), load(out / "large" / "inputs" / "twelve-x4_gt.obj")
    assert len(gt.F) == 4 * len(base.F) and len(gt.V) == len(base.V) + len(base.F) * 3 // 2     # Loop, once
    for variant in ("full", "parts2-own"):
        r = json.loads((out / "large" / "twelve-x4" / f"{variant}.json").read_text())
        assert r["faces"] == len(gt.F) and r["peak_rss_gb"] > 0.1 and 0 < r["seam_faces"] < len(gt.F)
        assert r["seam_aad_deg"] > 0 and r["interior_aad_deg"] > 0
    assert subgraph.main(["collect", "--out", str(out)]) == 0
    table = (out / "large.md").read_text()
    assert "| twelve-x4 | full | 1 |" in table and "| twelve-x4 | parts2-own | 2 |" in table and "peak memory" in table


def test_a_cad_part_made_large_by_midpoints_keeps_its_vertices_and_its_flat_faces(results, out, data, monkeypatch):
    import numpy as np
    import torch

    from ddmp.io.data import find_mesh
    from ddmp.io.meshfile import load
    from ddmp.mesh import face_normals
    from studies.subgraph import common

    def normals(m):
        return face_normals(torch.as_tensor(np.asarray(m.V)), torch.as_tensor(np.asarray(m.F, dtype=np.int64))).numpy()
    monkeypatch.setattr(common, "MADE", {"twelve-mid": ("twelve", 0.2, 1, "midpoint")})
    noisy, gt = common.inputs("twelve-mid", results, out / "made")
    base = load(find_mesh("twelve", "gt"))
    assert len(gt.F) == 4 * len(base.F) and np.array_equal(np.asarray(gt.V)[:len(base.V)], np.asarray(base.V))
    # each face's four children lie in its plane: the CAD part's sharp edges stay where they were
    parent, children = normals(base), normals(gt).reshape(-1, 4, 3)
    assert np.allclose(children, parent[:, None, :], atol=1e-6)
    assert noisy.n_faces == len(gt.F) and not np.allclose(np.asarray(noisy.V), np.asarray(gt.V))


def test_the_aad_at_a_wall_time_is_the_last_sample_before_it():
    samples = [{"wall_s": 10, "aad_deg": 5.0}, {"wall_s": 20, "aad_deg": 4.0}]
    assert subgraph.at(samples, 5) is None and subgraph.at(samples, 15) == 5.0 and subgraph.at(samples, 20) == 4.0


def test_the_time_to_the_full_fits_result_is_the_first_sample_within_the_target_over_its_whole_wall():
    full = {"samples": [{"wall_s": 100.0, "aad_deg": 7.0}, {"wall_s": 1000.0, "aad_deg": 5.0}]}
    parts = {"samples": [{"wall_s": 100.0, "aad_deg": 6.0}, {"wall_s": 300.0, "aad_deg": 5.09},
                         {"wall_s": 400.0, "aad_deg": 4.9}]}
    assert subgraph.time_to(parts, full) == "300 (0.30)"
    assert subgraph.time_to({"samples": [{"wall_s": 50.0, "aad_deg": 5.2}]}, full) == "never"
    assert subgraph.time_to(full, full) == "1000 (1.00)" and subgraph.time_to(parts, None) == ""


def test_the_ring_sets_each_choice_of_rows_beside_the_full_fit(monkeypatch):
    monkeypatch.setattr(subgraph, "RING", subgraph.RING[:1] + subgraph.RING[2:5])
    table = subgraph.ring(iterations=2)
    assert "| full fit, 40 iterations |" in table and "| 2 random halves of the nodes |" in table
    assert len([line for line in table.splitlines() if line.startswith("| ")]) == 1 + 4


def test_the_barycentric_map_takes_coarse_values_to_each_vertex_closest_point():
    import igl
    import numpy as np

    from ddmp import shapes
    from studies.subgraph.coarse import _rms, _torch_csr, barycentric_map
    V, F = shapes.flanged_ring(12)
    Vc, Fc, _, _ = igl.decimate(V, F.astype(np.int32), F.shape[0] // 4)
    W = barycentric_map(V, Vc, Fc)
    assert np.allclose(np.asarray(W.sum(axis=1)).ravel(), 1) and W.shape == (len(V), len(Vc))
    _, _, closest = igl.point_mesh_squared_distance(V, Vc, Fc)
    assert np.allclose(W @ Vc, closest, atol=1e-9)
    # the coarse mesh's own vertices map to themselves alone, and keep their code's variance
    own = barycentric_map(Vc, Vc, Fc)
    assert np.allclose(own.toarray(), np.eye(len(Vc)))
    assert np.allclose(_rms(_torch_csr(own)), 1)
    assert (_rms(_torch_csr(W)) >= 1 / np.sqrt(3) - 1e-6).all()


def test_coarse_to_fine_fits_both_phases_and_collect_tabulates_them(results, out, data):
    for carry in ("transfer", "base"):
        assert subgraph.main(["coarse", "--mesh", "twelve", "--preset", "cad", "--coarse-faces", "48",
                              "--coarse-iters", "5", "--fine-iters", "5", "--carry", carry, "--out", str(out),
                              "--results", str(results)]) == 0
        r = json.loads((out / "coarse" / "twelve" / f"{carry}-c48-5+5.json").read_text())
        assert [s["phase"] for s in r["samples"]] == ["coarse", "coarse", "switch", "fine"]
        assert r["coarse_faces"] <= 48 < r["faces"] and r["samples"][-1]["iteration"] == 10
    assert subgraph.main(["collect", "--out", str(out)]) == 0
    assert "| twelve | base | " in (out / "coarse.md").read_text()


def test_the_cost_model_reads_the_slope_of_each_fit_and_the_halos_of_a_mesh():
    from ddmp import shapes
    from ddmp.mesh import Transform
    from studies.subgraph.cost import halo_ratio, parameters, seconds_per_round
    samples = [{"iteration": 1, "wall_s": 9.0}] + [{"iteration": i, "wall_s": 2.0 + 1.5 * i} for i in (5, 10, 15)]
    assert abs(seconds_per_round(samples) - 1.5) < 1e-9        # the first sample (set-up) left out
    V, F = shapes.flanged_ring(24)
    V = Transform.fit(V, F).apply(V)
    r2, r4 = halo_ratio(V, F, 2, halo=2), halo_ratio(V, F, 4, halo=2)
    assert 1 < r2 < r4 and halo_ratio(V, F, 4, halo=0) == 1.0
    assert parameters() > 1_000_000


def test_a_clock_without_a_budget_never_stops_the_fit(monkeypatch):
    import time as time_module
    clock = subgraph.Clock(gt=None, budget=0)
    monkeypatch.setattr(time_module, "perf_counter", lambda: clock.start + 1e6)
    clock(2, {"loss": 1.0}, state=None)          # not a sample iteration: no score, and no TimeUp
    timed = subgraph.Clock(gt=None, budget=10)
    monkeypatch.setattr(time_module, "perf_counter", lambda: timed.start + 11)
    try:
        timed(2, {"loss": 1.0}, state=None)
    except subgraph.TimeUp:
        return
    raise AssertionError("a budgeted clock did not stop the fit")


def _killed_at(iteration: int, fit):
    """``fit`` (ddmp.run.loop.fit) that is interrupted after ``iteration``, as a killed process is."""
    def killed(state, hooks=()):
        def kill(it, record, st):
            if it == iteration:
                raise KeyboardInterrupt
        return fit(state, [*hooks, kill])
    return killed


def test_a_study_fit_killed_part_way_continues_from_its_last_sample_to_the_same_curve(results, out, data,
                                                                                      monkeypatch):
    import pytest

    import ddmp.run.loop as loop
    for name in ("full", "parts2-own"):
        monkeypatch.setitem(subgraph.VARIANTS, f"{name}-12", {**subgraph.VARIANTS[name], "iterations": 12})
    real = loop.fit
    killed_at_7 = _killed_at(7, real)
    for variant in ("full-12", "parts2-own-12"):
        whole = subgraph.fit_variant("twelve", variant, "cad", 0, out / "whole", results)
        monkeypatch.setattr(loop, "fit", killed_at_7)
        with pytest.raises(KeyboardInterrupt):
            subgraph.fit_variant("twelve", variant, "cad", 0, out / "cut", results)
        resume = out / "cut" / "small" / "twelve" / f"{variant}.resume.pt"
        assert resume.is_file() and not resume.with_name(f"{variant}.json").exists()
        monkeypatch.setattr(loop, "fit", real)
        again = subgraph.fit_variant("twelve", variant, "cad", 0, out / "cut", results)
        assert not resume.exists() and [s["from_iteration"] for s in again["segments"]] == [0, 5]
        assert again["iterations"] == whole["iterations"] == 12
        # the same fit, bit for bit: every sample's AAD and loss, before the kill and after it
        assert [(s["iteration"], s["aad_deg"], s["loss"]) for s in again["samples"]] == \
               [(s["iteration"], s["aad_deg"], s["loss"]) for s in whole["samples"]]


def test_a_saved_fit_on_parts_is_read_whole_and_by_parts(results, out, data, monkeypatch):
    import pytest

    import ddmp.run.loop as loop
    # a thin halo, so that a part of twelve is not all of it
    monkeypatch.setitem(subgraph.VARIANTS, "parts2-own-12", {**subgraph.VARIANTS["parts2-own"], "part_halo": 2,
                                                             "iterations": 12})
    real = loop.fit
    monkeypatch.setattr(loop, "fit", _killed_at(7, real))
    with pytest.raises(KeyboardInterrupt):
        subgraph.fit_variant("twelve", "parts2-own-12", "cad", 0, out, results)
    monkeypatch.setattr(loop, "fit", real)
    saved = out / "small" / "twelve" / "parts2-own-12.resume.pt"
    assert subgraph.main(["output", "--mesh", "twelve", "--variant", "parts2-own-12", "--state", str(saved),
                          "--preset", "cad", "--out", str(out), "--results", str(results)]) == 0
    (r,) = json.loads((out / "output.json").read_text())
    assert r["round"] == 5 and r["parts"] == 2 and r["seam_faces"] > 0
    # the same weights read two ways: each part's own batch statistics are not the whole mesh's
    assert r["whole_aad_deg"] > 0 and r["parts_aad_deg"] > 0 and r["whole_aad_deg"] != r["parts_aad_deg"]
    assert "| twelve | parts2-own-12 | 5 | 2 |" in (out / "output.md").read_text()
    # a full fit has no parts to read
    with pytest.raises(SystemExit, match="full fit"):
        subgraph.main(["output", "--mesh", "twelve", "--variant", "half-width", "--state", str(saved),
                       "--preset", "cad", "--out", str(out), "--results", str(results)])


def test_fits_in_progress_are_set_side_by_side_at_equal_counts_and_at_the_time_boxed_fits_pace(tmp_path):
    import torch
    # time-boxed: the full fit 10 s an iteration, the part fit 12 s a round
    for variant, per in (("full", 10.0), ("parts50k-own", 12.0)):
        timed = tmp_path / "large" / "m" / f"{variant}.json"
        timed.parent.mkdir(parents=True, exist_ok=True)
        timed.write_text(json.dumps({"samples": [{"iteration": 5, "wall_s": 5 * per}, {"iteration": 10,
                                                                                     "wall_s": 10 * per}]}))
    (tmp_path / "long" / "m").mkdir(parents=True)
    curves = {"full": [(25, 9.0), (50, 8.0), (55, 7.5), (60, 7.0)], "parts50k-own": [(25, 8.5), (50, 7.8)]}
    for variant, curve in curves.items():
        samples = [{"iteration": n, "aad_deg": a, "wall_s": 1e6} for n, a in curve]     # paused: no pace
        torch.save({"samples": samples, "state": {}}, tmp_path / "long" / "m" / f"{variant}.resume.pt")
    rows = [[c.strip() for c in line.split("|")[1:-1]] for line in subgraph.collect_in_progress(tmp_path).splitlines()
            if line.startswith("| m |")]
    by = {(r[1], r[2]): r[3:] for r in rows}
    assert by[("full", "50")] == ["8.00", "500", ""]
    # round 50 took 600 s, the time of full iteration 60; round 25 that of 30 (the last sample before: 25)
    assert by[("parts50k-own", "50")] == ["7.80", "600", "7.00"]
    assert by[("parts50k-own", "25")] == ["8.50", "300", "9.00"]
    assert by[("parts50k-own", "50 (last)")] == ["7.80", "600", "7.00"]
    assert (tmp_path / "long_m_in_progress.png").stat().st_size > 1000
    # a fit with no time-boxed fit to take its pace from is read at equal counts only, and the other
    # has no full fit's wall time to be set beside
    (tmp_path / "large" / "m" / "full.json").unlink()
    (tmp_path / "long_m_in_progress.png").unlink()
    rows = [[c.strip() for c in line.split("|")[1:-1]] for line in subgraph.collect_in_progress(tmp_path).splitlines()
            if line.startswith("| m |")]
    by = {(r[1], r[2]): r[3:] for r in rows}
    assert by[("full", "50")] == ["8.00", "", ""] and by[("full", "60 (last)")] == ["7.00", "", ""]
    assert by[("parts50k-own", "50")] == ["7.80", "600", ""]
    assert not (tmp_path / "long_m_in_progress.png").exists()


def test_a_fit_run_by_several_processes_says_so_beside_its_summed_wall_time():
    one = {"machine": "A"}
    assert subgraph.processes(one) == "1"
    assert subgraph.processes({**one, "segments": [{"machine": "A"}, {"machine": "A"}]}) == "2"
    assert subgraph.processes({**one, "segments": [{"machine": "A"}, {"machine": "B"}, {"machine": "A"}]}) == \
        "3 (2 chips)"
