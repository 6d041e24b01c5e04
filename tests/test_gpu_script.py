"""gpu/run_all.sh, rehearsed on the CPU with tiny sizes: its calls stay in step with the command
line, every stage writes what it measured into $OUT, and what comes back is at most 8 files.

The rehearsal gives every stage a time box far beyond what it needs (``STAGE_S``), so that a busy
machine cannot stop one; the time box itself is tested apart, with boxes no stage can finish in."""
import json
import os
import subprocess
import sys
import tarfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_gpu_script_runs_every_stage_and_brings_back_few_files(tmp_path):
    from ddmp import shapes
    from ddmp.io.meshfile import save
    from ddmp.noise import gaussian_noise
    V, F = shapes.flanged_ring(8)
    save(tmp_path / "data" / "fandisk" / "fandisk_gt.obj", V, F)
    save(tmp_path / "data" / "fandisk" / "fandisk_noise.obj", gaussian_noise(V, F, 0.3, seed=0), F)
    out = tmp_path / "out"
    env = {**os.environ, "DEVICE": "cpu", "ITERS": "1", "TOTAL_S": "7200", "STAGE_S": "3600", "BENCH_FACES": "1000",
           "FIT_START": "1000", "FIT_MAX": "2000", "TABLES": "1", "ROW_MESH": "fandisk", "DATA": str(tmp_path / "data"),
           "OUT": str(out), "RESULTS": str(tmp_path / "results"), "PY": sys.executable, "OMP_NUM_THREADS": "1"}
    r = subprocess.run(["bash", "gpu/run_all.sh"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=3600)
    assert r.returncode == 0, r.stderr[-2000:]
    log = (out / "run_all.log").read_text()
    assert "done in" in log and "skipped" not in log and "stopped at its time box" not in log, log[-2000:]
    files = sorted(p.name for p in out.iterdir())
    assert files == ["bench_cpu.json", "fandisk_cad-fast.json", "fandisk_cad.json", "largest.json", "run_all.log",
                     "runs.tgz"], files
    for preset in ("cad", "cad-fast"):
        m = json.loads((out / f"fandisk_{preset}.json").read_text())
        assert m["preset"] == preset and m["iterations"] == 1 and "output_aad_deg" in m
    assert [row["faces"] >= 1000 for row in json.loads((out / "largest.json").read_text())] == [True, True]
    assert json.loads((out / "bench_cpu.json").read_text())["rows"][0]["faces"] >= 1000
    with tarfile.open(out / "runs.tgz") as tar:
        names = tar.getnames()
    assert "runs/fandisk/ddmp-it1/metrics.json" in names and "table1.md" in names
    assert "quality/fandisk/cosine-ema-it1-s1/metrics.json" in names


def test_a_stage_past_its_time_box_is_stopped_and_the_script_goes_on(tmp_path):
    """With 5-second boxes (the least the script gives a stage) and the stages' own sizes (1000
    iterations, 20k faces, 1M faces), every stage is stopped, says so in the log, and the script
    still ends with its log and exits 0: more load only stops them sooner."""
    from ddmp import shapes
    from ddmp.io.meshfile import save
    V, F = shapes.flanged_ring(8)
    for kind in ("gt", "noise"):
        save(tmp_path / "data" / "fandisk" / f"fandisk_{kind}.obj", V, F)
    env = {**os.environ, "DEVICE": "cpu", "TOTAL_S": "600", "STAGE_S": "5", "TABLES": "1", "ROW_MESH": "fandisk",
           "DATA": str(tmp_path / "data"), "OUT": str(tmp_path / "out"), "RESULTS": str(tmp_path / "results"),
           "PY": sys.executable, "OMP_NUM_THREADS": "1"}
    r = subprocess.run(["bash", "gpu/run_all.sh"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    log = (tmp_path / "out" / "run_all.log").read_text()
    stages = ("fandisk, cad,", "fandisk, cad-fast,", "benchmark", "largest procedural mesh", "table 1 rows",
              "quality presets")
    for name in stages:
        assert any(name in line and "(at most 5 s)" in line for line in log.splitlines()), name
    assert log.count("stopped at its time box") == len(stages), log[-2000:]
    assert "done in" in log
