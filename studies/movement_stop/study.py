"""The output-movement early stop (``stop_rule: movement``, :mod:`ddmp.run.stopping`) measured on new fits.

    python -m studies.movement_stop fit [--mesh twelve] [--threads 1]
    python -m studies.movement_stop collect

The loss rule could be replayed over the curves the quality study had saved; the movement rule
cannot, since those curves do not say how far the output moved. ``fit`` therefore fits the
quality preset (``cad-hq`` / ``non-cad-hq``, 1000 iterations, seed 0, the stop off) on each
mesh again, now with ``move`` in every sampled record, into
``studies/movement_stop/results/<mesh>-s0/`` (checkpointed every 25 iterations:
a stopped fit continues when rerun, a finished one is kept). Selection meshes first (sharp-sphere,
twelve), then the other meshes with data, CAD parts and organic shapes in turn (:data:`ORDER`).

A stop only cuts a fit short, so the replay of a rule over such a curve is the stopped fit, and
the same curve gives the full-length fit it is compared with (the AAD every 10 iterations).
``collect`` replays the movement rule for every (window, tol) of the grid and the shipped loss
rule (:data:`ddmp.config.EARLY_STOP`) on the same curves, chooses the movement setting on the
selection meshes by :func:`studies.shared.choose_stop` (most saved, none above the paper that
was not, none more than ``STOP_WORST`` deg worse than its own full length), and writes
``time_to_result/movement_stop.md``.
"""
from __future__ import annotations

import argparse
import itertools
from pathlib import Path

from ddmp.config import EARLY_STOP, load_config
from ddmp.io.files import markdown_table, write_text_atomic
from ddmp.run.folder import finished_curve, fit_into
from experiments import rows
from experiments.common import add_run_args, apply_run_args
from studies import shared
from studies.shared import STOP_WORST, choose_stop, stop_outcome, stop_summary

OUT = shared.results_of("movement_stop")

WINDOWS = (50, 100, 200)
TOLS = (2e-5, 5e-5, 1e-4, 2e-4, 5e-4, 1e-3)     # mean edge lengths per iteration
SELECT = shared.SELECT
SEED = 0


#: the order of the fits: the selection meshes, then CAD parts and organic shapes in turn (the stop
#: matters most on organic shapes, whose AAD can rise late), the cheapest of each first
ORDER = ("twelve", "sharp-sphere", "part-lp", "fertility", "trim-star", "ankylosaurus", "fandisk", "grayloc",
         "block", "nicolo", "carter")


def the_rows(mesh=None) -> list:
    """One DDMP row per mesh of Tables 1 and 3 with data, in the order of :data:`ORDER`."""
    found = {}
    for cfg in rows.preset_rows(mesh):
        found.setdefault(cfg["mesh"], cfg)
    rank = {m: i for i, m in enumerate(ORDER)}
    return sorted(found.values(), key=lambda c: rank.get(c["mesh"], len(ORDER)))


def run_dir(cfg: dict, out: Path) -> Path:
    return out / f"{cfg['mesh']}-s{SEED}"


def fit_one(cfg: dict, results: Path, out: Path = OUT, device=None, progress=True, iters=None) -> dict:
    preset = shared.HQ_PRESET[cfg["preset"]]
    settings = {"iterations": iters or shared.COMMON["iterations"], "seed": SEED}

    def run(checkpoint):
        return rows.fit_row(cfg, preset=preset, device=device, progress=progress, results=results,
                            checkpoint=checkpoint, checkpoint_every=25, **settings)
    folder = run_dir(cfg, out) if iters is None else run_dir(cfg, out).with_name(f"{cfg['mesh']}-it{iters}")
    metrics, _ = fit_into(folder, run, stem=f"{cfg['mesh']}_movement", reuse=True, keep_mesh=False)
    return metrics


def the_fits(out: Path) -> list:
    """``(mesh, preset, seed, paper AAD, warm-up, records)`` of every finished fit with moves."""
    found = []
    for cfg in the_rows():
        records = finished_curve(run_dir(cfg, out))
        if records is None or not any("move" in r for r in records):
            continue
        preset = shared.HQ_PRESET[cfg["preset"]]
        found.append((cfg["mesh"], preset, SEED, rows.paper_aad(cfg), load_config(preset).bnf_warmup, records))
    return found


