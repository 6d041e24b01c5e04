"""``denoise``: one mesh in, the denoised mesh out, in the input's own coordinate frame.

It welds (or repairs) the input, normalizes it (:class:`ddmp.mesh.Transform`), builds the fixed
inputs (:func:`ddmp.method.problem.build_problem`) and the fit (:func:`ddmp.run.loop.build_state`),
resumes it from a checkpoint where one is given and exists, runs the loop with its hooks, and
maps the result back (:class:`ddmp.io.frame.InputFrame`). With ``holdout_refit`` it runs two fits:
the one with the hold-out finds the length (:func:`_find_length`), the one without it is returned.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Optional, Sequence, Union

import torch

from ..accel import Engine
from ..config import Config, load_config, with_early_stop
from ..io.cleanup import clean_input
from ..io.frame import InputFrame
from ..mesh import Mesh, Transform
from ..method.parts import n_parts_for
from ..method.problem import build_problem
from ..runtime import resolve_device, versions
from .checkpoint import read_checkpoint
from .folder import holdout_fit_path
from .hooks import Checkpoint, JsonlLog, ProgressBar, Score
from .loop import FitState, build_state, fit
from .provenance import fit_metrics, holdout_summary
from .result import DenoiseResult, MeshLike, as_mesh, load_ground_truth, score
from .stopping import LABELS, best_sample


def denoise(mesh: MeshLike, gt: Optional[MeshLike] = None, preset: Optional[str] = None,
            config: Optional[Union[Config, str]] = None, *, device=None, hooks: Sequence = (),
            progress: bool = False, log_path=None, eval_every: int = 10, repair: bool = False,
            checkpoint=None, checkpoint_every: int = 50, memory_check: bool = True,
            early_stop: Optional[bool] = None, **overrides) -> DenoiseResult:
    """Denoise one mesh with DDMP.

    Args:
        mesh: a path, a :class:`Mesh`, a ``(V, F)`` pair (arrays, lists or tensors), or a trimesh,
            Open3D or one-mesh PyTorch3D object (:func:`ddmp.run.result.as_mesh`).
        gt: optional ground truth with the same faces, used only to score (never to fit): the
            history gets ``aad_deg`` every ``eval_every`` iterations, the metrics AAD and AHD.
        preset: a shipped preset (:func:`ddmp.config.presets`; ``non-cad`` by default).
        config: a :class:`Config`, or a YAML file overriding the preset.
        device: ``cpu``, ``cuda`` or ``None`` (auto).
        hooks: callables ``hook(iteration, record, state)`` run after each step (:mod:`ddmp.hooks`),
            e.g. ``SaveEvery(folder, 100)`` or ``OnMesh(viewer.update)``.
        progress: add a :class:`~ddmp.hooks.ProgressBar`.
        log_path: add a :class:`~ddmp.hooks.JsonlLog` writing one JSON line per iteration there.
        repair: fit a repaired copy (:func:`ddmp.io.cleanup.repair`) of a mesh with degenerate or
            repeated faces or non-manifold edges; the result is then the repaired mesh, with
            ``result.source`` the input vertex of each of its vertices, and ``metrics["repair"]``
            what was changed.
        checkpoint: a file (``.pt``) to write the fit's state to every ``checkpoint_every``
            iterations and at the last; where it exists, the fit continues from it, bit for bit
            the same as a fit never stopped (an :class:`InputError` when it belongs to another mesh
            or config). It is left in place: delete it once the result is saved.
        early_stop: ``True``: stop without ground truth, by the config's own rule where it has one
            on (a preset's measured rule), else by the loss plateau (:func:`ddmp.config.with_early_stop`);
            ``False``: the fixed iteration count; ``None``: as the config says.
        memory_check: on the CPU, refuse a fit whose expected peak memory
            (:func:`ddmp.accel.footprint.estimated_peak_bytes`) exceeds what is available, with the
            estimate for the low-memory mode, instead of being killed part-way.
        overrides: any :class:`Config` field, e.g. ``iterations=200, seed=1`` (``None`` ignored).
    """
    mesh = as_mesh(mesh, topology=not repair)
    gt_mesh = load_ground_truth(gt, mesh)
    device = resolve_device(device)
    cfg = _resolve_config(preset, config, overrides, early_stop)
    engine = Engine.for_fit(cfg, device)          # the precision resolved, once
    if memory_check and n_parts_for(mesh.n_faces, cfg.part_faces) == 1:      # the full fit, parts or not
        engine.check_memory(mesh.name, mesh.n_faces)

    run = dict(gt_mesh=gt_mesh, eval_every=eval_every, progress=progress, checkpoint_every=checkpoint_every)
    start = time.perf_counter()
    state = build_fit(mesh, cfg, device, repair, engine)
    if memory_check and state.parts:        # a step holds one part and its halo; the output pass, the mesh or a part
        engine.check_memory(mesh.name, max(len(part.faces) for part in state.parts), mesh.n_faces, cfg.part_output)
    setup_s, finder, until = time.perf_counter() - start, None, None
    if cfg.holdout_refit:
        finder = _find_length(state, run, holdout_fit_path(checkpoint), holdout_fit_path(log_path))
        until, plain, start = finder["returned_iteration"], refit_config(cfg), time.perf_counter()
        state = build_fit(mesh, plain, device, repair, Engine.for_fit(plain, device))
        setup_s += time.perf_counter() - start          # the two fits' set-ups
    history, timing = _run(state, run, checkpoint, log_path, hooks, until, "ddmp (refit)" if finder else "ddmp")
    result = _result(state, mesh, gt_mesh, {"setup_time_s": round(setup_s, 3), **timing}, history)
    return _refitted(result, cfg, finder) if finder else result


def _refitted(result: DenoiseResult, cfg: Config, finder: dict) -> DenoiseResult:
    """``holdout_refit``'s result: the config asked for (to rerun it), the first fit's records and summary."""
    result.config, result.holdout_history = cfg, finder.pop("history")
    result.metrics.update(stop_rule=cfg.stop_rule, holdout_fit=finder, stopped_at=finder["returned_iteration"],
                          stopped_by=f"{LABELS['validation']} (in the hold-out fit; refit without it)")
    return result


def refit_config(cfg: Config) -> Config:
    """The config of ``holdout_refit``'s second fit: ``cfg`` without the hold-out and without a stop
    (it runs to the length the first one found), so the same fit as ``cfg`` with ``holdout: 0``."""
    return cfg.replace(holdout=0.0, stop_rule="off", holdout_refit=False)


def _find_length(state: FitState, run: dict, checkpoint, log_path) -> dict:
    """``holdout_refit``'s first fit: ``state`` (with its hold-out) run until its validation stop,
    with the score, log and progress bar but none of the caller's hooks (they watch the mesh that is
    returned). Its summary, ``returned_iteration`` the length of its least held-out error."""
    history, timing = _run(state, run, checkpoint, log_path, (), None, "ddmp (hold-out fit)")
    best = best_sample(history) or {}
    # returned_iteration: its end where no sample was taken, else its least sample's (holdout_summary)
    return {"iterations_run": state.progress.iteration, "returned_iteration": state.progress.iteration,
            **holdout_summary(state), **({"returned_aad_deg": best["aad_deg"]} if "aad_deg" in best else {}),
            "wall_time_s": timing["wall_time_s"], "history": history}


def _run(state: FitState, run: dict, checkpoint, log_path, hooks: Sequence, until: Optional[int], desc: str):
    """:func:`fit`, resumed from ``checkpoint`` where that exists, with ``denoise``'s own hooks, the
    caller's, and the checkpoint last (after the hooks that add to a record); returns the history
    and what the loop measured."""
    if checkpoint is not None and Path(checkpoint).is_file():
        device = state.problem.x_in.device
        state.load_state_dict(read_checkpoint(checkpoint, device), source=f"checkpoint {checkpoint}")
    own = _own_hooks(state, run["gt_mesh"], run["eval_every"], log_path, run["progress"], until, desc)
    last = [Checkpoint(checkpoint, run["checkpoint_every"])] if checkpoint is not None else []
    start = time.perf_counter()
    with state.engine.fitting() as kept:
        history = fit(state, [*own, *hooks, *last], until)
    wall = state.provenance.elapsed_s + time.perf_counter() - start
    return history, {"wall_time_s": round(wall, 3), "alloc_cache": kept or "off"}


def _own_hooks(state: FitState, gt_mesh: Optional[Mesh], eval_every: int, log_path, progress: bool,
               until: Optional[int] = None, desc: str = "ddmp") -> list:
    """The hooks ``denoise`` adds by itself: the score against ``gt_mesh``, the log, the progress bar."""
    frame, pr, device = state.frame, state.progress, state.problem.x_in.device
    own = [] if gt_mesh is None else [Score(torch.as_tensor(frame.transform.apply(gt_mesh.V[frame.map.source]),
                                                            device=device), eval_every)]
    own += [JsonlLog(log_path, pr.history)] if log_path is not None else []
    parts = len(state.parts or ())
    stop = LABELS.get(state.config.stop_rule)
    total = state.config.iterations if until is None else until
    own += [ProgressBar(total, desc, initial=pr.iteration, parts=parts, stop=stop)] if progress else []
    return own


def _resolve_config(preset, config, overrides: dict, early_stop=None) -> Config:
    """The fit's :class:`Config`, as the user asked for it (``precision: auto`` stays ``auto``)."""
    overrides = {k: v for k, v in overrides.items() if v is not None}
    if isinstance(config, Config):
        cfg = with_early_stop(config.replace(**overrides) if overrides else config, early_stop)
    else:
        cfg = load_config(preset, config, early_stop, **overrides)
    return cfg


