import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

import ddmp.run.loop
from ddmp import shapes
from ddmp.apps.cli import main
from ddmp.io.meshfile import load, save
from ddmp.run.folder import read_log


def test_denoise_writes_outputs(pair, tmp_path, cli):
    noisy, gt = pair
    code, out, err = cli("denoise", noisy, "--gt", gt, "--iters", 3, "--quiet", "-o", tmp_path / "o")
    assert code == 0
    assert out.startswith("AAD ") and " -> " in out.splitlines()[0]
    metrics = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert metrics["iterations"] == 3 and metrics["preset"] == "non-cad" and len(read_log(tmp_path / "o")) == 3
    assert {"input_aad_deg", "output_aad_deg", "input_ahd", "output_ahd", "wall_time_s", "versions"} <= set(metrics)
    assert load(tmp_path / "o" / "part_noise_ddmp.obj").n_faces == load(noisy).n_faces


def test_out_may_name_the_mesh_file_with_the_run_files_beside_it(pair, tmp_path, cli):
    noisy, _ = pair
    code, out, _ = cli("denoise", noisy, "--iters", 2, "--quiet", "-o", tmp_path / "res.ply")
    assert code == 0 and str(tmp_path / "res.ply") in out
    assert load(tmp_path / "res.ply").n_faces == load(noisy).n_faces          # another format than the input's
    run = tmp_path / "res_run"
    assert sorted(p.name for p in run.iterdir()) == ["config.yaml", "curve.jsonl", "log.jsonl", "metrics.json"]
    (tmp_path / "taken.obj").mkdir()
    code, _, err = cli("denoise", noisy, "--iters", 2, "--quiet", "-o", tmp_path / "taken.obj")
    assert code == 2 and "a folder of that name exists" in err


@pytest.mark.parametrize("device,says", [("mps", "device 'mps' is not supported"),
                                         ("banana", "unknown device 'banana'")])
def test_an_unknown_or_unavailable_device_is_one_line(pair, tmp_path, cli, device, says):
    code, _, err = cli("denoise", pair[0], "--device", device, "--quiet", "-o", tmp_path / "o")
    assert code == 2 and says in err and len(err.strip().splitlines()) == 1


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.strip() == f"ddmp {ddmp.__version__}"


def test_low_memory_flag_sets_the_large_mesh_mode(pair, tmp_path, cli):
    import yaml

    from ddmp.accel.precision import resolve_precision
    from ddmp.config import LOW_MEMORY
    noisy, _ = pair
    config = tmp_path / "c.yaml"
    config.write_text("base: cad\nsaved_precision: fp16\n")
    code, _, _ = cli("denoise", noisy, "--config", config, "--low-memory", "--iters", 2, "--quiet",
                     "-o", tmp_path / "o")
    assert code == 0
    used = yaml.safe_load((tmp_path / "o" / "config.yaml").read_text())
    assert used["base"] == "cad" and used["recompute"] is True and used["saved_precision"] == "bf16"
    # the config keeps what was asked for; the metrics say what it became on this chip
    assert used["precision"] == LOW_MEMORY["precision"] == "auto" and used["fused_norm"] is True
    metrics = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert metrics["precision"] == resolve_precision("auto", "cpu") and np.isfinite(metrics["wall_time_s"])
    assert metrics["precision_requested"] == "auto"
    code, _, _ = cli("denoise", noisy, "--low-memory", "--no-fused-norm", "--iters", 1, "--quiet", "-o", tmp_path / "p")
    assert code == 0 and yaml.safe_load((tmp_path / "p" / "config.yaml").read_text())["fused_norm"] is False


