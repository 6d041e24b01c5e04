"""Held-out organic meshes: the rule checked on inputs it was not chosen on, small enough to fit in a
session. Each is a confirm mesh's ground truth (or a shape of :data:`MADE`) decimated
(``igl.decimate``) to :data:`FACES` faces, with Gaussian noise along its normals, fitted with the
quality preset for its full length."""
from __future__ import annotations

from pathlib import Path

import igl
import numpy as np

from ddmp import shapes
from ddmp.apps.cli import main as ddmp
from ddmp.io.data import find_mesh
from ddmp.io.meshfile import load, save
from ddmp.noise import gaussian_noise
from ddmp.run.folder import finished, finished_curve

from .rules import PRESET

#: name -> (the mesh whose ground truth is decimated, noise level in mean edge lengths)
HELDOUT = {"nicolo-15k": ("nicolo", 0.3), "carter-15k": ("carter", 0.2)}
#: made the same way, but fitted only with and without a hold-out (``studies.stop_rules.validation``):
#: organic shapes the stop study did not fit, a Table mesh at a noise level other than its own
VALIDATION_ONLY = {"grayloc-15k": ("grayloc", 0.3), "ankylosaurus-15k": ("ankylosaurus", 0.2),
                   "lumpy-15k": ("lumpy", 0.2)}
#: shapes the project makes itself, with their ground truth: a shape no Table mesh is
MADE = {"lumpy": shapes.lumpy_sphere}
FACES, SEED = 15000, 0


def folder_of(out: Path, name: str, iters: int | None = None) -> Path:
    """``heldout/NAME`` for the preset's own length, ``heldout/NAME-itN`` for a fit of ``N`` iterations
    (as :func:`studies.stop_rules.study.fit_one` names them), so that a longer fit never reuses the
    finished preset-length one."""
    return out / "heldout" / (name if iters is None else f"{name}-it{iters}")


def make_input(name: str, out: Path) -> tuple[Path, Path]:
    """``(noisy, gt)`` OBJ files of held-out mesh ``name``, made once into ``heldout/inputs/``
    (derived from ../shared's meshes or made, so never committed)."""
    mesh, level = {**HELDOUT, **VALIDATION_ONLY}[name]
    where = out / "heldout" / "inputs"
    gt, noisy = where / f"{name}_gt.obj", where / f"{name}_noise.obj"
    if not noisy.is_file():
        if mesh in MADE:
            V, F = MADE[mesh]()
        else:
            full = load(find_mesh(mesh, "gt"))
            V, F = full.V, full.F
        U, G, _, _ = igl.decimate(np.asfortranarray(V, dtype=np.float64), np.asfortranarray(F, dtype=np.int32), FACES)
        V, F, *_ = igl.remove_unreferenced(U, G)
        where.mkdir(parents=True, exist_ok=True)
        save(gt, V, F)
        save(noisy, gaussian_noise(V, F, level, seed=SEED), F)
    return noisy, gt


def fit_heldout(name: str, out: Path, iters: int | None = None, device=None, quiet: bool = False,
                threads: int | None = None) -> int:
    """Fit held-out mesh ``name`` with the quality preset, its whole curve (``--no-early-stop``),
    resumed from its checkpoint where one is there; the exit status."""
    folder = folder_of(out, name, iters)
    if finished(folder) is not None:
        return 0                        # reused: its inputs need not be made again
    noisy, gt = make_input(name, out)
    args = ["denoise", str(noisy), "--gt", str(gt), "--preset", PRESET, "--seed", str(SEED), "--no-early-stop",
            "--checkpoint-every", "25", "-o", str(folder)]
    args += ["--iters", str(iters)] * bool(iters) + ["--device", str(device)] * bool(device)
    args += ["--threads", str(threads)] * bool(threads) + ["--quiet"] * quiet
    return ddmp(args)


def curves(out: Path, lengths: bool = False) -> dict:
    """``{name: (metrics, records)}`` of the held-out fits that have finished at the preset's length;
    with ``lengths``, ``{folder name: ...}`` of the fits of other lengths (``NAME-itN``) as well."""
    found = {}
    for name in HELDOUT:
        folders = [folder_of(out, name)]
        if lengths:
            folders += sorted(folder_of(out, name).parent.glob(f"{name}-it*"))
        for folder in folders:
            records = finished_curve(folder)
            if records is not None:
                found[folder.name] = (finished(folder), records)
    return found
