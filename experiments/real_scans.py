"""Real scans without ground truth (Sec. 4): the ``real-scan`` preset on angel and rabbit, and
renders of input and output, made with the ``ddmp`` commands themselves.

    python -m experiments.real_scans [--mesh angel] [--threads 1]

Writes ``experiments/results/real/<name>/`` (the denoised mesh, metrics.json, config.yaml,
log.jsonl) and ``experiments/results/figures/real_<name>_{input,ddmp}.png``.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ddmp.apps.cli import main as ddmp
from ddmp.errors import InputError
from ddmp.io.data import find_mesh

from .common import RESULTS, add_run_args, apply_run_args

# the axis each scan has pointing up (seen from the scanner's side with `ddmp render --front`)
SCANS = {"angel": "-y", "rabbit": "y"}


def render(name: str, mesh: Path, title: str, png: Path) -> int:
    """``ddmp render`` of a mesh of the scan ``name``, seen from the scanner's side; the exit status."""
    return ddmp(["render", str(mesh), "--front", f"--up={SCANS[name]}", "--size", "700", "520",
                 "--title", f"{name}: {title}", "-o", str(png)])


def run(name: str, quiet: bool = False, force: bool = False, results: Path = RESULTS, device=None) -> int:
    noisy = find_mesh(f"real/{name}", "noise")
    out = results / "real" / name
    fig = results / "figures"
    output = out / f"{noisy.stem}_ddmp.obj"
    if force or not (out / "metrics.json").is_file() or not output.is_file():
        args = ["denoise", str(noisy), "--preset", "real-scan", "-o", str(out)]
        code = ddmp(args + ["--device", str(device)] * bool(device) + ["--quiet"] * quiet)
        if code:
            return code
    for mesh, title, png in ((noisy, "input (real scan)", "input"),
                             (output, "DDMP, real-scan preset (50 iterations)", "ddmp")):
        code = render(name, mesh, title, fig / f"real_{name}_{png}.png")
        if code:
            return code
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mesh", choices=SCANS, action="append", help="default: both")
    ap.add_argument("--force", action="store_true", help="denoise again even where a result exists")
    args = apply_run_args(add_run_args(ap, iters=False).parse_args(argv))
    for name in args.mesh or SCANS:
        try:
            code = run(name, args.quiet, args.force, args.results, args.device)
        except InputError as exc:
            print(f"{name}: skipped: {exc}", file=sys.stderr)
            continue
        if code:
            return code
    return 0


if __name__ == "__main__":
    sys.exit(main())
