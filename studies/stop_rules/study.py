"""Stopping organic fits at their best without ground truth: the fits, with every statistic a rule could read.

    python -m studies.stop_rules fit [--set choose|confirm] [--only ankylosaurus fertility-n0.3] [--threads 1]
    python -m studies.stop_rules fit --preset non-cad-fast     # the same rows with the fast preset
    python -m studies.stop_rules collect
    python -m studies.stop_rules scan [--mesh angel] [--threads 1]
    python -m studies.stop_rules heldout [--only nicolo-15k] [--threads 1]

``fit`` fits the quality preset (``non-cad-hq``, 1000 iterations, seed 0, fp32) on the organic rows, with
every 10-iteration sample recording what :func:`ddmp.run.stopping.sample_statistics` measures
(``move``, ``face_turn``, ``normal_turn``, ``wmv``, beside the loss terms and, for scoring only,
the AAD). The rows to choose a rule on (``--set choose``): Table 1's ankylosaurus and fertility
at their own noise, and the same two meshes at 0.3 mean edge lengths (about 28k-30k faces each);
to confirm it on (``--set confirm``): nicolo (Table 1), carter and grayloc (Table 3). Each fit goes to
``studies/stop_rules/results/<name>-s0/``, checkpointed every 25 iterations (a stopped fit
continues when run again; a finished one is reused). ``--preset non-cad-fast`` fits the choice rows
with the fast preset (450 iterations) instead, into ``results/non-cad-fast/``, to see whether the
rule chosen for the quality preset holds there too.

``collect`` writes ``results/stop_rules.md``: for every finished fit its curve's best AAD and
iteration, the fixed-length AAD, and what the shipped loss stop returns; then every candidate rule
of :data:`GRID`, replayed over the curves (a rule only reads a curve's samples up to where it
stops, never the AAD), with the setting chosen on the ``choose`` fits by :func:`choose`.

``scan`` fits the two real scans of ``experiments.real_scans`` (no ground truth) with the
``real-scan`` preset past its 50 iterations, to :data:`SCAN_ITERS` (the preset's rate is constant,
so the first 50 are the preset's fit, bit for bit), keeping the mesh every 10 iterations; then it
renders the input, the preset's output at 50 and the output where the quality preset's own stop
(:func:`shipped_stop`) stops it, into
``results/figures/``, and adds where each scan stops to ``results/stop_rules.md``.

A rule either stops and returns the output there (``loss``, ``move``: the first part of the
fixed-length fit, bit for bit), or stops once its statistic has not reached a new minimum for
``patience`` samples and returns the output of the sample where it was lowest (``wmv``,
``face_turn``, ``normal_turn``: the best sample of the fixed-length fit, exactly, where the fit
keeps that sample's output).

``heldout`` fits the held-out meshes of :mod:`studies.stop_rules.heldout` (confirm meshes decimated
to 15k faces, re-noised) with the quality preset, and ``collect`` reports the shipped stop on them.

The rules, their replay and the choice are in :mod:`studies.stop_rules.rules`; the real scans in
:mod:`studies.stop_rules.scan`; the held-out meshes in :mod:`studies.stop_rules.heldout`; this
module fits the rows and writes the tables; the statistics beside the shipped rules' are added to
the fits by the hook of :mod:`studies.stop_rules.statistics`.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ddmp.config import EARLY_STOP, load_config
from ddmp.errors import InputError
from ddmp.io.files import markdown_table, write_text_atomic
from ddmp.run.folder import finished_curve, fit_into
from experiments import real_scans, rows
from experiments.common import add_run_args, apply_run_args
from studies import shared

from . import correlated, heldout, validation
from .rules import (
    GRID,
    OVER_FIXED,
    PRESET,
    SAVED_AT_LEAST,
    WITHIN_BEST,
    choose,
    judge,
    key_of,
    label_of,
    outcome,
    replay,
    shipped_stop,
)
from .scan import SCAN_ITERS, SCAN_PRESET, fit_scan, scan_table
from .statistics import StudyStatistics

OUT = shared.results_of("stop_rules")
SEED = 0
#: the presets the study fits; the first is the one a rule is chosen for, its fits at the top of OUT,
#: the others' in a folder of their own name
PRESETS = (PRESET, "non-cad-fast")
#: name -> (table, mesh, noise level or None for the row's own input)
FITS = {
    "choose": {"ankylosaurus": (1, "ankylosaurus", None), "fertility": (1, "fertility", None),
               "ankylosaurus-n0.3": (1, "ankylosaurus", 0.3), "fertility-n0.3": (1, "fertility", 0.3)},
    "confirm": {"nicolo": (1, "nicolo", None), "carter": (3, "carter", None), "grayloc": (3, "grayloc", None)},
}


def row_of(table: int, mesh: str, level) -> dict:
    """The DDMP row of ``mesh`` in ``table``, with its synthesized input's noise level replaced."""
    (cfg,) = rows.configs(table, mesh, "ddmp")
    if level is None:
        return cfg
    if cfg["input"] != "synthesized":
        raise ValueError(f"{mesh}: the paper's own input has no noise level to change")
    return {**cfg, "noise_level": level, "slug": f"{cfg['slug']}-n{level}"}