def write_bad(tmp_path, case):
    p = tmp_path / (f"{case}.off" if case == "nan" else f"{case}.obj")
    V, F = shapes.octahedron()
    if case == "empty":
        p.write_text("")
    elif case == "nan":
        p.write_text("OFF\n3 1 0\nnan 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    elif case == "zero_area":
        p.write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 4\n")
    elif case == "non_manifold":
        save(p, np.vstack([V, [[0, 0, 3]]]), np.vstack([F, [[0, 2, 6]]]))
    elif case == "garbled":
        p.write_text("v 1 2\nf 1 2 3\n")
    return p


@pytest.mark.parametrize("case,message", [("missing", "no such file"), ("empty", "empty mesh"),
                                          ("nan", "NaN or infinite"), ("zero_area", "zero-area"),
                                          ("non_manifold", "non-manifold"),
                                          ("garbled", "line 1: a vertex with 2 coordinates")])
def test_bad_input_exit_2_no_output(tmp_path, capfd, case, message):
    bad = write_bad(tmp_path, case)
    out_dir = tmp_path / "out"
    # capfd, not capsys: libigl's own stderr must be folded into the one line too
    code = main([str(a) for a in ("denoise", bad, "--iters", 2, "--quiet", "-o", out_dir)])
    out, err = capfd.readouterr()
    assert code == 2
    assert err.strip().splitlines() == [err.strip()]                  # one line
    assert err.startswith(f"ddmp: error: {bad}: ") and message in err
    assert not out_dir.exists()


def test_gt_with_other_faces(pair, tmp_path, cli):
    noisy, _ = pair
    other = save(tmp_path / "other.obj", *shapes.octahedron())
    code, _, err = cli("denoise", noisy, "--gt", other, "--iters", 2, "--quiet", "-o", tmp_path / "out")
    assert code == 2 and f"{other}: connectivity differs" in err and not (tmp_path / "out").exists()
    code, _, err = cli("eval", noisy, other)
    assert code == 2 and "connectivity differs" in err


def test_nan_during_fit_writes_nothing(pair, tmp_path, cli, monkeypatch):
    noisy, _ = pair
    monkeypatch.setattr(ddmp.method.objective, "consistency_loss", lambda *a: torch.tensor(float("inf")))
    code, _, err = cli("denoise", noisy, "--iters", 3, "--quiet", "-o", tmp_path / "out")
    assert code == 1 and "loss became inf" in err          # a fit that failed: 1, not the usage code 2
    # no mesh, metrics or config; only the log, which says what went wrong
    assert [p.name for p in (tmp_path / "out").iterdir()] == ["log.jsonl"]
    last = json.loads((tmp_path / "out" / "log.jsonl").read_text().splitlines()[-1])
    assert last["iteration"] == 1 and "loss became inf" in last["error"]


def test_bad_config_and_args(pair, tmp_path, cli):
    noisy, _ = pair
    cfg = tmp_path / "c.yaml"
    cfg.write_text("k_typo: 3\n")
    code, _, err = cli("denoise", noisy, "--config", cfg, "--quiet", "-o", tmp_path / "out")
    assert code == 2 and "unknown config field" in err
    code, _, err = cli("denoise", noisy, "--iters", 0, "--quiet", "-o", tmp_path / "out")
    assert code == 2 and "--iters" in err
    with pytest.raises(SystemExit) as exc:
        main(["denoise", str(noisy), "--preset", "fancy"])
    assert exc.value.code == 2
    assert not (tmp_path / "out").exists()


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
def test_cuda_unavailable(pair, tmp_path, cli):
    code, _, err = cli("denoise", pair[0], "--device", "cuda", "--quiet", "-o", tmp_path / "out")
    assert code == 2 and "CUDA is not available" in err


def test_noise_and_eval(pair, tmp_path, cli):
    _, gt = pair
    out = tmp_path / "n.obj"
    code, _, _ = cli("noise", gt, "--level", 0.2, "--seed", 1, "-o", out)
    assert code == 0 and out.exists()
    code, text, _ = cli("eval", out, gt, "--json")
    m = json.loads(text)
    assert code == 0 and m["aad_deg"] > 5 and m["ahd"] > 0
    code, _, err = cli("noise", gt, "--level", -1, "-o", tmp_path / "m.obj")
    assert code == 2 and "noise level" in err and not (tmp_path / "m.obj").exists()


def test_console_entry_point_has_no_traceback(tmp_path):
    r = subprocess.run([sys.executable, "-m", "ddmp", "denoise", str(tmp_path / "nope.obj")],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip() == f"ddmp: error: {tmp_path / 'nope.obj'}: no such file"


def test_a_fit_that_cannot_fit_in_memory_is_refused_before_it_starts(pair, tmp_path, cli, monkeypatch):
    import ddmp.accel.footprint
    noisy, _ = pair
    monkeypatch.setattr(ddmp.accel.footprint, "available_memory_bytes", lambda: 0.5e9)   # below any fit's need
    code, _, err = cli("denoise", noisy, "--iters", 2, "--quiet", "-o", tmp_path / "o")
    assert code == 2 and "GB are available; --low-memory needs about" in err and "--no-memory-check" in err
    assert not (tmp_path / "o" / "metrics.json").exists()
    code, _, err = cli("denoise", noisy, "--iters", 2, "--quiet", "--low-memory", "-o", tmp_path / "o")
    assert code == 2 and "low-memory mode already" in err
    code, _, _ = cli("denoise", noisy, "--iters", 2, "--quiet", "--no-memory-check", "-o", tmp_path / "o")
    assert code == 0 and (tmp_path / "o" / "metrics.json").exists()


def test_available_memory_is_the_least_of_meminfo_and_the_cgroup_limit(tmp_path):
    from ddmp.accel.footprint import available_memory_bytes, estimated_peak_bytes
    meminfo = tmp_path / "meminfo"
    meminfo.write_text("MemTotal:       24000000 kB\nMemAvailable:   20000000 kB\n")
    cg = tmp_path / "cg"
    cg.mkdir()
    assert available_memory_bytes(meminfo, cg) == 20000000 * 1024          # no cgroup files
    (cg / "memory.max").write_text("max\n")
    (cg / "memory.current").write_text("1000\n")
    assert available_memory_bytes(meminfo, cg) == 20000000 * 1024          # no limit set
    (cg / "memory.max").write_text(f"{8 * 2**30}\n")
    assert available_memory_bytes(meminfo, cg) == 8 * 2**30 - 1000         # a container's limit
    assert available_memory_bytes(tmp_path / "none", tmp_path / "none") is None
    n = 1_000_000
    assert estimated_peak_bytes(n) > estimated_peak_bytes(n, True) > estimated_peak_bytes(n, True, "bf16")


def test_out_of_memory_during_the_fit_is_one_line_not_a_traceback(pair, tmp_path, cli, monkeypatch):
    noisy, _ = pair

    def no_memory(state, it):
        raise MemoryError()
    monkeypatch.setattr(ddmp.run.loop, "step", no_memory)
    code, _, err = cli("denoise", noisy, "--iters", 3, "--quiet", "-o", tmp_path / "out")
    assert code == 1 and "out of memory at iteration 0" in err and "--low-memory" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert [p.name for p in (tmp_path / "out").iterdir()] == ["log.jsonl"]


def test_ctrl_c_during_a_fit_exits_130_and_writes_no_mesh(pair, tmp_path, cli, monkeypatch):
    noisy, _ = pair

    def interrupted(state, it):
        raise KeyboardInterrupt
    monkeypatch.setattr(ddmp.run.loop, "step", interrupted)
    code, _, err = cli("denoise", noisy, "--iters", 3, "--quiet", "-o", tmp_path / "out")
    assert code == 130 and err.strip() == "ddmp: interrupted; no mesh was written"
    assert not list((tmp_path / "out").glob("*.obj"))


def test_huge_pages_env_adds_glibcs_tunable_once():
    from ddmp.accel.process import HUGE_PAGES, huge_pages_env
    assert huge_pages_env({}, "madvise")["GLIBC_TUNABLES"] == HUGE_PAGES
    assert huge_pages_env({"GLIBC_TUNABLES": "glibc.malloc.arena_max=2"}, "always")["GLIBC_TUNABLES"] == \
        f"glibc.malloc.arena_max=2:{HUGE_PAGES}"
    assert huge_pages_env({"GLIBC_TUNABLES": HUGE_PAGES}, "madvise") is None       # set already: no loop
    assert huge_pages_env({"DDMP_HUGE_PAGES": "0"}, "madvise") is None             # opted out
    assert huge_pages_env({}, "never") is None and huge_pages_env({}, "") is None   # no THP, or unknown


def test_the_low_memory_command_runs_itself_again_with_huge_pages(pair, tmp_path, cli, monkeypatch):
    """The console entry re-executes itself once for --low-memory (glibc reads the tunable at
    start-up only); the fit records whether it ran with it. Opted out, nothing runs again
    (huge_pages_env, above), so that case runs in this process."""
    from ddmp.accel.process import _thp_mode
    noisy, _ = pair
    env = {k: v for k, v in os.environ.items() if k not in ("GLIBC_TUNABLES", "DDMP_HUGE_PAGES")}
    r = subprocess.run([sys.executable, "-m", "ddmp", "denoise", str(noisy), "--low-memory", "--iters", "1",
                        "--quiet", "-o", str(tmp_path / "on")], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr[-1000:]
    want = _thp_mode() in ("always", "madvise")
    assert json.loads((tmp_path / "on" / "metrics.json").read_text())["huge_pages"] is want
    monkeypatch.delenv("GLIBC_TUNABLES", raising=False)
    monkeypatch.setenv("DDMP_HUGE_PAGES", "0")
    code, _, err = cli("denoise", noisy, "--low-memory", "--iters", 1, "--quiet", "-o", tmp_path / "off")
    assert code == 0, err
    assert json.loads((tmp_path / "off" / "metrics.json").read_text())["huge_pages"] is False


def test_finished_curve_reads_only_a_finished_run_with_its_curve(tmp_path):
    from ddmp.run.folder import finished_curve
    run = tmp_path / "run"
    run.mkdir()
    (run / "curve.jsonl").write_text('{"iteration": 10, "loss": 1.5}\n{"iteration": 20, "loss": 1.0}\n')
    assert finished_curve(run) is None                                  # no metrics.json: not finished
    (run / "metrics.json").write_text('{"iterations": 20}')
    assert finished_curve(run) == [{"iteration": 10, "loss": 1.5}, {"iteration": 20, "loss": 1.0}]
    (run / "curve.jsonl").unlink()
    (run / "log.jsonl").write_text('{"iteration": 1, "loss": 2.0}\n')
    assert finished_curve(run) is None                                  # finished, but no curve kept


def test_a_fit_longer_than_its_presets_measured_stop_says_so(pair, tmp_path, cli):
    """The preset's stop was measured at the preset's own length: a longer --iters with it on gets one
    line saying so; a shorter one, a stop turned off, or a preset without a stop of its own, none."""
    from ddmp.apps.args import length_note
    base = dict(preset="non-cad-hq", config=None, early_stop=None)
    note = length_note({**base, "iterations": 2000})
    assert note.startswith("note: non-cad-hq's stop (whiteness, stop_tol -0.065)") and "1000" in note and "2000" in note
    assert length_note({**base, "iterations": 1000}) is None
    assert length_note({**base, "iterations": None}) is None
    assert length_note({**base, "iterations": 2000, "early_stop": False}) is None
    assert length_note({**base, "preset": "cad", "iterations": 5000, "early_stop": True}) is None
    # a config file's own length counts, and the line reaches the user
    (tmp_path / "short.yaml").write_text("base: non-cad-hq\niterations: 5\n")
    code, _, err = cli("denoise", pair[0], "--config", tmp_path / "short.yaml", "--iters", 8, "--quiet",
                       "-o", tmp_path / "o")
    assert code == 0, err
    assert "note: non-cad-hq's stop (whiteness, stop_tol -0.065) was measured at its own 5 iterations; at 8" in err
    code, _, err = cli("denoise", pair[0], "--config", tmp_path / "short.yaml", "--quiet", "-o", tmp_path / "p")
    assert code == 0 and "note:" not in err


def test_a_refit_writes_both_fits_curves_and_leaves_no_checkpoint(pair, tmp_path, cli):
    noisy, gt = pair
    config = tmp_path / "refit.yaml"
    config.write_text("base: cad\nholdout: 0.1\nstop_rule: validation\nholdout_refit: true\nstop_window: 30\n"
                      "bnf_warmup: 20\n")
    code, out, _ = cli("denoise", noisy, "--gt", gt, "--config", config, "--iters", 150, "--checkpoint-every", 20,
                       "--quiet", "-o", tmp_path / "o")
    assert code == 0, out
    folder = tmp_path / "o"
    metrics = json.loads((folder / "metrics.json").read_text())
    length = metrics["holdout_fit"]["returned_iteration"]
    assert len(read_log(folder)) == metrics["iterations_run"] == length
    assert len(read_log(folder / "log.holdout.jsonl")) == metrics["holdout_fit"]["iterations_run"]
    assert (folder / "holdout_curve.jsonl").is_file() and "stopped: held-out error" in out
    assert f"{length} of 150 iterations after {metrics['holdout_fit']['iterations_run']} of the hold-out fit" in out
    assert not list(folder.glob("*.pt"))
