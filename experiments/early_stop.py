"""The early stop (``ddmp.stopping``) measured on the finished fits, without fitting anything.

    python -m experiments.early_stop [--results experiments/results]

A stop only cuts a run short (the schedule is that of the full length), and it reads the loss every
10 iterations, which is what a finished fit's ``curve.jsonl`` keeps, with the AAD of the output at
the same iterations. So for every stop setting, replaying :func:`ddmp.stopping.should_stop` over
a curve gives the iteration where that fit would have stopped and the AAD it would have returned
(exactly, up to the curve's 4 significant digits of the loss). The fits: the quality preset's
(``cad-hq`` / ``non-cad-hq``, 1000 iterations, every seed) on every Table 1 and Table 3 DDMP row
with data, and the rows' own runs at the paper's settings (seed 0).

The issue asks to choose on sharp-sphere and twelve and confirm on the others; both are CAD parts
whose AAD still falls at iteration 1000, so most settings never stop them and the selection cannot
tell settings apart (the grid shows both halves). The setting shipped as ``--early-stop``
(:data:`ddmp.config.EARLY_STOP`) is chosen on all the quality fits by :func:`choose`: the most
iterations saved with no fit above the paper's AAD and none more than ``WORST`` deg above its own
full-length AAD. Writes ``time_to_result/early_stop.md``.
"""
from __future__ import annotations

import argparse
import itertools
import json
import statistics
import sys
from pathlib import Path

from ddmp.config import EARLY_STOP, load_config
from ddmp.io.files import markdown_table, write_text_atomic
from ddmp.runs import read_log
from ddmp.stopping import should_stop

from . import rows
from .common import RESULTS

WINDOWS = (100, 150, 200, 300)
TOLS = (0.005, 0.01, 0.02, 0.03, 0.05)
WORST = 0.15           # deg: how much worse than its own full length a stopped fit may be
SELECT = rows.SELECT


def stop_iteration(records: list, window: int, tol: float, warmup: int, rule: str = "loss") -> int:
    """Where a fit with this curve stops by ``rule`` (its last iteration where it does not)."""
    seen = []
    for r in records:
        seen.append(r)
        if should_stop(seen, window, tol, warmup, rule):
            return r["iteration"]
    return records[-1]["iteration"]


def the_fits(results: Path) -> list:
    """``(mesh, kind of fit, seed, paper AAD, warm-up, records)`` of every full-length fit with a curve."""
    out = []
    for cfg in rows.reference_rows():
        paper = rows.paper_aad(cfg)
        warm = load_config(cfg["preset"]).bnf_warmup
        quality, ref = rows.curve_runs(cfg, results)
        for f in quality:
            seed = int(f.name.rsplit("-s", 1)[1])
            out.append((cfg["mesh"], rows.HQ_PRESET[cfg["preset"]], seed, paper, warm, read_log(f / "curve.jsonl")))
        if ref is not None:
            seed = json.loads((ref / "metrics.json").read_text()).get("seed", 0)
            out.append((cfg["mesh"], f"{cfg['preset']} (paper settings)", seed, paper, warm,
                        read_log(ref / "curve.jsonl")))
    return out


def outcome(fit, window: int, tol: float, rule: str = "loss") -> dict:
    mesh, kind, seed, paper, warm, records = fit
    aad = {r["iteration"]: r["aad_deg"] for r in records if "aad_deg" in r}
    last = records[-1]["iteration"]
    it = stop_iteration(records, window, tol, warm, rule)
    return {"mesh": mesh, "kind": kind, "seed": seed, "paper": paper, "stop": it, "iterations": last,
            "aad": aad[it], "full": aad[last], "saved": 1 - it / last}


def summary(outcomes: list) -> dict:
    if not outcomes:
        return {"fits": 0, "saved": 0.0, "worst": 0.0, "mean": 0.0, "misses": 0}
    return {"fits": len(outcomes), "saved": statistics.mean(o["saved"] for o in outcomes),
            "worst": max(o["aad"] - o["full"] for o in outcomes),
            "mean": statistics.mean(o["aad"] - o["full"] for o in outcomes),
            # stops that leave a fit above the paper's AAD which its full length was not above
            "misses": sum(o["aad"] > o["paper"] >= o["full"] for o in outcomes)}


