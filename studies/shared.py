"""What the studies share: their candidates, the fit of a candidate, the selection rules, and
early stops replayed over finished curves. Each study (``studies/<name>/study.py``) imports this and
``experiments`` (the rows and the judging of the paper's tables), never another study.
"""
from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path
from typing import Optional

from ddmp.run.folder import fit_into
from ddmp.run.stopping import should_stop
from experiments import rows
from experiments.common import RESULTS, add_run_args, apply_run_args

HERE = Path(__file__).resolve().parent


def results_of(study: str) -> Path:
    """A study's own results folder, ``studies/<study>/results``."""
    return HERE / study / "results"


# overrides on the row's preset; the cosine decay is the fast presets' lever at full length
CANDIDATES = {
    "cosine": {"lr_schedule": "cosine", "lr_final": 0.1},
    "cosine-0.03": {"lr_schedule": "cosine", "lr_final": 0.03},
    "cosine-ema": {"lr_schedule": "cosine", "lr_final": 0.1, "output_ema": 0.98},
    "cosine-warmup": {"lr_schedule": "cosine", "lr_final": 0.1, "lr_warmup": 50},
    "cosine-bnf200": {"lr_schedule": "cosine", "lr_final": 0.1, "bnf_warmup": 200},
    "ema": {"output_ema": 0.98},           # averaging alone, at the paper's constant rate
}
COMMON = {"iterations": 1000, "precision": "auto"}
SELECT = ("sharp-sphere", "twelve")
# The candidate the shipped quality presets are made of (``ddmp/presets/<preset>-hq.yaml`` = the
# row preset + COMMON + its overrides, tested): the one choose picks from the select fits.
PRESET_CANDIDATE = rows.PRESET_CANDIDATE
HQ_PRESET = {"cad": "cad-hq", "non-cad": "non-cad-hq"}
FAST_PRESET = {"cad": "cad-fast", "non-cad": "non-cad-fast"}
# the quality schedule over the fewest iterations that reached the paper (studies.fewest): CAD only
SHORT_PRESET = {"cad": "cad-hq-short"}


# The shortest-fit study (studies.fewest): overrides on a CAD row's preset, the quality preset's
# schedule and average over fewer iterations. it300 (the schedule compressed) ended where the
# 1000-iteration fit is at its 300th (sharp-sphere 5.78 against 5.81). Larger steps were worse per
# iteration than the quality fit (twelve at 400: lr 0.03 2.82, at half width 3.19, against 1.84),
# and the cosine decay had already reached the paper sooner than the paper's constant rate, so the
# later candidates take smaller steps, or the quality schedule over 600 iterations. On fandisk the
# average lags in a short fit (cad-fast, without it, was at 1.87 deg at its 400th iteration, the
# quality fit at 2.45), so the last two are cad-fast's own settings (no average) and a shorter cad-fast.
_FAST = {"lr_schedule": "cosine", "lr_final": 0.1, "precision": "auto"}
_SHORT = {"lr_schedule": "cosine", "lr_final": 0.1, "output_ema": 0.98, "precision": "auto"}
HALF_WIDTHS = (16, 32, 64, 128, 128, 256, 256, 128, 128, 64, 32, 16)
FEWEST = {                                  # in the order they were fitted
    "it300": {**_SHORT, "iterations": 300},
    "narrow-lr3-it400": {**_SHORT, "iterations": 400, "lr_pos": 0.03, "lr_nrm": 0.03, "widths": HALF_WIDTHS},
    "narrow-lr2-it500": {**_SHORT, "iterations": 500, "lr_pos": 0.02, "lr_nrm": 0.02, "widths": HALF_WIDTHS},
    "lr3-it400": {**_SHORT, "iterations": 400, "lr_pos": 0.03, "lr_nrm": 0.03},
    "lr2-it500": {**_SHORT, "iterations": 500, "lr_pos": 0.02, "lr_nrm": 0.02},
    "lr05-it500": {**_SHORT, "iterations": 500, "lr_pos": 0.005, "lr_nrm": 0.005},
    "it600": {**_SHORT, "iterations": 600},
    "fast-it450": {**_FAST, "iterations": 450},
    "fast-it350": {**_FAST, "iterations": 350},
    # half width at the quality preset's own rate and length: 2.7x less per iteration on twelve (0.62
    # against 1.65-1.75 s), to tell the width from the larger rates above (it still lost: 1.34)
    "narrow-it1000": {**_SHORT, "iterations": 1000, "widths": HALF_WIDTHS},
    # the quality schedule over a length the 1000-iteration cad-hq fit had passed the paper at (its
    # 700th: twelve 0.97, sharp-sphere 4.52), since a compressed schedule ended where the long fit
    # was after as many iterations (it300, it600); and with the quality study's 50-iteration warm-up
    # of the rate, which was ahead of the plain cosine decay at 600 in that study (twelve 1.07
    # against 1.27, sharp-sphere 4.51 against 4.77)
    "it700": {**_SHORT, "iterations": 700},
    "warmup-it600": {**_SHORT, "iterations": 600, "lr_warmup": 50},
    # the warm-up at cad-fast's settings and shorter: in the quality study it put twelve at its 300th
    # iteration (1.72 deg) where the plain decay was at its 500th (1.69; 2.62 at its 300th), and
    # fandisk needed about 420 cad-fast iterations, where the 150 s target allows about 250
    "fast-warmup-it350": {**_FAST, "iterations": 350, "lr_warmup": 50},
    # which ended twelve at 1.43 deg (fast-it350: 2.04, cad-fast's 450: 1.52); so cad-fast's length with it
    "fast-warmup-it450": {**_FAST, "iterations": 450, "lr_warmup": 50},
    # fandisk only (the 150 s target's mesh; twelve missed at 350 already): how few iterations of
    # cad-fast with the warm-up end at the paper there (350 ended at 1.77, its curve 1.84 at 300)
    "fast-warmup-it300": {**_FAST, "iterations": 300, "lr_warmup": 50},
    "fast-warmup-it250": {**_FAST, "iterations": 250, "lr_warmup": 50},
}
#: the candidate the shipped ``cad-hq-short`` preset is made of (SHORT_PRESET), as ``select`` chose
FEWEST_PRESET = "warmup-it600"


