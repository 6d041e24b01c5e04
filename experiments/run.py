"""Reproduce the paper's Tables 1, 3 and 4 and compare every row with the paper.

    python -m experiments.run --table 1 [--mesh fandisk] [--variant DDMP] [--iters N] [--device cuda]
                              [--force] [--check] [--collect-only] [--figures]

Each (mesh, variant) runs once into experiments/results/runs/<mesh>/<slug>/ (the denoised mesh,
metrics.json with the AAD curve, config.yaml), or <slug>-it<N>/ when --iters shortens it; a
finished run is reused unless --force, and a table row shows the full-length run where there is
one, else the longest quick run (marked "quick run"). The runner then writes
experiments/results/table<N>.csv and .md, with
every row beside the paper's value. --check exits 1 where a full-length DDMP row misses its
tolerance: AAD <= paper + 0.3 deg on the paper's own inputs, + 0.6 deg on synthesized inputs
(AHD above paper x 1.2 is flagged, not failed).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ddmp.errors import DDMPError, InputError
from ddmp.io.files import markdown_table, write_csv_atomic, write_text_atomic
from ddmp.run.folder import finished, fit_into

from . import judging, rows
from .common import RESULTS, add_run_args, apply_run_args
from .make_configs import meshes
from .variants import NOT_IMPLEMENTED, TABLES


def run_one(cfg: dict, iters, device, force: bool, results: Path = RESULTS, progress: bool = True,
            precision: str = "fp32") -> dict:
    """A row into its run folder (:func:`ddmp.run.folder.fit_into`): reused where finished (unless ``force``);
    a DDMP row killed part-way (a session's end) continues from its checkpoint when run again."""
    want = iters or rows.full_iterations(cfg)

    def fit(checkpoint):
        if cfg["method"] != "ddmp":
            result = rows.baseline_row(cfg, results)
        else:
            result = rows.fit_row(cfg, device=device, progress=progress, iterations=want, results=results,
                                  precision=precision, checkpoint=checkpoint, checkpoint_every=25)
        result.metrics["variant_config"] = cfg.get("config", {})
        return result
    metrics, _ = fit_into(rows.run_dir(cfg, iters, results), fit, stem=f"{cfg['mesh']}_{cfg['slug']}",
                          reuse=not force, fresh=force, checkpoint=cfg["method"] == "ddmp")
    return metrics


def _ran(label: str, m: dict) -> str:
    return (f"{label}: AAD {m['output_aad_deg']:.2f} deg "
            f"({m.get('iterations') or '-'} iterations, {m['wall_time_s']:.0f} s)")


def ray_row(item: tuple, threads: int) -> dict:
    """One row as a Ray task (``--ray``): ``item = (cfg, iters, device, force, results, precision)``."""
    cfg, iters, device, force, results, precision = item
    m = run_one(cfg, iters, device, force, results, progress=False, precision=precision)
    return {"status": "ok", **{k: m.get(k) for k in ("output_aad_deg", "output_ahd", "iterations", "wall_time_s")}}


def run_on_ray(todo: list, args) -> None:
    """All rows of ``todo`` as Ray tasks (``make table1 RAY=1``); errors are printed per row."""
    from ddmp.apps.batch import run_many
    items = [(cfg, args.iters, args.device, args.force, args.results, args.precision) for cfg in todo]
    names = [f"table {args.table} {cfg['mesh']} / {cfg['variant']}" for cfg in todo]
    for row in run_many(ray_row, items, names, cpus_per_run=args.cpus_per_run, gpus_per_run=args.gpus_per_run,
                        address=args.address, progress=not args.quiet):
        if row["status"] == "ok":
            print(_ran(row["name"], row))
        else:
            print(f"{row['name']}: {'skipped' if 'InputError' in row['error'] else 'failed'}: {row['error']}")


def collect(table: int, results: Path = RESULTS, folder=None) -> list:
    """One row per paper row: ours (from ``results``, for the row configs in ``folder``) beside
    the paper's, or why there is none."""
    info, out = meshes(), []
    ours = {(c["mesh"], c["variant"]): c for c in rows.configs(table, folder=folder)}
    for (mesh, variant), p in rows.paper(table).items():
        m = info[mesh]
        row = {"table": table, "mesh": mesh, "type": m["type"], "variant": variant, "input": m["input"],
               "paper_input_aad_deg": m["paper_input_aad_deg"], "paper_aad_deg": float(p["aad_deg"]),
               "paper_ahd_1e-3": float(p["ahd_1e-3"])}
        cfg = ours.get((mesh, variant))
        found = rows.finished_run(cfg, results) if cfg is not None else None
        metrics = None if found is None else finished(found)
        if variant == "Input":
            row.update(_input_row(mesh, m))
        elif variant in NOT_IMPLEMENTED.get(table, ()):
            row["status"] = "not implemented"
        elif m["input"] == "no data":
            row["status"] = "no data"
        elif metrics is None:
            row["status"] = "not run"
        else:
            row.update(_fitted_row(cfg, metrics, row, results))
        out.append(row)
    return out


def _input_row(mesh: str, m: dict) -> dict:
    """The "Input" row of a mesh: the noisy input scored against its ground truth."""
    s = None
    if m["input"] != "no data":
        try:
            s = rows.input_scores({"mesh": mesh, "input": m["input"], "noise_seed": 0,
                                   "noise_level": float(m["noise_level"] or 0)})
        except InputError:
            pass
    return {"status": "no data" if s is None else "input", "aad_deg": s and s["aad_deg"],
            "ahd_1e-3": s and s["ahd"] * 1e3}


def _threads(metrics: dict) -> str:
    """The torch threads of a run; of each part (``1+2``, ``?`` where not recorded) when its resumed
    parts differ, since the wall time beside it is their sum."""
    parts = [p if isinstance(p, int) else "?" for p in metrics.get("threads_per_part", [])]
    return "+".join(map(str, parts)) if len(set(parts)) > 1 else str(metrics.get("threads", ""))


def _fitted_row(cfg: dict, metrics: dict, row: dict, results: Path) -> dict:
    """Ours on a row that was run: the scores, the provenance, the seeds, the judgement."""
    ddmp = cfg["method"] == "ddmp"
    full = not ddmp or metrics["iterations"] >= rows.full_iterations(cfg)
    new = {"method": cfg["method"], "input_aad_deg": metrics.get("input_aad_deg"),
           "aad_deg": metrics["output_aad_deg"], "ahd_1e-3": metrics["output_ahd"] * 1e3,
           "iterations": metrics.get("iterations", ""), "wall_s": metrics["wall_time_s"],
           "device": metrics.get("device", "cpu"), "threads": _threads(metrics),
           "commit": metrics.get("commit", "")}
    new["diff_deg"] = new["aad_deg"] - row["paper_aad_deg"]
    new["ahd_flag"] = "AHD high" if judging.ahd_high(new["ahd_1e-3"], row["paper_ahd_1e-3"]) else ""
    new["precision"] = metrics.get("precision", "fp32")
    if ddmp and full:
        seeds = rows.seed_values(cfg, metrics)
        if len(seeds) >= 3:
            s = judging.spread(seeds.values())
            new.update({"seeds": " ".join(map(str, sorted(seeds))), "median_aad_deg": s["median"],
                        "min_aad_deg": s["min"], "max_aad_deg": s["max"]})
    if ddmp:
        new.update(judging.quality_column(cfg, row["paper_aad_deg"]))
    if not ddmp:
        new["status"] = "baseline"
    elif not full:
        new["status"] = "quick run"
    else:
        judged = new.get("median_aad_deg", new["aad_deg"])      # the median of the seeds where run
        new["status"] = "ok" if judging.within_tolerance(judged, row["paper_aad_deg"], row["input"]) else "miss"
    return new


COLUMNS = ["table", "mesh", "type", "variant", "input", "status", "paper_input_aad_deg", "input_aad_deg",
           "paper_aad_deg", "aad_deg", "diff_deg", "seeds", "median_aad_deg", "min_aad_deg", "max_aad_deg",
           "paper_ahd_1e-3", "ahd_1e-3", "ahd_flag", "iterations", "precision", "wall_s", "device", "threads",
           "commit", "hq_seeds", "hq_median_aad_deg", "hq_min_aad_deg", "hq_max_aad_deg", "hq_status"]


def _fmt(v, digits=2):
    if v is None or v == "":
        return ""
    return f"{v:.{digits}f}" if isinstance(v, float) else str(v)


def write(table: int, table_rows: list, results: Path = RESULTS) -> tuple:
    """``table<N>.csv`` (every column, provenance included) and ``table<N>.md`` (ours beside the
    paper first, then what the judgement rests on)."""
    csv_path, md_path = results / f"table{table}.csv", results / f"table{table}.md"
    write_csv_atomic(csv_path, [{k: _fmt(r.get(k), 4) for k in COLUMNS} for r in table_rows], COLUMNS)
    head = ["mesh", "variant", "AAD ours", "AAD paper", "status", "diff", "median of seeds [range]",
            "quality preset: median of seeds [range]", "AHD ours", "AHD paper", "input (ours / paper AAD)",
            "iterations", "precision"]
    intro = (f"# Table {table}: this implementation beside the paper\n\n"
             "AAD in degrees, AHD in 1e-3 of the ground-truth bounding-box diagonal. "
             "Input: `exact` = the paper's own noisy file, `synthesized` = Gaussian noise made here "
             "(level and seed in the config). Where other network seeds were fitted "
             "(`python -m studies.seeds`), the median of all seeds and their range are shown, and the "
             "status judges the median. The quality preset column is `cad-hq` / `non-cad-hq` (chosen in "
             "`studies/quality/results/quality.md`, reproduced by `python -m studies.quality confirm`), fitted for "
             "their full 1000 iterations (`--no-early-stop`: `non-cad-hq` now stops by the residual's whiteness, "
             "`studies/stop_rules/`), \"met\" "
             "where its median is at most the "
             f"paper's AAD. Wall time, device, threads and commit of each run are in `table{table}.csv`. "
             f"Generated by `python -m experiments.run --table {table}`.\n\n")
    write_text_atomic(md_path, intro + markdown_table(head, [_md_cells(r) for r in table_rows]))
    return csv_path, md_path


def _md_cells(r: dict) -> list:
    inp = f"{r['input']} ({_fmt(r.get('input_aad_deg'))} / {r['paper_input_aad_deg']})" \
        if r.get("input_aad_deg") is not None else r["input"]
    status = r["status"] + (f", {r['ahd_flag']}" if r.get("ahd_flag") else "")
    seeds = (f"{r['median_aad_deg']:.2f} (seeds {r['seeds']}) [{r['min_aad_deg']:.2f}, {r['max_aad_deg']:.2f}]"
             if r.get("median_aad_deg") is not None else "")
    hq = (f"{r['hq_median_aad_deg']:.2f} (seeds {r['hq_seeds']}) [{r['hq_min_aad_deg']:.2f}, "
          f"{r['hq_max_aad_deg']:.2f}], {r['hq_status']}" if r.get("hq_median_aad_deg") is not None
          else r.get("hq_status", ""))
    diff = _fmt(r.get("diff_deg")) if r.get("diff_deg") is None else f"{r['diff_deg']:+.2f}"
    return [r["mesh"], r["variant"], _fmt(r.get("aad_deg")), _fmt(r["paper_aad_deg"]), status, diff, seeds, hq,
            _fmt(r.get("ahd_1e-3")), _fmt(r["paper_ahd_1e-3"]), inp, _fmt(r.get("iterations")),
            _fmt(r.get("precision"))]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Reproduce the paper's tables.")
    ap.add_argument("--table", type=int, required=True, choices=sorted(TABLES))
    ap.add_argument("--mesh")
    ap.add_argument("--variant", help="a variant name as in the paper (\"DDMP w/o E_con\") or its slug (ddmp-nocon)")
    ap.add_argument("--force", action="store_true", help="rerun rows that have results")
    ap.add_argument("--collect-only", action="store_true", help="only rebuild the tables from existing runs")
    ap.add_argument("--check", action="store_true", help="exit 1 if a full-length DDMP row misses its tolerance")
    ap.add_argument("--figures", action="store_true", help="also draw the figures of each run")
    ap.add_argument("--configs", type=Path, help="run these row configs (default: experiments/configs/table<N>)")
    ap.add_argument("--ray", action="store_true", help="run the rows as Ray tasks (needs ddmp[ray])")
    ap.add_argument("--address", help="with --ray: join this Ray cluster (default: start a local instance)")
    ap.add_argument("--precision", choices=("fp32", "bf16"), default="fp32",
                    help="DDMP rows in bf16 (the table's precision column says so; bf16 was within 0.05 deg of "
                         "fp32 on fandisk and block at 1000 iterations, studies/bf16/results/bf16.md)")
    ap.add_argument("--cpus-per-run", type=float, default=2)
    ap.add_argument("--gpus-per-run", type=float, default=0)
    args = apply_run_args(add_run_args(ap).parse_args(argv))
    todo = rows.configs(args.table, args.mesh, args.variant, args.configs)
    if not todo:
        print(f"no config matches table {args.table} mesh={args.mesh} variant={args.variant}", file=sys.stderr)
        return 2
    if args.ray and not args.collect_only:
        run_on_ray(todo, args)
    for cfg in todo:
        label = f"table {args.table} {cfg['mesh']} / {cfg['variant']}"
        if not args.collect_only and not args.ray:
            try:
                m = run_one(cfg, args.iters, args.device, args.force, args.results, progress=not args.quiet,
                            precision=args.precision)
                print(_ran(label, m))
            except DDMPError as exc:
                print(f"{label}: skipped: {exc}")
        found = rows.finished_run(cfg, args.results)
        if args.figures and found is not None:
            from .figures import figures_for
            figures_for(cfg, *rows.inputs(cfg, args.results), run=found, results=args.results)
    table = collect(args.table, args.results, args.configs)
    paths = write(args.table, table, args.results)
    print(f"wrote {paths[0]} and {paths[1]}")
    if args.check:
        misses = [r for r in table if r["status"] == "miss"]
        for r in misses:
            judged = f"median AAD {r['median_aad_deg']:.2f}" if r.get("median_aad_deg") else f"AAD {r['aad_deg']:.2f}"
            print(f"MISS table {args.table} {r['mesh']} / {r['variant']}: {judged} vs paper "
                  f"{r['paper_aad_deg']:.2f} (+{judging.TOLERANCE[r['input']]} allowed)", file=sys.stderr)
        checked = sum(r["status"] in ("ok", "miss") for r in table)
        print(f"check: {checked - len(misses)} of {checked} full-length rows within tolerance")
        return 1 if misses else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
