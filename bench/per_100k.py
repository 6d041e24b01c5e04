"""How long a fit takes on this machine: seconds per iteration per 100k faces, as a user measures it.

    python -m bench.per_100k [--iters 10] [--threads 1 2] [--only organic cad scan]

Runs ``ddmp denoise MESH --preset P --iters N --no-early-stop --quiet --threads T`` as its own
process for each kind of mesh of :data:`KINDS` and each thread count, one at a time, and reads
``s_per_iteration`` (wall time of the fit over its iterations, the first included) from the run's
``metrics.json``. Writes ``bench/results/per_100k.json`` and ``.md`` with the chip, the precision
the preset resolved to, and the 1-minute load before and after each run.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from ddmp.io.files import markdown_table, write_text_atomic

HERE = Path(__file__).resolve().parent
#: kind -> (how the mesh is found or made, preset, extra flags)
KINDS = {
    "organic": ("carter", "non-cad-fast", []),
    "cad": ("procedural:358", "cad-fast", []),
    "scan": ("real/rabbit", "real-scan", ["--low-memory"]),
}


def mesh_file(spec: str, folder: Path) -> Path:
    """A data mesh's noisy file (``carter``, ``real/rabbit``), or a procedural CAD-like part
    (``procedural:SEGMENTS``, :func:`ddmp.shapes.flanged_ring` with 0.3 mean edge lengths of noise)."""
    if spec.startswith("procedural:"):
        from ddmp import shapes
        from ddmp.io.meshfile import save
        from ddmp.noise import gaussian_noise
        V, F = shapes.flanged_ring(int(spec.split(":")[1]))
        return save(folder / "part_noise.obj", gaussian_noise(V, F, 0.3, seed=0), F)
    from ddmp.io.data import find_mesh
    return find_mesh(spec, "noise")


def run(kind: str, threads: int, iters: int, folder: Path) -> dict:
    spec, preset, extra = KINDS[kind]
    path = mesh_file(spec, folder)
    out = folder / f"{kind}-{threads}"
    load = os.getloadavg()[0]
    cmd = [sys.executable, "-m", "ddmp", "denoise", str(path), "--preset", preset, "--iters", str(iters),
           "--no-early-stop", "--quiet", "--threads", str(threads), "-o", str(out), *extra]
    child = subprocess.Popen(cmd, stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(child.pid, 0)          # this child's own peak RSS (KiB on Linux)
    child.returncode = os.waitstatus_to_exitcode(status)
    if child.returncode:
        raise SystemExit(f"bench.per_100k: {' '.join(cmd)} exited {child.returncode}")
    m = json.loads((out / "metrics.json").read_text())
    s = m["s_per_iteration"]
    return {"kind": kind, "mesh": spec, "preset": preset, "flags": extra, "faces": m["n_faces"], "threads": threads,
            "iterations": m.get("iterations_run", iters), "s_per_iteration": s,
            "s_per_iteration_per_100k": round(s * 1e5 / m["n_faces"], 3), "setup_s": m.get("setup_time_s"),
            "precision": m.get("precision"), "machine": m.get("machine"), "peak_rss_mb": round(usage.ru_maxrss / 1024),
            "load_before": round(load, 2), "load_after": round(os.getloadavg()[0], 2),
            "command": " ".join(["ddmp denoise", path.name, "--preset", preset, "--iters", str(iters),
                                 "--no-early-stop", "--quiet", "--threads", str(threads), *extra])}


def table(rows: list) -> str:
    head = ["kind", "mesh (faces)", "preset", "threads", "precision", "s / iteration", "per 100k faces",
            "peak RSS MB", "load before / after"]
    lines = [[r["kind"], f"{r['mesh']} ({r['faces']:,})", r["preset"] + "".join(" " + f for f in r["flags"]),
              r["threads"], r["precision"], f"{r['s_per_iteration']:.2f}", f"{r['s_per_iteration_per_100k']:.2f}",
              r["peak_rss_mb"] or "", f"{r['load_before']} / {r['load_after']}"] for r in rows]
    machines = sorted({r["machine"] for r in rows})
    return (f"`python -m bench.per_100k` on {', '.join(machines)}; each row one `ddmp denoise` process, "
            f"{rows[0]['iterations']} iterations, the first included, one run at a time.\n\n"
            + markdown_table(head, lines))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.per_100k", description=__doc__.splitlines()[0])
    ap.add_argument("--iters", type=int, default=10)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--only", nargs="+", choices=list(KINDS), default=list(KINDS))
    ap.add_argument("--out", type=Path, default=HERE / "results" / "per_100k.json")
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for kind in args.only:
            for threads in args.threads:
                rows.append(run(kind, threads, args.iters, Path(tmp)))
                print(json.dumps(rows[-1]), flush=True)
    # merged by kind and threads into what an earlier run wrote, so that a part can be rerun alone
    new = {(r["kind"], r["threads"]) for r in rows}
    if args.out.is_file():
        rows = [r for r in json.loads(args.out.read_text()) if (r["kind"], r["threads"]) not in new] + rows
    rows.sort(key=lambda r: (list(KINDS).index(r["kind"]), r["threads"]))
    write_text_atomic(args.out, json.dumps(rows, indent=1) + "\n")
    write_text_atomic(args.out.with_suffix(".md"), table(rows) + "\n")
    print(args.out.with_suffix(".md"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
