"""How much a row moves with the random seed and with the noise draw.

    python -m studies.seeds --table 3 --mesh twelve --variant posnet-nolap
                                [--seeds 1 2] [--noise-seeds 1] [--iters 1000] [--threads 1]
                                [--preset cad-fast]

Refits one row of a table with other network seeds (``seed``: PosNet's code, the weights) on
the row's own input, and, for synthesized inputs, with other noise draws (``noise_seed``) at the
row's seed. Appends one line per fit to
``studies/seeds/results/<slug>_<mesh>_seeds.jsonl`` (which the tables read for their seed medians):
``{"seed", "noise_seed", "preset", "input_aad_deg", "output_aad_deg", "output_ahd", "iterations", "wall_time_s"}``,
so the spread of a row that misses its tolerance can be read beside the paper's value.
``--preset`` fits with another preset (e.g. a fast one) instead of the row's; its lines go to
``<slug>_<mesh>_<preset>_seeds.jsonl``, so that a fast run and the reference can be compared seed
by seed.
"""
from __future__ import annotations

import argparse
import json
import sys

from ddmp.config import PRESETS
from experiments import rows
from experiments.common import RESULTS, add_run_args, apply_run_args
from studies import shared

OUT = shared.results_of("seeds")


def fit_seed(cfg: dict, seed: int, noise_seed: int, iters, preset=None, results=RESULTS, device=None) -> dict:
    row = {**cfg, "noise_seed": noise_seed} if cfg["input"] == "synthesized" else cfg
    m = rows.fit_row(row, preset=preset, iterations=iters, seed=seed, results=results, device=device).metrics
    return {"seed": seed, "noise_seed": noise_seed if cfg["input"] == "synthesized" else None,
            "preset": m["preset"],
            **{k: m[k] for k in ("input_aad_deg", "output_aad_deg", "output_ahd", "iterations", "wall_time_s")}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--table", type=int, required=True, choices=(1, 3, 4))
    ap.add_argument("--mesh", required=True)
    ap.add_argument("--variant", required=True)
    ap.add_argument("--seeds", type=int, nargs="*", default=[1, 2])
    ap.add_argument("--noise-seeds", type=int, nargs="*", default=[])
    ap.add_argument("--preset", choices=PRESETS, help="fit with this preset instead of the row's")
    args = apply_run_args(add_run_args(shared.add_out_arg(ap, OUT)).parse_args(argv))
    found = rows.configs(args.table, args.mesh, args.variant)
    if len(found) != 1 or found[0]["method"] != "ddmp":
        print(f"no DDMP row '{args.variant}' for {args.mesh} in Table {args.table}", file=sys.stderr)
        return 2
    cfg = found[0]
    if args.noise_seeds and cfg["input"] != "synthesized":
        print(f"{args.mesh}: the input is the paper's own file; there is no noise draw to vary", file=sys.stderr)
        return 2
    base_seed = cfg.get("config", {}).get("seed", 0)
    todo = [(s, cfg.get("noise_seed", 0)) for s in args.seeds] + [(base_seed, n) for n in args.noise_seeds]
    tag = f"_{args.preset}" if args.preset else ""
    path = args.out / f"{cfg['slug']}_{cfg['mesh']}{tag}_seeds.jsonl"
    path.parent.mkdir(parents=True, exist_ok=True)
    for seed, noise_seed in todo:
        line = fit_seed(cfg, seed, noise_seed, args.iters, args.preset, args.results, args.device)
        with open(path, "a") as fh:                 # one complete line per finished fit
            fh.write(json.dumps(line) + "\n")
        print(f"seed {seed}, noise seed {noise_seed}: input {line['input_aad_deg']:.2f} -> "
              f"AAD {line['output_aad_deg']:.2f} deg ({line['wall_time_s']:.0f} s)")
    print(f"wrote {path}")
    return 0