def fits_of(out: Path, preset: str = PRESET) -> Path:
    """The folder of ``preset``'s fits."""
    return out if preset == PRESET else out / preset


def fit_one(name: str, cfg: dict, results: Path, out: Path = OUT, device=None, progress=True, iters=None,
            preset: str = PRESET) -> dict:
    # the whole curve, in fp32 on every chip: the rule was chosen on fp32 fits, and a resumed fit
    # must not change precision where ``auto`` would give bf16
    settings = {"seed": SEED, "early_stop": False, "precision": "fp32", **({"iterations": iters} if iters else {})}

    def run(checkpoint):
        return rows.fit_row(cfg, preset=preset, device=device, progress=progress, results=results,
                            checkpoint=checkpoint, checkpoint_every=25, hooks=[StudyStatistics()], **settings)
    folder = fits_of(out, preset) / (f"{name}-s{SEED}" if iters is None else f"{name}-it{iters}-s{SEED}")
    metrics, _ = fit_into(folder, run, stem=f"{name}_{preset}", reuse=True, keep_mesh=False)
    return metrics


def curves_of(out: Path, split: str, preset: str = PRESET) -> dict:
    found = {}
    for name in FITS[split]:
        records = finished_curve(fits_of(out, preset) / f"{name}-s{SEED}")
        if records is not None:
            found[name] = records
    return found


def grid_table(out: Path, warmup: int) -> str:
    choose_curves, confirm_curves = curves_of(out, "choose"), curves_of(out, "confirm")
    if not choose_curves:
        return "No fit of the choice set has finished: nothing is chosen.\n"
    def cells(j, of):
        if j is None:
            return ["not recorded", "", ""] if of else ["", "", ""]
        n = "" if j["n"] == len(of) else f" ({j['n']} of {len(of)} fits)"
        return [f"{j['best']:+.2f}{n}", f"{j['fixed']:+.2f}", f"{100 * j['saved']:.0f} %"]
    lines = []
    for rule, grid in GRID.items():
        for params in grid:
            c, f = judge(choose_curves, rule, params, warmup), judge(confirm_curves, rule, params, warmup)
            lines.append([rule, ", ".join(f"{v:g}" for v in params), *cells(c, choose_curves),
                          *cells(f, confirm_curves)])
    chosen = choose(choose_curves, warmup)
    head = ["rule", "setting", "choose: worst above best", "above fixed", "saved",
            "confirm: worst above best", "above fixed", "saved"]
    said = (f"Chosen among the settings measured on all {len(choose_curves)} choice fits that meet the targets "
            f"(within {WITHIN_BEST} deg of each curve's best, at most {OVER_FIXED} above its fixed length, at least "
            f"{100 * SAVED_AT_LEAST:.0f} % of the iterations saved on average): the least above the best in the worst "
            "case, then the most saved: "
            + (f"**{label_of(*chosen)}**." if chosen else "none meets the targets."))
    if confirm_curves and len(confirm_curves) < len(FITS["confirm"]):
        said += (f" The confirm columns are over the {len(confirm_curves)} of {len(FITS['confirm'])} confirm fits "
                 f"finished so far ({', '.join(confirm_curves)}).")
    return said + "\n\n" + markdown_table(head, lines)


