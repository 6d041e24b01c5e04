"""The validation stop (``stop_rule: validation``, :mod:`ddmp.method.holdout`) on the held-out
meshes: each fitted twice with the quality preset for its full length, without a hold-out and with
``holdout`` (fp32, the same chip, seed 0 or ``--seeds``: the networks' and the hold-out's draw), into
``results/validation/<name>-h<fraction>[-s<seed>]/``. A fit with and one without the hold-out differ
by the hold-out and by where their trajectories part; the fits of other seeds measure the second.

The rule is replayed over the hold-out fit's curve for each window of :data:`WINDOWS`: it stops at
the first sample where the least held-out error so far is ``window`` iterations old (and the fit
``window`` past E_bnf's warm-up), and returns the output of that least sample. What it returns is
read from the same curve (the AAD is recorded every 10 iterations, as the held-out error is), and
set beside the curve's best, the fixed length, and the fit without the hold-out at the same
iteration: the hold-out's own cost. The fit without the hold-out, stopped at window 50's return,
is what ``holdout_refit: true`` returns (the same fit, bit for bit: ``tests/test_holdout.py``), for
the hold-out fit's iterations to its stop on top of its own. The samples are read unrounded from the fit's ``log.jsonl``
(:func:`samples`): the held-out error moves in its 4th digit near its minimum, which fits saved
before ``curve.jsonl`` kept it exact had rounded away.
"""
from __future__ import annotations

import re
from pathlib import Path

from ddmp.apps.cli import main as ddmp
from ddmp.config import load_config
from ddmp.io.data import find_mesh
from ddmp.io.files import markdown_table, write_text_atomic
from ddmp.run.folder import finished, finished_curve, read_log
from ddmp.run.stopping import best_sample, past_minimum

from . import heldout
from .rules import PRESET, key_of, outcome, shipped_stop
from .rules import replay as replay_rule

#: the windows (iterations) the rule is replayed with
WINDOWS = (50, 100, 200)

#: the plateau rule's ``(window, fraction)`` grid, and the pair chosen on nicolo-15k's three iid
#: hold-out fits (both seeds, both normals) before any other mesh was fitted with a hold-out
PLATEAU_GRID = tuple((w, f) for w in (50, 100, 200) for f in (0.01, 0.003, 0.001))
PLATEAU = (100, 0.001)
CHOSEN_ON = ("nicolo-15k",)

#: the CAD rows (issue 60: does the stop hold where the CAD presets are fixed-length today?): the
#: paper's own noisy inputs, fitted with the CAD quality preset; name -> preset
CAD = {"fandisk": "cad-hq", "block": "cad-hq"}


def meshes() -> tuple:
    """Every mesh the validation stage fits, the organic ones first."""
    return (*heldout.HELDOUT, *heldout.VALIDATION_ONLY, *CAD)


def preset_of(name: str) -> str:
    return CAD.get(name, PRESET)


def inputs(name: str, out: Path) -> tuple[Path, Path]:
    """``(noisy, gt)`` of a validation mesh: a CAD row's are the paper's files, a held-out mesh's
    are made (:func:`studies.stop_rules.heldout.make_input`)."""
    if name in CAD:
        return find_mesh(name, "noise"), find_mesh(name, "gt")
    return heldout.make_input(name, out)


def _hold_out_tag(fraction: float, normals: str, rings: int = 0) -> str:
    """``h<fraction>``, ``-r<rings>`` for discs, and ``-filled`` for filled normals (nothing to fill
    or make discs of without a hold-out)."""
    return f"h{fraction:g}" + (f"-r{rings}" if fraction and rings else "") + \
        ("-filled" if fraction and normals == "filled" else "")


def folder_of(out: Path, name: str, fraction: float, seed: int = heldout.SEED, normals: str = "dropped",
              rings: int = 0) -> Path:
    return out / "validation" / (f"{name}-{_hold_out_tag(fraction, normals, rings)}"
                                 + (f"-s{seed}" if seed != heldout.SEED else ""))


def fit(name: str, out: Path, fraction: float, threads=None, quiet: bool = False, seed: int = heldout.SEED,
        normals: str = "dropped", rings: int = 0, iters: int = 0) -> int:
    """One fit of held-out mesh ``name`` with a hold-out of ``fraction`` (0: none) in discs of
    ``rings`` rings, ``seed`` and ``holdout_normals: normals``, for the preset's length (or ``iters``),
    resumed from its checkpoint where one is there, reused where finished; the exit status."""
    folder = folder_of(out, name, fraction, seed, normals, rings)
    if finished(folder) is not None:
        return 0
    noisy, gt = inputs(name, out)
    tag, preset = _hold_out_tag(fraction, normals, rings), preset_of(name)
    # one config per hold-out and preset (the organic preset's keep their first names)
    config = out / "validation" / "configs" / (f"{tag}.yaml" if preset == PRESET else f"{preset}-{tag}.yaml")
    write_text_atomic(config, f"base: {preset}\nholdout: {fraction:g}\n"
                      + f"holdout_rings: {rings}\n" * bool(fraction and rings)
                      + "holdout_normals: filled\n" * bool(fraction and normals == "filled") + "precision: fp32\n")
    args = ["denoise", str(noisy), "--gt", str(gt), "--config", str(config), "--seed", str(seed),
            "--no-early-stop", "--checkpoint-every", "25", "-o", str(folder)] + ["--iters", str(iters)] * bool(iters)
    return ddmp(args + ["--threads", str(threads)] * bool(threads) + ["--quiet"] * quiet)


