"""Steps on parts of the mesh (``part_faces``): does a fit on parts reach the full fit's result in
less wall time? First on a small mesh, at equal wall time, each variant beside the full fit.

``python -m studies.subgraph small --mesh fertility --budget 600 --threads 1`` fits the mesh's
Table 1 row with the ``--preset`` (``non-cad-fast`` by default) once per variant of
:data:`VARIANTS`, each stopped at ``--budget`` seconds of fitting, scoring the output against the
ground truth every :data:`SAMPLE` iterations (rounds, for the part fits) with the wall time there.
Each fit writes ``results/small/<mesh>/<variant>.json``; ``collect`` writes ``results/small.md``,
the AAD of each variant at fixed wall times, and ``results/small_<mesh>.png``, the curves.

Only the variants' AAD against wall time is compared, on one chip and thread count: the fits run
one after another or two at a time (``--only``), and each file records its chip, threads and the
load when it began.
"""
from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from ddmp.io.files import markdown_table, write_text_atomic
from experiments.common import RESULTS

from .common import VARIANTS, at, inputs, peak_rss_bytes, seam_aads, settings_for

HERE = Path(__file__).resolve().parent
OUT = HERE / "results"
#: iterations (rounds) between two scores of the output
SAMPLE = 5
#: the wall times (s) the tables read the curves at: the small meshes', the large ones'
AT = (60, 120, 240, 480, 600, 900)
AT_LARGE = (600, 1200, 1800, 2400, 3000, 3600)
#: the part size whose seams a full fit is scored on (the same faces as ``parts50k-own``'s)
SEAM_PARTS = 50_000


class TimeUp(Exception):
    """Raised by :class:`Clock` once the budget is spent: the fit stops there."""


class Clock:
    """A hook: the wall time since the fit began in every record, the AAD every ``SAMPLE``
    iterations, and :class:`TimeUp` after ``budget`` seconds (0: none, the fit runs to its end).

    With a ``path``, each sample also writes the fit's state there with the samples so far
    (atomically), so that a fit longer than a session continues where it was killed
    (:meth:`resume`): its wall time goes on from the checkpoint's, and each process that ran it
    is a segment (its chip, threads, load and first iteration), since segments may run on
    different machines."""

    def __init__(self, gt, budget: float, path: Path = None):
        self.gt, self.budget, self.start, self.samples = gt, budget, time.perf_counter(), []
        self.path, self.offset, self.segments = path, 0.0, []

    def resume(self, saved: dict) -> None:
        self.samples, self.offset, self.segments = saved["samples"], saved["wall_s"], saved["segments"]

    def __call__(self, iteration, record, state):
        from ddmp.metrics import aad
        wall = self.offset + time.perf_counter() - self.start
        if iteration % SAMPLE == 0 or iteration == 1:
            score = aad(state.output_in_input_frame(), self.gt.V, self.gt.F)
            self.samples.append({"iteration": iteration, "wall_s": round(wall, 2), "aad_deg": round(score, 4),
                                 "loss": round(record["loss"], 5)})
            if self.path is not None:
                import torch

                from ddmp.io.files import atomic_path
                with atomic_path(self.path) as tmp:
                    torch.save({"state": state.state_dict(), "samples": self.samples, "wall_s": wall,
                                "segments": self.segments}, tmp)
        if self.budget and wall > self.budget:
            raise TimeUp


