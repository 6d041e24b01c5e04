"""The paper's hyperparameter search, on Ray Tune (the ``ray`` extra: ``pip install -e '.[ray]'`` in the checkout).

    ddmp tune NOISY[,GT] ... [--preset cad] [--trials 16] [--iters 200] -o best.yaml

Searches the loss weights k1..k5 (``k_pos, k_lap, k_nrm, k_bnf, k_con``) and the bilateral pass
count (Eq. 7) on validation meshes with ground truth, minimizing their mean AAD, as the paper
did on sharp-sphere, twelve, carter and grayloc. Random search (seeded) proposes the trials and
ASHA stops the bad ones early (the first trial is the preset's own weights): a trial fits the
validation meshes one after another, always in the same order, and reports the mean AAD of the
meshes done so far, so trials are compared
on the same meshes at every rung and a trial that is bad on the first meshes never fits the
rest. The best trial is written as a YAML preset that ``ddmp denoise --config`` takes.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

from ..errors import InputError
from ..io.files import write_csv_atomic, write_text_atomic
from .args import add_ray_args

#: the paper's ranges of its five weights; a weight of another term is searched log-uniform in DEFAULT_RANGE
RANGES = {"k_pos": (0.5, 10.0), "k_lap": [0.0, 0.5, 1.0, 2.0, 4.0, 8.0], "k_nrm": (0.5, 10.0),
          "k_bnf": (0.5, 10.0), "k_con": (0.2, 5.0)}
DEFAULT_RANGE = (0.2, 10.0)


def weight_fields() -> tuple:
    """The weight field of every registered error term (:func:`ddmp.method.objective.terms`), in its order."""
    from ..method.objective import terms
    return tuple(t.weight for t in terms())


@dataclass(frozen=True)
class Validation:
    """One validation mesh: the noisy input and its ground truth (paths)."""

    name: str
    noisy: str
    gt: str


def validation_set(specs: Sequence[str]) -> list:
    """``NOISY``, ``NOISY,GT`` or a dataset name (``sharp-sphere``) -> :class:`Validation` list.

    ``NOISY`` alone needs its ground truth beside it (``x_noise.obj`` -> ``x_gt.obj``); a name
    is looked up in the data search path (:mod:`ddmp.io.data`) and needs both files there.
    """
    from ..io.data import find_mesh
    out = []
    for spec in specs:
        noisy, _, gt = spec.partition(",")
        path = Path(noisy)
        if not gt and not path.suffix:                         # a dataset name
            noisy, gt = str(find_mesh(noisy, "noise")), str(find_mesh(noisy, "gt"))
        elif not gt:
            stem = path.stem[: -len("_noise")] if path.stem.endswith("_noise") else path.stem
            guess = path.with_name(f"{stem}_gt{path.suffix}")
            if not guess.is_file():
                raise InputError(f"{noisy}: tuning needs a ground truth; give it as {noisy},GT "
                                 f"(no {guess.name} beside it)")
            gt = str(guess)
        for p in (noisy, gt):
            if not Path(p).is_file():
                raise InputError(f"{p}: no such file")
        stem = Path(noisy).stem
        # absolute: Ray Tune runs each trial in a folder of its own
        out.append(Validation(stem[: -len("_noise")] if stem.endswith("_noise") else stem,
                              str(Path(noisy).resolve()), str(Path(gt).resolve())))
    if not out:
        raise InputError("tuning needs at least one validation mesh")
    return out


def search_space(base=None) -> dict:
    """The weight of every error term, with ranges around the paper's presets (non-CAD 3,4,4,4,1
    with 1 pass; CAD 3,0,3,4,2 with 5), and the bilateral pass count.

    Log-uniform where a weight scales a term (:data:`RANGES`, else :data:`DEFAULT_RANGE`); a list
    is a choice (``k_lap`` may be 0, as in the CAD preset).
    """
    from ray import tune
    ranges = {k: RANGES.get(k, DEFAULT_RANGE) for k in weight_fields()}
    space = {k: tune.choice(r) if isinstance(r, list) else tune.loguniform(*r) for k, r in ranges.items()}
    return {**space, "bnf_iterations": tune.randint(1, 6)}               # 1..5


def _trial(params: dict, meshes: Sequence[Validation], preset: str, iterations: int, device=None, threads: int = 1):
    """A Ray Tune function trainable: fit the meshes in order, report the running mean AAD."""
    import torch
    from ray import tune

    from ..run.entry import denoise
    torch.set_num_threads(max(1, threads))
    aads = []
    for i, v in enumerate(meshes):
        r = denoise(v.noisy, gt=v.gt, preset=preset, device=device, iterations=iterations,
                    **{k: params[k] for k in (*weight_fields(), "bnf_iterations")})
        aads.append(r.metrics["output_aad_deg"])
        tune.report({"mean_aad": sum(aads) / len(aads), "meshes_done": i + 1,
                     **{f"aad_{m.name}": a for m, a in zip(meshes, aads)}})


def tune(meshes: Sequence[Validation], out, *, preset: str = "non-cad", trials: int = 16, iterations: int = 200,
         cpus_per_trial: float = 1, gpus_per_trial: float = 0, address: Optional[str] = None, seed: int = 0,
         device=None, progress: bool = True) -> dict:
    """Run the search; write the best config to ``out`` (YAML) and every trial to ``<out>.trials.csv``.

    The first trial is the base preset's own weights (its row says ``trial: preset``), so the
    search is always compared with the paper's choice on the same meshes and budget.

    Returns ``{"best": params, "best_mean_aad": float, "preset_mean_aad": float or None,
    "trials": [rows], "preset_path": Path}``.
    """
    from ray import tune as rtune
    from ray.tune.schedulers import ASHAScheduler
    from ray.tune.search import BasicVariantGenerator

    from ..config import load_config
    from .batch import check_resources, error_text, init_ray
    if trials < 1 or iterations < 1:
        raise InputError(f"--trials and --iters must be at least 1 (got {trials}, {iterations})")
    base = load_config(preset)                      # fails early on a bad preset name
    out = Path(out).resolve()
    # the first trial is the base preset itself: the search is judged against it on the same budget
    start = {k: getattr(base, k) for k in (*weight_fields(), "bnf_iterations")}
    check_resources(init_ray(address), cpus_per_trial, gpus_per_trial, "trial")
    trainable = rtune.with_resources(
        rtune.with_parameters(_trial, meshes=list(meshes), preset=preset, iterations=iterations, device=device,
                              threads=max(1, int(cpus_per_trial))),
        {"cpu": cpus_per_trial, "gpu": gpus_per_trial})
    scheduler = ASHAScheduler(time_attr="meshes_done", max_t=len(meshes), grace_period=1, reduction_factor=2)
    tuner = rtune.Tuner(
        trainable,
        param_space=search_space(base),
        tune_config=rtune.TuneConfig(metric="mean_aad", mode="min", num_samples=trials, scheduler=scheduler,
                                     search_alg=BasicVariantGenerator(points_to_evaluate=[start], random_state=seed)),
        run_config=rtune.RunConfig(name=out.stem, storage_path=str(out.parent / ".ray_tune"),
                                   verbose=1 if progress else 0),
    )
    rows = [_trial_row(r, start, meshes, error_text) for r in tuner.fit()]
    return _best(rows, meshes, base, preset, iterations, out)


def _trial_row(r, start: dict, meshes: Sequence[Validation], error_text) -> dict:
    """One row of ``<out>.trials.csv`` from a Ray Tune result."""
    m = r.metrics or {}
    return {"trial": "preset" if all(r.config.get(k) == v for k, v in start.items()) else "search",
            **{k: r.config.get(k) for k in (*weight_fields(), "bnf_iterations")},
            "mean_aad": m.get("mean_aad"), "meshes_done": m.get("meshes_done", 0),
            "status": "error" if r.error else ("complete" if m.get("meshes_done") == len(meshes) else "stopped early"),
            "error": "" if not r.error else error_text(r.error),
            **{f"aad_{v.name}": m.get(f"aad_{v.name}") for v in meshes}}


def _best(rows: list, meshes: Sequence[Validation], base, preset: str, iterations: int, out: Path) -> dict:
    """Write the best trial's config to ``out`` and every trial beside it; what :func:`tune` returns."""
    finished = [r for r in rows
                if r["status"] == "complete" and r["mean_aad"] is not None and math.isfinite(r["mean_aad"])]
    if not finished:
        _write_trials(rows, out)
        errors = sorted({r["error"] for r in rows if r["error"]})
        raise InputError(f"no trial finished all {len(meshes)} meshes" + (f": {'; '.join(errors)}" if errors else ""))
    best = min(finished, key=lambda r: r["mean_aad"])
    params = {k: (int(best[k]) if k == "bnf_iterations" else round(float(best[k]), 4))
              for k in (*weight_fields(), "bnf_iterations")}
    text = (f"# ddmp tune: best of {len(rows)} trials, mean AAD {best['mean_aad']:.3f} deg over "
            f"{', '.join(v.name for v in meshes)} at {iterations} iterations (base preset {preset})\n"
            + base.replace(**params).to_yaml())
    path = write_text_atomic(out, text)
    _write_trials(rows, out)
    ref = [r for r in rows if r["trial"] == "preset" and r["status"] == "complete"]
    return {"best": params, "best_mean_aad": best["mean_aad"], "trials": rows, "preset_path": path,
            "preset_mean_aad": ref[0]["mean_aad"] if ref else None}


