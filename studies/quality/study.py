"""Choosing a quality preset: levers on the paper's settings, chosen on two meshes, confirmed on the rest.

    python -m studies.quality select  [--candidates cosine cosine-ema ...] [--seeds 0] [--threads 1]
    python -m studies.quality confirm [--candidates NAME] [--seeds 0 1] [--mesh fandisk]
    python -m studies.quality collect

(``--iters N``: shorter fits for a smoke test, into their own folders, left out of the table.)

Every candidate is a set of config overrides applied to a row's own preset (``cad`` or
``non-cad``: the paper's weights stay), at the paper's 1000 iterations or fewer. ``select`` fits
them on the meshes the paper tuned its weights on (sharp-sphere and twelve, Table 3's DDMP rows);
``confirm`` fits the chosen one, unchanged, on every Table 1 mesh with data and on the Table 3
DDMP rows. Each fit goes to ``studies/quality/results/<mesh>/<candidate>-s<seed>/`` (metrics,
curve, config; checkpointed every 25 iterations, so a stopped fit continues when rerun; a
finished one is reused). ``collect`` (also run after the others) writes
``studies/quality/results/quality.md``: for each mesh the paper's DDMP AAD, this
repository's 1000-iteration reference (seed 0, constant rate), and each candidate's median over
the seeds fitted, with their range, and "met" where the median is at most the paper's value
(at its two decimals).
"""
from __future__ import annotations

import statistics
import sys
from pathlib import Path

from ddmp.io.files import markdown_table, write_text_atomic
from ddmp.run.folder import finished
from experiments import judging, rows
from studies import shared
from studies.shared import CANDIDATES, COMMON, PRESET_CANDIDATE, SELECT

OUT = shared.results_of("quality")


def fit_candidate(cfg: dict, candidate: str, seed: int, results: Path, out: Path = OUT, device=None, progress=True,
                  iters=None) -> dict:
    """A candidate on a row, into its run folder (reused where finished; only the metrics are kept)."""
    settings = {**COMMON, **CANDIDATES[candidate], **({"iterations": iters} if iters else {})}
    return shared.fit_candidate(cfg, candidate, settings, seed, shared.quality_dir(cfg, candidate, seed, out, iters),
                                results=results, device=device, progress=progress)


def collect(results: Path, out: Path = OUT) -> str:
    """The table of every candidate that has a finished fit, one line per mesh (the references
    at the paper's settings from the reproduction's ``results``)."""
    cfgs = {c["mesh"]: c for c in shared.quality_rows("confirm")}
    names = {p.parent.name.rsplit("-s", 1)[0] for p in out.glob("*/*/metrics.json")}
    done = [c for c in CANDIDATES if c in names]            # full-length runs only
    head = ["mesh", "split", "paper DDMP", "reference (1000 it, seed 0)", *done]
    lines = []
    for mesh, cfg in cfgs.items():
        ref = rows.finished_run(cfg, results)
        ref_m = finished(ref) if ref and ref.name == "ddmp" else None
        want = rows.paper_aad(cfg)
        cells = [mesh, "select" if mesh in SELECT else "confirm", _f(want), _f(ref_m and ref_m["output_aad_deg"])]
        for cand in done:
            values = [m["output_aad_deg"] for m in rows.quality_fits(cfg, cand, out).values()]
            if not values:
                cells.append("")
                continue
            med = statistics.median(values)
            mark = "" if want is None else (" (met)" if judging.beats(med, want) else " (missed)")
            spread = f" [{min(values):.2f}, {max(values):.2f}], {len(values)} seeds" if len(values) > 1 else ", 1 seed"
            cells.append(f"{med:.2f}{spread}{mark}")
        lines.append(cells)
    return markdown_table(head, lines)


def _f(v):
    return "" if v is None else f"{v:.2f}"


def main(argv=None) -> int:
    args = shared.study_args(__doc__.splitlines()[0], CANDIDATES, PRESET_CANDIDATE, argv, out=OUT)
    if args.stage != "collect":
        todo = shared.quality_rows(args.stage, args.mesh)
        if not todo:
            print(f"no row with data for {args.mesh!r} in stage {args.stage}", file=sys.stderr)
            return 2
        for seed in args.seeds:                       # seed 0 of every candidate first: the choice needs it
            for cand in args.candidates:
                for cfg in todo:
                    m = fit_candidate(cfg, cand, seed, args.results, args.out, args.device, not args.quiet, args.iters)
                    print(f"{cfg['mesh']} {cand} seed {seed}: AAD {m['output_aad_deg']:.2f} deg, "
                          f"{m['wall_time_s']:.0f} s ({m['precision']})", flush=True)
    name, margins = shared.choose(args.out)
    rule = ("\nSelection (seed 0 on " + " and ".join(SELECT) + "; the candidate whose worst margin to the paper, "
            "max of AAD - paper, is smallest, ties by the mean margin): "
            + ", ".join(f"`{k}` {w:+.3f} / {m:+.3f}" for k, (w, m) in sorted(margins.items(), key=lambda kv: kv[1]))
            + (f"; chosen: **`{name}`**" if name else "; not all candidates have finished")
            + f"; the presets `cad-hq` and `non-cad-hq` are made of `{PRESET_CANDIDATE}`.\n")
    text = ("# Quality preset: candidates against the paper's DDMP\n\nGenerated by `python -m studies.quality "
            "collect`; candidates (overrides on the row's own preset, "
            f"{', '.join(f'{k}: {v}' for k, v in COMMON.items())}):\n\n"
            + "".join(f"- `{k}`: {v}\n" for k, v in CANDIDATES.items()) + rule + "\n" + collect(args.results, args.out))
    print(write_text_atomic(args.out / "quality.md", text))
    return 0