def fit_variant(mesh: str, variant: str, preset: str, budget: float, out: Path, results: Path = RESULTS,
                kind: str = "small") -> dict:
    """One fit of ``variant`` on ``mesh``'s row, time-boxed to ``budget`` s (0: to the preset's
    end); writes ``out/<kind>/<mesh>/<variant>.json`` and returns its record. A fit that was killed
    continues from ``<variant>.resume.pt`` beside it (written at every sample, removed at the end)."""
    import torch

    from ddmp.config import load_config
    from ddmp.mesh import Mesh
    from ddmp.run.entry import build_fit
    from ddmp.run.loop import fit
    from ddmp.runtime import cpu_model
    noisy, gt = inputs(mesh, results, out / "large" / "inputs")
    settings = settings_for(variant, noisy.n_faces)
    cfg = load_config(preset, precision="fp32", seed=0, **settings)
    load = os.getloadavg()
    start = time.perf_counter()
    state = build_fit(Mesh(noisy.V, noisy.F, mesh), cfg, torch.device("cpu"))
    setup_s = time.perf_counter() - start
    path = out / kind / mesh / f"{variant}.json"
    resume = path.with_suffix(".resume.pt")
    clock = Clock(gt, budget, resume)
    if resume.is_file():
        saved = torch.load(resume, weights_only=True)
        state.load_state_dict(saved["state"], source=str(resume))
        clock.resume(saved)
    else:
        resume.parent.mkdir(parents=True, exist_ok=True)
    clock.segments.append({"from_iteration": state.progress.iteration, "machine": cpu_model(),
                           "threads": torch.get_num_threads(), "load_before": load})
    try:
        fit(state, [clock])
    except TimeUp:
        pass
    seams = seam_scores(state, gt)
    record = {"mesh": mesh, "variant": variant, "preset": preset, "settings": settings, "faces": noisy.n_faces,
              "parts": len(state.parts or ()) or 1,
              "part_faces_max": max((len(p.faces) for p in state.parts or ()), default=noisy.n_faces),
              "setup_s": round(setup_s, 2), "budget_s": budget, "iterations": state.progress.iteration,
              "machine": cpu_model(), "threads": torch.get_num_threads(), "load_before": load,
              "load_after": os.getloadavg(), "peak_rss_gb": round(peak_rss_bytes() / 1e9, 2), **seams,
              "samples": clock.samples, **({"segments": clock.segments} if len(clock.segments) > 1 else {})}
    write_text_atomic(path, json.dumps(record, indent=1) + "\n")
    resume.unlink(missing_ok=True)
    return record


def seam_scores(state, gt) -> dict:
    """The final output's AAD on the faces within 3 rings of a part boundary and on the rest: of the
    fit's own parts, or for the full fit of the parts that :data:`SEAM_PARTS` faces would make (its
    baseline for the same faces)."""
    from ddmp.method.parts import make_parts, n_parts_for, seam_faces
    from ddmp.metrics import face_angle_errors
    p = state.problem
    parts = state.parts or make_parts(p, max(n_parts_for(p.faces.shape[0], SEAM_PARTS), 2), 0)
    seam = seam_faces(parts, p, 3)
    err = face_angle_errors(state.output_in_input_frame(), gt.V, gt.F).numpy()
    return {"seam_faces": int(seam.sum()), **seam_aads(err, seam)}


def _records(out: Path, kind: str) -> list:
    """The fits of ``results/<kind>/``, by mesh and in the order of :data:`VARIANTS`."""
    records = [json.loads(p.read_text()) for p in sorted((out / kind).glob("*/*.json"))]
    return sorted(records, key=lambda r: (r["mesh"], list(VARIANTS).index(r["variant"])))


