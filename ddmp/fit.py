"""The fitting loop: one noisy mesh in, PosNet's positions out (Sec. 3, Fig. 2).

Read top to bottom:

* :func:`prepare` computes what is fixed for a mesh (the smoothed base shape, both dual graphs,
  NormNet's face features) once, on the device;
* :func:`init_state` builds the :class:`Model` (the two networks, PosNet's fixed code ``z``, the
  optimizers) and the loop's :class:`Progress`;
* :func:`step` is one iteration: forward, the loss of Eq. (10) (:mod:`ddmp.objective`), backward, Adam;
* :func:`fit` calls :func:`step` until ``iterations`` steps are taken and hands each record to the
  hooks (:mod:`ddmp.hooks`: score, log, progress bar, snapshots, checkpoints, the viewer, or your own);
* :func:`denoise` does all of it for a file, in the input's own coordinate frame, and resumes a
  fit from its checkpoint (:meth:`FitState.state_dict`) when given one.
"""
from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence, Union

import numpy as np
import torch
from torch_geometric.data import Data

from . import allocator, fused_norm, memory, objective, propagation, stopping
from .config import Config, load_config
from .errors import FitError, InputError
from .filters import vertex_update
from .graphs import face_graph, vertex_graph
from .hooks import Checkpoint, JsonlLog, ProgressBar, Score
from .io.cleanup import InputMap, prepare_input
from .mesh import Mesh, Transform, face_areas, face_centroids, face_normals
from .nets import NormNet, PosNet
from .result import DenoiseResult, MeshLike, as_mesh, load_ground_truth, score
from .runtime import (
    check_memory,
    huge_pages_on,
    machine,
    release_freed_memory_promptly,
    resolve_device,
    resolve_precision,
    set_precision,
    versions,
)
from .smoothing import smooth

# --------------------------------------------------------------------------- what is fixed for a mesh


@dataclass
class Problem:
    """Per-mesh constants, in the normalized frame, on one device."""

    x_in: torch.Tensor        # [N_v, 3] noisy positions
    x_smooth: torch.Tensor    # [N_v, 3] S(x_in), PosNet's base
    faces: torch.Tensor       # [N_f, 3]
    n_in: torch.Tensor        # [N_f, 3] noisy face normals
    features: torch.Tensor    # [N_f, 7] NormNet's input: centroid, normal, area
    vertex_graph: Data        # edge_index, adj_t, mean_t
    face_graph: Data          # edge_index, adj_t


def prepare(V: np.ndarray, F: np.ndarray, config: Config, device: torch.device) -> Problem:
    """Build the fixed inputs of the fit from a normalized mesh ``(V, F)``."""
    V_smooth = smooth(V, F, config.smoothing, config.smoothing_iterations)
    to = dict(device=device, dtype=torch.float32)
    x_in, x_smooth = torch.as_tensor(V, **to), torch.as_tensor(V_smooth, **to)
    faces = torch.as_tensor(F, device=device, dtype=torch.long)
    n_in = face_normals(x_in, faces)
    features = torch.cat([face_centroids(x_in, faces), n_in, face_areas(x_in, faces)[:, None]], dim=1)
    return Problem(x_in, x_smooth, faces, n_in, features,
                   vertex_graph(F, V.shape[0]).to(device), face_graph(F).to(device))

# --------------------------------------------------------------------------- what changes during a fit


@dataclass
class InputFrame:
    """Maps the fit's normalized positions back to the output mesh in the input's frame."""

    map: InputMap             # fitted vertices <-> input vertices (welding, repair, unreferenced)
    transform: Transform      # input frame -> the fit's normalized frame

    def to_input(self, x: torch.Tensor) -> np.ndarray:
        """``[K, 3]`` fitted positions -> the output's vertex positions in the input's frame."""
        return self.map.positions(self.transform.invert(x.detach().cpu().double().numpy()))

    @property
    def faces(self) -> np.ndarray:
        """The output's faces: the input's, or the repaired mesh's."""
        return self.map.output_faces()