def replay(records: list, window: int, warmup: int):
    """``(stop iteration, returned record)`` of the shipped validation rule
    (:func:`ddmp.run.stopping.past_minimum`) over ``records`` (1-based, every 10th iteration, as
    ``curve.jsonl`` keeps them); the last sample's where it never stops."""
    for k in range(1, len(records) + 1):
        if past_minimum(records[:k], window, warmup):
            return records[k - 1]["iteration"], best_sample(records[:k])
    return records[-1]["iteration"], best_sample(records)


def plateau(records: list, window: int, fraction: float):
    """``(stop iteration, returned record)`` of the plateau rule, a candidate (not in ddmp): stop at
    the first sample where the held-out error fell by less than ``fraction`` of its fall since the
    first sample over the last ``window`` iterations, and return the least sample so far.

        e(t - window) - e(t) < fraction * (e(t_1) - e(t))

    The level is the curve's own (scale-free), so it reads nothing of the noise's size. The minimum
    rule (:func:`replay`) waits for a rise that the positions' error, dominated by the noise
    variance, makes only slowly or never; this one stops where the error stops falling."""
    records = [r for r in records if "holdout_error" in r]
    by_iteration = {r["iteration"]: r["holdout_error"] for r in records}
    first = records[0]["holdout_error"]
    for k, r in enumerate(records):
        before = by_iteration.get(r["iteration"] - window)
        if before is not None and before - r["holdout_error"] < fraction * (first - r["holdout_error"]):
            return r["iteration"], best_sample(records[:k + 1])
    return records[-1]["iteration"], best_sample(records)


def samples(folder: Path):
    """A finished fit's sampled records (its curve's iterations), unrounded from its ``log.jsonl``
    where it kept one (the last record of an iteration, where a resumed fit wrote it twice); its
    ``curve.jsonl`` else; ``None`` where it has not finished."""
    curve = finished_curve(folder)
    if curve is None or not (folder / "log.jsonl").is_file():
        return curve
    logged = {r["iteration"]: r for r in read_log(folder / "log.jsonl")}
    return [logged.get(r["iteration"], r) for r in curve]


def _returned(returned: dict, stop: int, best: dict, last: dict) -> list:
    """The cells of one rule's return: the AAD returned and where, over the curve's best, saved."""
    return [f"{returned['aad_deg']:.2f} at {returned['iteration']} (stop {stop})",
            f"{returned['aad_deg'] - best['aad_deg']:+.2f}", f"{1 - stop / last['iteration']:.0%}"]


def transferred(plain: dict, iteration: int) -> str:
    """The fit without a hold-out (``plain``: its AAD by iteration) at ``iteration``, against its
    own best: what returning that fit, stopped where the hold-out fit's rule stopped, would give."""
    over = over_best(plain, iteration)
    return "" if over is None else f"{plain[iteration]:.2f} ({over:+.2f})"


def both_fits(stop: int, returned: int, fixed: int) -> str:
    """A rule used as a length finder (``holdout_refit``): the hold-out fit to its stop, then the
    fit without it to the return, against the fixed length (the share saved; negative: more)."""
    return f"{stop} + {returned} ({1 - (stop + returned) / fixed:.0%})"


def over_best(plain: dict, iteration: int):
    """The fit without a hold-out at ``iteration`` over its own best (``None`` where not sampled)."""
    return plain[iteration] - min(plain.values()) if iteration in plain else None


def on_normals(records: list) -> list:
    """``records`` with the normals' held-out error (``holdout_normal_error``, discs only) in place of
    the positions', so that :func:`replay` runs the same rule on it."""
    return [{**r, "holdout_error": r["holdout_normal_error"]} if "holdout_normal_error" in r else r for r in records]


def own_stop(records: list, preset: str, warmup: int) -> str:
    """Where the stop that ``preset`` ships (:func:`rules.shipped_stop`) stops a fit without a
    hold-out, run with ``--no-early-stop``: the AAD it returns there, over the curve's best, and
    the share of the fit's iterations saved; ``"off"`` where the preset has no stop, blank where the
    fit did not record what the rule reads."""
    rule, params = shipped_stop(preset)
    if rule == "off":
        return "off"
    if not any(key_of(rule) in r for r in records):
        return ""
    stop, returned = replay_rule(records, rule, params, warmup)
    o = outcome(records)
    aad = o["aad"][returned]
    return f"{aad:.2f} at {returned} ({aad - o['best']:+.2f}; {1 - stop / o['last']:.0%} saved)"


