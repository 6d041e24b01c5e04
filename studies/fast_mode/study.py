"""Time to result: the fast presets against the reference 1000-iteration runs of Table 1.

    python -m studies.fast_mode [--mesh fandisk] [--threads 1] [--device cuda] [--force] [--collect-only]
                                 [--results experiments/results] [--out studies/fast_mode/results]

For every Table 1 mesh that has data, fits the same input as the Table 1 DDMP row (the paper's
noisy file, or the same synthesized one) with ``cad-fast`` or ``non-cad-fast`` (the row's weights,
450 iterations, cosine learning-rate decay), writes ``studies/fast_mode/results/<mesh>_<preset>.json``, and
puts each beside the reference run (``experiments/results/runs/<mesh>/ddmp``) in
``studies/fast_mode/results/fast_mode.md``. The target: AAD within 0.2 deg of the reference in at
most half its wall time. The reference AAD at the fast run's iteration count is listed too, so that one can tell
the schedule's effect from stopping early, and the seconds per iteration of both, since on a shared
machine the load, not the code, sets most of the difference between two runs' speeds.
``--results`` says where the reference runs are: on a GPU, point it at the GPU's own Table 1
runs and ``--out`` elsewhere, so that both sides ran on the same device.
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

OUT = shared.results_of("fast_mode")

AAD_MARGIN = 0.2
WALL_FRACTION = 0.5


def fast_rows(mesh=None) -> list:
    """The Table 1 DDMP rows that have data, each with its fast preset."""
    return [{**cfg, "fast_preset": shared.FAST_PRESET[cfg["preset"]]}
            for cfg in rows.configs(1, mesh, "ddmp") if cfg["input"] != "no data"]


def result_path(cfg: dict, out: Path = OUT) -> Path:
    return out / f"{cfg['mesh']}_{cfg['fast_preset']}.json"


def fit_fast(cfg: dict, progress: bool, device=None, results: Path = RESULTS, out: Path = OUT) -> dict:
    load = os.getloadavg()                          # the machine is shared: say how busy it was
    result = rows.fit_row(cfg, preset=cfg["fast_preset"], device=device, progress=progress, results=results)
    m = {**result.metrics, "load_before": load, "load_after": os.getloadavg()}
    write_text_atomic(result_path(cfg, out), json.dumps(m, indent=1))
    return m


def _aad_at(history: list, iteration: int):
    hits = [h["aad_deg"] for h in history if h.get("iteration") == iteration and "aad_deg" in h]
    return hits[0] if hits else None


def table(cfgs: list, results: Path = RESULTS, out: Path = OUT) -> str:
    from ddmp.run.folder import read_log
    head = ["mesh", "preset", "reference AAD (1000 it)", "fast iterations", "reference AAD there", "fast AAD", "diff",
            "reference wall s", "fast wall s", "wall fraction", "s/it reference / fast", "target"]
    rows = []
    for cfg in cfgs:
        ref_dir, fast_path = results / "runs" / cfg["mesh"] / "ddmp", result_path(cfg, out)
        ref = json.loads((ref_dir / "metrics.json").read_text()) if (ref_dir / "metrics.json").exists() else None
        fast = json.loads(fast_path.read_text()) if fast_path.exists() else None
        cells = [cfg["mesh"], cfg["fast_preset"]]
        n_fast = fast.get("iterations") if fast else None
        at = _aad_at(read_log(ref_dir), n_fast) if ref and n_fast else None
        cells += [f"{ref['output_aad_deg']:.2f}" if ref else "not run", str(n_fast or ""),
                  f"{at:.2f}" if at is not None else ""]
        cells += [f"{fast['output_aad_deg']:.2f}" if fast else "not run"]
        if ref and fast and ref.get("device", "cpu") != fast.get("device", "cpu"):
            why = f"not comparable: reference on {ref.get('device')}, fast on {fast.get('device')}"
            cells += ["", "", "", "", "", why]
        elif ref and fast:
            diff, frac = fast["output_aad_deg"] - ref["output_aad_deg"], fast["wall_time_s"] / ref["wall_time_s"]
            ok = diff <= AAD_MARGIN and frac <= WALL_FRACTION
            speed = f"{ref['s_per_iteration']:.2f} / {fast['s_per_iteration']:.2f}"
            cells += [f"{diff:+.2f}", f"{ref['wall_time_s']:.0f}", f"{fast['wall_time_s']:.0f}", f"{frac:.2f}",
                      speed, "met" if ok else "missed"]
        else:
            cells += ["", f"{ref['wall_time_s']:.0f}" if ref else "", f"{fast['wall_time_s']:.0f}" if fast else "",
                      "", "", ""]
        rows.append(cells)
    return markdown_table(head, rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mesh")
    ap.add_argument("--out", type=Path, default=OUT, help=f"where the fast runs and fast_mode.md go (default: {OUT})")
    ap.add_argument("--force", action="store_true", help="refit meshes that have a result")
    ap.add_argument("--collect-only", action="store_true", help="only rebuild fast_mode.md")
    args = apply_run_args(add_run_args(ap, iters=False).parse_args(argv))   # --results: the reference runs
    out = args.out.resolve()
    cfgs = fast_rows(args.mesh)
    if not cfgs:
        print(f"no Table 1 mesh with data matches {args.mesh!r}", file=sys.stderr)
        return 2
    if not args.collect_only:
        for cfg in cfgs:
            if result_path(cfg, out).exists() and not args.force:
                continue
            m = fit_fast(cfg, not args.quiet, args.device, args.results, out)
            print(f"{cfg['mesh']} {cfg['fast_preset']}: AAD {m['output_aad_deg']:.2f} deg, {m['wall_time_s']:.0f} s")
    write_text_atomic(out / "fast_mode.md", "# Fast mode against the reference (Table 1 meshes with data)\n\n"
                      "Generated by `python -m studies.fast_mode`; target: AAD at most reference + "
                      f"{AAD_MARGIN} deg in at most {WALL_FRACTION:.0%} of the reference wall time.\n\n"
                      + table(fast_rows(), args.results, out))
    print(out / "fast_mode.md")
    return 0