@dataclass
class Model:
    """What is fitted: the networks (``None`` where a variant leaves one out), PosNet's fixed code
    ``z [N_v, code_dim]``, one Adam optimizer and one learning-rate schedule per network."""

    posnet: Optional[PosNet]
    normnet: Optional[NormNet]
    z: torch.Tensor
    optimizers: list
    schedulers: list

    def nets(self) -> dict:
        return {"posnet": self.posnet, "normnet": self.normnet}


@dataclass
class Progress:
    """What the loop tracks: the last forward pass, the output average, the steps and their records."""

    x_out: torch.Tensor                               # [N_v, 3] PosNet's positions (detached)
    n_out: Optional[torch.Tensor] = None              # [N_f, 3] NormNet's normals (detached)
    x_avg: Optional[torch.Tensor] = None              # [N_v, 3] their moving average (config.output_ema)
    x_sampled: Optional[torch.Tensor] = None          # [N_v, 3] the output positions at the last stop sample
    iteration: int = 0                                # steps taken
    history: list = field(default_factory=list)       # their records
    elapsed_s: float = 0.0                            # fitting wall time before this process (resumed)
    resumed_at: list = field(default_factory=list)    # the step counts it was resumed at
    machines: list = field(default_factory=list)      # what each part ran on (the first, then each resume)
    threads: list = field(default_factory=list)       # the torch CPU threads of each part, likewise

    TENSORS = ("x_out", "n_out", "x_avg", "x_sampled")


@dataclass
class FitState:
    """One fit: its config, the per-mesh constants, the way back to the input's frame, the
    :class:`Model` and the loop's :class:`Progress`."""

    config: Config
    problem: Problem
    frame: InputFrame
    model: Model
    progress: Progress
    _cache: dict = field(default_factory=dict)

    def state_dict(self) -> dict:
        """Everything that changes during a fit: the networks (weights and batch-norm running
        statistics), Adam's moments, the schedules, the :class:`Progress`. With the fixed
        inputs, which :func:`prepare` and :func:`init_state` rebuild from the mesh and the seed,
        this continues a fit bit for bit (:meth:`load_state_dict`)."""
        m = self.model
        nets = {k: None if n is None else n.state_dict() for k, n in m.nets().items()}
        progress = {f.name: getattr(self.progress, f.name) for f in dataclasses.fields(Progress)}
        return {"fingerprint": self.fingerprint(), **progress, **nets,
                "optimizers": [o.state_dict() for o in m.optimizers],
                "schedulers": [s.state_dict() for s in m.schedulers]}

    def load_state_dict(self, d: dict, source: str = "checkpoint") -> None:
        """Continue from :meth:`state_dict`. Raises :class:`InputError` when ``d`` was written
        for another mesh or another config (its result would be neither fit's)."""
        check_fingerprint(self.fingerprint(), d.get("fingerprint", {}), source)
        m, device = self.model, self.problem.x_in.device
        for key, net in m.nets().items():
            if net is not None:
                net.load_state_dict(d[key])
        for opt, sd in zip(m.optimizers, d["optimizers"]):
            opt.load_state_dict(sd)
        for sched, sd in zip(m.schedulers, d["schedulers"]):
            sched.load_state_dict(sd)
        # .get: a checkpoint from before a tensor was added to Progress
        tensors = {k: None if d.get(k) is None else d[k].to(device) for k in Progress.TENSORS}
        # a checkpoint from before machines (threads) were recorded: its parts say so
        unknown = ["not recorded"] * (len(d["resumed_at"]) + 1)
        self.progress = Progress(**tensors, iteration=d["iteration"], history=list(d["history"]),
                                 elapsed_s=d["elapsed_s"], resumed_at=[*d["resumed_at"], d["iteration"]],
                                 machines=[*d.get("machines", unknown), machine(device)],
                                 threads=[*d.get("threads", unknown), torch.get_num_threads()])
        self._cache.clear()

    def fingerprint(self) -> dict:
        """What a checkpoint must agree on to be this fit's: the config, a hash of the fit's input
        (positions in the normalized frame, faces) and PosNet's base ``S(x_in)``, which the code
        makes from the two: an edit of the smoothing would otherwise resume onto another base.
        The base is kept as its mean and RMS displacement, compared to a tolerance
        (:func:`check_fingerprint`), since another chip rounds it in other bits."""
        if "fingerprint" not in self._cache:
            p = self.problem
            h = hashlib.sha256(p.x_in.detach().cpu().numpy().tobytes())
            h.update(p.faces.cpu().numpy().tobytes())
            d = (p.x_smooth - p.x_in).detach().double().norm(dim=1)
            self._cache["fingerprint"] = {"input": f"{p.x_in.shape[0]} vertices, {p.faces.shape[0]} faces, "
                                                   f"sha256 {h.hexdigest()[:16]}", "config": self.config.to_dict(),
                                          "base": [d.mean().item(), d.square().mean().sqrt().item()]}
        return self._cache["fingerprint"]

    def output(self) -> torch.Tensor:
        """The output positions ``[N_v, 3]`` of the last forward pass, in the fit's frame: PosNet's
        (or their moving average, ``config.output_ema``), or NormNet's normals applied to them by
        Eq. (8). Computed once per iteration (Eq. (8) is not free)."""
        if "x" not in self._cache:
            pr = self.progress
            x = pr.x_avg if pr.x_avg is not None else pr.x_out
            if self.config.output == "posnet":
                self._cache["x"] = x
            else:
                V = vertex_update(x.cpu().double().numpy(), self.problem.faces.cpu().numpy(),
                                  pr.n_out.cpu().double().numpy(), self.config.vertex_update_iterations)
                self._cache["x"] = torch.as_tensor(V, device=pr.x_out.device)
        return self._cache["x"]

    def mean_edge(self) -> float:
        """The input's mean edge length in the fit's frame (the unit of :func:`ddmp.stopping.movement`)."""
        if "edge" not in self._cache:
            i, j = self.problem.vertex_graph.edge_index
            x = self.problem.x_in
            self._cache["edge"] = float((x[i] - x[j]).norm(dim=1).mean())
        return self._cache["edge"]

    def output_in_input_frame(self) -> np.ndarray:
        """:meth:`output` as ``[N, 3]`` float64 positions of the input mesh, in its own frame."""
        if "V" not in self._cache:
            self._cache["V"] = self.frame.to_input(self.output())
        return self._cache["V"]


