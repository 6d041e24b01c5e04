"""How a row is judged against the paper: the tolerance, the quality preset's rule, seed medians.

* A full-length DDMP row is ``ok`` where its AAD (the median of its seeds, where other seeds were
  fitted) is at most the paper's plus :data:`TOLERANCE` (0.3 deg on the paper's own inputs, 0.6
  on inputs synthesized here), else ``miss``; an AHD above :data:`AHD_FLAG` times the paper's is
  flagged, not failed.
* The quality preset ``beats`` the paper where its median is at most the paper's value.
* An early stop replayed over a finished fit's curve (:func:`stop_outcome`), and the setting chosen
  from a grid of them (:func:`choose_stop`): ``experiments.early_stop`` and ``experiments.movement_stop``.
"""
from __future__ import annotations

import json
import statistics
from pathlib import Path

import numpy as np

from ddmp.run.stopping import should_stop

from . import rows

TOLERANCE = {"exact": 0.3, "synthesized": 0.6}
AHD_FLAG = 1.2


def beats(median: float, paper: float) -> bool:
    """The judgement of the quality preset: the median at most the paper's value, at the paper's
    two decimals (so that a median of 1.2000000000000002 ties 1.20)."""
    return round(median, 2) <= paper


def within_tolerance(aad: float, paper: float, input_kind: str) -> bool:
    """A DDMP row's judgement: ``aad`` (its seed median where there is one) at most paper + tolerance."""
    return aad - paper <= TOLERANCE[input_kind]


def ahd_high(ahd: float, paper: float) -> bool:
    return ahd > AHD_FLAG * paper


def spread(values) -> dict:
    """``{"median", "min", "max"}`` of a row's seeds."""
    v = sorted(values)
    return {"median": float(np.median(v)), "min": v[0], "max": v[-1]}


def quality_column(cfg: dict, paper_aad: float, results: Path) -> dict:
    """The quality preset on a table row, where it was fitted: the median of its seeds, their
    range, and whether it beats the paper."""
    found = rows.preset_aads(cfg, results)
    if found is None:
        return {}
    if not found:
        return {"hq_status": "not run"}
    s = spread(found.values())
    return {"hq_seeds": " ".join(map(str, sorted(found))), "hq_median_aad_deg": s["median"],
            "hq_min_aad_deg": s["min"], "hq_max_aad_deg": s["max"],
            "hq_status": ("met" if beats(s["median"], paper_aad) else "missed")
            + ("" if len(found) > 1 else ", 1 seed of 2")}


def choose(results: Path):
    """The quality study's selection rule, fixed before the select fits ended: of the candidates
    with a full-length seed-0 fit on every select mesh, the one whose worst margin to the paper
    (``max over meshes of AAD - paper DDMP AAD``) is smallest, ties broken by the mean margin.
    The worst margin, not the mean, because the preset must beat the paper on every row.
    Returns ``(name, {name: (worst, mean)})``; the name is None while a candidate is unfinished."""
    margins = {}
    for cand in rows.CANDIDATES:
        m = []
        for cfg in rows.quality_rows("select"):
            path = rows.quality_dir(cfg, cand, 0, results) / "metrics.json"
            if not path.is_file():
                break
            m.append(json.loads(path.read_text())["output_aad_deg"] - rows.paper_aad(cfg))
        else:
            margins[cand] = (max(m), statistics.mean(m))
    name = min(margins, key=margins.get) if len(margins) == len(rows.CANDIDATES) else None
    return name, margins


# --------------------------------------------------------------------------- early stops on curves

STOP_WORST = 0.15      # deg: how much worse than its own full length a stopped fit may be


def stop_iteration(records: list, window: int, tol: float, warmup: int, rule: str = "loss") -> int:
    """Where a fit with this curve stops by ``rule`` (its last iteration where it does not)."""
    seen = []
    for r in records:
        seen.append(r)
        if should_stop(seen, window, tol, warmup, rule):
            return r["iteration"]
    return records[-1]["iteration"]


def stop_outcome(fit, window: int, tol: float, rule: str = "loss") -> dict:
    """Where a fit ``(mesh, kind, seed, paper AAD, warm-up, records)`` stops, and its AAD there and at full length."""
    mesh, kind, seed, paper, warm, records = fit
    aad = {r["iteration"]: r["aad_deg"] for r in records if "aad_deg" in r}
    last = records[-1]["iteration"]
    it = stop_iteration(records, window, tol, warm, rule)
    return {"mesh": mesh, "kind": kind, "seed": seed, "paper": paper, "stop": it, "iterations": last,
            "aad": aad[it], "full": aad[last], "saved": 1 - it / last}


def stop_summary(outcomes: list) -> dict:
    """Over :func:`stop_outcome`'s: the mean share saved, the worst and mean AAD change, the new misses."""
    if not outcomes:
        return {"fits": 0, "saved": 0.0, "worst": 0.0, "mean": 0.0, "misses": 0}
    return {"fits": len(outcomes), "saved": statistics.mean(o["saved"] for o in outcomes),
            "worst": max(o["aad"] - o["full"] for o in outcomes),
            "mean": statistics.mean(o["aad"] - o["full"] for o in outcomes),
            # stops that leave a fit above the paper's AAD which its full length was not above
            "misses": sum(o["aad"] > o["paper"] >= o["full"] for o in outcomes)}


def choose_stop(grid: dict):
    """The setting with the most saved over the quality fits, no miss and worst <= STOP_WORST."""
    ok = [(s["saved"], -k[1], k) for k, s in grid.items() if s["misses"] == 0 and s["worst"] <= STOP_WORST]
    return max(ok)[2] if ok else None
