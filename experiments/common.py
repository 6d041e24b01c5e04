"""What the reproduction's scripts (and the studies) share: the results folder and one set of run arguments."""
from __future__ import annotations

import argparse
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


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
