"""Whole fitting iterations with one of the compiled kernels against torch's own operators.

    python -m bench.kernels [--lever propagation|fused_norm] [--faces 20000] [--precision fp32 bf16]
                            [--rounds 8] [--threads 1] [--preset cad] [--low-memory]
                            [--out bench/results/kernels_20k.json]

The levers: ``propagation``, the CSR kernel against torch's sparse product (switched off with
:func:`ddmp.accel.propagation.torch_only`; the same bits either way, tests/test_propagation.py), and
``fused_norm``, batch norm + LeakyReLU as one operator (:mod:`ddmp.accel.fused_norm`) against torch's two
(the same formula, another rounding, so the two halves of the fit drift apart by rounding; the
time of a step does not depend on it). One process per precision; the two paths alternate step by
step on one fit (:func:`ddmp.run.loop.step`), so that both see the same load; the times are medians
over ``--rounds`` steps each, after two warm-up steps each. ``compiled`` is the kernel's path,
``torch`` torch's.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import subprocess
import sys
import time


def switches(state, lever: str) -> dict:
    """``{"compiled": context, "torch": context}``: a step in the one runs the lever's kernel, in the other not."""
    from ddmp.accel import propagation
    if lever == "propagation":
        return {"compiled": contextlib.nullcontext, "torch": propagation.torch_only}
    engine = state.engine                  # the fused norm is the engine's choice, not the networks'

    @contextlib.contextmanager
    def fused(flag: bool):
        engine.fused_norm = flag
        try:
            yield
        finally:
            engine.fused_norm = state.config.fused_norm
    return {"compiled": lambda: fused(True), "torch": lambda: fused(False)}


def run_one(faces: int, precision: str, rounds: int, preset: str, low_memory: bool,
            lever: str = "propagation") -> dict:
    import torch

    from bench.bench import ring_for
    from ddmp import Mesh
    from ddmp.accel import fused_norm, propagation
    from ddmp.accel.process import huge_pages_on, release_freed_memory_promptly
    from ddmp.config import load_config
    from ddmp.run.entry import build_fit
    from ddmp.run.loop import step
    from ddmp.runtime import cpu_model

    V, F = ring_for(faces)
    cfg = load_config(preset, precision=precision, recompute=low_memory)
    if low_memory:
        release_freed_memory_promptly()
    state = build_fit(Mesh(V, F, "ring"), cfg, torch.device("cpu"))
    t = time.perf_counter()
    kernel = propagation.status() if lever == "propagation" else \
        ("compiled" if fused_norm.available() else "torch")
    rec = {"lever": lever, "faces": int(F.shape[0]), "precision": precision, "preset": preset, "low_memory": low_memory,
           "threads": torch.get_num_threads(), "cpu": cpu_model(), "kernel": kernel,
           "kernel_load_s": round(time.perf_counter() - t, 3), "huge_pages": huge_pages_on(),
           "load_before": os.getloadavg()}
    times = {"compiled": [], "torch": []}
    for i in range(2 * (rounds + 2)):
        name = "compiled" if i % 2 == 0 else "torch"
        with switches(state, lever)[name]():
            t = time.perf_counter()
            step(state, 200).tolist()
            if i >= 4:
                times[name].append(time.perf_counter() - t)
    rec["s_per_iteration"] = {k: round(statistics.median(v), 4) for k, v in times.items()}
    rec["all_s"] = {k: [round(x, 4) for x in v] for k, v in times.items()}
    rec["speedup"] = round(rec["s_per_iteration"]["torch"] / rec["s_per_iteration"]["compiled"], 3)
    rec["load_after"] = os.getloadavg()
    return rec


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lever", choices=("propagation", "fused_norm"), default="propagation")
    ap.add_argument("--faces", type=int, default=20000)
    ap.add_argument("--precision", nargs="+", default=["fp32", "bf16"], choices=("fp32", "bf16"))
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--preset", default="cad")
    ap.add_argument("--low-memory", action="store_true")
    ap.add_argument("--out", default="bench/results/kernels_20k.json")
    ap.add_argument("--one", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.one:
        import torch
        torch.set_num_threads(args.threads)
        print(json.dumps(run_one(args.faces, args.one, args.rounds, args.preset, args.low_memory, args.lever)))
        return 0
    rows = []
    for precision in args.precision:
        cmd = [sys.executable, "-m", "bench.kernels", "--one", precision, "--lever", args.lever,
               "--faces", str(args.faces), "--rounds", str(args.rounds), "--threads", str(args.threads),
               "--preset", args.preset, *(["--low-memory"] if args.low_memory else [])]
        out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
        rows.append(json.loads(out.strip().splitlines()[-1]))
        r = rows[-1]
        print(f"{args.lever}, {r['faces']} faces {precision}: compiled {r['s_per_iteration']['compiled']} s, torch "
              f"{r['s_per_iteration']['torch']} s per iteration, x{r['speedup']} ({r['cpu']}, {r['threads']} "
              f"thread(s), load {r['load_before'][0]:.2f} -> {r['load_after'][0]:.2f})", file=sys.stderr)
    with open(args.out, "w") as fh:
        json.dump({"command": "python -m bench.kernels " + " ".join(argv or sys.argv[1:]), "rows": rows}, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
