"""bench.bench runs end to end on a tiny mesh and writes what it says (no timing is asserted)."""
import json
import os
from pathlib import Path

import pytest

from bench import bench
from ddmp.config import load_config

ROOT = Path(__file__).resolve().parent.parent


def test_layer_shapes_are_both_networks_layers():
    cfg = load_config("cad")
    shapes = bench.layer_shapes(10, 20, cfg, head=True)
    assert len(shapes) == 2 * (len(cfg.widths) + 2)
    assert shapes[0] == (10, cfg.code_dim, 32) and shapes[13] == (10, 16, 3)       # PosNet: code in, 3 out
    assert shapes[14] == (20, 7, 32) and shapes[-1] == (20, 16, 3)                 # NormNet: 7 features in
    assert len(bench.layer_shapes(10, 20, cfg, head=False)) == 2 * len(cfg.widths)


def test_bench_writes_json_and_table_with_its_command(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)                          # the per-size subprocess runs `-m bench.bench`
    out = tmp_path / "r.json"
    args = ["--faces", "300", "--iters", "1", "--threads", "1", "--out", str(out)]
    assert bench.main(args) == 0
    result = json.loads(out.read_text())
    (row,) = result["rows"]
    assert row["faces"] >= 300 and row["threads"] == 1
    # the mesh is the procedural ring of about that size (closed, genus 1: V = F / 2)
    assert 2 * row["vertices"] == row["faces"] and row["iterations_timed"] == 1
    # every part of an iteration is timed, and with one timed iteration the whole spans its parts
    # (no ratio of timings between runs is asserted: a busy machine moves them)
    it = row["iteration_s"]
    parts = ("posnet_forward", "normnet_forward", "losses", "backward", "optimizer_step")
    assert set(it) == {*parts, "iteration"} and all(it[k] > 0 for k in parts), it
    assert it["iteration"] >= sum(it[k] for k in parts) - 5e-4            # 4-digit rounding of each
    assert all(v > 0 for v in row["stages_s"].values())
    # the ratios are what they say, of the numbers beside them
    assert row["ratio_to_floor"] == pytest.approx(it["iteration"] / row["floor_s"], abs=2e-3)
    assert row["ratio_bound_unfused"] == pytest.approx((row["floor_s"] + row["traffic_floor_s"]) / row["floor_s"],
                                                       abs=2e-3)
    # no implementation can be faster than the dense GEMM floor plus the least traffic on top of it
    assert row["floor_s"] > 0 and row["traffic_floor_s"] > 0 and row["ratio_bound_unfused"] > 1
    table = out.with_suffix(".md").read_text()
    assert f"python -m bench.bench {' '.join(args)}" in table and f"({os.cpu_count()} CPUs" in table
    assert f"| {row['faces']} |" in table


def test_scale_exponent_is_the_log_log_slope():
    from bench import scale
    rows = [{"faces": f, "peak_rss_mb": 100.0 * f ** 0.5,
             "seconds": {k: 1e-3 * f ** (2.0 if k == "ahd" else 1.0) for k in scale.STAGES}} for f in (10, 100, 1000)]
    a = scale.exponents(rows)
    assert a["iteration"] == 1.0 and a["ahd"] == 2.0 and a["peak_rss_mb"] == 0.5


def test_scale_runs_end_to_end(tmp_path, monkeypatch):
    import json

    from bench import scale
    monkeypatch.chdir(ROOT)                          # the per-size subprocess runs `-m bench.scale`
    out = tmp_path / "s.json"
    assert scale.main(["--faces", "400", "800", "--iters", "1", "--threads", "1", "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    faces = [r["faces"] for r in result["rows"]]
    assert faces == sorted(faces) and len(faces) == 2
    assert set(result["rows"][0]["seconds"]) == set(scale.STAGES) and result["rows"][0]["peak_rss_mb"] > 100
    assert "exponent a" in out.with_suffix(".md").read_text() and "low_memory" in result["exponents"]


def test_cpu_model_tells_the_chips_with_and_without_amx_apart(monkeypatch):
    """Both Xeons of these machines report one model name; the record must still say which ran."""
    import ddmp.runtime
    if not Path("/proc/cpuinfo").is_file():
        pytest.skip("no /proc/cpuinfo: the model name is unknown")
    seen = {}
    for flags, unit in ((("avx2", "avx512f", "avx512_bf16", "amx_bf16"), "[AMX-BF16]"),
                        (("avx2", "avx512f", "avx512_bf16"), "[AVX512-BF16, no AMX]"),
                        (("avx2", "avx512f"), "[AVX-512, no AMX]"), (("avx2",), "[AVX2]")):
        monkeypatch.setattr(ddmp.runtime, "cpu_flags", lambda flags=flags: frozenset(flags))
        seen[unit] = ddmp.runtime.cpu_model()
        assert seen[unit].endswith(" " + unit)
    assert len({name.rsplit(" [", 1)[0] for name in seen.values()}) == 1


def test_the_kernel_bench_switches_what_the_engine_runs():
    """bench.kernels times a step with a lever on against one with it off: the fused norm must be
    on in one and off in the other (it rounds otherwise, so the first losses differ in their bits)."""
    import torch

    from bench.kernels import switches
    from ddmp import Mesh, shapes
    from ddmp.accel import fused_norm
    from ddmp.run.entry import build_fit
    from ddmp.run.loop import step
    if not fused_norm.available():
        pytest.skip("the fused norm did not build here")
    V, F = shapes.flanged_ring(12)
    losses = {}
    for name in ("compiled", "torch"):
        state = build_fit(Mesh(V, F, "ring"), load_config("cad"), torch.device("cpu"))
        with switches(state, "fused_norm")[name]():
            assert state.engine.fused_norm is (name == "compiled")
            losses[name] = step(state, 0)[0].item()
        assert state.engine.fused_norm is False                    # the config's own setting again
    assert losses["compiled"] != losses["torch"] and losses["compiled"] == pytest.approx(losses["torch"], rel=1e-5)


def test_per_100k_times_a_user_run_and_scales_it_to_100k_faces(tmp_path, monkeypatch):
    from bench import per_100k
    monkeypatch.setitem(per_100k.KINDS, "cad", ("procedural:8", "cad", []))
    out = tmp_path / "per_100k.json"
    assert per_100k.main(["--iters", "2", "--threads", "1", "--only", "cad", "--out", str(out)]) == 0
    (row,) = json.loads(out.read_text())
    assert row["iterations"] == 2 and row["threads"] == 1 and row["faces"] > 0
    assert row["s_per_iteration_per_100k"] == pytest.approx(row["s_per_iteration"] * 1e5 / row["faces"], rel=1e-2)
    assert row["peak_rss_mb"] > 50 and row["machine"]
    assert "ddmp denoise part_noise.obj --preset cad --iters 2" in row["command"]
    assert "| cad |" in out.with_suffix(".md").read_text()
    # a rerun of one part merges into what is there, by kind and threads
    monkeypatch.setitem(per_100k.KINDS, "organic", ("procedural:6", "non-cad", []))
    assert per_100k.main(["--iters", "1", "--threads", "1", "--only", "organic", "--out", str(out)]) == 0
    assert [(r["kind"], r["iterations"]) for r in json.loads(out.read_text())] == [("organic", 1), ("cad", 2)]
