"""`ddmp batch`, `ddmp tune` and the table runner on a local Ray instance (tiny meshes, few iterations)."""
import csv
import json
import os

import pytest
import yaml

from ddmp import shapes
from ddmp.io.meshfile import save
from ddmp.noise import gaussian_noise

ray = pytest.importorskip("ray", reason="Ray is not installed: pip install 'ddmp[ray]' (make test installs it)")


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    from ddmp.apps.batch import init_ray
    init_ray(num_cpus=2)
    yield
    ray.shutdown()


def _pair(folder, name, segments=12, level=0.3, gt=True):
    V, F = shapes.flanged_ring(segments)
    save(folder / f"{name}_noise.obj", gaussian_noise(V, F, level, seed=1), F)
    if gt:
        save(folder / f"{name}_gt.obj", V, F)




def test_batch_reports_the_broken_mesh_and_finishes_the_others(tmp_path, cli):
    src, out = tmp_path / "meshes", tmp_path / "out"
    src.mkdir()
    _pair(src, "a")
    _pair(src, "b", gt=False)
    (src / "broken_noise.obj").write_text("v 0 0 0\nf 1 2 3\n")
    code, stdout, _ = cli("batch", src, "-o", out, "--iters", 2, "--cpus-per-run", 1, "--quiet")
    assert code == 1                                         # one mesh failed
    assert "2 of 3 meshes done" in stdout
    assert "broken: error: InputError:" in stdout and "refers to no vertex" in stdout
    rows = {r["name"]: r for r in csv.DictReader((out / "batch.csv").open())}
    assert set(rows) == {"a", "b", "broken"}
    assert rows["a"]["status"] == rows["b"]["status"] == "ok" and rows["broken"]["status"] == "error"
    assert float(rows["a"]["output_aad_deg"]) > 0 and rows["b"]["output_aad_deg"] == ""   # b has no ground truth
    assert (out / "a" / "a_noise_ddmp.obj").is_file() and not (out / "broken").exists()

    # a second run skips the complete results and retries only the failure
    stamp = os.stat(out / "a" / "metrics.json").st_mtime_ns
    code, stdout, _ = cli("batch", src, "-o", out, "--iters", 2, "--cpus-per-run", 1, "--quiet")
    assert code == 1 and "a: AAD" in stdout and "(already complete)" in stdout
    assert os.stat(out / "a" / "metrics.json").st_mtime_ns == stamp
    rows = {r["name"]: r for r in csv.DictReader((out / "batch.csv").open())}
    assert rows["a"]["status"] == "done" and rows["broken"]["status"] == "error"

    # other iterations: not the same result, so it runs again
    code, stdout, _ = cli("batch", src, "-o", out, "--iters", 3, "--cpus-per-run", 1, "--quiet")
    assert "(already complete)" not in stdout
    assert os.stat(out / "a" / "metrics.json").st_mtime_ns != stamp


def test_batch_longer_than_its_presets_measured_stop_says_so(tmp_path, cli):
    src = tmp_path / "meshes"
    src.mkdir()
    _pair(src, "a", segments=8)
    (tmp_path / "short.yaml").write_text("base: non-cad-hq\niterations: 1\n")
    code, stdout, err = cli("batch", src, "-o", tmp_path / "out", "--config", tmp_path / "short.yaml", "--iters", 2,
                            "--cpus-per-run", 1, "--quiet")
    assert code == 0 and "1 of 1 meshes done" in stdout
    assert "note: non-cad-hq's stop (whiteness, stop_tol -0.065) was measured at its own 1 iterations; at 2" in err


def test_batch_runs_the_subgraph_mode_from_a_config(tmp_path, cli):
    src, out = tmp_path / "meshes", tmp_path / "out"
    src.mkdir()
    _pair(src, "a", segments=16)
    (tmp_path / "parts.yaml").write_text("base: cad\npart_faces: 130\npart_halo: 4\n")
    code, stdout, _ = cli("batch", src, "-o", out, "--config", tmp_path / "parts.yaml", "--iters", 3,
                          "--cpus-per-run", 1, "--quiet")
    assert code == 0 and "1 of 1 meshes done" in stdout
    metrics = json.loads((out / "a" / "metrics.json").read_text())
    assert metrics["parts"] == 2 and metrics["iterations_run"] == 3


def test_batch_of_an_empty_folder_is_a_clear_error(tmp_path, cli):
    code, _, err = cli("batch", tmp_path, "--quiet")
    assert code == 2 and "no *_noise.<obj|off|ply|stl> meshes" in err


