"""What the study's commands share: the mesh's Table row (or a mesh made larger), a curve read at a
wall time."""
from __future__ import annotations

from pathlib import Path

from experiments import rows

#: the meshes made for the study: name -> (the Table mesh whose ground truth is subdivided by Loop's
#: rule, each time 4 times the faces; Gaussian noise in mean edge lengths of the subdivided mesh;
#: how many times it is subdivided, 1 where not given)
MADE = {"grayloc-x4": ("grayloc", 0.2), "grayloc-x16": ("grayloc", 0.2, 2)}
SEED = 0


def row(mesh: str) -> dict:
    found = [c for c in rows.configs(1, mesh, "ddmp")] or [c for c in rows.configs(3, mesh, "ddmp")]
    if not found:
        raise SystemExit(f"studies.subgraph: no Table 1 or 3 DDMP row for '{mesh}'")
    return found[0]


def inputs(mesh: str, results: Path, made: Path) -> tuple:
    """``(noisy, gt)`` meshes: a Table row's, or a :data:`MADE` mesh's, made once into ``made/``
    (derived from ../shared's meshes, so never committed)."""
    if mesh not in MADE:
        return rows.inputs(row(mesh), results)
    import igl
    import numpy as np

    from ddmp.io.data import find_mesh
    from ddmp.io.meshfile import load, save
    from ddmp.mesh import Mesh
    from ddmp.noise import add_noise
    source, level, times = (*MADE[mesh], 1)[:3]
    gt_path, noisy_path = made / f"{mesh}_gt.obj", made / f"{mesh}_noise.obj"
    if not noisy_path.is_file():
        base = load(find_mesh(source, "gt"))
        V, F = np.asarray(base.V, dtype=np.float64), np.asarray(base.F, dtype=np.int64)
        for _ in range(times):
            V, F = igl.loop(V, F)
        made.mkdir(parents=True, exist_ok=True)
        save(gt_path, V, F)
        save(noisy_path, add_noise(V, F, level, "gaussian", SEED), F)
    gt, noisy = load(gt_path), load(noisy_path)
    return Mesh(noisy.V, noisy.F, str(noisy_path)), gt


def peak_rss_bytes() -> float:
    """This process's peak resident memory so far, in bytes: a fit's, where the process runs one."""
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024.0     # KiB on Linux


def at(samples: list, wall: float):
    """The AAD of the last sample at or before ``wall`` seconds (``None`` before the first)."""
    seen = [s for s in samples if s["wall_s"] <= wall]
    return seen[-1]["aad_deg"] if seen else None
