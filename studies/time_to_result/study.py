"""Time to result: the paper's preset, the fast, the quality and the short quality preset, one machine, one run.

    python -m studies.time_to_result [--mesh fandisk block] [--only paper fast quality short] [--threads 1]

For each mesh (its Table 1 DDMP row: the same input), fits in this one process, one after the
other: the row's own preset at its 1000 iterations (the paper's settings, fp32), the fast preset
(``cad-fast`` / ``non-cad-fast``), the quality preset (``cad-hq`` / ``non-cad-hq``) and, for a CAD
row, the quality schedule over the fewest iterations that reached the paper (``cad-hq-short``,
chosen by ``studies.fewest``). ``--only`` fits some of them and keeps the others' finished
fits in the table, whose *cpu* column then tells the machines apart. Each fit goes to
``studies/time_to_result/results/<mesh>/<label>/`` and the table to
``studies/time_to_result/results/time_to_result.md``, with the CPU, the threads and the load
average before and after every fit, since on a shared machine the load sets much of a wall time.
A finished fit is reused only with ``--collect-only``; otherwise every fit of the table is made
again, so that its wall times come from one run.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from ddmp.io.files import markdown_table, write_text_atomic
from ddmp.run.folder import fit_into
from experiments import rows
from experiments.common import add_run_args, apply_run_args
from studies import shared

MESHES = ("fandisk", "block")
#: the fits of a row, in table order; each one's folder and ``--only`` name
NAMES = ("paper", "fast", "quality", "short")


def plans(cfg: dict, iters=None) -> list:
    """``(label, preset, overrides)`` of the fits of a row: three, or four where the row's preset
    has a short quality preset."""
    fast, hq = shared.FAST_PRESET[cfg["preset"]], shared.HQ_PRESET[cfg["preset"]]
    short = {"iterations": iters} if iters else {}
    out = [("paper", cfg["preset"], {"precision": "fp32", **short}), ("fast", fast, short),
           (f"quality ({hq})", hq, short)]
    if cfg["preset"] in shared.SHORT_PRESET:
        out.append((f"short ({shared.SHORT_PRESET[cfg['preset']]})", shared.SHORT_PRESET[cfg["preset"]], short))
    return out


def name_of(label: str) -> str:
    """``quality (cad-hq)`` -> ``quality``: a fit's folder and ``--only`` name."""
    return label.split(" ")[0]


OUT = shared.results_of("time_to_result")


def this_cpu() -> str:
    from ddmp.runtime import cpu_model
    return f"{cpu_model()} ({os.cpu_count()} CPUs)"


def fit_preset(cfg: dict, label: str, preset: str, overrides: dict, results: Path, out: Path = OUT, device=None,
               progress=True) -> dict:
    """One fit of the table, always run (its wall time is the point), only the metrics kept."""
    name = name_of(label)

    def run(_):
        before = os.getloadavg()[0]
        result = rows.fit_row(cfg, preset=preset, device=device, progress=progress, results=results, **overrides)
        result.metrics.update({"label": label, "load_before": before, "load_after": os.getloadavg()[0],
                               "cpu": this_cpu()})
        return result
    metrics, _ = fit_into(out / cfg["mesh"] / name, run, stem=f"{cfg['mesh']}_{name}",
                          checkpoint=False, keep_mesh=False)
    return metrics


def finished(out: Path, cfgs) -> list:
    """``(cfg, metrics)`` of the table's finished fits, each mesh's in the order paper, fast, quality, short."""
    order = {name: i for i, name in enumerate(NAMES)}
    return [(cfg, {"label": p.parent.name, **json.loads(p.read_text())}) for cfg in cfgs
            for p in sorted((out / cfg["mesh"]).glob("*/metrics.json"),
                            key=lambda p: order.get(p.parent.name, len(NAMES)))]


def machines(fits: list) -> str:
    """The CPUs the fits recorded (a ``--collect-only`` elsewhere must not name its own)."""
    cpus = {m.get("cpu") for _, m in fits}
    named = ", ".join(sorted(c for c in cpus if c))
    if None not in cpus:
        return named
    return (named + "; " if named else "") + f"not recorded by some fits, collected on {this_cpu()}"


def table(fits: list) -> str:
    head = ["mesh", "preset", "iterations", "precision", "AAD deg", "paper DDMP deg", "wall s", "s/iteration",
            "threads", "load before/after", "cpu", "date"]
    lines = []
    for cfg, m in fits:
        paper = rows.paper_aad(cfg)
        lines.append([cfg["mesh"], m["label"], m["iterations"], m["precision"], f"{m['output_aad_deg']:.2f}",
                      "" if paper is None else f"{paper:.2f}", f"{m['wall_time_s']:.0f}",
                      f"{m['s_per_iteration']:.2f}", m["threads"],
                      f"{m['load_before']:.2f}/{m['load_after']:.2f}", m.get("cpu", "not recorded"),
                      m.get("date", "")])
    return markdown_table(head, lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mesh", nargs="+", default=list(MESHES))
    ap.add_argument("--only", nargs="+", choices=NAMES, metavar="LABEL",
                    help="fit only these of a mesh's presets (default: all)")
    ap.add_argument("--collect-only", action="store_true", help="only rebuild the table")
    args = apply_run_args(add_run_args(shared.add_out_arg(ap, OUT)).parse_args(argv))
    cfgs = [c for m in args.mesh for c in rows.configs(1, m, "ddmp")]
    if len(cfgs) != len(args.mesh) or any(c["input"] == "no data" for c in cfgs):
        print(f"every mesh needs a Table 1 DDMP row with data: {args.mesh}", file=sys.stderr)
        return 2
    if not args.collect_only:
        for cfg in cfgs:
            for label, preset, overrides in plans(cfg, args.iters):
                if args.only and name_of(label) not in args.only:
                    continue
                m = fit_preset(cfg, label, preset, overrides, args.results, args.out, args.device, not args.quiet)
                print(f"{cfg['mesh']} {label}: AAD {m['output_aad_deg']:.2f} deg in {m['wall_time_s']:.0f} s "
                      f"({m['precision']})", flush=True)
    # the table keeps every mesh's finished fits, not only this run's meshes
    shown = [c for m in dict.fromkeys([*MESHES, *args.mesh]) for c in rows.configs(1, m, "ddmp")]
    fits = finished(args.out, shown)
    text = (f"# Time to result\n\nGenerated by `python -m studies.time_to_result`, {time.strftime('%Y-%m-%d')}; "
            f"CPU: {machines(fits)}. Each run of the script made its fits one after the other in one "
            "process; a run with `--only` adds its fits to the others', so compare wall times between "
            "rows of one cpu and one date.\n\n"
            + table(fits))
    print(write_text_atomic(args.out / "time_to_result.md", text))
    return 0