def choose(grid: dict):
    """The setting with the most saved over the quality fits, no miss and worst <= WORST."""
    ok = [(s["saved"], -k[1], k) for k, s in grid.items() if s["misses"] == 0 and s["worst"] <= WORST]
    return max(ok)[2] if ok else None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", type=Path, default=RESULTS)
    args = ap.parse_args(argv)
    fits = the_fits(args.results)
    quality = [f for f in fits if "paper settings" not in f[1]]
    grid, cells = {}, []
    for window, tol in itertools.product(WINDOWS, TOLS):
        sel = summary([outcome(f, window, tol) for f in quality if f[0] in SELECT])
        conf = summary([outcome(f, window, tol) for f in quality if f[0] not in SELECT])
        grid[(window, tol)] = summary([outcome(f, window, tol) for f in quality])
        mark = " (shipped)" if {"stop_window": window, "stop_tol": tol} == EARLY_STOP else ""
        cells.append([f"{window}{mark}", tol, f"{100 * sel['saved']:.0f} %", f"{sel['worst']:+.2f}", sel["misses"],
                      f"{100 * conf['saved']:.0f} %", f"{conf['worst']:+.2f}", f"{conf['mean']:+.2f}", conf["misses"]])
    chosen = choose(grid)
    shipped = (EARLY_STOP["stop_window"], EARLY_STOP["stop_tol"])
    by_kind = {}
    for f in fits:
        by_kind.setdefault("paper" if "paper settings" in f[1] else "quality", []).append(outcome(f, *shipped))
    said = {k: summary(v) for k, v in by_kind.items()}
    head = ("window", "tol", "select: saved", "worst vs full", "new above paper",
            "confirm: saved", "worst vs full", "mean vs full", "new above paper")
    per_fit = [[o["mesh"], o["kind"], o["seed"], f"{o['paper']:.2f}", o["stop"], f"{100 * o['saved']:.0f} %",
                f"{o['aad']:.2f}", f"{o['full']:.2f}", f"{o['aad'] - o['full']:+.2f}"]
               for o in (outcome(f, *shipped) for f in fits)]
    text = (f"# The early stop on the finished fits\n\nGenerated by `python -m experiments.early_stop` from "
            f"{len(fits)} curves ({len(quality)} of the quality presets); nothing was fitted for it (see the "
            f"script's docstring for why a replay of the curve is the stopped fit). AAD in degrees; *saved* is "
            f"the share of the run's iterations left out; *worst vs full* the largest AAD increase over the same "
            f"fit at full length; *new above paper* the stopped fits above the paper's AAD that were not at "
            f"full length.\n\n## Settings (quality-preset fits; select: {', '.join(SELECT)})\n\n"
            + markdown_table(head, cells)
            + f"\n\nChosen by the rule (most saved, no fit above the paper, none more than {WORST} deg above its "
              f"full length): window {chosen[0]}, tol {chosen[1]}; shipped as `--early-stop`: window {shipped[0]}, "
              f"tol {shipped[1]}.\n\n"
            + "".join(f"With it, the {k} fits ({s['fits']}) save {100 * s['saved']:.0f} % of their iterations on "
                      f"average, AAD {s['mean']:+.2f} deg on average against their full length (worst "
                      f"{s['worst']:+.2f}); {s['misses']} stopped above the paper that were not at full length. "
                      for k, s in said.items())
            + "\n\n## Every fit with the shipped setting\n\n"
            + markdown_table(("mesh", "fit", "seed", "paper", "stops at", "saved", "AAD stopped", "AAD full",
                              "difference"), per_fit))
    out = args.results / "time_to_result" / "early_stop.md"
    write_text_atomic(out, text)
    print(text)
    if chosen != shipped:
        print(f"note: the rule now chooses {chosen}, the shipped setting is {shipped}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