def collect(out: Path, kind: str = "small") -> str:
    """The table of the time-boxed fits of ``results/<kind>/`` (``small``: Table meshes; ``large``:
    the choice meshes, a Table mesh or a made one, with peak memory and seams) and the plots
    ``<kind>_<mesh>.png``."""
    records, large = _records(out, kind), kind == "large"
    if not records:
        return f"No {kind} fit has finished.\n"
    times = AT_LARGE if large else AT
    lines = []
    for r in records:
        s = r["samples"]
        best = min(s, key=lambda x: x["aad_deg"])
        read = [at(s, t) if t <= r["budget_s"] * 1.05 else None for t in times]
        line = [r["mesh"], r["variant"], r["parts"], r["part_faces_max"], r["iterations"],
                f"{best['aad_deg']:.2f} ({best['wall_s']:.0f})", *["" if v is None else f"{v:.2f}" for v in read]]
        if large:
            line[5:5] = [f"{s[-1]['wall_s'] / max(s[-1]['iteration'], 1):.1f}"]      # to the last sample
            line += [" / ".join("-" if r[k] is None else f"{r[k]:.2f}" for k in ("seam_aad_deg", "interior_aad_deg")),
                     f"{r['peak_rss_gb']:.1f}", r["preset"], f"{r['machine']}, {r['threads']}"]
        lines.append(line)
    for mesh in sorted({r["mesh"] for r in records}):
        _plot([r for r in records if r["mesh"] == mesh], out / f"{kind}_{mesh}.png")
    head = ["mesh", "variant", "parts", "largest part (faces)", "iterations (rounds)",
            "best AAD (at s)", *[f"AAD at {t} s" for t in times]]
    if large:
        head[5:5] = ["s / iteration (round)"]
        # the pairs of a mesh ran side by side on one machine, but not every mesh on the same one
        head += ["AAD within 3 rings of a part boundary / elsewhere", "peak memory (GB)", "preset",
                 "machine, threads"]
    machines = sorted({f"{r['machine']}, {r['threads']} thread(s)" for r in records})
    what = "a made mesh's (`common.MADE`) or a Table mesh's row" if large else "the mesh's Table 1 row"
    return (f"# Steps on parts of a mesh, {kind} meshes at equal wall time\n\nGenerated by `python -m "
            f"studies.subgraph collect` from `results/{kind}/`. Each fit: {what}, seed 0, fp32, time-boxed; AAD "
            f"against the ground truth every {SAMPLE} iterations (rounds)"
            + ("; a full fit's seams are those of the parts of `parts50k-own`; the peak memory is the fit's "
               "process's, set-up included; the machine is each row's" if large else
               f". Machine: {'; '.join(machines)}") + ".\n\n"
            + markdown_table(head, lines))


def collect_long(out: Path) -> str:
    """The table of ``results/long/`` (each fit to its preset's end, or its stop) and ``long_<mesh>.png``."""
    records = _records(out, "long")
    if not records:
        return "No fit to the preset's end has finished.\n"
    lines = []
    for r in records:
        s = r["samples"]
        best, last = min(s, key=lambda x: x["aad_deg"]), s[-1]
        full = next((f for f in records if f["mesh"] == r["mesh"] and f["variant"] == "full"), None)
        there = "" if full is None else f"{at(full['samples'], last['wall_s']):.2f}"
        lines.append([r["mesh"], r["variant"], r["iterations"], f"{last['aad_deg']:.2f}",
                      f"{best['aad_deg']:.2f} at {best['iteration']}", f"{last['wall_s']:.0f}",
                      f"{last['wall_s'] / max(r['iterations'], 1):.2f}", processes(r), there, time_to(r, full)])
        _plot([x for x in records if x["mesh"] == r["mesh"]], out / f"long_{r['mesh']}.png",
              f"{r['mesh']}: fits to the preset's end (or its stop)")
    machines = sorted({f"{r['machine']}, {r['threads']} thread(s)" for r in records})
    head = ["mesh", "variant", "iterations run", "final AAD", "best", "wall s", "s / iteration",
            "processes (chips): wall s is a timing only at 1", "full fit at that wall time",
            f"first within {WITHIN} of the full fit's final AAD: wall s (of its wall)"]
    return ("# Fits to the preset's end\n\nGenerated by `python -m studies.subgraph collect` from `results/long/` "
            "(`python -m studies.subgraph long`): seed 0, fp32, the preset's own stop on. "
            f"Machine: {'; '.join(machines)}.\n\n" + markdown_table(head, lines) + collect_in_progress(out))


#: the issue's quality target: a final AAD within this of the full fit's (deg)
WITHIN = 0.1


def processes(record: dict) -> str:
    """How many processes ran a fit, and on how many chips: a fit resumed over sessions sums its
    segments' wall times, each beside other work and perhaps on another chip, so its wall time and
    pace are no timing; read its pace from a time-boxed fit instead."""
    segments = record.get("segments") or [{"machine": record["machine"]}]
    chips = len({x["machine"] for x in segments})
    return f"{len(segments)}" + (f" ({chips} chips)" if chips > 1 else "")


def time_to(record: dict, full) -> str:
    """When ``record``'s fit first came within :data:`WITHIN` of the full fit's final AAD (its first
    such sample's wall time, and that over the full fit's whole wall time: the issue's time target),
    ``never`` where it did not, blank without a full fit."""
    if full is None:
        return ""
    level, wall = full["samples"][-1]["aad_deg"] + WITHIN, full["samples"][-1]["wall_s"]
    hit = next((s for s in record["samples"] if s["aad_deg"] <= level), None)
    return "never" if hit is None else f"{hit['wall_s']:.0f} ({hit['wall_s'] / wall:.2f})"