#: the rules each fit's line reports, beside the grid: the shipped loss stop and the residual's whiteness
REPORTED = {"shipped loss stop": ("loss", (EARLY_STOP["stop_window"], EARLY_STOP["stop_tol"])),
            "residual white": ("whiteness", (10, 0.0))}


def shipped_and_white() -> dict:
    """The rules a line of another preset's or a held-out fit reports: the quality preset's shipped
    stop, and the residual's white point."""
    shipped = shipped_stop()
    return {f"{PRESET}'s stop ({label_of(*shipped)})": shipped, "residual white": REPORTED["residual white"]}


def fit_line(records: list, warmup: int, reported: dict = REPORTED) -> list:
    """A finished fit's cells: its best and fixed-length AAD, then for each rule of ``reported``
    the AAD it returns and where, that minus the best, and the iterations it saves."""
    o = outcome(records)
    aad = o["aad"]
    cells = [f"{o['best']:.2f} at {o['best_it']}", f"{o['full']:.2f} at {o['last']}"]
    for rule, params in reported.values():
        if not any(key_of(rule) in r for r in records):
            cells += ["not recorded", "", ""]
            continue
        stop, returned = replay(records, rule, params, warmup)
        cells += [f"{aad[returned]:.2f} at {returned}", f"{aad[returned] - o['best']:+.2f}",
                  f"{100 * (1 - stop / o['last']):.0f} %"]
    return cells


#: the organic meshes whose quality-preset fits the quality study kept (bf16 on AMX Xeons, seeds 0 and 1,
#: before the statistics other than the loss terms were recorded): the loss rules can be replayed on them
EARLIER_MESHES = ("ankylosaurus", "fertility", "nicolo", "carter", "grayloc")


def earlier_curves(quality: Path = rows.QUALITY_FITS) -> dict:
    found = {}
    for mesh in EARLIER_MESHES:
        for folder in sorted((quality / mesh).glob(f"{shared.PRESET_CANDIDATE}-s*")):
            records = finished_curve(folder)
            if records is not None:
                found[f"{mesh} {folder.name.rsplit('-', 1)[1]}"] = records
    return found


def earlier_table(warmup: int, quality: Path = rows.QUALITY_FITS) -> str:
    """The loss rules over the quality study's organic fits: each fit's line, then the grid's loss settings."""
    curves = earlier_curves(quality)
    if not curves:
        return "None found.\n"
    loss = {k: v for k, v in REPORTED.items() if v[0] == "loss"}
    head = ["fit", "curve's best", "fixed length", *[c for label in loss for c in (label, "- best", "saved")]]
    fits = markdown_table(head, [[name, *fit_line(r, warmup, loss)] for name, r in curves.items()])
    lines = []
    for params in GRID["loss"]:
        j = judge(curves, "loss", params, warmup)
        lines.append(["loss", ", ".join(f"{v:g}" for v in params), f"{j['best']:+.2f}", f"{j['fixed']:+.2f}",
                      f"{100 * j['saved']:.0f} %"])
    grid = markdown_table(["rule", "setting", "worst above best", "above fixed", "saved"], lines)
    return fits + "\n" + grid


def fits_table(out: Path, preset: str, warmup: int, reported: dict, splits=tuple(FITS)) -> str:
    """The fits of ``preset`` in ``splits``: each one's best and fixed-length AAD, and what each rule
    of ``reported`` returns."""
    lines = []
    for split in splits:
        for name in FITS[split]:
            records = finished_curve(fits_of(out, preset) / f"{name}-s{SEED}")
            if records is None:
                lines.append([name, split, "not run"] + [""] * (1 + 3 * len(reported)))
                continue
            lines.append([name, split, *fit_line(records, warmup, reported)])
    head = ["fit", "split", "curve's best (AAD deg at iteration)", "fixed length"]
    for label in reported:
        head += [label, "- best", "saved"]
    return markdown_table(head, lines)


