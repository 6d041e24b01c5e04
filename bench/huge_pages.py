"""The low-memory mode with and without glibc's huge pages, and either mode with and without the
caching allocator: user, system and wall time, minor page faults and peak RSS of ``ddmp denoise
--low-memory`` (bench/NOTES.md, session 12), or of ``ddmp denoise`` (``--mode default``).

    python -m bench.huge_pages --faces 250000 --iters 2 --threads 1 [--repeats 1] [--only huge|plain]
                               [--fused-norm on|off|both] [--malloc cache off prompt heap adaptive]
                               [--mode low-memory|default] [--out bench/results/huge_pages.json]

Each run is a fresh process under ``/usr/bin/time -v`` on the same procedural part (Gaussian
noise 0.3, seed 0), the real-scan preset; ``DDMP_HUGE_PAGES=0`` is the mode without them, the
default the one with them (the CLI runs itself again with ``GLIBC_TUNABLES=glibc.malloc.hugetlb=1``).
``--fused-norm`` runs the fits with batch norm fused (``on``, the default: part of ``--low-memory``
since session 14; :mod:`ddmp.accel.fused_norm`) or without it (``off``: ``--no-fused-norm``), or each
(``both``). ``--malloc`` compares glibc settings (issue 25 item 2, session 15): ``prompt``, the
mode as it was (every freed block of 1 MiB or more unmapped at once,
:func:`ddmp.accel.process.release_freed_memory_promptly`); ``heap``, no mappings at all (``mmap_max=0``:
every block from the heap, whose freed space is reused without faulting it in again) and the heap's
top returned only beyond ``--trim-mb``; ``adaptive``, glibc's defaults (its mmap threshold rises as
blocks are freed); ``cache``, the mode as shipped since then: ``prompt`` with the large freed blocks kept
for reuse (:mod:`ddmp.accel.allocator`; ``prompt`` is it with ``DDMP_ALLOC_CACHE=0``); ``off``,
``DDMP_ALLOC_CACHE=0`` in either mode (in the low-memory mode that is ``prompt``; in the default
mode glibc's defaults, as the default mode was before the cache). ``--mode default`` runs the
default mode instead (no huge pages there: ``--only`` and the huge-page column do not apply; pass
``--fused-norm off``, the default mode's own). The variants alternate, so that a change of load hits
all of them.
"""
from __future__ import annotations

import argparse
import itertools
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

FIELDS = {"user_s": r"User time \(seconds\): ([0-9.]+)", "system_s": r"System time \(seconds\): ([0-9.]+)",
          "minor_faults": r"Minor \(reclaiming a frame\) page faults: (\d+)",
          "peak_rss_mb": r"Maximum resident set size \(kbytes\): (\d+)"}


def malloc_env(malloc: str, trim_mb: int) -> dict:
    """The environment of a ``--malloc`` variant (the CLI adds the huge-page tunable to it)."""
    if malloc in ("prompt", "off"):
        return {"DDMP_ALLOC_CACHE": "0"}
    if malloc == "cache":
        return {}
    if malloc == "adaptive":
        return {"DDMP_MALLOC": "glibc", "DDMP_ALLOC_CACHE": "0"}
    return {"DDMP_MALLOC": "glibc", "DDMP_ALLOC_CACHE": "0",
            "GLIBC_TUNABLES": f"glibc.malloc.mmap_max=0:glibc.malloc.trim_threshold={trim_mb << 20}"}


def run(mesh: Path, out: Path, iters: int, threads: int, huge: bool, fused: bool = True,
        malloc: str = "prompt", trim_mb: int = 256, low_memory: bool = True) -> dict:
    env = {k: v for k, v in os.environ.items()
           if k not in ("GLIBC_TUNABLES", "DDMP_HUGE_PAGES", "DDMP_MALLOC", "DDMP_ALLOC_CACHE")}
    env.update({"OMP_NUM_THREADS": str(threads), **({} if huge else {"DDMP_HUGE_PAGES": "0"}),
                **malloc_env(malloc, trim_mb)})
    cmd = ["/usr/bin/time", "-v", sys.executable, "-m", "ddmp", "denoise", str(mesh), "--preset", "real-scan",
           *(["--low-memory"] if low_memory else []), "--iters", str(iters), "--threads", str(threads), "--quiet",
           "-o", str(out)]
    cmd.append("--fused-norm" if fused else "--no-fused-norm")
    load, start = os.getloadavg()[0], time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - start
    if r.returncode != 0:
        raise SystemExit(r.stderr[-2000:])
    row = {k: float(m.group(1)) for k, pat in FIELDS.items() if (m := re.search(pat, r.stderr))}
    row["peak_rss_mb"] = round(row["peak_rss_mb"] / 1024, 1)
    metrics = json.loads((out / "metrics.json").read_text())
    return {"mode": "low-memory" if low_memory else "default", "huge_pages": metrics.get("huge_pages"),
            "fused_norm": metrics.get("fused_norm", "off"),
            "malloc": malloc, **({"trim_mb": trim_mb} if malloc == "heap" else {}),
            "alloc_cache": metrics.get("alloc_cache"),
            "wall_s": round(wall, 1), **row,
            "s_per_iteration": metrics["s_per_iteration"], "setup_s": metrics.get("setup_time_s"),
            "faces": metrics["n_faces"], "propagation": metrics.get("propagation"),
            "load_before": load, "load_after": os.getloadavg()[0]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--faces", type=int, default=250000)
    ap.add_argument("--iters", type=int, default=2)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--only", choices=("huge", "plain"), help="run one variant only (the default mode is 'huge')")
    ap.add_argument("--fused-norm", choices=("on", "off", "both"), default="on")
    ap.add_argument("--malloc", nargs="+", choices=("cache", "off", "prompt", "heap", "adaptive"),
                    default=["cache"])
    ap.add_argument("--mode", choices=("low-memory", "default"), default="low-memory")
    ap.add_argument("--trim-mb", type=int, default=256, help="heap: return the heap's top beyond this")
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "huge_pages.json")
    args = ap.parse_args(argv)
    from bench.bench import ring_for
    from ddmp.io.meshfile import save
    from ddmp.noise import gaussian_noise
    from ddmp.runtime import cpu_model
    V, F = ring_for(args.faces)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        mesh = save(Path(tmp) / "part.ply", gaussian_noise(V, F, 0.3, seed=0), F)
        for k in range(args.repeats):
            fused = {"off": (False,), "on": (True,), "both": (False, True)}[args.fused_norm]
            modes = (False, True) if args.only is None else (args.only == "huge",)
            if args.mode == "default":
                modes = (True,)                 # the default mode has no huge pages to switch
            for huge, fuse, malloc in itertools.product(modes, fused, args.malloc):
                row = run(mesh, Path(tmp) / f"out{k}{huge}{fuse}{malloc}", args.iters, args.threads, huge, fuse,
                          malloc, args.trim_mb, args.mode == "low-memory")
                rows.append(row)
                print(json.dumps(row), flush=True)
    result = {"command": "python -m bench.huge_pages " + " ".join(argv if argv is not None else sys.argv[1:]),
              "cpu": cpu_model(), "date": time.strftime("%Y-%m-%d %H:%M:%S"), "rows": rows}
    from ddmp.io.files import write_text_atomic
    write_text_atomic(args.out, json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
