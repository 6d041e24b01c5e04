"""Coarse to fine: most iterations on a decimated copy of the mesh, the rest on the mesh itself.

GCN weights do not depend on the mesh's size, so a fit's networks can be carried from a coarse
copy to the full mesh. ``python -m studies.subgraph coarse --mesh fertility`` fits the mesh's row
(``non-cad-fast``, fp32, seed 0, stop off) ``--coarse-iters`` iterations on a copy decimated to
``--coarse-faces`` faces (libigl's edge-collapse decimation of the noisy input, in the fit's
frame), then ``--fine-iters`` on the full mesh, with the same Adam states and a cosine schedule of
its own. PosNet's carry-over (``--carry``):

* ``transfer``: PosNet's weights, with its code interpolated to the full mesh's vertices
  (barycentric at each vertex's closest point on the coarse copy, rescaled to unit variance);
* ``base``: a fresh PosNet and code, on a base that carries the coarse fit's displacement:
  ``S(x_in) + W (x_c - S(x_c))``, with ``W`` the same barycentric map.

NormNet's weights are carried in both (its input, centroid, normal and area, is geometric; the
coarse copy's areas are scaled to the full mesh's mean). During the coarse phase the output on the
full mesh is read through the map, ``S(x_in) + W (x_c - S(x_c))``, and scored every
:data:`SAMPLE` iterations; the wall time counts from the coarse phase's first step, decimation and
set-up not counted. Each fit writes ``results/coarse/<mesh>/<name>.json``.
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Optional

import numpy as np

from ddmp.io.files import markdown_table, write_text_atomic

SAMPLE = 5


def barycentric_map(V: np.ndarray, Vc: np.ndarray, Fc: np.ndarray):
    """The sparse ``[N, N_c]`` map taking values at the coarse vertices to the full mesh's vertices:
    barycentric weights of each vertex's closest point on the coarse surface."""
    import igl
    import scipy.sparse as sp
    _, face, C = igl.point_mesh_squared_distance(V, Vc, Fc)
    B = igl.barycentric_coordinates(C, Vc[Fc[face, 0]], Vc[Fc[face, 1]], Vc[Fc[face, 2]])
    B = np.clip(B, 0, None)
    B /= B.sum(axis=1, keepdims=True)
    rows = np.repeat(np.arange(len(V)), 3)
    return sp.csr_matrix((B.ravel(), (rows, Fc[face].ravel())), shape=(len(V), len(Vc)))


def _torch_csr(W):
    import torch
    return torch.sparse_csr_tensor(torch.as_tensor(W.indptr), torch.as_tensor(W.indices),
                                   torch.as_tensor(W.data, dtype=torch.float32), size=W.shape)


def fit_coarse_to_fine(mesh: str, coarse_faces: int, coarse_iters: int, fine_iters: int, carry: str,
                       out: Path, preset: str = "non-cad-fast", results: Optional[Path] = None) -> dict:
    """One fit, coarse then fine (the module's docstring); writes and returns its record."""
    import igl
    import torch

    from ddmp.config import load_config
    from ddmp.mesh import Mesh
    from ddmp.method.problem import build_problem
    from ddmp.metrics import aad
    from ddmp.run import loop
    from ddmp.run.entry import build_fit
    from ddmp.runtime import cpu_model
    from experiments import rows
    from experiments.common import RESULTS

    from .common import row
    noisy, gt = rows.inputs(row(mesh), RESULTS if results is None else results)
    cfg = load_config(preset, precision="fp32", seed=0, stop_rule="off")
    full = build_fit(Mesh(noisy.V, noisy.F, mesh), cfg, torch.device("cpu"))
    P = full.problem
    V, F = P.x_in.double().numpy(), P.faces.numpy().astype(np.int32)
    Vc, Fc, _, _ = igl.decimate(V, F, coarse_faces)
    ccfg = cfg.replace(iterations=coarse_iters)
    pc = build_problem(Vc, Fc, ccfg, torch.device("cpu"))
    pc.features[:, 6] *= P.features[:, 6].mean() / pc.features[:, 6].mean()
    torch.manual_seed(cfg.seed)
    coarse = loop.build_state(pc, ccfg, full.frame)
    W = _torch_csr(barycentric_map(V, Vc, Fc))
    samples, load, start = [], os.getloadavg(), time.perf_counter()

    def score(phase, iteration, x):
        wall = time.perf_counter() - start
        samples.append({"phase": phase, "iteration": iteration, "wall_s": round(wall, 2),
                        "aad_deg": round(aad(full.frame.to_input(x), gt.V, gt.F), 4)})

    for it in range(coarse_iters):
        loop.step(coarse, it)
        if (it + 1) % SAMPLE == 0 or it == 0:
            score("coarse", it + 1, P.x_smooth + W @ (coarse.progress.x_out - pc.x_smooth))
    m, fcfg = coarse.model, cfg.replace(iterations=fine_iters)
    carried = P.x_smooth + W @ (coarse.progress.x_out - pc.x_smooth)
    if carry == "transfer":
        z = W @ m.z
        z = z / torch.as_tensor(_rms(W), dtype=z.dtype)[:, None]
        posnet, pos_opt = m.posnet, m.optimizers[0]
    else:
        P.x_smooth = carried
        z, posnet, pos_opt = full.model.z, full.model.posnet, full.model.optimizers[0]
    for opt, lr in ((pos_opt, cfg.lr_pos), (m.optimizers[1], cfg.lr_nrm)):
        for group in opt.param_groups:
            group["lr"] = group["initial_lr"] = lr
    optimizers = [pos_opt, m.optimizers[1]]
    full.model = loop.Model(posnet, m.normnet, z, optimizers, [loop.lr_scheduler(o, fcfg) for o in optimizers])
    full.config = fcfg
    score("switch", coarse_iters, loop.output_pass(full)[0])
    for it in range(fine_iters):
        # the loss weights read the fit's own iteration (E_bnf's warm-up is over), the schedule its phase's
        _, x_out, _ = loop.descend(full, [(P, z)], coarse_iters + it)
        for sched in full.model.schedulers:
            sched.step()
        full.progress.x_out = x_out.detach()
        full.forget()
        if (it + 1) % SAMPLE == 0:
            score("fine", coarse_iters + it + 1, full.progress.x_out)
    name = f"{carry}-c{coarse_faces}-{coarse_iters}+{fine_iters}"
    record = {"mesh": mesh, "name": name, "carry": carry, "preset": preset, "faces": noisy.n_faces,
              "coarse_faces": int(Fc.shape[0]), "coarse_iters": coarse_iters, "fine_iters": fine_iters,
              "machine": cpu_model(), "threads": torch.get_num_threads(), "load_before": load, "samples": samples}
    path = out / "coarse" / mesh / f"{name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(path, json.dumps(record, indent=1) + "\n")
    return record


