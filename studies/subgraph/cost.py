"""The cost of a step on a part, from the fits of ``results/small/``, and what a data-parallel
step (one part per worker, gradients all-reduced) would take: ``python -m studies.subgraph cost``.

* **Time.** Each time-boxed fit gives its seconds per round (the slope of wall time against
  rounds, the first sample left out). A round touches ``sum_k |part_k with halo|`` faces in its
  steps, and, in the part mode, the whole mesh once more in its output pass without a graph. The
  least-squares fit ``t = a * faces stepped + b * faces of the output pass`` over the part fits and
  the full fit (whose round is one step on the whole mesh, no output pass) gives ``a`` and ``b``.
* **Halos.** The faces a part carries with its halo, against its own, on the meshes named
  (:func:`halo_ratio`), at several part counts: the overhead a worker's step pays.
* **Building a part.** A part's problem is built from the whole mesh's when its step comes
  (``Part.problem``), not stored: :func:`build_share` times the build against the step it feeds,
  in one process, interleaved, so that both see the same load.
* **Bytes.** A data-parallel step all-reduces the gradient of both networks, 4 bytes a parameter
  in fp32; a ring all-reduce sends and receives ``2 (K - 1) / K`` times that per worker.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ddmp.io.files import markdown_table


def seconds_per_round(samples: list) -> float:
    """The least-squares slope of wall time against rounds, the first sample (set-up effects) left out."""
    it = np.array([s["iteration"] for s in samples[1:]], dtype=float)
    wall = np.array([s["wall_s"] for s in samples[1:]], dtype=float)
    return float(np.polyfit(it, wall, 1)[0])


def touched(mesh: str, settings: dict) -> tuple:
    """``(faces stepped per round, faces of the output pass)`` of a variant of :mod:`.study` on ``mesh``."""
    import torch

    from ddmp.config import load_config
    from ddmp.mesh import Mesh
    from ddmp.run.entry import build_fit
    from experiments import rows
    from experiments.common import RESULTS

    from .common import row
    noisy, _ = rows.inputs(row(mesh), RESULTS)
    settings = dict(settings)
    parts = settings.pop("parts", 0)
    if parts:
        settings["part_faces"] = -(-noisy.n_faces // parts)
    state = build_fit(Mesh(noisy.V, noisy.F, mesh), load_config("non-cad-fast", **settings), torch.device("cpu"))
    if not state.parts:
        return noisy.n_faces, 0
    return sum(len(p.faces) for p in state.parts), noisy.n_faces


def halo_ratio(V: np.ndarray, F: np.ndarray, n_parts: int, halo: int = 12, method: str = "bisection") -> float:
    """The mean over parts of (faces with the halo) / (own faces), the parts cut by ``method``."""
    import torch

    from ddmp.config import load_config
    from ddmp.method.parts import make_parts
    from ddmp.method.problem import build_problem
    p = build_problem(V, F, load_config("non-cad"), torch.device("cpu"))
    parts = make_parts(p, n_parts, halo, method=method)
    return float(np.mean([len(q.faces) / len(q.own_faces) for q in parts]))


def build_share(mesh: str, n_parts: int, repeats: int = 3) -> list:
    """For each part of ``mesh`` cut into ``n_parts`` (``non-cad-fast``): its faces with the halo, the
    median seconds of building its problem and of one step on it (:func:`ddmp.run.loop.descend`)."""
    import time

    import torch

    from ddmp.config import load_config
    from ddmp.mesh import Mesh
    from ddmp.run.entry import build_fit
    from ddmp.run.loop import descend
    from experiments import rows
    from experiments.common import RESULTS

    from .common import row
    noisy, _ = rows.inputs(row(mesh), RESULTS)
    cfg = load_config("non-cad-fast", seed=0, part_faces=-(-noisy.n_faces // n_parts))
    state = build_fit(Mesh(noisy.V, noisy.F, mesh), cfg, torch.device("cpu"))
    out = []
    for part in state.parts:
        build, step = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            sub = part.problem(state.problem)
            t1 = time.perf_counter()
            descend(state, [(sub, state.model.z[part.vertices])], 0)
            build.append(t1 - t0)
            step.append(time.perf_counter() - t1)
        out.append((len(part.faces), float(np.median(build)), float(np.median(step))))
    return out


def parameters() -> int:
    from ddmp.config import load_config
    from ddmp.method.networks import builder
    cfg = load_config("non-cad")
    build = builder(cfg.architecture)
    return sum(x.numel() for name, d in (("posnet", cfg.code_dim), ("normnet", 7))
               for x in build(name, d, cfg).parameters())


def cost(out: Path, halo_meshes=("grayloc", "carter"), part_counts=(2, 4, 8, 16),
         build_meshes=(("grayloc", 2), ("grayloc", 8))) -> str:
    records = [json.loads(p.read_text()) for p in sorted((out / "small").glob("*/*.json"))]
    records = [r for r in records if "widths" not in r["settings"]]       # another network, another cost
    lines, X, y = [], [], []
    for r in records:
        stepped, output = touched(r["mesh"], r["settings"])
        t = seconds_per_round(r["samples"])
        X.append([stepped, output])
        y.append(t)
        lines.append([r["mesh"], r["variant"], f"{stepped:,}", f"{output:,}", f"{t:.2f}"])
    (a, b), *_ = np.linalg.lstsq(np.array(X, dtype=float), np.array(y), rcond=None)
    for line, x in zip(lines, X):
        line.append(f"{a * x[0] + b * x[1]:.2f}")
    text = ("## Time per round\n\n" + markdown_table(
        ["mesh", "variant", "faces stepped per round", "faces of the output pass", "s per round", "model"], lines)
        + f"\nModel: {a * 1e6:.1f} us per face stepped (forward, loss, backward, Adam) and {b * 1e6:.1f} us per "
        "face of the output pass; one thread.\n")
    from ddmp.io.data import find_mesh
    from ddmp.io.meshfile import load
    halo_lines = []
    for name in halo_meshes:
        m = load(find_mesh(name, "noise"))
        from ddmp.mesh import Transform
        V = Transform.fit(m.V, m.F).apply(m.V)
        for method in ("bisection", "metis"):
            halo_lines.append([f"{name} ({m.n_faces:,})", method,
                               *[f"{halo_ratio(V, m.F, k, method=method):.2f}" for k in part_counts]])
    text += ("\n## Faces a part carries with its 12-ring halo, over its own\n\nBy `part_method`: recursive "
             "coordinate bisection of the face centroids, or METIS on the face graph (pymetis).\n\n"
             + markdown_table(["mesh (faces)", "part_method", *[f"{k} parts" for k in part_counts]], halo_lines))
    build_lines = []
    for mesh, k in build_meshes:
        faces, build_s, step_s = np.array(build_share(mesh, k)).T
        build_lines.append([mesh, f"{k}", f"{int(faces.min()):,}-{int(faces.max()):,}", f"{np.median(build_s):.3f}",
                            f"{np.median(step_s):.2f}", f"{100 * (build_s / step_s).max():.1f}"])
    text += ("\n## Building a part's problem when its step comes, against the step\n\n"
             + markdown_table(["mesh", "parts", "faces with halo", "build (s, median part)", "step (s, median part)",
                               "build / step, the most of any part (%)"], build_lines)
             + "\nEach part's medians of 3, build and step interleaved in one process, so both see the same "
             "load; one thread.\n")
    n = parameters()
    text += (f"\n## Bytes a data-parallel step exchanges\n\nBoth networks: {n:,} parameters, so {4 * n / 1e6:.1f} MB "
             f"of fp32 gradient per step; a ring all-reduce over K workers sends and receives "
             f"2 (K - 1) / K of it per worker (K = 8: {2 * 7 / 8 * 4 * n / 1e6:.1f} MB).\n")
    return text, {"a_s_per_face": a, "b_s_per_face": b, "parameters": n}
