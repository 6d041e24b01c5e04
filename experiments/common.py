"""What the experiment scripts share: the results folder and one set of run arguments."""
from __future__ import annotations

import argparse
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"
#: the fast presets' comparison with the reference runs (experiments.fast_mode; read by experiments.bf16)
FAST_MODE = Path(__file__).resolve().parent.parent / "bench" / "fast_mode"


def add_run_args(ap: argparse.ArgumentParser, iters: bool = True) -> argparse.ArgumentParser:
    """``--threads --device --results --quiet`` (and ``--iters``), the same in every script."""
    ap.add_argument("--threads", type=int, help="torch CPU threads (default: torch's)")
    ap.add_argument("--device", default=None, help="cpu, cuda or cuda:N (default: cuda when available)")
    ap.add_argument("--results", type=Path, default=RESULTS, help=f"results folder (default: {RESULTS})")
    ap.add_argument("--quiet", action="store_true", help="no progress bars")
    if iters:
        ap.add_argument("--iters", type=int, help="iterations for DDMP rows (default: the preset's)")
    return ap


def apply_run_args(args: argparse.Namespace) -> argparse.Namespace:
    from ddmp.runtime import set_threads
    set_threads(args.threads)
    args.results = Path(args.results).resolve()
    return args


def study_args(description: str, candidates, chosen, argv=None) -> argparse.Namespace:
    """The arguments of a select/confirm/collect study over ``candidates`` (names): ``stage``,
    ``--candidates`` (default: all of them for ``select``, ``[chosen]`` otherwise), ``--seeds``,
    ``--mesh`` and the run arguments."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("stage", choices=("select", "confirm", "collect"))
    ap.add_argument("--candidates", nargs="+", choices=list(candidates), metavar="NAME",
                    help=f"default: every candidate for select, the chosen one ({chosen}) for confirm")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--mesh")
    args = apply_run_args(add_run_args(ap).parse_args(argv))
    if args.candidates is None:
        args.candidates = list(candidates) if args.stage == "select" else [chosen]
    return args
