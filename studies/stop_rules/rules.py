"""The candidate stop rules, replayed over a finished fit's curve, and how one is chosen.

A curve is the list of a fit's records (one per 10-iteration sample; ``curve.jsonl``). A rule reads
only the samples up to where it stops, never the AAD, which :func:`judge` reads to score it
against the study's targets (:data:`WITHIN_BEST`, :data:`OVER_FIXED`, :data:`SAVED_AT_LEAST`).
"""
from __future__ import annotations

from ddmp.config import load_config
from ddmp.run.stopping import KEYS
from studies import shared

#: the preset a rule is chosen for
PRESET = "non-cad-hq"


def outcome(records: list) -> dict:
    """A finished curve's best AAD and its iteration, its last iteration and the AAD there."""
    aad = {r["iteration"]: r["aad_deg"] for r in records if "aad_deg" in r}
    best = min(aad, key=aad.get)
    last = records[-1]["iteration"]
    return {"aad": aad, "best_it": best, "best": aad[best], "last": last, "full": aad[last]}


def stop_at_minimum(records: list, key: str, patience: int, warmup: int):
    """``(stop, returned)``: the first sample after ``warmup`` at which ``key`` has not reached a
    new minimum for ``patience`` samples, and the sample of that minimum (the last sample and its
    minimum where it never stops)."""
    best_it, best, since = None, float("inf"), 0
    samples = [r for r in records if key in r and r["iteration"] > warmup]
    for r in samples:
        if r[key] < best:
            best_it, best, since = r["iteration"], r[key], 0
        else:
            since += 1
            if since >= patience:
                return r["iteration"], best_it
    return records[-1]["iteration"], best_it if best_it is not None else records[-1]["iteration"]


def replay(records: list, rule: str, params: tuple, warmup: int):
    """``(stop, returned)`` iterations of ``rule`` with ``params`` on a finished fit's records."""
    if rule in ("loss", "movement", "whiteness"):
        window, tol = params
        it = shared.stop_iteration(records, window, tol, warmup, rule)
        return it, it
    (patience,) = params
    return stop_at_minimum(records, rule, patience, warmup)


#: the candidate rules and their settings
GRID = {
    "loss": [(w, t) for w in (100, 150, 200, 300) for t in (0.005, 0.01, 0.02, 0.03)],
    "movement": [(w, t) for w in (100, 200) for t in (5e-5, 1e-4, 2e-4, 5e-4)],
    "whiteness": [(w, t) for w in (10, 30)
                  for t in (-0.08, -0.07, -0.065, -0.06, -0.055, -0.05, -0.04, -0.03, -0.02, -0.01, 0.0, 0.02)],
    "wmv": [(p,) for p in (5, 10, 20, 30)],
    "face_turn": [(p,) for p in (5, 10, 20, 30)],
    "normal_turn": [(p,) for p in (5, 10, 20, 30)],
}
WITHIN_BEST, OVER_FIXED, SAVED_AT_LEAST = 0.05, 0.05, 0.30      # deg, deg, mean share: the study's targets


def key_of(rule: str) -> str:
    """The record field ``rule`` reads."""
    return KEYS.get(rule, rule)


def label_of(rule: str, params: tuple) -> str:
    """``"whiteness 10, -0.065"``: a rule and its setting, as the tables name them."""
    return f"{rule} {', '.join(f'{v:g}' for v in params)}"


def judge(curves: dict, rule: str, params: tuple, warmup: int):
    """Over those of ``{name: records}`` that record what ``rule`` reads: the worst AAD above each
    curve's best and above its fixed length, the mean share of iterations saved, and how many curves
    (``None`` where none records it: a fit made before the statistic was)."""
    above_best, above_fixed, saved = [], [], []
    for records in curves.values():
        if not any(key_of(rule) in r for r in records):
            continue
        aad = {r["iteration"]: r["aad_deg"] for r in records if "aad_deg" in r}
        stop, returned = replay(records, rule, params, warmup)
        last = records[-1]["iteration"]
        above_best.append(aad[returned] - min(aad.values()))
        above_fixed.append(aad[returned] - aad[last])
        saved.append(1 - stop / last)
    if not saved:
        return None
    return {"best": max(above_best), "fixed": max(above_fixed), "saved": sum(saved) / len(saved), "n": len(saved)}


def choose(curves: dict, warmup: int):
    """Among the settings that meet the three targets on every curve, the one that returns the
    least above each curve's best (its worst case), then the one that saves the most; ``None``
    where none meets them. The margin comes first because the rule must hold on meshes it was not
    chosen on; the saving is a target to meet, not the thing to maximise."""
    ok = [(round(j["best"], 6), -j["saved"], rule, params) for rule, grid in GRID.items() for params in grid
          for j in [judge(curves, rule, params, warmup)]
          if j is not None and j["n"] == len(curves) and j["best"] <= WITHIN_BEST and j["fixed"] <= OVER_FIXED
          and j["saved"] >= SAVED_AT_LEAST]
    return min(ok)[2:] if ok else None


def shipped_stop(preset: str = PRESET) -> tuple:
    """``(rule, (window, tol))``: the stop that ``preset`` has on."""
    cfg = load_config(preset)
    return cfg.stop_rule, (cfg.stop_window, cfg.stop_tol)
