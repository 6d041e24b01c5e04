"""The ``ddmp`` command: the parser, and errors turned into one line and an exit code.

Each command's parser and logic live with what they belong to (:mod:`~ddmp.apps.fit_commands`,
:mod:`~ddmp.apps.mesh_commands`, :mod:`~ddmp.apps.batch`, :mod:`~ddmp.apps.tune`); each module's
``register(sub)`` adds its commands with ``set_defaults(run=handler)``. The only module that
prints errors or exits. Everything heavy (torch, PyG, libigl, scipy) is imported inside the
handler that needs it, so that ``ddmp --help`` and a mistyped argument answer at once.

Exit codes: 0 done, 1 a fit that failed (a non-finite loss, memory, the disk) or a batch with a
failed mesh, 2 bad usage or bad input, 130 interrupted (Ctrl-C).
"""
from __future__ import annotations

import argparse
import os
import sys
from typing import Optional, Sequence

from .. import __version__
from ..errors import DDMPError, FitError
from . import batch, fit_commands, mesh_commands, tune

EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 1, 2, 130


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="ddmp",
                                 description="Dual Deep Mesh Prior: denoise a triangle mesh from itself alone.")
    ap.add_argument("--version", action="version", version=f"ddmp {__version__}")
    sub = ap.add_subparsers(dest="command", required=True)
    for module in (fit_commands, mesh_commands, batch, tune):
        module.register(sub)
    return ap


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = parser()
    args, extra = ap.parse_known_args(argv)
    if extra and not getattr(args, "takes_extra", False):
        ap.error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        return args.run(args, extra) if getattr(args, "takes_extra", False) else args.run(args)
    except FitError as exc:
        return _fail(str(exc), EXIT_FAILED)
    except DDMPError as exc:
        return _fail(str(exc), EXIT_USAGE)
    except OSError as exc:                      # e.g. the disk filled up while writing a result
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        return _fail(f"{where}{exc.strerror or exc}", EXIT_FAILED)
    except KeyboardInterrupt:
        print("ddmp: interrupted; no mesh was written", file=sys.stderr)
        return EXIT_INTERRUPTED


def entry() -> None:
    """The console script (``ddmp``, ``python -m ddmp``). A fit asked for with ``--low-memory`` is
    run again once in the environment of :func:`ddmp.accel.process.huge_pages_env` (glibc reads
    its tunables at start-up only; bench/NOTES.md, "Memory");
    ``DDMP_HUGE_PAGES=0`` keeps the process as it is."""
    argv = sys.argv[1:]
    known, _ = parser().parse_known_args(argv)      # a usage error ends here, as it would in main
    if getattr(known, "low_memory", False):
        from ..accel import huge_pages_env
        env = huge_pages_env(dict(os.environ))
        if env is not None:
            os.execve(sys.executable, [sys.executable, "-m", "ddmp", *argv], env)
    sys.exit(main(argv))


def _fail(message: str, code: int) -> int:
    print(f"ddmp: error: {' '.join(message.splitlines())}", file=sys.stderr)
    return code


if __name__ == "__main__":
    entry()