def collect(out: Path) -> str:
    fits = the_fits(out)
    sel = [f for f in fits if f[0] in SELECT]
    conf = [f for f in fits if f[0] not in SELECT]
    grid, cells = {}, []
    for window, tol in itertools.product(WINDOWS, TOLS):
        s = stop_summary([stop_outcome(f, window, tol, "movement") for f in sel])
        c = stop_summary([stop_outcome(f, window, tol, "movement") for f in conf])
        grid[(window, tol)] = s
        cells.append([window, f"{tol:g}", f"{100 * s['saved']:.0f} %", f"{s['worst']:+.2f}", s["misses"],
                      f"{100 * c['saved']:.0f} %", f"{c['worst']:+.2f}", f"{c['mean']:+.2f}", c["misses"]])
    chosen = choose_stop(grid) if sel else None
    loss = (EARLY_STOP["stop_window"], EARLY_STOP["stop_tol"], "loss")
    per_fit = []
    for f in fits:
        outcomes = [stop_outcome(f, *setting) for setting in ([(*chosen, "movement")] if chosen else []) + [loss]]
        cols = [f[0], "select" if f[0] in SELECT else "confirm", f"{f[3]:.2f}", outcomes[0]["iterations"],
                f"{outcomes[0]['full']:.2f}"]
        for o in outcomes:
            cols += [o["stop"], f"{o['aad']:.2f}", f"{o['aad'] - o['full']:+.2f}"]
        per_fit.append(cols)
    head = ["mesh", "split", "paper", "iterations", "AAD full"]
    if chosen:
        head += ["movement: stops at", "AAD", "vs full"]
    head += ["loss (shipped): stops at", "AAD", "vs full"]
    said = ""
    if chosen:
        for name, group in (("selection", sel), ("confirmation", conf)):
            if not group:
                said += f"No {name} fit is finished yet. "
                continue
            m = stop_summary([stop_outcome(f, *chosen, "movement") for f in group])
            lo = stop_summary([stop_outcome(f, *loss) for f in group])
            said += (f"On the {name} fits ({m['fits']}), the chosen movement stop saves {100 * m['saved']:.0f} % of "
                     f"the iterations, AAD {m['mean']:+.2f} deg on average against full length (worst "
                     f"{m['worst']:+.2f}), {m['misses']} newly above the paper; the shipped loss stop "
                     f"{100 * lo['saved']:.0f} %, {lo['mean']:+.2f} (worst {lo['worst']:+.2f}), {lo['misses']}. ")
    text = (f"# The output-movement early stop\n\nGenerated by `python -m studies.movement_stop collect` from "
            f"{len(fits)} fits (the quality preset, 1000 iterations, seed {SEED}, fitted by `movement_stop fit` "
            f"with the output's movement recorded; see the script's docstring). *move* is the mean distance the "
            f"output (the EMA of PosNet's positions) moved per iteration, in mean edge lengths of the input; "
            f"a stop at window *w*, tol *t* comes at the first sample after E_bnf's warm-up where the mean move "
            f"over the last *w* iterations is below *t*. AAD in degrees; columns as in `early_stop.md`.\n\n"
            f"## Settings (select: {', '.join(SELECT)})\n\n"
            + markdown_table(("window", "tol", "select: saved", "worst vs full", "new above paper",
                              "confirm: saved", "worst vs full", "mean vs full", "new above paper"), cells)
            + "\n\n"
            + (f"Chosen on the selection fits (most saved, none newly above the paper, none more than {STOP_WORST} deg "
               f"worse than full length): window {chosen[0]}, tol {chosen[1]:g}. " if chosen else
               "No selection fit is finished yet: nothing is chosen. ")
            + said + "\n\n## Every fit\n\n" + markdown_table(head, per_fit) + "\n")
    write_text_atomic(out / "movement_stop.md", text)
    return text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("stage", choices=("fit", "collect"))
    ap.add_argument("--mesh", help="only this mesh (fit)")
    add_run_args(shared.add_out_arg(ap, OUT))   # --iters: shorter fits for a smoke test, into their own folders
    args = apply_run_args(ap.parse_args(argv))
    if args.stage == "fit":
        for cfg in the_rows(args.mesh):
            m = fit_one(cfg, args.results, args.out, device=args.device, progress=not args.quiet, iters=args.iters)
            print(f"{cfg['mesh']}: AAD {m.get('output_aad_deg', float('nan')):.2f} deg, "
                  f"{m.get('s_per_iteration')} s per iteration", flush=True)
    print(collect(args.out))
    return 0
