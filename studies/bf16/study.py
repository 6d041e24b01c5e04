"""bf16 against fp32: the same fit with ``precision: bf16``, on the inputs of Table 1.

    python -m studies.bf16 [--mesh fandisk] [--preset cad-fast] [--threads 1] [--collect-only]
                            [--results experiments/results] [--out studies/bf16/results]

For fandisk and block (their Table 1 inputs, seed 0) and the presets ``cad-fast`` and ``cad``,
and fertility with ``non-cad-fast``, fits ``precision: bf16`` (the wide layers under autocast;
the first and last blocks, the heads and the losses in float32) and writes
``studies/bf16/results/<mesh>_<preset>_bf16.json``; the fp32 side is the run already there: Table 1's
DDMP row for ``cad``, ``studies/fast_mode/results`` for the fast presets. ``studies/bf16/results/bf16.md`` puts
both side by side with the difference and the chip. The decision
it feeds: ``precision: auto`` picks bf16 for the fast presets and the large-mesh mode where every
difference is at most ``MARGIN`` deg (one seed each, so the seed-to-seed spread of a fit, a few
tenths of a degree on fandisk, is the scale to read them against).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from ddmp.io.files import markdown_table, write_text_atomic
from experiments import rows
from experiments.common import RESULTS, add_run_args, apply_run_args
from studies import shared

OUT = shared.results_of("bf16")
#: the fp32 side of the fast presets: the fast-mode study's runs (data, not an import of that study)
FAST_MODE = shared.results_of("fast_mode")
# (mesh, preset): the paper's own CAD inputs with both CAD presets, and one non-CAD mesh with its fast preset
CASES = (("fandisk", "cad-fast"), ("fandisk", "cad"), ("block", "cad-fast"), ("block", "cad"),
         ("fertility", "non-cad-fast"))
MARGIN = 0.05


def result_path(mesh: str, preset: str, out: Path = OUT) -> Path:
    return out / f"{mesh}_{preset}_bf16.json"


def fp32_metrics(mesh: str, preset: str, results: Path = RESULTS, fast_mode: Path = FAST_MODE):
    """The fp32 side: Table 1's DDMP run (paper presets) or the fast-mode run (fast presets); None if absent."""
    reference = preset in ("cad", "non-cad")
    path = results / "runs" / mesh / "ddmp" / "metrics.json" if reference else fast_mode / f"{mesh}_{preset}.json"
    return json.loads(path.read_text()) if path.is_file() else None


def fit_bf16(mesh: str, preset: str, progress: bool, device=None, results: Path = RESULTS, out: Path = OUT) -> dict:
    (cfg,) = rows.configs(1, mesh, "ddmp")
    load = os.getloadavg()
    result = rows.fit_row(cfg, preset=preset, device=device, progress=progress, results=results, precision="bf16")
    from ddmp.runtime import cpu_model
    m = {**result.metrics, "cpu": cpu_model(), "load_before": load, "load_after": os.getloadavg()}
    write_text_atomic(result_path(mesh, preset, out), json.dumps(m, indent=1))
    return m


def table(out: Path = OUT, results: Path = RESULTS, fast_mode: Path = FAST_MODE) -> str:
    head = ["mesh", "preset", "iterations", "fp32 AAD", "bf16 AAD", "bf16 - fp32", f"within {MARGIN}", "fp32 s/it",
            "bf16 s/it", "bf16 chip"]
    cells = []
    for mesh, preset in CASES:
        path = result_path(mesh, preset, out)
        ref = fp32_metrics(mesh, preset, results, fast_mode)
        if not path.is_file() or ref is None:
            continue
        m = json.loads(path.read_text())
        diff = m["output_aad_deg"] - ref["output_aad_deg"]
        cells.append([mesh, preset, m["iterations"], f"{ref['output_aad_deg']:.2f}", f"{m['output_aad_deg']:.2f}",
                      f"{diff:+.3f}", "yes" if diff <= MARGIN else "no", ref["s_per_iteration"],
                      m["s_per_iteration"], m.get("cpu", "")])
    return markdown_table(head, cells)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mesh", choices=sorted({m for m, _ in CASES}))
    ap.add_argument("--preset", choices=sorted({p for _, p in CASES}))
    ap.add_argument("--collect-only", action="store_true")
    ap.add_argument("--out", type=Path, default=OUT)
    add_run_args(ap)
    args = ap.parse_args(argv)
    apply_run_args(args)
    if not args.collect_only:
        for mesh, preset in CASES:
            if args.mesh not in (None, mesh) or args.preset not in (None, preset):
                continue
            if not result_path(mesh, preset, args.out).is_file():
                m = fit_bf16(mesh, preset, not args.quiet, args.device, args.results, args.out)
                print(f"{mesh} {preset} bf16: AAD {m['output_aad_deg']:.2f} deg, {m['wall_time_s']:.0f} s",
                      file=sys.stderr)
    text = table(args.out, args.results)
    write_text_atomic(args.out / "bf16.md", "`python -m studies.bf16`, seed 0, one thread each; s/it are of "
                      "different runs on a shared machine (not comparable)\n\n" + text)
    print(text)
    return 0