#: the counts (iterations, rounds) at which fits still in progress are set side by side
IN_PROGRESS_AT = (25, 50, 100, 150, 200, 250, 300, 350, 400, 450)


def collect_in_progress(out: Path) -> str:
    """The fits of ``results/long/`` not finished yet, from the samples in their resume files: AAD at
    equal counts, and at equal wall time with each count's wall time read from the time-boxed fit
    of the same mesh and variant (``results/large/``, side by side on one machine), since a fit
    resumed over sessions, paused and beside other work, has no wall time of its own. Plotted as
    ``long_<mesh>_in_progress.png``."""
    import torch
    fits = {}
    for path in sorted((out / "long").glob("*/*.resume.pt")):
        mesh, variant = path.parent.name, path.name.removesuffix(".resume.pt")
        timed = out / "large" / mesh / f"{variant}.json"
        per = None                      # no time-boxed fit to take its pace from: counts only
        if timed.is_file():
            t = json.loads(timed.read_text())["samples"][-1]
            per = t["wall_s"] / t["iteration"]
        saved = torch.load(path, weights_only=True)
        samples = saved["samples"] if per is None else [{**s, "wall_s": s["iteration"] * per} for s in saved["samples"]]
        fits.setdefault(mesh, {})[variant] = (per, samples)
    if not fits:
        return ""
    text = ("\n## Still in progress\n\nThe samples so far of the fits above that have not ended, read from their "
            "resume files: AAD at equal counts of iterations (rounds), and the full fit's AAD at the same wall "
            "time, each count's wall time being the count times the seconds per iteration (round) of the same "
            "variant's time-boxed fit on the same mesh (`results/large/`: the two fits side by side on one "
            "machine); blank where the mesh has no such fit.\n\n")
    for mesh, variants in fits.items():
        full = variants.get("full")
        lines = []
        paced = full is not None and full[0] is not None
        for variant, (per, samples) in variants.items():
            def cells(n):
                if per is None:
                    return ["", ""]
                there = None if not paced or variant == "full" else at(full[1], n * per)
                return [f"{n * per:.0f}", "" if there is None else f"{there:.2f}"]
            by_count = {s["iteration"]: s["aad_deg"] for s in samples}
            lines += [[mesh, variant, n, f"{by_count[n]:.2f}", *cells(n)] for n in IN_PROGRESS_AT if n in by_count]
            last = samples[-1]
            lines.append([mesh, variant, f"{last['iteration']} (last)", f"{last['aad_deg']:.2f}",
                          *cells(last["iteration"])])
        text += markdown_table(["mesh", "variant", "iterations (rounds)", "AAD", "wall s (from s / iteration)",
                                "full fit at that wall time (its last sample before)"], lines) + "\n"
        if all(per is not None for per, _ in variants.values()):        # a plot against wall time needs paces
            _plot([{"variant": v, "mesh": mesh, "samples": s} for v, (_, s) in variants.items()],
                  out / f"long_{mesh}_in_progress.png", f"{mesh}: fits to the preset's end, so far")
    return text


def _plot(records: list, path: Path, title: str = "") -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for r in records:
        ax.plot([s["wall_s"] for s in r["samples"]], [s["aad_deg"] for s in r["samples"]], label=r["variant"],
                lw=2 if r["variant"] == "full" else 1.2)
    ax.set_xlabel("wall time (s)")
    ax.set_ylabel("AAD (deg)")
    ax.set_title(title or f"{records[0]['mesh']}: the full fit against fits on parts")
    lows = [s["aad_deg"] for r in records for s in r["samples"]]
    ax.set_ylim(min(lows) * 0.95, min(max(lows), 3 * min(lows)))
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


#: the ring experiment: (label, parts, which nodes' loss counts in each part's step)
RING = (("full fit, 40 iterations", 1, None), ("full fit, 80 iterations", 1, None),
        ("2 compact parts, loss on own nodes", 2, "own"), ("2 compact parts, loss on all nodes", 2, "all"),
        ("2 random halves of the nodes", 2, "random"), ("2 compact parts, own faces, all vertices", 2, "faces"),
        ("2 compact parts, own vertices, all faces", 2, "vertices"))