def build_fit(mesh: Mesh, cfg: Config, device: torch.device, repair: bool = False,
          engine: Optional[Engine] = None) -> FitState:
    """A fresh :class:`FitState` for ``mesh``: duplicate vertices welded (and the mesh repaired if
    asked), unreferenced vertices left out, the normalized frame, the fixed inputs, the networks,
    run by ``engine`` (by default ``Engine.for_fit(cfg, device)``)."""
    work, input_map = clean_input(mesh, repair)
    transform = Transform.fit(work.V, work.F)
    torch.manual_seed(cfg.seed)
    p = build_problem(transform.apply(work.V), work.F, cfg, device)
    return build_state(p, cfg, InputFrame(input_map, transform), engine)


def _result(state: FitState, mesh: Mesh, gt_mesh: Optional[Mesh], run: dict, history: list) -> DenoiseResult:
    """The :class:`DenoiseResult` of a finished fit, in the input's frame, with its metrics; ``run``
    is what the loop measured (``setup_time_s``, ``wall_time_s``, ``alloc_cache``)."""
    cfg, pr, frame = state.config, state.progress, state.frame
    out = Mesh(state.output_in_input_frame(), frame.faces.copy(), name=f"{mesh.name} (denoised)",
               info=frame.map.carried(mesh.info))
    normals = None if pr.n_out is None else pr.n_out.cpu().double().numpy()
    positions = None if state.model.posnet is None else frame.to_input(pr.x_out)
    metrics = {"input": mesh.name, **fit_metrics(state, run),
               "n_vertices": mesh.n_vertices, "n_faces": mesh.n_faces, "versions": versions()}
    input_map = frame.map
    if input_map.report:
        metrics["repair" if input_map.repaired else "cleanup"] = input_map.report
    restrict = input_map.restrict
    metrics.update(score(restrict(mesh), out, None if gt_mesh is None else restrict(gt_mesh)))
    return DenoiseResult(out, cfg, metrics, history, normals, positions,
                         input_map.source if input_map.repaired else None)