def _write_trials(rows: Sequence[dict], out: Path) -> Path:
    names = list(rows[0]) if rows else list(weight_fields())
    # means over more meshes first: a mean over one mesh is not comparable with one over four
    ordered = sorted(rows, key=lambda r: (-(r["meshes_done"] or 0), r["mean_aad"] is None, r["mean_aad"] or 0))
    return write_csv_atomic(out.with_suffix(".trials.csv"), ordered, names)


# --------------------------------------------------------------------------- the command


def register(sub) -> None:
    from ..config import PRESETS
    t = sub.add_parser("tune", help="search the loss weights on validation meshes with Ray Tune (needs the ray extra)")
    t.add_argument("meshes", nargs="+", metavar="NOISY[,GT]",
                   help="validation meshes: a noisy file (with x_gt beside x_noise), NOISY,GT, or a dataset name")
    t.add_argument("--preset", choices=PRESETS, default="non-cad",
                   help="the preset the weights are searched for (its other fields are kept)")
    t.add_argument("--trials", type=int, default=16, help="trial budget (default 16)")
    t.add_argument("--iters", type=int, default=200, help="iterations per fit (default 200)")
    t.add_argument("--seed", type=int, default=0, help="seed of the random search")
    t.add_argument("--device", default=None)
    t.add_argument("-o", "--out", required=True, metavar="YAML", help="best config, as a preset for --config")
    t.add_argument("--quiet", action="store_true")
    add_ray_args(t, "trial")
    t.set_defaults(run=tune_command)


def tune_command(args) -> int:
    meshes = validation_set(args.meshes)
    r = tune(meshes, args.out, preset=args.preset, trials=args.trials, iterations=args.iters,
             cpus_per_trial=args.cpus, gpus_per_trial=args.gpus, address=args.address, seed=args.seed,
             device=args.device, progress=not args.quiet)
    best = ", ".join(f"{k} {v:g}" for k, v in r["best"].items())
    done = sum(t["status"] == "complete" for t in r["trials"])
    print(f"best of {len(r['trials'])} trials ({done} ran every mesh): "
          f"mean AAD {r['best_mean_aad']:.3f} deg with {best}")
    if r["preset_mean_aad"] is not None:
        print(f"the {args.preset} preset's own weights (trial 1): mean AAD {r['preset_mean_aad']:.3f} deg")
    print(f"wrote {r['preset_path']} (use: ddmp denoise MESH --config {r['preset_path']})")
    return 0
