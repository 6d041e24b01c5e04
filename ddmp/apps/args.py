"""What several commands share: the fit's arguments, Ray's, and the one-line summary of a run."""
from __future__ import annotations

import argparse

from ..config import EARLY_STOP, LOW_MEMORY, PRESETS
from ..errors import InputError


def add_fit_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", choices=PRESETS, default=None,
                   help="parameter preset (default: non-cad, or the one a --config file names)")
    p.add_argument("--config", metavar="FILE", help="YAML file overriding any config field")
    p.add_argument("--iters", type=int, metavar="N", help="iterations (default: the preset's)")
    p.add_argument("--seed", type=int, help="random seed (default 0)")
    p.add_argument("--device", default=None, help="cpu, cuda or cuda:N (default: cuda when available)")
    p.add_argument("--threads", type=int, metavar="N", help="torch CPU threads")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--low-memory", action="store_true",
                   help="the bundle for large meshes: activations recomputed instead of kept (recompute), the kept "
                        "ones in bf16, bf16 compute where the chip has it, batch norm fused (--fused-norm; "
                        "overrides those fields of --config)")
    p.add_argument("--early-stop", action=argparse.BooleanOptionalAction, default=None,
                   help="stop without ground truth by the preset's own measured rule where it has one "
                        "(docs/presets.md), else once the loss has stopped falling (stop_window: "
                        f"{EARLY_STOP['stop_window']}, stop_tol: {EARLY_STOP['stop_tol']}; studies/early_stop/); "
                        "--no-early-stop: the fixed iteration count")
    p.add_argument("--fused-norm", action=argparse.BooleanOptionalAction, default=None,
                   help="batch norm + LeakyReLU as one compiled operator (CPU; faster, another rounding: "
                        "fused_norm: true, measured in bench/NOTES.md); --no-fused-norm turns it off, "
                        "also in --low-memory")
    p.add_argument("--no-memory-check", action="store_true",
                   help="fit even where the expected peak memory exceeds what is available")


def add_ray_args(p: argparse.ArgumentParser, unit: str) -> None:
    p.add_argument("--address", help="join this Ray cluster (default: $RAY_ADDRESS, else a local instance)")
    p.add_argument(f"--cpus-per-{unit}", type=float, default=2 if unit == "run" else 1, dest="cpus",
                   help=f"CPUs per {unit}; also its torch threads (default {2 if unit == 'run' else 1})")
    p.add_argument(f"--gpus-per-{unit}", type=float, default=0, dest="gpus",
                   help=f"GPUs per {unit}, fractions share one (default 0)")


def fit_kwargs(args) -> dict:
    """``ddmp.denoise`` keyword arguments from :func:`add_fit_args`'s (and the torch threads set)."""
    from ..runtime import set_threads
    set_threads(args.threads)
    if args.iters is not None and args.iters < 1:
        raise InputError(f"--iters must be at least 1, got {args.iters}")
    return dict(preset=args.preset, config=args.config, device=args.device, progress=not args.quiet,
                iterations=args.iters, seed=args.seed, memory_check=not args.no_memory_check,
                early_stop=args.early_stop,
                **{**(LOW_MEMORY if args.low_memory else {}),
                   **({} if args.fused_norm is None else {"fused_norm": args.fused_norm})})


def length_note(kwargs: dict) -> str | None:
    """A line for a fit run longer than its preset's (or config file's) own length while that config's
    own stop is on, else ``None``: each stop was measured at its preset's length, and a longer fit can
    run past the best without stopping (studies/stop_rules/README.md)."""
    from ..config import load_config
    if kwargs["iterations"] is None or kwargs["early_stop"] is False:
        return None
    own = load_config(kwargs["preset"], kwargs["config"])
    if own.stop_rule == "off" or kwargs["iterations"] <= own.iterations:
        return None
    return (f"note: {own.preset}'s stop ({own.stop_rule}, stop_tol {own.stop_tol:g}) was measured at its own "
            f"{own.iterations} iterations; at {kwargs['iterations']} it may run past the best without stopping "
            "(studies/stop_rules/README.md)")


def summary(metrics: dict) -> str:
    """One line: AAD/AHD before and after (with a ground truth), then what the run took."""
    if "iterations" in metrics:
        # metrics.json from before iterations_run says stopped_at where a stop ended the fit
        ran = metrics.get("iterations_run", metrics.get("stopped_at", metrics["iterations"]))
        first = metrics.get("holdout_fit")            # holdout_refit: the fit that found the length
        wall = metrics["wall_time_s"] + (first["wall_time_s"] if first else 0.0)
        after = f" after {first['iterations_run']} of the hold-out fit" if first else ""
        if ran < metrics["iterations"]:
            stopped = f", stopped: {metrics['stopped_by']}" if "stopped_by" in metrics else ", stopped early"
            took = f"{ran} of {metrics['iterations']} iterations{after}{stopped}; {wall:.1f} s on {metrics['device']}"
        else:
            took = f"{metrics['iterations']} iterations{after}, {wall:.1f} s on {metrics['device']}"
    else:                                   # a classical baseline: no iterations, no device
        took = f"{metrics['wall_time_s']:.2f} s"
    if "output_aad_deg" not in metrics:
        return took
    return (f"AAD {metrics['input_aad_deg']:.2f} -> {metrics['output_aad_deg']:.2f} deg, "
            f"AHD {metrics['input_ahd'] * 1e3:.2f} -> {metrics['output_ahd'] * 1e3:.2f} e-3 ({took})")
