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

from ddmp.cli import main as ddmp
from ddmp.data import find_mesh
from ddmp.errors import InputError

HERE = Path(__file__).parent
RESULTS = HERE / "results"
SCANS = ("angel", "rabbit")


def run(name: str, threads: int = 0, quiet: bool = False) -> int:
    noisy = find_mesh(f"real/{name}", "noise")
    out = RESULTS / "real" / name
    fig = RESULTS / "figures"
    args = ["denoise", str(noisy), "--preset", "real-scan", "-o", str(out)]
    args += ["--threads", str(threads)] * bool(threads) + ["--quiet"] * quiet
    code = ddmp(args)
    if code:
        return code
    code = ddmp(["render", str(noisy), "--title", f"{name}: input (real scan)", "-o", str(fig / f"real_{name}_input.png")])
    return code or ddmp(["render", str(out / f"{noisy.stem}_ddmp.obj"), "--title", f"{name}: DDMP, real-scan preset",
                         "-o", str(fig / f"real_{name}_ddmp.png")])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mesh", choices=SCANS, action="append", help="default: both")
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    for name in args.mesh or SCANS:
        try:
            code = run(name, args.threads, args.quiet)
        except InputError as exc:
            print(f"{name}: skipped: {exc}", file=sys.stderr)
            continue
        if code:
            return code
    return 0


if __name__ == "__main__":
    sys.exit(main())
