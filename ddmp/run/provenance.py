"""Where and how a fit ran: its parts (a resumed fit has several), and the summary in ``metrics.json``."""
from __future__ import annotations

from dataclasses import dataclass, field

import torch

from ..runtime import machine
from .stopping import LABELS, best_sample


@dataclass
class Provenance:
    """The wall time and machines of a fit's parts: the first, then one per resume."""

    elapsed_s: float = 0.0                            # fitting wall time before this process (resumed)
    resumed_at: list = field(default_factory=list)    # the step counts it was resumed at
    machines: list = field(default_factory=list)      # what each part ran on
    threads: list = field(default_factory=list)       # the torch CPU threads of each part

    @classmethod
    def here(cls, device: torch.device) -> "Provenance":
        """A fit's first part, on this machine."""
        return cls(machines=[machine(device)], threads=[torch.get_num_threads()])

    @classmethod
    def resumed(cls, d: dict, device: torch.device) -> "Provenance":
        """The parts of a checkpoint ``d`` and the one that starts now, on this machine."""
        return cls(elapsed_s=d["elapsed_s"], resumed_at=[*d["resumed_at"], d["iteration"]],
                   machines=[*d["machines"], machine(device)], threads=[*d["threads"], torch.get_num_threads()])


def holdout_summary(state) -> dict:
    """The hold-out's size and, where the validation stop returns it, its best sample."""
    p = state.problem
    if p.holdout is None:
        return {}
    out = {"holdout_scored": int(p.holdout.numel()),
           # holdout_normals: filled reads every face (face_data_rows None)
           "holdout_unread_faces": 0 if p.face_data_rows is None else int(p.faces.shape[0] - p.face_data_rows.numel())}
    best = best_sample(state.progress.history)
    if best is not None and state.config.stop_rule == "validation":
        out.update(returned_iteration=best["iteration"], returned_holdout_error=best["holdout_error"])
    return out


def fit_metrics(state, run: dict) -> dict:
    """The summary of a finished fit (before its scores): config, times, machine, what the engine
    ran (:meth:`ddmp.accel.engine.Engine.describe`: the precision it became, with the one asked
    for where they differ); ``run`` is what the entry measured (``setup_time_s``, ``wall_time_s``,
    ``alloc_cache``)."""
    cfg, pr, prov, device = state.config, state.progress, state.provenance, state.problem.x_in.device
    wall, ran = run["wall_time_s"], state.engine.describe()
    precision = ran.pop("precision")
    return {"preset": cfg.preset, "iterations": cfg.iterations, "seed": cfg.seed, "precision": precision,
            **({"precision_requested": cfg.precision} if cfg.precision != precision else {}),
            "setup_time_s": run["setup_time_s"], "wall_time_s": wall,
            "s_per_iteration": round(wall / max(pr.iteration, 1), 4),
            "iterations_run": pr.iteration, "stop_rule": cfg.stop_rule,
            **({"stopped_at": pr.iteration, "stopped_by": LABELS[cfg.stop_rule]}
               if pr.iteration < cfg.iterations and cfg.stop_rule in LABELS else {}),
            **({"parts": len(state.parts), "part_faces_max": max(len(p.faces) for p in state.parts)}
               if state.parts else {}),
            **holdout_summary(state),
            **({"resumed_at": prov.resumed_at, "machines": prov.machines, "threads_per_part": prov.threads}
               if prov.resumed_at else {}),
            "device": str(device), "machine": prov.machines[-1], "threads": prov.threads[-1],
            **({"huge_pages": ran.pop("huge_pages")} if "huge_pages" in ran else {}),
            **({"alloc_cache": run["alloc_cache"]} if device.type == "cpu" else {}),
            **ran}