def other_preset(out: Path, preset: str) -> str:
    """``preset``'s fits under the quality preset's shipped stop, then the whiteness settings judged on them."""
    cfg = load_config(preset)
    warmup, reported = cfg.bnf_warmup, shipped_and_white()
    curves = curves_of(out, "choose", preset)
    lines = []
    for params in GRID["whiteness"]:
        j = judge(curves, "whiteness", params, warmup)
        if j is not None:
            lines.append([label_of("whiteness", params), f"{j['best']:+.2f}", f"{j['fixed']:+.2f}",
                          f"{100 * j['saved']:.0f} %", str(j["n"])])
    chosen = choose(curves, warmup) if curves else None
    said = (f"Generated with the rest from `python -m studies.stop_rules fit --preset {preset}` ({cfg.iterations} "
            f"iterations, seed {SEED}; the AAD for scoring only). The rule chosen on these fits alone, as for "
            f"{PRESET}: " + (f"**{label_of(*chosen)}**." if chosen else "none meets the targets.") + "\n\n")
    return (said + fits_table(out, preset, warmup, reported, ("choose",)) + "\n"
            + markdown_table(["whiteness setting", "worst above best", "above fixed", "saved", "fits"], lines))


def heldout_table(out: Path) -> str:
    """Each held-out fit (:mod:`studies.stop_rules.heldout`): its input, its best and fixed-length
    AAD, and what the quality preset's shipped stop and the white point return."""
    warmup = load_config(PRESET).bnf_warmup
    reported = shipped_and_white()
    done = heldout.curves(out, lengths=True)
    lines = []
    for name, (mesh, level) in heldout.HELDOUT.items():
        if name not in done:
            lines.append([name, f"{mesh}, {heldout.FACES} faces, noise {level}", "not run"]
                         + [""] * (2 + 3 * len(reported)))
        for label in [k for k in done if k == name or k.startswith(f"{name}-it")]:
            metrics, records = done[label]
            lines.append([label, f"{mesh}, {metrics['n_faces']} faces, noise {level}",
                          f"{metrics['input_aad_deg']:.2f}", *fit_line(records, warmup, reported)])
    head = ["fit", "input", "input AAD", "curve's best", "fixed length"]
    for label in reported:
        head += [label, "- best", "saved"]
    return markdown_table(head, lines)