def check_fingerprint(mine: dict, theirs: dict, source: str) -> None:
    """:class:`InputError` naming what differs where a checkpoint's fingerprint is not this fit's."""
    if theirs.get("input") != mine["input"]:
        raise InputError(f"{source} was written for another mesh ({theirs.get('input')}, this one is "
                         f"{mine['input']}); delete it to start afresh")
    # a field added since the checkpoint was written counts as its default (which keeps the old behaviour)
    ours, old = mine["config"], {**Config().to_dict(), **theirs.get("config", {})}
    changed = sorted(k for k in set(ours) | set(old) if ours.get(k) != old.get(k))
    if changed:
        diffs = ", ".join(f"{k}: {old.get(k)!r} -> {ours.get(k)!r}" for k in changed)
        raise InputError(f"{source} was written with another config ({diffs}); delete it to start afresh")
    # absent from a checkpoint written before the base was recorded: that one resumes as before
    if "base" in theirs and not np.allclose(theirs["base"], mine["base"], rtol=1e-4, atol=1e-12):
        raise InputError(f"{source} was written onto another smoothed base S(x_in) (mean, RMS displacement "
                         f"{_pair(theirs['base'])} -> {_pair(mine['base'])}: was the smoothing code changed?); "
                         "delete it to start afresh")


def _pair(values: Sequence[float]) -> str:
    return ", ".join(f"{v:.6g}" for v in values)


