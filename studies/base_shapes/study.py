"""AAD of Table 4's base shapes ``S(x_in)`` by themselves, before any fitting.

    python -m studies.base_shapes --mesh carter [--sigma-s 0.2 0.35 0.5] [--passes 20 60]
                                      [--updates 10 30] [--results DIR] [--out DIR]

The paper notes that a base close to the output can leave the network an identity mapping, so a
Table 4 row often ends near its base's AAD. This prints the AAD (and AHD) of each base on the
row's own input: the input itself (No smooth), BNF with the defaults of ``ddmp.method.smoothing``,
LS-CW (3 cotangent steps) and LS-no-CW (30 uniform steps), then the BNF base over a grid of
range widths ``sigma_s``, filter passes and vertex updates. Writes the lines to
``studies/base_shapes/results/base_shapes_<mesh>.jsonl`` (``--out``):
``{"base", "sigma_s", "passes", "updates", "aad_deg", "ahd"}``.
"""
from __future__ import annotations

import argparse
import itertools
import json
import sys

from ddmp.config import load_config
from ddmp.errors import InputError
from ddmp.method.filters import filter_normals_bnf, vertex_update
from ddmp.method.smoothing import smooth
from ddmp.metrics import evaluate
from experiments import rows
from experiments.common import add_run_args, apply_run_args
from experiments.variants import TABLES
from studies import shared

OUT = shared.results_of("base_shapes")


def bases(cfgs: list) -> dict:
    """``{variant: (smoothing method, iterations)}`` of Table 4 row configs, as their fits make the
    base, in the table's column order."""
    by_variant = {cfg["variant"]: cfg for cfg in cfgs}
    out = {}
    for name in (v for v in TABLES[4] if v in by_variant):
        c = load_config(by_variant[name]["preset"], **by_variant[name].get("config", {}))
        out[name] = (c.smoothing, c.smoothing_iterations)
    return out


def base_lines(noisy, gt, methods: dict, sigma_s=(), passes=(), updates=()) -> list:
    """One dict per base of ``methods`` (:func:`bases`), then BNF over ``sigma_s x passes x updates``."""
    def score(V):
        m = evaluate(V, noisy.F, gt.V, gt.F)
        return {"aad_deg": round(m["aad_deg"], 4), "ahd": m["ahd"]}
    out = [{"base": name, "sigma_s": None, "passes": None, "updates": None,
            **score(smooth(noisy.V, noisy.F, method, k))} for name, (method, k) in methods.items()]
    for s, t in itertools.product(sigma_s, passes):
        n = filter_normals_bnf(noisy.V, noisy.F, sigma_s=s, iterations=t)
        for k in updates:
            out.append({"base": "BNF", "sigma_s": s, "passes": t, "updates": k,
                        **score(vertex_update(noisy.V, noisy.F, n, k))})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mesh", required=True)
    ap.add_argument("--sigma-s", type=float, nargs="*", default=[0.2, 0.35, 0.5])
    ap.add_argument("--passes", type=int, nargs="*", default=[20, 60])
    ap.add_argument("--updates", type=int, nargs="*", default=[10, 30])
    args = apply_run_args(add_run_args(shared.add_out_arg(ap, OUT), iters=False).parse_args(argv))
    cfgs = rows.configs(4, mesh=args.mesh)
    if not cfgs:
        print(f"{args.mesh}: not a Table 4 mesh", file=sys.stderr)
        return 2
    try:
        noisy, gt = rows.inputs(cfgs[0], args.results)
    except InputError as exc:
        print(f"{args.mesh}: {exc}", file=sys.stderr)
        return 2
    lines = base_lines(noisy, gt, bases(cfgs), args.sigma_s, args.passes, args.updates)
    path = args.out / f"base_shapes_{args.mesh}.jsonl"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(json.dumps(x) + "\n" for x in lines))
    for x in lines:
        grid = "" if x["sigma_s"] is None else f" sigma_s {x['sigma_s']}, {x['passes']} passes, {x['updates']} updates"
        print(f"{args.mesh} {x['base']}{grid}: AAD {x['aad_deg']:.2f} deg, AHD {x['ahd'] * 1e3:.2f}e-3")
    print(f"wrote {path}")
    return 0