def collect(out: Path = OUT) -> str:
    warmup = load_config(PRESET).bnf_warmup
    chosen = choose(curves_of(out, "choose"), warmup)
    reported = {**REPORTED, **({f"chosen ({label_of(*chosen)})": chosen} if chosen else {})}
    others = "".join(f"\n## The same study with {preset}\n\n" + other_preset(out, preset) for preset in PRESETS[1:])
    white = REPORTED["residual white"][1]
    return ("# Stopping organic fits at their best\n\nGenerated by `python -m studies.stop_rules collect` from the "
            f"fits of `python -m studies.stop_rules fit` ({PRESET}, seed {SEED}; the AAD is read for scoring "
            "only). Each rule is replayed over the fit's curve: the shipped `--early-stop` (loss plateau, window "
            f"{EARLY_STOP['stop_window']}, tol {EARLY_STOP['stop_tol']}) and the residual's whiteness (`stop_rule: "
            f"whiteness`, window {white[0]}, tol {white[1]:g}: the first sample where the neighbour correlation of "
            "the output's residual is at most 0). \"not recorded\": the fit was made before the statistic was.\n\n"
            + fits_table(out, PRESET, warmup, reported) + "\n## Every candidate rule\n\n" + grid_table(out, warmup)
            + others
            + "\n## Held-out meshes\n\nGenerated by `python -m studies.stop_rules heldout`: the ground truth of a "
            f"confirm mesh decimated to {heldout.FACES} faces (`igl.decimate`), Gaussian noise along its normals "
            f"(seed {heldout.SEED}), fitted with {PRESET} for its full length. No rule was chosen on these.\n\n"
            + heldout_table(out)
            + "\n## The validation stop on the held-out meshes\n\nGenerated by `python -m studies.stop_rules "
            "validation`: each held-out mesh fitted with a hold-out (`holdout`, ddmp.method.holdout) and without "
            "one, the same preset, seed and chip; the validation rule replayed over the hold-out fit's curve "
            f"(`studies/stop_rules/validation.py`). The held-out meshes are made as above ({PRESET}); the CAD rows "
            f"({', '.join(f'{n}: {p}' for n, p in validation.CAD.items())}) are the paper's own noisy inputs.\n\n"
            + validation.table(out)
            + "\n## Scanner-like noise with ground truth\n\nGenerated by `python -m studies.stop_rules correlated`: "
            "a held-out mesh's ground truth with noise correlated over a few rings (`ddmp noise --kind correlated`), "
            f"fitted with `{SCAN_PRESET}` past its end; rho, the residual's neighbour correlation, beside the real "
            "scans' (`studies/stop_rules/correlated.py`).\n\n" + correlated.table(out)
            + "\n## The loss rules on the quality study's organic fits\n\nThe quality preset's fits of "
            "`studies/quality/` (the same preset, bf16 on AMX Xeons, seeds 0 and 1) recorded the loss but not the "
            "other statistics, so only the loss rules replay on them.\n\n" + earlier_table(warmup)
            + f"\n## The real scans\n\nGenerated by `python -m studies.stop_rules scan`: the `{SCAN_PRESET}` "
            f"preset (non-cad, constant rate) fitted past its {load_config(SCAN_PRESET).iterations} iterations, "
            f"with no ground truth; where {PRESET}'s own stop (`{label_of(*shipped_stop())}`) "
            "would stop it. rho: the residual's neighbour correlation.\n\n" + scan_table(out))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("stage", choices=("fit", "collect", "scan", "heldout", "validation", "correlated"))
    ap.add_argument("--mesh", choices=real_scans.SCANS, action="append", help="scan: which (default: both)")
    ap.add_argument("--set", choices=tuple(FITS), default="choose", help="which fits (fit)")
    ap.add_argument("--only", nargs="+", metavar="NAME", help="only these fits (fit, heldout)")
    ap.add_argument("--preset", choices=PRESETS, default=PRESET, help=f"which preset's fits (fit; default {PRESET})")
    ap.add_argument("--holdout", type=float, nargs="+", default=[0.0, 0.05],
                    help="validation: the hold-out fractions to fit each held-out mesh with (0: none)")
    ap.add_argument("--holdout-rings", type=int, default=0, help="validation, correlated: the hold-out discs' rings")
    ap.add_argument("--holdout-normals", choices=("dropped", "filled"), default="dropped",
                    help="validation: holdout_normals, what E_nrm does with the faces that use a held-out vertex")
    ap.add_argument("--seeds", type=int, nargs="+", default=[heldout.SEED],
                    help="validation, correlated: the seeds (networks and hold-out draw) to fit each with")
    args = apply_run_args(add_run_args(shared.add_out_arg(ap, OUT)).parse_args(argv))
    args.out = Path(args.out).resolve()
    if args.stage == "fit":
        todo = {n: f for n, f in FITS[args.set].items() if args.only is None or n in args.only}
        if not todo:
            print(f"no {args.set} fit named {' or '.join(args.only)} (they are {', '.join(FITS[args.set])})",
                  file=sys.stderr)
            return 2
        for name, (table, mesh, level) in todo.items():
            m = fit_one(name, row_of(table, mesh, level), args.results, args.out, args.device, not args.quiet,
                        args.iters, args.preset)
            print(f"{name}: AAD {m['output_aad_deg']:.2f} deg, {m['s_per_iteration']} s per iteration", flush=True)
    if args.stage == "heldout":
        for name in [n for n in heldout.HELDOUT if args.only is None or n in args.only]:
            code = heldout.fit_heldout(name, args.out, args.iters, args.device, args.quiet, args.threads)
            if code:
                return code
    if args.stage == "validation":
        for name in [n for n in validation.meshes() if args.only is None or n in args.only]:
            for seed in args.seeds:
                for fraction in args.holdout:
                    code = validation.fit(name, args.out, fraction, args.threads, args.quiet, seed,
                                          args.holdout_normals, args.holdout_rings, args.iters)
                    if code:
                        return code
    if args.stage == "correlated":
        for name in [n for n in correlated.CORRELATED if args.only is None or n in args.only]:
            for seed in args.seeds:
                for fraction in args.holdout:
                    code = correlated.fit(name, args.out, fraction, args.holdout_rings,
                                          args.iters or correlated.ITERS, args.threads, args.quiet, seed)
                    if code:
                        return code
    if args.stage == "scan":
        for name in args.mesh or real_scans.SCANS:
            try:
                code = fit_scan(name, args.out, args.iters or SCAN_ITERS, args.device, args.quiet)
            except InputError as exc:
                print(f"{name}: skipped: {exc}", file=sys.stderr)
                continue
            if code:
                return code
    text = collect(args.out)
    write_text_atomic(args.out / "stop_rules.md", text)
    print(text)
    return 0
