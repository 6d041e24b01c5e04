"""Table 3, DDMP w/o E_con on twelve: is the miss the vertex update or NormNet's normals?

    python -m studies.vertex_update_sweep [--iters 1000] [--seed 0]

Fits the row once (CAD preset, k_con = 0, output by the vertex update) and applies NormNet's
final normals with 10, 20, 50, 100 and 200 vertex-update iterations (Eq. 8), starting from
PosNet's positions (the paper's variant) and from the noisy input. Writes
``studies/vertex_update_sweep/results/ddmp-nocon_twelve_seed<S>.json``: ``{"<start>-<k>": [AAD deg, AHD]}``.
"""
from __future__ import annotations

import argparse
import json

from ddmp.method.filters import vertex_update
from ddmp.metrics import evaluate
from ddmp.run.entry import denoise
from experiments.common import add_run_args, apply_run_args
from experiments.rows import configs, inputs
from studies import shared

OUT = shared.results_of("vertex_update_sweep")

COUNTS = (10, 20, 50, 100, 200)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    args = apply_run_args(add_run_args(shared.add_out_arg(ap, OUT)).parse_args(argv))
    cfg = configs(3, "twelve", "ddmp-nocon")[0]
    noisy, gt = inputs(cfg, args.results)
    r = denoise(noisy, gt=gt, preset=cfg["preset"], iterations=args.iters or 1000, seed=args.seed,
                device=args.device, progress=not args.quiet, **cfg["config"])
    print(f"fit: AAD {r.metrics['output_aad_deg']:.2f} deg with "
          f"{r.config.vertex_update_iterations} vertex-update iterations")
    # Eq. (8) is translation- and scale-equivariant, so the input frame gives what the fit's frame gives
    F = noisy.F
    out = {}
    for start, V0 in (("posnet", r.positions), ("noisy", noisy.V)):
        for k in COUNTS:
            e = evaluate(vertex_update(V0, F, r.normals, k), F, gt.V, gt.F)
            out[f"{start}-{k}"] = [e["aad_deg"], e["ahd"]]
            print(f"from {start}, {k} iterations: AAD {e['aad_deg']:.2f} deg, AHD {1e3 * e['ahd']:.2f} e-3")
    path = args.out / f"ddmp-nocon_twelve_seed{args.seed}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {path}")
    return 0
