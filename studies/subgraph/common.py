"""What the study's commands share: its variants, the mesh's Table row (or a mesh made larger), a
curve read at a wall time."""
from __future__ import annotations

from pathlib import Path

from ddmp.config import LOW_MEMORY, WIDTHS
from experiments import rows

#: the meshes made for the study: name -> (the Table mesh whose ground truth is subdivided, each
#: time 4 times the faces; Gaussian noise in mean edge lengths of the subdivided mesh; how many
#: times it is subdivided; the rule: Loop's, or ``midpoint``, each triangle cut into four with no
#: vertex moved, which keeps a CAD part's flat faces and sharp edges as they are)
MADE = {"grayloc-x4": ("grayloc", 0.2, 1, "loop"), "grayloc-x16": ("grayloc", 0.2, 2, "loop"),
        "fandisk-x4": ("fandisk", 0.3, 1, "midpoint")}
SEED = 0

#: ``--low-memory``'s settings at the study's fixed precision (fp32), for the 1M-face fits
_LOW = {k: v for k, v in LOW_MEMORY.items() if k != "precision"}

#: the variants: config overrides on the preset (part_faces as a fraction of the mesh's faces)
VARIANTS = {
    "full": {},
    "parts2-own": {"parts": 2, "part_loss": "own"},
    "parts2-part": {"parts": 2, "part_loss": "part"},
    "parts4-own": {"parts": 4, "part_loss": "own"},
    "parts4-part": {"parts": 4, "part_loss": "part"},
    "parts4-own-halo4": {"parts": 4, "part_loss": "own", "part_halo": 4},
    "parts2-spread8-own-halo4": {"parts": 2, "part_loss": "own", "part_halo": 4, "part_spread": 8},
    "parts4-spread8-own-halo4": {"parts": 4, "part_loss": "own", "part_halo": 4, "part_spread": 8},
    "parts4-spread8-part-halo2": {"parts": 4, "part_loss": "part", "part_halo": 2, "part_spread": 8},
    # one Adam step a round on the mean of the parts' gradients: a data-parallel step, on one machine
    "parts2-sum": {"parts": 2, "part_loss": "own", "part_step": "sum"},
    "parts4-sum": {"parts": 4, "part_loss": "own", "part_step": "sum"},
    # the whole mesh each step, with networks of half the official widths (not a part mode: its cheaper step)
    "half-width": {"widths": tuple(w // 2 for w in WIDTHS)},
    # parts of a fixed size, for the large meshes (the halo is 12-14 % of a part from about 30k faces)
    "parts50k-own": {"part_faces": 50_000, "part_loss": "own"},
    # the same parts cut by METIS on the face graph: fewer halo faces (results/cost.md); do they fit better?
    "parts50k-own-metis": {"part_faces": 50_000, "part_loss": "own", "part_method": "metis"},
    # at 1M faces: the full fit as --low-memory runs it (11.2 GB), against parts read by parts (2.7 GB)
    "full-low-memory": dict(_LOW),
    "parts50k-own-low-memory": {"part_faces": 50_000, "part_loss": "own", "part_output": "parts", **_LOW},
}


def settings_for(variant: str, n_faces: int) -> dict:
    """:data:`VARIANTS`' overrides of ``variant`` for a mesh of ``n_faces``: ``parts: k`` made into
    the ``part_faces`` that cut it into ``k`` parts."""
    settings = dict(VARIANTS[variant])
    parts = settings.pop("parts", 0)
    if parts:
        settings["part_faces"] = -(-n_faces // parts)
    return settings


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
    source, level, times, rule = MADE[mesh]
    gt_path, noisy_path = made / f"{mesh}_gt.obj", made / f"{mesh}_noise.obj"
    if not noisy_path.is_file():
        base = load(find_mesh(source, "gt"))
        V, F = np.asarray(base.V, dtype=np.float64), np.asarray(base.F, dtype=np.int64)
        subdivide = {"loop": igl.loop, "midpoint": igl.upsample}[rule]
        for _ in range(times):
            V, F = subdivide(V, F)
        made.mkdir(parents=True, exist_ok=True)
        save(gt_path, V, F)
        save(noisy_path, add_noise(V, F, level, "gaussian", SEED), F)
    gt, noisy = load(gt_path), load(noisy_path)
    return Mesh(noisy.V, noisy.F, str(noisy_path)), gt


def seam_aads(err, seam) -> dict:
    """The mean of the face errors ``err`` on the ``seam`` faces and on the rest, rounded as the
    records keep them; ``None`` for a side with no faces (a small mesh may be all seam)."""
    return {key: round(float(err[m].mean()), 4) if m.any() else None
            for key, m in (("seam_aad_deg", seam), ("interior_aad_deg", ~seam))}


def peak_rss_bytes() -> float:
    """This process's peak resident memory so far, in bytes: a fit's, where the process runs one."""
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024.0     # KiB on Linux


def at(samples: list, wall: float):
    """The AAD of the last sample at or before ``wall`` seconds (``None`` before the first)."""
    seen = [s for s in samples if s["wall_s"] <= wall]
    return seen[-1]["aad_deg"] if seen else None
