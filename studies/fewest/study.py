"""The shortest CAD fit that still reaches the paper's AAD: fewer iterations, other rates, narrower networks.

    python -m studies.fewest select  [--candidates NAME ...] [--seeds 0] [--threads 1]
    python -m studies.fewest confirm [--candidates NAME] [--seeds 0] [--mesh fandisk]
    python -m studies.fewest collect

Every candidate (:data:`studies.shared.FEWEST`) is a set of config overrides on a CAD row's own
preset (``cad``: the paper's weights stay): the cosine decay of the fast and quality presets,
with or without the quality preset's output average, with or without a 50-iteration warm-up of
the rate, over fewer iterations than the paper's 1000, at the official rate or a larger or
smaller one, some with the networks at half width (``widths``; one at the full 1000).
``select`` fits them on sharp-sphere and twelve (Table 3's DDMP rows, the meshes the paper tuned
its weights on); ``confirm`` fits one, unchanged, on every CAD row of
Table 1 with data. Fits go to ``studies/fewest/results/<mesh>/<candidate>-s<seed>/`` (metrics and curve;
checkpointed every 25 iterations, so a stopped fit continues when rerun; a finished one is
reused). ``collect`` (also run after the others) writes ``studies/fewest/results/fewest.md``.
The chosen candidate (``shared.FEWEST_PRESET``, ``warmup-it600``) is shipped as ``cad-hq-short``.

The choice (:func:`choose`): among the candidates that reach the paper's AAD on both selection
meshes (seed 0, at the paper's two decimals), the one whose two fits took the least wall time in
all. ``select`` fits twelve first and leaves out the second fit of a candidate that missed the
paper on the first (it cannot be chosen); a candidate with no fit is "not run" and out of the
choice. The fits of a ``select`` run go one after the other under the same load, so their times
compare, but a time is not a benchmark (it is the fit's own wall clock, set-up included).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from ddmp.io.files import markdown_table, write_text_atomic
from ddmp.run.folder import finished
from experiments import judging, rows
from studies import shared
from studies.shared import FEWEST, FEWEST_PRESET, SELECT

OUT = shared.results_of("fewest")


def folder(cfg: dict, candidate: str, seed: int, out: Path, iters=None) -> Path:
    """``<mesh>/<candidate>-s<seed>`` in ``out``; a smoke test (``--iters``) ``<candidate>-it<N>-s<seed>``."""
    short = f"-it{iters}" if iters is not None and iters != FEWEST[candidate]["iterations"] else ""
    return out / cfg["mesh"] / f"{candidate}{short}-s{seed}"


def study_rows(stage: str, mesh=None) -> list:
    """Table 3's DDMP rows of the selection meshes, or Table 1's CAD DDMP rows with data."""
    if stage == "select":
        found = [c for c in rows.configs(3, None, "ddmp") if c["mesh"] in SELECT]
    else:
        found = [c for c in rows.configs(1, None, "ddmp") if c["input"] != "no data" and c["preset"] == "cad"]
    return [c for c in found if mesh is None or c["mesh"] == mesh]


def fit_candidate(cfg: dict, candidate: str, seed: int, results: Path, out: Path = OUT, device=None, progress=True,
                  iters=None):
    settings = {**FEWEST[candidate], **({"iterations": iters} if iters else {})}
    return shared.fit_candidate(cfg, candidate, settings, seed, folder(cfg, candidate, seed, out, iters),
                                results=results, device=device, progress=progress)


def fits(cfg: dict, candidate: str, seed: int, out: Path):
    """The finished fit's metrics, or ``None``."""
    return finished(folder(cfg, candidate, seed, out))


def judge(out: Path, seed: int = 0) -> dict:
    """``{candidate: (verdict, wall s of its select fits)}``: ``missed`` where a finished select fit
    is above the paper, ``met`` where both are at or below it, ``not run`` where none has finished,
    else ``pending``."""
    verdicts = {}
    for cand in FEWEST:
        got = [(cfg, fits(cfg, cand, seed, out)) for cfg in study_rows("select")]
        done = [(cfg, m) for cfg, m in got if m is not None]
        wall = sum(m["wall_time_s"] for _, m in done)
        if any(not judging.beats(m["output_aad_deg"], rows.paper_aad(cfg)) for cfg, m in done):
            verdicts[cand] = ("missed", wall)
        else:
            verdicts[cand] = ("met" if len(done) == len(got) else "pending" if done else "not run", wall)
    return verdicts


def choose(out: Path, seed: int = 0):
    """``(name or None, judge(...))``: the ``met`` candidate of least wall time, once none is pending."""
    judged = judge(out, seed)
    if any(verdict == "pending" for verdict, _ in judged.values()):
        return None, judged
    meeting = sorted((wall, cand) for cand, (verdict, wall) in judged.items() if verdict == "met")
    return (meeting[0][1] if meeting else None), judged