def _rms(W) -> np.ndarray:
    """Per row, the root of the sum of squared weights: the standard deviation of a row's mix of
    unit-variance codes, by which the interpolated code is divided."""
    import torch
    Wd = W.to_sparse_coo().coalesce()
    rows, vals = Wd.indices()[0], Wd.values()
    return torch.zeros(W.shape[0]).index_add_(0, rows, vals ** 2).sqrt().numpy()


def collect(out: Path) -> str:
    """The table of ``results/coarse/`` (each fit beside the full fit of ``results/small/`` at its
    last wall time), and ``coarse_<mesh>.png``."""
    from .common import at
    records = [json.loads(p.read_text()) for p in sorted((out / "coarse").glob("*/*.json"))]
    full = {p.parent.name: json.loads(p.read_text()) for p in (out / "small").glob("*/full.json")}
    head = ["mesh", "fit", "coarse faces", "coarse + fine iterations", "AAD at the switch (mapped; after)",
            "last AAD (at s)", "full fit at that wall time"]
    lines = []
    for r in records:
        s = r["samples"]
        before = [x for x in s if x["phase"] == "coarse"][-1]
        after = [x for x in s if x["phase"] == "switch"][0]
        last = s[-1]
        ref = full.get(r["mesh"])
        lines.append([r["mesh"], r["carry"], r["coarse_faces"], f"{r['coarse_iters']} + {r['fine_iters']}",
                      f"{before['aad_deg']:.2f}; {after['aad_deg']:.2f}",
                      f"{last['aad_deg']:.2f} ({last['wall_s']:.0f})",
                      "" if ref is None else f"{at(ref['samples'], last['wall_s']):.2f}"])
    machines = sorted({f"{r['machine']}, {r['threads']} thread(s)" for r in records})
    for mesh in sorted({r["mesh"] for r in records}):
        _plot([r for r in records if r["mesh"] == mesh], full.get(mesh), out / f"coarse_{mesh}.png")
    return ("# Coarse to fine\n\nGenerated by `python -m studies.subgraph collect` from `results/coarse/`; "
            f"the full fit's column reads `results/small/<mesh>/full.json`. Machine: {'; '.join(machines)}.\n\n"
            + markdown_table(head, lines))


def _plot(records: list, full, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4.5))
    if full is not None:
        ax.plot([s["wall_s"] for s in full["samples"]], [s["aad_deg"] for s in full["samples"]], lw=2, label="full fit")
    for r in records:
        s = r["samples"]
        ax.plot([x["wall_s"] for x in s], [x["aad_deg"] for x in s], lw=1.2, label=r["name"])
    ax.set_xlabel("wall time (s)")
    ax.set_ylabel("AAD (deg)")
    ax.set_ylim(0, 20)
    ax.set_title(f"{records[0]['mesh']}: coarse to fine against the full fit (coarse phase read through the map)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