def init_state(p: Problem, cfg: Config, frame: InputFrame) -> FitState:
    """Both networks (or the one a variant fits), the code ``z ~ N(0, 1)`` and one Adam each.

    ``torch.manual_seed(cfg.seed)`` must have been called before this for a run to be
    reproducible: the networks' initial weights come from the global generator.
    """
    device = p.x_in.device
    fused = {"fused_norm": cfg.fused_norm}
    posnet = PosNet(cfg.code_dim, cfg.widths, cfg.negative_slope, **fused).to(device) \
        if cfg.networks != "normnet" else None
    normnet = NormNet(p.features.shape[1], cfg.widths, cfg.negative_slope, **fused).to(device) \
        if cfg.networks != "posnet" else None
    nets = [n for n in (posnet, normnet) if n is not None]
    if cfg.low_memory:
        for net in nets:
            memory.checkpoint_blocks(net, cfg.saved_precision)
    gen = torch.Generator().manual_seed(cfg.seed)
    z = torch.randn(p.x_in.shape[0], cfg.code_dim, generator=gen).to(device)
    lrs = [cfg.lr_pos] * (posnet is not None) + [cfg.lr_nrm] * (normnet is not None)
    optimizers = [torch.optim.Adam(n.parameters(), lr=lr, betas=cfg.betas) for n, lr in zip(nets, lrs)]
    model = Model(posnet, normnet, z, optimizers, [lr_scheduler(o, cfg) for o in optimizers])
    return FitState(cfg, p, frame, model, Progress(x_out=p.x_in, machines=[machine(device)],
                                                     threads=[torch.get_num_threads()]))


def lr_scheduler(optimizer: torch.optim.Optimizer, config: Config):
    """Constant learning rate (the paper), or a cosine decay to ``lr * lr_final`` at the last
    iteration; either after a linear warm-up over ``lr_warmup`` iterations when that is set."""
    n = max(config.iterations - 1, 1)
    if config.lr_warmup == 0:
        if config.lr_schedule == "constant":
            return torch.optim.lr_scheduler.LambdaLR(optimizer, lambda it: 1.0)
        # torch's CosineAnnealingLR; it stays at eta_min after T_max steps
        eta_min = optimizer.defaults["lr"] * config.lr_final
        return torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=n, eta_min=eta_min)
    w, low = config.lr_warmup, config.lr_final

    def factor(it: int) -> float:
        cosine = (1 + math.cos(math.pi * min(it, n) / n)) / 2
        decay = 1.0 if config.lr_schedule == "constant" else low + (1 - low) * cosine
        return min(1.0, (it + 1) / w) * decay
    return torch.optim.lr_scheduler.LambdaLR(optimizer, factor)


def precision_context(precision: str, device: torch.device):
    """Autocast for ``bf16`` (and ``auto`` where it means bf16); nothing for ``fp32`` and ``tf32``
    (set once by :func:`ddmp.runtime.set_precision`). The losses always run in float32, outside this context."""
    if resolve_precision(precision, device) == "bf16":
        return torch.autocast(device_type=device.type, dtype=torch.bfloat16)
    return contextlib.nullcontext()

# --------------------------------------------------------------------------- one iteration


def step(state: FitState, iteration: int) -> torch.Tensor:
    """One iteration (0-based ``iteration``): forward both networks, the loss of Eq. (10),
    backward, gradient clipping (NormNet), one Adam step each, the learning-rate schedule.

    Returns the detached ``[1 + T]`` tensor ``(E, E_1, ..., E_T)`` on the device, in the order of
    :func:`ddmp.objective.active_terms`; reading it is the step's only host synchronization.
    """
    cfg, p, m = state.config, state.problem, state.model
    state._cache.pop("x", None), state._cache.pop("V", None)
    # the low-memory mode never holds both networks' activations at once (ddmp.memory)
    two_pass = cfg.low_memory and m.posnet is not None and m.normnet is not None
    autocast = precision_context(cfg.precision, p.x_in.device)
    with autocast:
        if m.posnet is None:
            x_out = p.x_in
        elif two_pass:
            x_out = (p.x_smooth + memory.without_graph(m.posnet, m.z, p.vertex_graph.adj_t).float()).requires_grad_()
        else:
            x_out = p.x_smooth + m.posnet(m.z, p.vertex_graph.adj_t).float()
        n_out = m.normnet(p.features, p.face_graph.adj_t).float() if m.normnet is not None else None
    terms = objective.loss_terms(x_out, n_out, p, cfg)
    loss = objective.total(terms, objective.weights(cfg, iteration))
    for opt in m.optimizers:
        opt.zero_grad(set_to_none=True)
    loss.backward()
    if two_pass:
        def again():
            with precision_context(cfg.precision, p.x_in.device):
                return m.posnet(m.z, p.vertex_graph.adj_t).float()
        memory.second_pass(again, x_out.grad)
    if m.normnet is not None:
        torch.nn.utils.clip_grad_norm_(m.normnet.parameters(), cfg.grad_clip_nrm)
    for opt, sched in zip(m.optimizers, m.schedulers):
        opt.step()
        sched.step()
    _track(state.progress, x_out, n_out, cfg.output_ema if m.posnet is not None else 0.0)
    return torch.stack([loss.detach(), *(v.detach() for v in terms.values())])


