"""The largest procedural mesh a device fits in the low-memory mode, by doubling the faces.

    python -m bench.largest --device cuda --start 1000000 --max 16000000 --out largest.json

Each size is 3 iterations of the cad preset (``recompute: true``); the first that runs out of
memory ends the search. Every size that fitted is in ``--out`` as soon as it has run (faces,
s per iteration, peak CUDA memory where on a GPU), so a search stopped by a time box keeps them.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--start", type=int, default=1_000_000)
    ap.add_argument("--max", type=int, default=16_000_000)
    ap.add_argument("--out", type=Path, default=Path("largest.json"))
    args = ap.parse_args(argv)
    import torch

    from bench.bench import ring_for
    from ddmp import Mesh, denoise
    from ddmp.errors import FitError, InputError
    from ddmp.io.files import write_text_atomic
    found, faces = [], args.start
    while faces <= args.max:
        V, F = ring_for(faces)
        try:
            r = denoise(Mesh(V, F, "ring"), preset="cad", iterations=3, device=args.device, recompute=True)
        # InputError: refused up front as too large for the memory left (on the CPU)
        except (FitError, InputError, MemoryError, torch.cuda.OutOfMemoryError) as exc:
            print(f"{F.shape[0]} faces: {type(exc).__name__}: {str(exc).splitlines()[0][:200]}", flush=True)
            break
        peak = torch.cuda.max_memory_allocated() / 2 ** 30 if args.device.startswith("cuda") else None
        found.append({"faces": int(F.shape[0]), "s_per_iteration": r.metrics["s_per_iteration"], "peak_cuda_gib": peak})
        print(json.dumps(found[-1]), flush=True)
        write_text_atomic(args.out, json.dumps(found, indent=1) + "\n")
        if args.device.startswith("cuda"):
            torch.cuda.empty_cache()
            torch.cuda.reset_peak_memory_stats()
        faces *= 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