def quality_rows(stage: str, mesh=None) -> list:
    """The DDMP rows a stage of the quality study fits: Table 3's on the selection meshes
    (``select``), or every row of Tables 1 and 3 with data (``confirm``)."""
    if stage == "select":
        return [c for c in rows.configs(3, None, "ddmp") if c["mesh"] in SELECT and (mesh is None or c["mesh"] == mesh)]
    return rows.preset_rows(mesh)


def quality_dir(cfg: dict, candidate: str, seed: int, quality: Path, iters=None) -> Path:
    """``<mesh>/<candidate>-s<seed>`` in the quality study's results; a shorter run (``--iters``, a
    smoke test) ``<candidate>-it<N>-s<seed>``, which the tables leave out."""
    short = f"-it{iters}" if iters is not None and iters != COMMON["iterations"] else ""
    return quality / cfg["mesh"] / f"{candidate}{short}-s{seed}"


def reference_rows() -> list:
    """The DDMP row of every mesh with data and a paper AAD, one per mesh: Table 1's, else Table 3's.
    The rows whose finished curves the time-to-result studies read."""
    out, seen = [], set()
    for cfg in rows.configs(1, variant="ddmp") + rows.configs(3, variant="ddmp"):
        if cfg["input"] == "no data" or rows.paper_aad(cfg) is None or cfg["mesh"] in seen:
            continue
        seen.add(cfg["mesh"])
        out.append(cfg)
    return out


def curve_runs(cfg: dict, results: Path = RESULTS, quality: Optional[Path] = None) -> tuple:
    """``(quality, reference)``: the run folders of the quality preset's finished fits on the row
    that kept a curve (by seed, in ``quality``: the quality study's results), and the row's own run
    at the paper's settings in ``results`` (``None`` without a finished curve)."""
    def finished(f: Path) -> bool:
        return (f / "curve.jsonl").is_file() and (f / "metrics.json").is_file()
    found = sorted(((quality or rows.QUALITY_FITS) / cfg["mesh"]).glob(f"{PRESET_CANDIDATE}-s*"))
    quality = [f for f in found if finished(f)]
    ref = rows.run_dir(cfg, results=results)
    return quality, (ref if finished(ref) else None)


def fit_candidate(cfg: dict, candidate: str, settings: dict, seed: int, folder: Path, *, results: Path = RESULTS,
                  device=None, progress: bool = True) -> dict:
    """A study's candidate (``settings``: config overrides) on a row, into ``folder``: checkpointed
    every 25 iterations, a finished fit reused, only the metrics (with the candidate) kept."""
    def run(checkpoint):
        result = rows.fit_row(cfg, device=device, progress=progress, results=results, seed=seed,
                         checkpoint=checkpoint, checkpoint_every=25, **settings)
        result.metrics["candidate"] = {"name": candidate, **settings}
        return result
    metrics, _ = fit_into(folder, run, stem=f"{cfg['mesh']}_{candidate}", reuse=True, keep_mesh=False)
    return metrics


def choose(quality: Path):
    """The quality study's selection rule, fixed before the select fits ended: of the candidates
    with a full-length seed-0 fit on every select mesh, the one whose worst margin to the paper
    (``max over meshes of AAD - paper DDMP AAD``) is smallest, ties broken by the mean margin.
    The worst margin, not the mean, because the preset must beat the paper on every row.
    Returns ``(name, {name: (worst, mean)})``; the name is None while a candidate is unfinished."""
    margins = {}
    for cand in CANDIDATES:
        m = []
        for cfg in quality_rows("select"):
            path = quality_dir(cfg, cand, 0, quality) / "metrics.json"
            if not path.is_file():
                break
            m.append(json.loads(path.read_text())["output_aad_deg"] - rows.paper_aad(cfg))
        else:
            margins[cand] = (max(m), statistics.mean(m))
    name = min(margins, key=margins.get) if len(margins) == len(CANDIDATES) else None
    return name, margins


# --------------------------------------------------------------------------- early stops replayed on curves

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


def add_out_arg(ap: argparse.ArgumentParser, out: Path) -> argparse.ArgumentParser:
    """``--out``: the study's own results folder (``--results`` stays the reproduction's, where the
    rows' inputs and their runs at the paper's settings are)."""
    ap.add_argument("--out", type=Path, default=out, help=f"the study's results (default: {out})")
    return ap


def study_args(description: str, candidates, chosen, argv=None, out: Optional[Path] = None) -> argparse.Namespace:
    """The arguments of a select/confirm/collect study over ``candidates`` (names): ``stage``,
    ``--candidates`` (default: all of them for ``select``, ``[chosen]`` otherwise), ``--seeds``,
    ``--mesh``, ``--out`` and the run arguments."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("stage", choices=("select", "confirm", "collect"))
    ap.add_argument("--candidates", nargs="+", choices=list(candidates), metavar="NAME",
                    help=f"default: every candidate for select, the chosen one ({chosen}) for confirm")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--mesh")
    add_out_arg(ap, out)
    args = apply_run_args(add_run_args(ap).parse_args(argv))
    args.out = Path(args.out).resolve()
    if args.candidates is None:
        args.candidates = list(candidates) if args.stage == "select" else [chosen]
    return args