def quality_at(cfg: dict, iteration: int, quality=None):
    """The AAD of the quality preset's 1000-iteration fit (seed 0) at ``iteration``, from its
    curve (``None`` where it has none): where the same mesh was after as many steps."""
    path = shared.quality_dir(cfg, rows.PRESET_CANDIDATE, 0, quality or rows.QUALITY_FITS) / "curve.jsonl"
    if not path.is_file():
        return None
    for line in path.read_text().splitlines():
        r = json.loads(line)
        if r["iteration"] == iteration and "aad_deg" in r:
            return r["aad_deg"]
    return None


def collect(out: Path, seed: int = 0) -> str:
    """One line per finished fit: the candidate, the mesh, its AAD against the paper and against
    the quality fit after as many iterations, its time."""
    head = ["candidate", "iterations", "lr", "lr warm-up", "widths", "average", "mesh", "split", "paper DDMP", "AAD",
            "quality fit at that iteration", "wall s", "s/iteration", "precision"]
    lines = []
    for cand, c in FEWEST.items():
        for stage in ("select", "confirm"):
            for cfg in study_rows(stage):
                m = fits(cfg, cand, seed, out)
                if m is None:
                    continue
                want, ref = rows.paper_aad(cfg), quality_at(cfg, c["iterations"])
                mark = "" if judging.beats(m["output_aad_deg"], want) else " (missed)"
                lines.append([f"`{cand}`", c["iterations"], c.get("lr_pos", 0.01), c.get("lr_warmup", 0),
                              "half" if c.get("widths") else "official", c.get("output_ema", "none"),
                              cfg["mesh"], stage, f"{want:.2f}", f"{m['output_aad_deg']:.2f}{mark}",
                              "" if ref is None else f"{ref:.2f}", f"{m['wall_time_s']:.0f}",
                              f"{m['s_per_iteration']:.2f}", m["precision"]])
    return markdown_table(head, lines)


def main(argv=None) -> int:
    args = shared.study_args(__doc__.splitlines()[0], FEWEST, FEWEST_PRESET, argv, out=OUT)
    if args.stage == "confirm" and None in args.candidates:
        print("nothing chosen yet (shared.FEWEST_PRESET): name --candidates", file=sys.stderr)
        return 2
    if args.stage != "collect":
        todo = study_rows(args.stage, args.mesh)
        if not todo:
            print(f"no row with data for {args.mesh!r} in stage {args.stage}", file=sys.stderr)
            return 2
        # the cheaper mesh first; a candidate above the paper on one selection mesh is out, so
        # its other fit is not made (it cannot be chosen)
        todo = sorted(todo, key=lambda c: c["mesh"] != "twelve")
        for seed in args.seeds:
            for cand in args.candidates:
                for cfg in todo:
                    if args.stage == "select" and not args.iters and judge(args.out, seed)[cand][0] == "missed":
                        print(f"{cfg['mesh']} {cand} seed {seed}: skipped (above the paper on a selection mesh)")
                        continue
                    m = fit_candidate(cfg, cand, seed, args.results, args.out, args.device, not args.quiet, args.iters)
                    print(f"{cfg['mesh']} {cand} seed {seed}: AAD {m['output_aad_deg']:.2f} deg, "
                          f"{m['wall_time_s']:.0f} s ({m['precision']})", flush=True)
    name, judged = choose(args.out)
    rule = ("\nSelection (seed 0 on " + " and ".join(SELECT) + "; of the candidates at or below the paper on "
            "both, the least wall time of the two fits): "
            + ", ".join(f"`{k}` {verdict}, {wall:.0f} s" for k, (verdict, wall) in judged.items())
            + (f"; chosen: **`{name}`**" if name else
               "; nothing chosen: " + ("a candidate is half-way" if any(v == "pending" for v, _ in judged.values())
                                       else "none met the paper on both"))
            + (f"; the shipped preset is made of `{FEWEST_PRESET}`" if FEWEST_PRESET else "") + ".\n")
    text = ("# The shortest CAD fit that reaches the paper\n\nGenerated by `python -m studies.fewest collect` "
            "(seed 0, AAD in degrees; every candidate has the cosine decay to a tenth of the rate; the times are "
            "each fit's own wall clock, and the fits do not record the CPU or the load: bench/NOTES.md says "
            "what ran beside them). *Quality fit at that iteration*: the AAD of the "
            "1000-iteration `cad-hq` fit of the same input (seed 0, `studies/quality/results`) after as many "
            "iterations. Candidates (overrides on the row's `cad` preset):\n\n"
            + "".join(f"- `{k}`: {v}\n" for k, v in FEWEST.items()) + rule + "\n" + collect(args.out))
    print(write_text_atomic(args.out / "fewest.md", text))
    return 0