def _track(progress: Progress, x_out: torch.Tensor, n_out: Optional[torch.Tensor], ema: float) -> None:
    """Keep the step's outputs, and their moving average with decay ``ema`` where that is on."""
    progress.x_out = x_out.detach()
    progress.n_out = None if n_out is None else n_out.detach()
    if ema:
        # started at the first positions, so no bias correction; their weight is d^t by step t
        x, avg = progress.x_out, progress.x_avg
        progress.x_avg = x.clone() if avg is None else avg.mul_(ema).add_(x, alpha=1 - ema)


# --------------------------------------------------------------------------- the loop


def fit(state: FitState, hooks: Sequence = ()) -> list:
    """Take steps until ``state.config.iterations`` are taken (from ``state.iteration``: 0, or
    where a resumed fit stopped), or until the early stop says so (``stop_window``,
    :mod:`ddmp.stopping`); after each, call every hook with ``(iteration, record, state)``.
    Returns the records of all steps (``state.history``).

    Raises :class:`FitError` when the loss becomes non-finite or memory runs out; each hook's
    ``close(error)`` is called in any case.
    """
    names = [f"E_{t.name}" for t in objective.active_terms(state.config)]
    error = None
    pr = state.progress
    try:
        for it in range(pr.iteration, state.config.iterations):
            try:
                values = step(state, it).tolist()
            except (MemoryError, torch.cuda.OutOfMemoryError) as exc:
                raise FitError(_out_of_memory_message(it, state)) from exc
            record = {"iteration": it + 1, "loss": values[0], **dict(zip(names, values[1:]))}
            if not math.isfinite(values[0]):
                raise FitError(_nonfinite_message(it, record, state))
            if state.model.posnet is not None and (it + 1) % stopping.SAMPLE == 0:
                _sample_movement(state, record)
            # counted before the hooks run, so that a checkpoint written by one includes this step
            pr.iteration = it + 1
            pr.history.append(record)
            for hook in hooks:
                hook(it + 1, record, state)
            cfg = state.config
            if stopping.should_stop(pr.history, cfg.stop_window, cfg.stop_tol, cfg.bnf_warmup, cfg.stop_rule):
                break
    except BaseException as exc:
        error = exc
        raise
    finally:
        for hook in hooks:
            close = getattr(hook, "close", None)
            if close is not None:
                close(error)
    return pr.history


def _sample_movement(state: FitState, record: dict) -> None:
    """Add ``move`` to the record, how far PosNet's positions (their average where ``output_ema``
    is on) moved per iteration since the last sample (:func:`ddmp.stopping.movement`), and keep
    this sample's positions for the next."""
    pr = state.progress
    x = pr.x_avg if pr.x_avg is not None else pr.x_out
    if pr.x_sampled is not None:
        record["move"] = stopping.movement(x, pr.x_sampled, state.mean_edge(), stopping.SAMPLE)
    pr.x_sampled = x.clone()


def _out_of_memory_message(it: int, state: FitState) -> str:
    p, device = state.problem, state.problem.x_in.device
    hint = ("--low-memory (low_memory: true) needs about a quarter of the memory" if not state.config.low_memory
            else "this is the low-memory mode already: the mesh needs a machine with more memory")
    return (f"out of memory at iteration {it} ({p.faces.shape[0]:,} faces on {device}); no mesh was written; "
            f"{hint}")


