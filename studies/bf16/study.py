"""bf16 against fp32: the same fit with ``precision: bf16``, on the inputs of Table 1.

    python -m studies.bf16 [--mesh fandisk] [--preset cad-fast] [--threads 1] [--collect-only]
                            [--fit bf16 fp32] [--seeds 0 1 2] [--results experiments/results]
                            [--out studies/bf16/results]

For fandisk and block (their Table 1 inputs, seed 0) and the presets ``cad-fast`` and ``cad``,
and fertility with ``non-cad-fast``, fits ``precision: bf16`` (the wide layers under autocast;
the first and last blocks, the heads and the losses in float32) and writes
``studies/bf16/results/<mesh>_<preset>_bf16.json``; the fp32 side is the run already there: Table 1's
DDMP row for ``cad``, ``studies/fast_mode/results`` for the fast presets, or with ``--fit fp32`` an
fp32 fit beside it (``<mesh>_<preset>_fp32.json``, on the same chip, so that the chip's own rounding
is not read as bf16's). ``bf16.md`` in ``--out`` puts both side by side with the difference and
the chips. The decision
it feeds: ``precision: auto`` picks bf16 for the fast presets and the large-mesh mode where every
difference is at most ``MARGIN`` deg (one seed each, so the seed-to-seed spread of a fit, a few
tenths of a degree on fandisk, is the scale to read them against; ``--seeds`` fits more, and
``bf16.md`` then sets each seed's difference and their mean beside it).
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


def result_path(mesh: str, preset: str, out: Path = OUT, precision: str = "bf16", seed: int = 0) -> Path:
    return out / f"{mesh}_{preset}_{precision}{f'_s{seed}' if seed else ''}.json"


def fp32_metrics(mesh: str, preset: str, results: Path = RESULTS, fast_mode: Path = FAST_MODE, out: Path = OUT):
    """The fp32 side: the fp32 fit in ``out`` (``--fit fp32``: on the chip of the bf16 fit) where there is
    one, else Table 1's DDMP run (paper presets) or the fast-mode run (fast presets); None if absent."""
    reference = preset in ("cad", "non-cad")
    path = results / "runs" / mesh / "ddmp" / "metrics.json" if reference else fast_mode / f"{mesh}_{preset}.json"
    path = next((p for p in (result_path(mesh, preset, out, "fp32"), path) if p.is_file()), None)
    return json.loads(path.read_text()) if path else None


def fit(mesh: str, preset: str, progress: bool, device=None, results: Path = RESULTS, out: Path = OUT,
        precision: str = "bf16", seed: int = 0) -> dict:
    (cfg,) = rows.configs(1, mesh, "ddmp")
    load = os.getloadavg()
    result = rows.fit_row(cfg, preset=preset, device=device, progress=progress, results=results, precision=precision,
                          seed=seed)
    from ddmp.runtime import cpu_model
    m = {**result.metrics, "cpu": cpu_model(), "load_before": load, "load_after": os.getloadavg()}
    write_text_atomic(result_path(mesh, preset, out, precision, seed), json.dumps(m, indent=1))
    return m


def table(out: Path = OUT, results: Path = RESULTS, fast_mode: Path = FAST_MODE) -> str:
    head = ["mesh", "preset", "iterations", "fp32 AAD", "bf16 AAD", "bf16 - fp32", f"within {MARGIN}", "fp32 s/it",
            "bf16 s/it", "bf16 chip", "fp32 chip"]
    cells = []
    for mesh, preset in CASES:
        path = result_path(mesh, preset, out)
        ref = fp32_metrics(mesh, preset, results, fast_mode, out)
        if not path.is_file() or ref is None:
            continue
        m = json.loads(path.read_text())
        diff = m["output_aad_deg"] - ref["output_aad_deg"]
        cells.append([mesh, preset, m["iterations"], f"{ref['output_aad_deg']:.2f}", f"{m['output_aad_deg']:.2f}",
                      f"{diff:+.3f}", "yes" if diff <= MARGIN else "no", ref["s_per_iteration"],
                      m["s_per_iteration"], m.get("cpu", ""), ref.get("cpu", "not recorded")])
    return markdown_table(head, cells)


def seeds_fitted(mesh: str, preset: str, out: Path, precision: str) -> list:
    """The seeds of the ``precision`` fits of ``mesh`` with ``preset`` in ``out`` (:func:`result_path`'s names)."""
    stem = f"{mesh}_{preset}_{precision}"
    return sorted(int(p.stem.removeprefix(stem).removeprefix("_s") or 0) for p in out.glob(f"{stem}*.json"))


def seeds_table(out: Path = OUT) -> str:
    """Each seed fitted in both precisions in ``out`` (one chip), and per case the mean difference
    over them: the seed-to-seed spread against which one seed's difference is to be read."""
    cells = []
    for mesh, preset in CASES:
        diffs = []
        for seed in seeds_fitted(mesh, preset, out, "fp32"):
            paths = [result_path(mesh, preset, out, p, seed) for p in ("fp32", "bf16")]
            if all(p.is_file() for p in paths):
                fp32, bf16 = (json.loads(p.read_text())["output_aad_deg"] for p in paths)
                diffs.append(bf16 - fp32)
                cells.append([mesh, preset, seed, f"{fp32:.2f}", f"{bf16:.2f}", f"{bf16 - fp32:+.3f}"])
        if len(diffs) > 1:
            cells.append([mesh, preset, f"mean of {len(diffs)}", "", "", f"{sum(diffs) / len(diffs):+.3f}"])
    return markdown_table(["mesh", "preset", "seed", "fp32 AAD", "bf16 AAD", "bf16 - fp32"], cells) if cells else ""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mesh", choices=sorted({m for m, _ in CASES}))
    ap.add_argument("--preset", choices=sorted({p for _, p in CASES}))
    ap.add_argument("--collect-only", action="store_true")
    ap.add_argument("--fit", nargs="+", choices=("bf16", "fp32"), default=["bf16"],
                    help="which sides to fit here (fp32: on the bf16 side's chip, instead of the reference runs)")
    ap.add_argument("--seeds", nargs="+", type=int, default=[0], help="seeds to fit (default: 0, the row's)")
    ap.add_argument("--out", type=Path, default=OUT)
    add_run_args(ap)
    args = ap.parse_args(argv)
    apply_run_args(args)
    if not args.collect_only:
        for mesh, preset in CASES:
            if args.mesh not in (None, mesh) or args.preset not in (None, preset):
                continue
            for seed in args.seeds:
                for precision in args.fit:
                    if not result_path(mesh, preset, args.out, precision, seed).is_file():
                        m = fit(mesh, preset, not args.quiet, args.device, args.results, args.out, precision, seed)
                        print(f"{mesh} {preset} {precision} seed {seed}: AAD {m['output_aad_deg']:.2f} deg, "
                              f"{m['wall_time_s']:.0f} s", file=sys.stderr)
    text = table(args.out, args.results)
    where = "" if args.out.resolve() == OUT.resolve() else f" --out {args.out}"
    seeds = seeds_table(args.out)
    write_text_atomic(args.out / "bf16.md", f"`python -m studies.bf16{where}`, seed 0, one thread each; s/it are of "
                      "different runs on a shared machine (not comparable)\n\n" + text
                      + (f"\n## Seeds, both precisions fitted here\n\n{seeds}" if seeds else ""))
    print(text)
    return 0
