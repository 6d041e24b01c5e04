"""The subgraph mode's peak memory: a step holds one part and its halo, but each round's output is a
forward pass over the whole mesh without a graph (``part_output: whole``), or one pass per part
(``part_output: parts``). How much does the whole mesh add to the memory check's estimate for the
largest part (``ddmp.accel.footprint``)?

``python -m studies.subgraph memory`` runs each of :data:`CASES` not yet in ``results/memory.json``
(all of them with ``--again``) in a fresh process, so that its peak resident memory is its own: the
fit's set-up (the peak there is recorded too), then ``--rounds`` rounds with the output read after
each (so the output pass runs each round), and records the process's peak next to the estimate
for its largest part. ``results/memory.md`` is the table.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from ddmp.io.files import markdown_table, write_text_atomic

#: (mesh, part_faces, memory mode, part_output): the paper's grayloc and the meshes made large, cut at
#: two sizes; at 1M faces only the per-part output pass, since the whole one alone is ~10 GB there
CASES = (("grayloc", 25_000, "default", "whole"), ("grayloc-x4", 50_000, "default", "whole"),
         ("grayloc-x4", 25_000, "default", "whole"), ("grayloc-x4", 50_000, "low_memory_16bit", "whole"),
         ("grayloc-x16", 50_000, "low_memory_16bit", "parts"), ("grayloc-x16", 25_000, "low_memory_16bit", "parts"),
         ("grayloc-x4", 50_000, "default", "parts"), ("grayloc-x4", 50_000, "low_memory_16bit", "parts"))


def _key(record: dict) -> tuple:
    return record["mesh"], record["part_faces"], record["mode"], record.get("output", "whole")


def measure(mesh: str, part_faces: int, mode: str, output: str, rounds: int, out: Path) -> dict:
    """One case, in this process: its peak RSS after ``rounds`` rounds with each round's output read."""
    import torch

    from ddmp.accel import footprint
    from ddmp.config import LOW_MEMORY, load_config
    from ddmp.mesh import Mesh
    from ddmp.run.entry import build_fit
    from ddmp.run.loop import fit
    from ddmp.runtime import cpu_model
    from experiments.common import RESULTS

    from .common import inputs, peak_rss_bytes
    noisy, _ = inputs(mesh, RESULTS, out / "large" / "inputs")
    # --low-memory's own settings (its precision is the chip's); else fp32
    low = dict(LOW_MEMORY) if mode == "low_memory_16bit" else {}
    cfg = load_config("non-cad-fast", seed=0, iterations=rounds, part_faces=part_faces, part_output=output,
                      **{"precision": "fp32", **low})
    state = build_fit(Mesh(noisy.V, noisy.F, mesh), cfg, torch.device("cpu"))
    setup_peak = peak_rss_bytes()
    largest = max(len(p.faces) for p in state.parts)

    def read(iteration, record, st):
        st.progress.x_out                     # the deferred output pass runs here
    fit(state, [read])
    peak = peak_rss_bytes()
    part_estimate = footprint.estimated_peak_bytes(largest, bool(low), low.get("saved_precision", "fp32"))
    return {"mesh": mesh, "faces": noisy.n_faces, "part_faces": part_faces, "mode": mode, "output": output,
            "parts": len(state.parts), "largest_part": largest, "rounds": rounds, "peak_gb": round(peak / 1e9, 3),
            "setup_peak_gb": round(setup_peak / 1e9, 3),
            "part_estimate_gb": round(part_estimate / 1e9, 3),
            "whole_mesh_kb_per_face": round((peak - part_estimate) / noisy.n_faces / 1e3, 2),
            "machine": cpu_model(), "threads": torch.get_num_threads()}


def run_all(rounds: int, out: Path, threads: int, again: bool = False) -> str:
    """Each case not yet measured (every case with ``again``) in its own process; writes
    ``results/memory.json`` after each and returns the table."""
    path = out / "memory.json"
    done = {} if again or not path.is_file() else {_key(r): r for r in json.loads(path.read_text())}
    for case in CASES:
        if case in done:
            continue
        mesh, part_faces, mode, output = case
        cmd = [sys.executable, "-m", "studies.subgraph", "memory", "--one", mesh, str(part_faces), mode, output,
               "--rounds", str(rounds), "--threads", str(threads), "--out", str(out)]
        ran = subprocess.run(cmd, capture_output=True, text=True, check=True)
        done[case] = json.loads(ran.stdout.strip().splitlines()[-1])
        print(done[case], flush=True)
        write_text_atomic(path, json.dumps([done[c] for c in CASES if c in done], indent=1) + "\n")
    return table([done[c] for c in CASES if c in done])


def table(records: list) -> str:
    rows = [[r["mesh"], f"{r['faces']:,}", r["mode"], r.get("output", "whole"), f"{r['part_faces']:,}", r["parts"],
             f"{r['largest_part']:,}", f"{r['part_estimate_gb']:.2f}",
             f"{r['setup_peak_gb']:.2f}" if "setup_peak_gb" in r else "", f"{r['peak_gb']:.2f}",
             f"{r['whole_mesh_kb_per_face']:.1f}"]
            for r in records]
    machines = sorted({f"{r['machine']}, {r['threads']} thread(s)" for r in records})
    return ("# The subgraph mode's peak memory\n\nGenerated by `python -m studies.subgraph memory`: each case in its "
            f"own process, `non-cad-fast` (fp32; the low-memory case `--low-memory`'s settings), "
            f"{records[0]['rounds']} rounds with each round's output read (`part_output`: one pass over the "
            "whole mesh, or one per part). 'estimate' is the memory check's for the largest part alone; 'after "
            "set-up' the peak before the first step (not recorded in the first cases); the last column is "
            "what the measured peak adds to the estimate, per face of the whole mesh. Machine: "
            f"{'; '.join(machines)}.\n\n"
            + markdown_table(["mesh", "faces", "mode", "output pass", "part_faces", "parts",
                              "largest part with halo (faces)", "estimate for it (GB)", "peak after set-up (GB)",
                              "measured peak (GB)", "added per face of the mesh (KB)"], rows))