def _nonfinite_message(it: int, record: dict, state: FitState) -> str:
    """Why the loss became NaN or inf: the input where it can be told, else the optimization."""
    terms = ", ".join(f"{k[2:]}={v:.4g}" for k, v in record.items() if k.startswith("E_"))
    problem = f"loss became {record['loss']} at iteration {it} ({terms}); no mesh was written"
    p = state.problem
    if not torch.isfinite(p.x_in).all() or not torch.isfinite(p.features).all():
        return f"{problem}. The cause is the input: its coordinates overflow float32 once normalized; rescale the mesh"
    area = p.features[:, 6].double()
    smallest = float(area.min() / area.mean()) if area.numel() else 1.0
    if smallest < 1e-6:
        return (f"{problem}. The cause is likely the input: its smallest face has {smallest:.2g} of the mean face "
                "area (a collapsed component or sliver); --repair removes zero-area faces")
    return f"{problem}. Try a lower learning rate or another seed"


def read_checkpoint(path, device) -> dict:
    """A checkpoint written by :class:`ddmp.hooks.Checkpoint` (tensors, numbers, strings only:
    read with ``weights_only``, so a file from elsewhere cannot run code). Raises :class:`InputError`."""
    try:
        d = torch.load(path, map_location=device, weights_only=True)
    except Exception as exc:                    # torch raises many kinds for a file that is not its own
        raise InputError(f"checkpoint {path} cannot be read ({type(exc).__name__}: {str(exc).splitlines()[0][:200]}); "
                         "delete it to start afresh") from exc
    if not isinstance(d, dict) or "fingerprint" not in d:
        raise InputError(f"checkpoint {path} is not a ddmp checkpoint; delete it to start afresh")
    return d


# --------------------------------------------------------------------------- a file in, a file out


def denoise(mesh: MeshLike, gt: Optional[MeshLike] = None, preset: Optional[str] = None,
            config: Optional[Union[Config, str]] = None, *, device=None, hooks: Sequence = (),
            progress: bool = False, log_path=None, eval_every: int = 10, repair: bool = False,
            checkpoint=None, checkpoint_every: int = 50, memory_check: bool = True,
            **overrides) -> DenoiseResult:
    """Denoise one mesh with DDMP.

    Args:
        mesh: a path, a :class:`Mesh`, a ``(V, F)`` pair (arrays, lists or tensors), or a trimesh,
            Open3D or one-mesh PyTorch3D object (:func:`ddmp.result.as_mesh`).
        gt: optional ground truth with the same faces, used only to score (never to fit): the
            history gets ``aad_deg`` every ``eval_every`` iterations, the metrics AAD and AHD.
        preset: ``non-cad`` (default), ``cad``, ``real-scan``, ``cad-fast`` or ``non-cad-fast``.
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
        memory_check: on the CPU, refuse a fit whose expected peak memory
            (:func:`ddmp.runtime.estimated_peak_bytes`) exceeds what is available, with the
            estimate for the low-memory mode, instead of being killed part-way.
        overrides: any :class:`Config` field, e.g. ``iterations=200, seed=1`` (``None`` ignored).
    """
    mesh = as_mesh(mesh, topology=not repair)
    gt_mesh = load_ground_truth(gt, mesh)
    device = resolve_device(device)
    cfg, requested = _resolve_config(preset, config, overrides, device)
    if memory_check and device.type == "cpu":
        check_memory(mesh.name, mesh.n_faces, cfg.low_memory, cfg.saved_precision)
    # freed blocks go back to the OS at once: the peak is what is live
    prompt = cfg.low_memory and release_freed_memory_promptly()

    setup_start = time.perf_counter()
    state = setup(mesh, cfg, device, repair)
    if checkpoint is not None and Path(checkpoint).is_file():
        state.load_state_dict(read_checkpoint(checkpoint, device), source=f"checkpoint {checkpoint}")
    setup_s = time.perf_counter() - setup_start

    frame, pr = state.frame, state.progress
    own = [] if gt_mesh is None else [Score(torch.as_tensor(frame.transform.apply(gt_mesh.V[frame.map.source]),
                                                            device=device), eval_every)]
    own += [JsonlLog(log_path, pr.history)] if log_path is not None else []
    own += [ProgressBar(cfg.iterations, initial=pr.iteration)] if progress else []
    # last, after the hooks that add to a record
    last = [Checkpoint(checkpoint, checkpoint_every)] if checkpoint is not None else []
    start = time.perf_counter()
    with allocator.keeping(prompt) as kept:     # and the large ones are first kept for reuse: no page faults
        history = fit(state, [*own, *hooks, *last])
    wall = pr.elapsed_s + time.perf_counter() - start
    run = {"setup_time_s": round(setup_s, 3), "wall_time_s": round(wall, 3), "alloc_cache": kept or "off"}
    return _result(state, mesh, gt_mesh, run, requested, history)


