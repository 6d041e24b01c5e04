"""How each stage of a run grows with the mesh: load, set-up, s/iteration, peak memory, evaluation.

    python -m bench.scale [--faces 50000 100000 250000 500000 1000000] [--iters 2] [--threads 2]
                          [--mode low_memory|low_memory_fp16|low_memory_bf16|default]
                          [--precision fp32|bf16] [--device cpu|cuda] [--out bench/results/scale.json]

For each size, a fresh subprocess makes the procedural part with about that many faces
(``bench.bench.ring_for``) and its Gaussian-noise copy (0.3 mean edge lengths), writes both as
OBJ, and times

* ``load``: reading and checking the noisy file (``ddmp.io.meshfile.load``: parse, validate, weld);
* ``input``: ``ddmp.io.cleanup.clean_input`` (weld, compact) and the normalizing transform;
* ``smoothing``: the base shape S(x) of the real-scan preset (30 uniform Laplacian steps);
* ``graphs``: both dual graphs with their GCN and mean operators;
* ``iteration``: seconds per iteration of ``ddmp.denoise`` with the real-scan preset (the mean over
  ``--iters`` iterations, the first included);
* ``aad``, ``ahd``: the two scores of the output against the ground truth;

and the process's peak RSS. Each figure's growth exponent ``a`` in ``figure ~ faces^a`` is a
least-squares fit over the sizes run (``bench/results/scale.md``); a stage near 1 is linear. The load
average is recorded before and after each size, since the machine is shared.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

STAGES = ("load", "input", "smoothing", "graphs", "iteration", "aad", "ahd")
MODES = ("low_memory", "low_memory_fp16", "low_memory_bf16", "default")


def run_one(faces: int, iters: int, mode: str, precision: str = "fp32", device: str = "cpu") -> dict:
    import numpy as np
    import torch

    from ddmp.config import load_config
    from ddmp.io.cleanup import clean_input
    from ddmp.io.meshfile import load, save
    from ddmp.mesh import Mesh, Transform
    from ddmp.method.graphs import face_graph, vertex_graph
    from ddmp.method.smoothing import smooth
    from ddmp.metrics import aad, ahd
    from ddmp.noise import gaussian_noise
    from ddmp.run.entry import denoise

    from .bench import ring_for

    V, F = ring_for(faces)
    rec = {"faces": int(F.shape[0]), "vertices": int(V.shape[0]), "mode": mode, "precision": precision,
           "device": device, "iterations": iters,
           "threads": torch.get_num_threads(), "load_before": os.getloadavg()[0]}
    t = {}
    with tempfile.TemporaryDirectory() as tmp:
        noisy_path = save(Path(tmp) / "noisy.obj", gaussian_noise(V, F, 0.3, seed=0), F)
        start = time.perf_counter()
        noisy = load(noisy_path)
        t["load"] = time.perf_counter() - start
    gt = Mesh(V, F, "gt")
    cfg = load_config("real-scan", iterations=iters, recompute=mode.startswith("low_memory"),
                      saved_precision=mode.split("_")[-1] if mode.endswith(("fp16", "bf16")) else "fp32",
                      precision=precision)
    start = time.perf_counter()
    work, _ = clean_input(noisy)
    transform = Transform.fit(work.V, work.F)
    Vn = transform.apply(work.V)
    t["input"] = time.perf_counter() - start
    start = time.perf_counter()
    smooth(Vn, work.F, cfg.smoothing, cfg.smoothing_iterations)
    t["smoothing"] = time.perf_counter() - start
    start = time.perf_counter()
    vertex_graph(work.F, work.n_vertices), face_graph(work.F)
    t["graphs"] = time.perf_counter() - start
    result = denoise(noisy, config=cfg, device=device)
    if device.startswith("cuda"):
        rec["cuda_peak_mb"] = round(torch.cuda.max_memory_allocated() / 2**20, 1)
    t["iteration"] = result.metrics["s_per_iteration"]
    rec["fit_setup_s"] = result.metrics["setup_time_s"]
    start = time.perf_counter()
    aad(result.mesh.V, gt.V, gt.F)
    t["aad"] = time.perf_counter() - start
    start = time.perf_counter()
    ahd(result.mesh.V, result.mesh.F, gt.V, gt.F)
    t["ahd"] = time.perf_counter() - start
    rec["seconds"] = {k: round(v, 4) for k, v in t.items()}
    rec["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    rec["load_after"] = os.getloadavg()[0]
    assert np.isfinite(result.mesh.V).all()
    return rec


def exponents(rows: list) -> dict:
    """``figure ~ faces^a``: the least-squares slope of log(figure) on log(faces), per figure."""
    import numpy as np
    if len(rows) < 2:
        return {}
    x = np.log([r["faces"] for r in rows])
    out = {}
    for k in (*STAGES, "peak_rss_mb"):
        y = [r["peak_rss_mb"] if k == "peak_rss_mb" else r["seconds"][k] for r in rows]
        if min(y) > 0:
            out[k] = round(float(np.polyfit(x, np.log(y), 1)[0]), 2)
    return out


def table(rows: list, slopes: dict) -> str:
    from ddmp.io.files import markdown_table
    cuda = any("cuda_peak_mb" in r for r in rows)
    head = ["faces", "mode", *(f"{k} s" if k != "iteration" else "s/iteration" for k in STAGES), "peak RSS MB",
            *(["CUDA peak MB"] if cuda else []), "load before/after"]
    cells = [[f"{r['faces']:,}", _key(r), *(r["seconds"][k] for k in STAGES), r["peak_rss_mb"],
              *([r.get("cuda_peak_mb", "")] if cuda else []), f"{r['load_before']:.2f}/{r['load_after']:.2f}"]
             for r in rows]
    if slopes:
        cells.append(["exponent a", "", *(slopes.get(k, "") for k in STAGES), slopes.get("peak_rss_mb", ""),
                      *([""] if cuda else []), ""])
    return markdown_table(head, cells)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--faces", type=int, nargs="+", default=[50000, 100000, 250000, 500000, 1000000])
    ap.add_argument("--iters", type=int, default=2)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--mode", choices=MODES, default="low_memory",
                    help="low_memory: checkpointing; _fp16/_bf16: its saved block inputs in that precision")
    ap.add_argument("--precision", choices=("fp32", "bf16"), default="fp32",
                    help="compute precision of the fit (bf16: autocast; pays on CPUs with AMX-BF16)")
    ap.add_argument("--device", default="cpu", help="cpu or cuda[:N]")
    ap.add_argument("--out", default="bench/results/scale.json")
    ap.add_argument("--one", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    import torch
    torch.set_num_threads(args.threads)
    if args.one:
        print(json.dumps(run_one(args.one, args.iters, args.mode, args.precision, args.device)))
        return 0
    out = Path(args.out)
    previous = json.loads(out.read_text())["rows"] if out.is_file() else []
    rows = list(previous)
    for faces in args.faces:
        cmd = [sys.executable, "-m", "bench.scale", "--one", str(faces), "--iters", str(args.iters),
               "--threads", str(args.threads), "--mode", args.mode, "--precision", args.precision,
               "--device", args.device]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode:
            # out of memory, as a rule: a larger mesh would not fit either
            print(f"{faces} faces: failed ({done.stderr.strip().splitlines()[-1] if done.stderr else done.returncode});"
                  " larger sizes skipped", file=sys.stderr)
            break
        row = json.loads(done.stdout.strip().splitlines()[-1])
        rows = [r for r in rows if _key(r) != _key(row) or r["faces"] != row["faces"]] + [row]
        print(f"{row['faces']} faces: {row['seconds']['iteration']} s/iteration, {row['peak_rss_mb']} MB",
              file=sys.stderr)
        _write(out, rows, argv)                     # each finished size is kept, even if a later one is killed
    return 0


def _key(row: dict) -> str:
    """The series a row belongs to: its mode, and its compute precision where that is not fp32."""
    precision, device = row.get("precision", "fp32"), row.get("device", "cpu")
    key = row["mode"] if precision == "fp32" else f"{row['mode']} + {precision} compute"
    return key if device == "cpu" else f"{key} on {device}"


def _write(out: Path, rows: list, argv) -> None:
    import platform

    from ddmp.io.files import write_text_atomic
    from ddmp.runtime import cpu_model
    rows = sorted(rows, key=lambda r: (_key(r), r["faces"]))
    by_mode = {m: [r for r in rows if _key(r) == m] for m in sorted({_key(r) for r in rows})}
    slopes = {m: exponents(rs) for m, rs in by_mode.items()}
    from ddmp.accel.precision import has_fast_bf16
    result = {"machine": {"cpu": cpu_model(), "cpus": os.cpu_count(), "platform": platform.platform(),
                          "fast_bf16": has_fast_bf16("cpu")},
              "date": time.strftime("%Y-%m-%d %H:%M:%S"), "rows": rows, "exponents": slopes}
    write_text_atomic(out, json.dumps(result, indent=1) + "\n")
    text = (f"`python -m bench.scale {' '.join(argv if argv is not None else sys.argv[1:])}`, {result['date']}, "
            f"{result['machine']['cpu']} ({result['machine']['cpus']} CPUs, "
            f"{'with' if result['machine']['fast_bf16'] else 'without'} AMX-BF16)\n\n")
    for m, rs in by_mode.items():
        text += f"### {m}\n\n" + table(rs, slopes[m]) + "\n"
    write_text_atomic(out.with_suffix(".md"), text)


if __name__ == "__main__":
    sys.exit(main())
