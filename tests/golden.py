"""Same-seed outputs of a few small fits, recorded once, so that a refactor of the fitting code
can be checked to change nothing, bit for bit.

    python tests/golden.py          # (re)record tests/data/golden.npz -- only when a change is
                                      # *meant* to alter the numbers; say so in the commit

Each case is a 12-iteration fit of a 12-segment procedural part (480 faces) with one thread, with
E_bnf switched on after 5 iterations so that every loss term takes part.
"""
from __future__ import annotations

import platform
from pathlib import Path

import numpy as np

PATH = Path(__file__).parent / "data" / "golden.npz"
ITERATIONS = 12
# name -> (preset, config overrides): the reference presets and each branch of the loop
CASES = {
    "cad": ("cad", {}),
    "non-cad": ("non-cad", {}),
    "cosine": ("cad", {"lr_schedule": "cosine"}),
    "posnet-only": ("cad", {"networks": "posnet"}),
    "normnet-vertex-update": ("cad", {"networks": "normnet", "output": "vertex_update"}),
    "ddmp-vertex-update": ("cad", {"output": "vertex_update", "k_con": 0.0}),
    "low-memory": ("cad", {"low_memory": True}),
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


def cpu_model() -> str:
    try:
        flags = [ln for ln in Path("/proc/cpuinfo").read_text().splitlines() if ln.startswith("flags")]
        isa = sorted({f for f in flags[0].split(":", 1)[1].split() if f.startswith(("avx", "amx"))}) if flags else []
        return " ".join(isa) or platform.processor()
    except OSError:
        return platform.processor()


def main() -> None:
    import torch
    out = {"cpu": np.array(cpu_model()), "torch": np.array(torch.__version__)}
    for name in CASES:
        V, losses = fit_case(name)
        out[f"{name}/V"], out[f"{name}/loss"] = V, losses
        print(f"{name}: final loss {losses[-1]:.6f}")
    PATH.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(PATH, **out)
    print(f"wrote {PATH}")


if __name__ == "__main__":
    main()
