"""Same-seed outputs of a few small fits, recorded once per kind of chip, so that a refactor of the
fitting code can be checked to change nothing, bit for bit.

    python tests/golden.py          # (re)record this chip's file in tests/data/golden/ -- only for a
                                      # chip without one, or when a change is *meant* to alter the
                                      # numbers (then every chip's file is stale; say so in the commit)

Each case is a 12-iteration fit of a 12-segment procedural part (480 faces) with one thread, with
E_bnf switched on after 5 iterations so that every loss term takes part. A chip is its vendor and
its vector units (:func:`chip`): torch's kernels (MKL's on x86) sum in another order on another
chip, and these fits amplify a difference in the last bit to several percent of the loss within six
iterations, so a recording is only a bit-for-bit reference on its own kind of chip.
"""
from __future__ import annotations

import hashlib
import platform
from pathlib import Path

import numpy as np

FOLDER = Path(__file__).parent / "data" / "golden"
ITERATIONS = 12
# name -> (preset, config overrides): the reference presets and each branch of the loop
CASES = {
    "cad": ("cad", {}),
    "non-cad": ("non-cad", {}),
    "cosine": ("cad", {"lr_schedule": "cosine"}),
    "posnet-only": ("cad", {"networks": "posnet"}),
    "normnet-vertex-update": ("cad", {"networks": "normnet", "output": "vertex_update"}),
    "ddmp-vertex-update": ("cad", {"output": "vertex_update", "k_con": 0.0}),
    "low-memory": ("cad", {"recompute": True}),
}


def part():
    from ddmp import Mesh, shapes
    from ddmp.noise import gaussian_noise
    V, F = shapes.flanged_ring(12)
    return Mesh(gaussian_noise(V, F, 0.3, seed=0), F, "noisy"), Mesh(V, F, "gt")


def fit_case(name: str):
    """``(V_out [N, 3] float64, losses [ITERATIONS] float64)`` of one case."""
    import torch

    from ddmp import denoise
    torch.set_num_threads(1)
    preset, overrides = CASES[name]
    noisy, gt = part()
    r = denoise(noisy, gt=gt, preset=preset, iterations=ITERATIONS, seed=0, bnf_warmup=5, **overrides)
    return r.mesh.V, np.array([h["loss"] for h in r.history])


def chip() -> str:
    """The CPU's vendor and its AVX/AMX flags (two Xeons here share a model name, not their units)."""
    from ddmp.runtime import cpu_flags, cpuinfo
    isa = sorted(f for f in cpu_flags() if f.startswith(("avx", "amx")))
    return " ".join([cpuinfo("vendor_id"), *isa]).strip() or platform.processor()


def path_for(key: str) -> Path:
    vendor, *isa = key.split() or ["unknown"]
    unit = next((u for u in ("amx_bf16", "avx512f", "avx2") if u in isa), "other")
    return FOLDER / f"{vendor}-{unit}-{hashlib.sha1(key.encode()).hexdigest()[:8]}.npz"


def recordings() -> dict:
    """``{chip: recorded arrays}`` of every file in :data:`FOLDER`."""
    out = {}
    for path in sorted(FOLDER.glob("*.npz")):
        rec = np.load(path)
        out[str(rec["cpu"])] = rec
    return out


def main() -> None:
    import torch
    key = chip()
    out = {"cpu": np.array(key), "torch": np.array(torch.__version__)}
    for name in CASES:
        V, losses = fit_case(name)
        out[f"{name}/V"], out[f"{name}/loss"] = V, losses
        print(f"{name}: final loss {losses[-1]:.6f}")
    path = path_for(key)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **out)
    print(f"wrote {path} ({key})")


if __name__ == "__main__":
    main()