def ring(iterations: int = 40) -> str:
    """Why a compact part's step learns less: two parts whose 12-ring halo covers the whole
    256-face test ring (so every forward pass, batch statistics included, is the full fit's), with
    the loss on different sets of nodes; ``cad``, 40 rounds (2 steps each), seed 0, fp32."""
    import torch

    from ddmp import shapes
    from ddmp.config import load_config
    from ddmp.mesh import Mesh
    from ddmp.method.parts import make_parts
    from ddmp.metrics import aad
    from ddmp.noise import gaussian_noise
    from ddmp.run.entry import build_fit
    from ddmp.run.loop import fit
    V, F = shapes.flanged_ring(16)
    noisy = gaussian_noise(V, F, 0.3, seed=0)
    lines = []
    for label, n, rows_of in RING:
        its = 2 * iterations if "80" in label else iterations
        cfg = load_config("cad", iterations=its, seed=0, precision="fp32")
        state = build_fit(Mesh(noisy, F), cfg, torch.device("cpu"))
        if n > 1:
            state.parts = make_parts(state.problem, n, 12)
            gen = torch.Generator().manual_seed(0)
            shuffled_v, shuffled_f = torch.randperm(len(V), generator=gen), torch.randperm(len(F), generator=gen)
            for k, part in enumerate(state.parts):
                if rows_of == "all" or rows_of == "vertices":
                    part.face_rows = None
                if rows_of == "all" or rows_of == "faces":
                    part.vertex_rows = None
                if rows_of == "random":
                    part.vertex_rows, part.face_rows = shuffled_v[k::n].sort().values, shuffled_f[k::n].sort().values
        fit(state)
        lines.append([label, f"{aad(state.output_in_input_frame(), V, F):.2f}"])
    from ddmp.runtime import cpu_model
    return (f"Input AAD {aad(noisy, V, F):.2f} deg; machine {cpu_model()}, {torch.get_num_threads()} thread(s).\n\n"
            + markdown_table(["fit", "AAD deg"], lines))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m studies.subgraph", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    for name, budget, mesh, what in (
            ("small", 600.0, "fertility", "time-boxed fits of each variant on a small mesh"),
            ("long", 0.0, "fertility", "fits of each variant to the preset's end (results/long/)"),
            ("large", 3000.0, "grayloc-x4", "time-boxed fits on a mesh made large (common.MADE; results/large/)")):
        small = sub.add_parser(name, help=what)
        small.add_argument("--mesh", default=mesh)
        small.add_argument("--preset", default="non-cad-fast")
        small.add_argument("--budget", type=float, default=budget, help="seconds of fitting per variant (0: no limit)")
        small.add_argument("--only", nargs="*", choices=list(VARIANTS), help="these variants (default: all)")
        small.add_argument("--threads", type=int, default=1)
        small.add_argument("--out", type=Path, default=OUT)
        small.add_argument("--results", type=Path, default=RESULTS)
    rg = sub.add_parser("ring", help="the 256-face ring: which nodes' loss a compact part's step takes")
    rg.add_argument("--out", type=Path, default=OUT)
    co = sub.add_parser("coarse", help="coarse to fine: most iterations on a decimated copy")
    co.add_argument("--mesh", default="fertility")
    co.add_argument("--coarse-faces", type=int, default=7000)
    co.add_argument("--coarse-iters", type=int, default=300)
    co.add_argument("--fine-iters", type=int, default=60)
    co.add_argument("--carry", choices=("transfer", "base"), default="transfer")
    co.add_argument("--preset", default="non-cad-fast")
    co.add_argument("--results", type=Path, default=RESULTS)
    co.add_argument("--threads", type=int, default=1)
    co.add_argument("--out", type=Path, default=OUT)
    cs = sub.add_parser("cost", help="the cost model: time per round against faces, halos, bytes per step")
    cs.add_argument("--out", type=Path, default=OUT)
    me = sub.add_parser("memory", help="the mode's peak memory with either output pass (results/memory.md)")
    me.add_argument("--one", nargs=4, metavar=("MESH", "PART_FACES", "MODE", "OUTPUT"),
                    help="one case, in this process")
    me.add_argument("--again", action="store_true", help="measure every case, not only those not yet in memory.json")
    me.add_argument("--rounds", type=int, default=2)
    me.add_argument("--threads", type=int, default=1)
    me.add_argument("--out", type=Path, default=OUT)
    ou = sub.add_parser("output", help="a saved fit's output read whole and by parts (results/output.md)")
    ou.add_argument("--mesh", default="grayloc-x4")
    ou.add_argument("--variant", default="parts50k-own", choices=[v for v in VARIANTS if v != "full"])
    ou.add_argument("--state", type=Path, nargs="+", required=True, help="saved fits (<variant>.resume.pt)")
    ou.add_argument("--preset", default="non-cad-fast")
    ou.add_argument("--results", type=Path, default=RESULTS)
    ou.add_argument("--threads", type=int, default=1)
    ou.add_argument("--out", type=Path, default=OUT)
    col = sub.add_parser("collect", help="the table and the plots from the fits")
    col.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    if args.command in ("small", "long", "large"):
        from ddmp.runtime import set_threads
        set_threads(args.threads)
        for variant in args.only or VARIANTS:
            r = fit_variant(args.mesh, variant, args.preset, args.budget, args.out, args.results, args.command)
            best = min(r["samples"], key=lambda s: s["aad_deg"])
            print(f"{args.mesh} {variant}: {r['iterations']} iterations, best {best['aad_deg']:.2f} at "
                  f"{best['wall_s']:.0f} s, last {r['samples'][-1]['aad_deg']:.2f}", flush=True)
        return 0
    if args.command == "ring":
        head = "# The ring: which nodes' loss a part's step takes\n\nGenerated by `python -m studies.subgraph ring`. "
        what = ring.__doc__.split("\n\n")[0].replace("\n    ", " ")
        write_text_atomic(args.out / "ring.md", f"{head}{what}\n\n{ring()}")
        print(args.out / "ring.md")
        return 0
    if args.command == "cost":
        from ddmp.runtime import cpu_model

        from .cost import cost
        text, model = cost(args.out)
        fits = sorted({json.loads(p.read_text())["machine"] for p in (args.out / "small").glob("*/*.json")})
        head = ("# The cost of steps on parts\n\nGenerated by `python -m studies.subgraph cost` from `results/small/` "
                f"(machine of the fits: {', '.join(fits)}; halos computed on {cpu_model()}).\n\n")
        write_text_atomic(args.out / "cost.md", head + text)
        write_text_atomic(args.out / "cost.json", json.dumps(model, indent=1) + "\n")
        print(args.out / "cost.md")
        return 0
    if args.command == "memory":
        from ddmp.runtime import set_threads

        from . import memory
        set_threads(args.threads)
        if args.one:
            mesh, part_faces, mode, output = args.one
            print(json.dumps(memory.measure(mesh, int(part_faces), mode, output, args.rounds, args.out)))
            return 0
        write_text_atomic(args.out / "memory.md", memory.run_all(args.rounds, args.out, args.threads, args.again))
        print(args.out / "memory.md")
        return 0
    if args.command == "output":
        from ddmp.runtime import set_threads

        from . import output
        set_threads(args.threads)
        print(output.run(args.mesh, args.variant, args.state, args.out, args.preset, args.results))
        return 0
    if args.command == "coarse":
        from ddmp.runtime import set_threads

        from .coarse import fit_coarse_to_fine
        set_threads(args.threads)
        r = fit_coarse_to_fine(args.mesh, args.coarse_faces, args.coarse_iters, args.fine_iters, args.carry, args.out,
                               args.preset, args.results)
        print(f"{r['mesh']} {r['name']}: last {r['samples'][-1]['aad_deg']:.2f} at {r['samples'][-1]['wall_s']:.0f} s")
        return 0
    from . import coarse
    write_text_atomic(args.out / "coarse.md", coarse.collect(args.out))
    write_text_atomic(args.out / "long.md", collect_long(args.out))
    write_text_atomic(args.out / "large.md", collect(args.out, "large"))
    write_text_atomic(args.out / "small.md", collect(args.out))
    print(args.out / "small.md")
    return 0