def _resolve_config(preset, config, overrides: dict, device: torch.device) -> tuple:
    """The fit's :class:`Config` (``precision`` resolved for ``device`` and set) and the precision asked for."""
    overrides = {k: v for k, v in overrides.items() if v is not None}
    cfg = (config.replace(**overrides) if overrides else config) if isinstance(config, Config) \
        else load_config(preset, config, **overrides)
    requested = cfg.precision
    cfg = cfg.replace(precision=resolve_precision(cfg.precision, device))
    set_precision(cfg.precision, device)
    return cfg, requested


def setup(mesh: Mesh, cfg: Config, device: torch.device, repair: bool = False) -> FitState:
    """A fresh :class:`FitState` for ``mesh``: duplicate vertices welded (and the mesh repaired if
    asked), unreferenced vertices left out, the normalized frame, the fixed inputs, the networks."""
    work, input_map = prepare_input(mesh, repair)
    transform = Transform.fit(work.V, work.F)
    torch.manual_seed(cfg.seed)
    p = prepare(transform.apply(work.V), work.F, cfg, device)
    return init_state(p, cfg, InputFrame(input_map, transform))


def _result(state: FitState, mesh: Mesh, gt_mesh: Optional[Mesh], run: dict, requested: str,
            history: list) -> DenoiseResult:
    """The :class:`DenoiseResult` of a finished fit, in the input's frame, with its metrics; ``run``
    is what the loop measured (``setup_time_s``, ``wall_time_s``, ``alloc_cache``)."""
    cfg, pr, frame, device = state.config, state.progress, state.frame, state.problem.x_in.device
    out = Mesh(state.output_in_input_frame(), frame.faces.copy(), name=f"{mesh.name} (denoised)",
               info=frame.map.carried(mesh.info))
    normals = None if pr.n_out is None else pr.n_out.cpu().double().numpy()
    positions = None if state.model.posnet is None else frame.to_input(pr.x_out)
    times = {k: run[k] for k in ("setup_time_s", "wall_time_s")}
    wall = times["wall_time_s"]
    metrics = {"input": mesh.name, "preset": cfg.preset, "iterations": cfg.iterations, "seed": cfg.seed,
               "precision": cfg.precision, **({"precision_requested": requested} if requested != cfg.precision else {}),
               **times, "s_per_iteration": round(wall / max(pr.iteration, 1), 4),
               **({"stopped_at": pr.iteration} if pr.iteration < cfg.iterations else {}),
               **({"resumed_at": pr.resumed_at, "machines": pr.machines, "threads_per_part": pr.threads}
                  if pr.resumed_at else {}),
               "device": str(device), "machine": pr.machines[-1],
               "threads": pr.threads[-1],
               **({"huge_pages": huge_pages_on(), "alloc_cache": run["alloc_cache"]} if cfg.low_memory else {}),
               **({"propagation": propagation.status()} if device.type == "cpu" else {}),
               **({"fused_norm": "compiled" if fused_norm.available() else "torch"}
                  if cfg.fused_norm and device.type == "cpu" else {}),
               "n_vertices": mesh.n_vertices, "n_faces": mesh.n_faces, "versions": versions()}
    input_map = frame.map
    if input_map.report:
        metrics["repair" if input_map.repaired else "cleanup"] = input_map.report
    restrict = input_map.restrict
    metrics.update(score(restrict(mesh), out, None if gt_mesh is None else restrict(gt_mesh)))
    return DenoiseResult(out, cfg, metrics, history, normals, positions,
                         input_map.source if input_map.repaired else None)
