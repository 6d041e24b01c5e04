"""Does the live viewer slow a fit down? (The target: by at most 10 %.)

    python -m bench.viewer_overhead [--segments 128] [--iters 60] [--repeats 3] [--threads 1]

Fits the same procedural part with and without ``--viewer`` (interleaved, so that a change in the
machine's load hits both), reports the median seconds per iteration of each and their ratio,
and the viewer worker's own time per update (colouring, GLB encoding, sending). Writes
``bench/results/viewer_overhead.json``.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import torch

from ddmp import denoise, shapes
from ddmp.mesh import Mesh
from ddmp.noise import gaussian_noise


def fit(noisy: Mesh, gt: Mesh, iters: int, viewer=None) -> float:
    r = denoise(noisy, gt=gt, preset="cad", iterations=iters, hooks=[] if viewer is None else [viewer.hook()])
    return r.metrics["s_per_iteration"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--segments", type=int, default=128)
    ap.add_argument("--iters", type=int, default=60)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "viewer_overhead.json")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    from ddmp.apps.viewer import Viewer
    from ddmp.runtime import cpu_model
    V, F = shapes.flanged_ring(args.segments)
    gt = Mesh(V, F, "part_gt")
    noisy = Mesh(gaussian_noise(V, F, 0.3, seed=0), F, "part_noise")
    load_before = os.getloadavg()
    plain, viewed, update_s = [], [], []
    viewer = Viewer(noisy, gt, port=0)
    draw = viewer._draw

    def timed_draw(*a, **k):                         # the worker's own cost per update: mesh, status, curve
        t = time.perf_counter()
        out = draw(*a, **k)
        update_s.append(time.perf_counter() - t)
        return out

    viewer._draw = timed_draw
    try:
        fit(noisy, gt, 5)                            # warm-up
        for _ in range(args.repeats):
            plain.append(fit(noisy, gt, args.iters))
            viewed.append(fit(noisy, gt, args.iters, viewer))
    finally:
        viewer.close()
    result = {
        "faces": int(F.shape[0]), "iterations": args.iters, "repeats": args.repeats, "threads": args.threads,
        "s_per_it_plain": plain, "s_per_it_viewer": viewed,
        "median_plain": statistics.median(plain), "median_viewer": statistics.median(viewed),
        "ratio": statistics.median(viewed) / statistics.median(plain),
        "viewer_update_s_median": statistics.median(update_s) if update_s else None, "updates": len(update_s),
        "load_before": load_before, "load_after": os.getloadavg(),
        "machine": f"{cpu_model()}, {os.cpu_count()} cores", "torch": torch.__version__,
        "date": time.strftime("%Y-%m-%d %H:%M"),
    }
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"{result['faces']} faces, {args.iters} iterations x {args.repeats}, {args.threads} thread(s): "
          f"{result['median_plain']:.3f} s/it plain, {result['median_viewer']:.3f} s/it with the viewer "
          f"(x{result['ratio']:.3f}); worker {1e3 * (result['viewer_update_s_median'] or 0):.1f} ms per update; "
          f"load {load_before[0]:.2f} -> {result['load_after'][0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