def parse(folder: Path) -> tuple:
    """``(name, fraction, seed, normals, rings)`` of a fit's folder (:func:`folder_of`)."""
    m = re.fullmatch(r"(.+)-h([0-9.e-]+?)(?:-r(\d+))?(-filled)?(?:-s(\d+))?", folder.name)
    return m[1], float(m[2]), int(m[5] or heldout.SEED), "filled" if m[4] else "dropped", int(m[3] or 0)


def table(out: Path) -> str:
    lines, plain_lines, grid_lines = [], [], []
    for folder in sorted((out / "validation").glob("*-h*"), key=lambda f: parse(f)[2::-1] + parse(f)[3:]):
        name, fraction, seed, normals, rings = parse(folder)
        records = samples(folder)
        if records is None:
            continue
        warmup = load_config(preset_of(name)).bnf_warmup
        metrics = finished(folder)
        scored = [r for r in records if "aad_deg" in r]
        best, last = min(scored, key=lambda r: r["aad_deg"]), scored[-1]
        if fraction == 0:
            plain_lines.append([name, seed, f"{best['aad_deg']:.2f} at {best['iteration']}", f"{last['aad_deg']:.2f}",
                                own_stop(records, preset_of(name), warmup)])
            continue
        plain = samples(folder_of(out, name, 0, seed))
        at = {r["iteration"]: r["aad_deg"] for r in plain or () if "aad_deg" in r}
        cost = (f"{last['aad_deg'] - at[last['iteration']]:+.2f} at {last['iteration']}; "
                f"{best['aad_deg'] - at[best['iteration']]:+.2f} at {best['iteration']}") if at else "not run"
        what = f"{fraction:g}" + f", discs of {rings} rings" * bool(rings) + ", normals filled" * (normals == "filled")
        scores = [("", records)]
        if any("holdout_normal_error" in r for r in records):
            scores.append((", scored on the normals inside the discs", on_normals(records)))
        for label, curve in scores:         # the rule on the positions' error, and on the normals' where recorded
            line = [name, seed, what + label, metrics.get("holdout_scored", ""),
                    f"{best['aad_deg']:.2f} at {best['iteration']}", f"{last['aad_deg']:.2f}", cost]
            returns = [replay(curve, window, warmup) for window in WINDOWS]
            for stop, returned in returns:
                line += _returned(returned, stop, best, last)
            (stop, returned), fixed = returns[0], last["iteration"]
            # holdout_refit: the hold-out fit to its stop, then the fit without it to the return
            line += [transferred(at, returned["iteration"]), both_fits(stop, returned["iteration"], fixed)]
            stop, returned = plateau(curve, *PLATEAU)
            line += _returned(returned, stop, best, last) + [transferred(at, returned["iteration"]),
                                                             both_fits(stop, returned["iteration"], fixed)]
            lines.append(line)
            role = "choice" if name in CHOSEN_ON else "confirm"
            cells = []
            for window, fraction in PLATEAU_GRID:
                stop, returned = plateau(curve, window, fraction)
                over = over_best(at, returned["iteration"])
                cells.append(f"{returned['aad_deg'] - best['aad_deg']:+.2f} / "
                             + ("-" if over is None else f"{over:+.2f}") + f" ({stop})")
            grid_lines.append([name, role, seed, what + label] + cells)
    head = ["fit", "seed", "hold-out", "scored vertices", "curve's best", "fixed length",
            "hold-out's cost (AAD with - without, same seed)"]
    for window in WINDOWS:
        head += [f"validation, window {window}", "- best", "saved"]
    head += [f"refit (`holdout_refit`): without the hold-out at window {WINDOWS[0]}'s return (- its best)",
             "refit's iterations: both fits (saved)"]
    head += ["plateau {} / {:g}".format(*PLATEAU), "- best", "saved", "without the hold-out at its return (- its best)",
             "as a length finder: both fits (saved)"]
    text = markdown_table(head, lines) if lines else "No hold-out fit has finished.\n"
    if grid_lines:
        text += ("\nThe plateau rule (`plateau`, a candidate not in ddmp) over its grid, window / fraction: "
                 "the hold-out fit's return over its own curve's best / the fit without the hold-out stopped "
                 "there over its best (stop iteration). Chosen, {} / {:g}, on the choice fits only; the "
                 "confirm fits are read with it unchanged.\n\n".format(*PLATEAU)
                 + markdown_table(["fit", "role", "seed", "hold-out"]
                                  + [f"{w} / {f:g}" for w, f in PLATEAU_GRID], grid_lines))
    if plain_lines:
        text += ("\nThe fits without a hold-out, by seed (the spread that the cost column's one seed "
                 "cannot tell from the hold-out's own cost):\n\n"
                 + markdown_table(["fit", "seed", "curve's best", "fixed length",
                                   "the preset's own stop (`stop_rule`): returned (- best; saved)"], plain_lines))
    return text