def test_tune_writes_a_preset_that_denoise_accepts(tmp_path, cli, monkeypatch):
    from ddmp.config import load_config
    _pair(tmp_path, "v1", segments=12)
    _pair(tmp_path, "v2", segments=10, level=0.2)
    preset = tmp_path / "best.yaml"
    monkeypatch.chdir(tmp_path)               # relative paths: trials run in folders of their own
    code, out, err = cli("tune", "v1_noise.obj", "v2_noise.obj,v2_gt.obj",
                         "--preset", "cad", "--trials", 4, "--iters", 2, "-o", preset, "--quiet")
    assert code == 0, err
    assert "best of 4 trials" in out
    cfg = load_config(None, preset)
    assert cfg.preset == "cad" and cfg.iterations == 1000 and cfg.bnf_warmup == 100   # the preset's other fields
    assert 0.5 <= cfg.k_pos <= 10 and 0.2 <= cfg.k_con <= 5 and 1 <= cfg.bnf_iterations <= 5
    trials = list(csv.DictReader(preset.with_suffix(".trials.csv").open()))
    assert len(trials) == 4
    preset_row = [t for t in trials if t["trial"] == "preset"]
    assert len(preset_row) == 1                            # the preset's own weights are trial 1
    assert float(preset_row[0]["k_con"]) == 2.0 and int(preset_row[0]["bnf_iterations"]) == 5   # cad: 3,0,3,4,2 / 5
    best = min(float(t["mean_aad"]) for t in trials if t["status"] == "complete")
    assert f"mean AAD {best:.3f} deg" in out
    assert yaml.safe_load(preset.read_text())["k_pos"] == cfg.k_pos
    # the preset is a config for denoise
    code, out, err = cli("denoise", tmp_path / "v1_noise.obj", "--config", preset, "--iters", 1, "--quiet",
                         "-o", tmp_path / "d")
    assert code == 0, err


def test_tune_needs_a_ground_truth(tmp_path, cli):
    _pair(tmp_path, "x", gt=False)
    code, _, err = cli("tune", tmp_path / "x_noise.obj", "-o", tmp_path / "b.yaml")
    assert code == 2 and "tuning needs a ground truth" in err


def test_table_rows_run_as_ray_tasks(tmp_path, capsys):
    """`python -m experiments.run --ray --configs FOLDER` runs those rows as Ray tasks and builds
    the table from them (`make table1 RAY=1`)."""
    import shutil
    from pathlib import Path

    from ddmp.errors import InputError
    from ddmp.io.data import find_mesh
    try:
        find_mesh("part-lp", "gt")
    except InputError as exc:
        pytest.skip(f"needs the paper's meshes: {exc}")
    rows = tmp_path / "rows"
    rows.mkdir()
    shutil.copy(Path(__file__).parents[1] / "experiments" / "configs" / "table1" / "part-lp__ddmp.yaml", rows)
    results = tmp_path / "results"
    from experiments.run import main as run_table
    code = run_table(["--table", "1", "--configs", str(rows), "--ray", "--iters", "2", "--cpus-per-run", "1",
                      "--quiet", "--results", str(results)])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "table 1 part-lp / DDMP: AAD" in out
    metrics = results / "runs" / "part-lp" / "ddmp-it2" / "metrics.json"
    assert metrics.is_file()
    table = (results / "table1.md").read_text()
    assert "| part-lp | DDMP |" in table and "quick run" in table


def test_error_text_digs_out_the_cause():
    from ddmp.apps.batch import error_text
    from ddmp.errors import InputError

    class WrappedError(Exception):                     # what Ray raises around a task's exception
        cause = InputError("x.obj: no such file")
    assert error_text(WrappedError("\x1b[36mray::ImplicitFunc.train()\x1b[39m (pid=1)\n  raise ...")) == \
        "InputError: x.obj: no such file"
    assert error_text(ValueError("first\nlast line")) == "ValueError: last line"


def test_batch_refuses_gpus_the_cluster_does_not_have(tmp_path, cli):
    """Ray would wait forever for a GPU that is not there; say so instead."""
    src = tmp_path / "m"
    src.mkdir()
    _pair(src, "a")
    code, _, err = cli("batch", src, "--gpus-per-run", 0.5, "--quiet", "-o", tmp_path / "o")
    assert code == 2 and "asks for 0.5 GPU(s) but the Ray cluster has 0" in err


def test_tune_searches_the_weight_of_every_error_term(monkeypatch):
    """A registered term is searched with the paper's five: the space is read from the registry."""
    from ddmp.apps import tune
    from ddmp.method import objective
    objective.register_term("toy", lambda x, n, p, c: x.sum() * 0, objective.POSNET)
    try:
        space = tune.search_space()
    finally:
        objective.unregister_term("toy")
    assert set(space) == {"k_pos", "k_lap", "k_nrm", "k_bnf", "k_con", "k_toy", "bnf_iterations"}
    assert space["k_toy"].lower == tune.DEFAULT_RANGE[0] and space["k_toy"].upper == tune.DEFAULT_RANGE[1]
