"""The fitting loop: one noisy mesh in, PosNet's positions out (Sec. 3, Fig. 2).

Read top to bottom: :func:`prepare` computes everything that is fixed for a mesh (normalized
positions, the smoothed base shape, both dual graphs, NormNet's face features) once, on the
device; :func:`denoise` fits both networks jointly with Adam and maps the result back to the
input's own coordinate frame.
"""
from __future__ import annotations

import contextlib
import json
import math
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional, Union

import numpy as np
import torch
import yaml
from torch_geometric.data import Data
from tqdm.auto import tqdm

from . import __version__
from .config import Config, load_config
from .errors import FitError, InputError
from .graphs import face_graph, vertex_graph
from .losses import bilateral_loss, consistency_loss, laplacian_loss, normal_loss, position_loss
from .mesh import Mesh, Transform, compact, face_areas, face_centroids, face_normals, load, save, write_text_atomic
from .metrics import aad, check_same_connectivity, evaluate
from .baselines import vertex_update
from .nets import NormNet, PosNet
from .smoothing import smooth

MeshLike = Union[str, Path, Mesh]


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


def active_terms(config: Config) -> tuple:
    """The error terms a variant fits: PosNet's, NormNet's, and E_con only when both are fitted."""
    pos, nrm = ("pos", "lap"), ("nrm", "bnf")
    return {"both": pos + nrm + ("con",), "posnet": pos, "normnet": nrm}[config.networks]


def loss_terms(x_out: torch.Tensor, n_out: Optional[torch.Tensor], p: Problem, config: Config) -> dict:
    """The error terms of Eq. (10) for one forward pass (those of :func:`active_terms`)."""
    terms = {}
    for name in active_terms(config):
        if name == "pos":
            terms[name] = position_loss(x_out, p.x_in)
        elif name == "lap":
            terms[name] = laplacian_loss(x_out, p.vertex_graph.mean_t)
        elif name == "nrm":
            terms[name] = normal_loss(n_out, p.n_in)
        elif name == "bnf":
            terms[name] = bilateral_loss(n_out, x_out, p.faces, p.face_graph.edge_index,
                                         sigma_s=config.bnf_sigma_s, iterations=config.bnf_iterations,
                                         target_grad=config.bnf_target_grad, source=config.bnf_source)
        else:
            terms[name] = consistency_loss(x_out, n_out, p.faces)
    return terms


def weights(config: Config, iteration: int) -> dict:
    """The weights K of Eq. (10) at ``iteration``; E_bnf is off during the warm-up."""
    return {"pos": config.k_pos, "lap": config.k_lap, "nrm": config.k_nrm,
            "bnf": config.k_bnf if iteration >= config.bnf_warmup else 0.0, "con": config.k_con}


@dataclass
class DenoiseResult:
    """A denoised mesh in the input's own frame, with what it took to get it.

    ``config`` is a :class:`Config` for DDMP, a plain dict of parameters for a baseline.
    """

    mesh: Mesh
    config: Union[Config, dict]
    metrics: dict
    history: list = field(default_factory=list)

    def save(self, out_dir: Union[str, Path], stem: str = "denoised", suffix: str = ".obj") -> dict:
        """Write ``<stem><suffix>``, ``metrics.json`` and ``config.yaml`` (each atomically)."""
        out_dir = Path(out_dir)
        paths = {"mesh": save(out_dir / f"{stem}{suffix}", self.mesh.V, self.mesh.F)}
        record = {**self.metrics, "history": self.history}
        paths["metrics"] = write_text_atomic(out_dir / "metrics.json", json.dumps(record, indent=2) + "\n")
        text = self.config.to_yaml() if isinstance(self.config, Config) else yaml.safe_dump(self.config, sort_keys=False)
        paths["config"] = write_text_atomic(out_dir / "config.yaml", text)
        return paths


def score(noisy: Mesh, out: Mesh, gt: Optional[Mesh]) -> dict:
    """Input and output AAD/AHD against ``gt`` (empty without one)."""
    if gt is None:
        return {}
    before = evaluate(noisy.V, noisy.F, gt.V, gt.F)
    after = evaluate(out.V, out.F, gt.V, gt.F)
    return {"ground_truth": gt.name, "input_aad_deg": before["aad_deg"], "output_aad_deg": after["aad_deg"],
            "input_ahd": before["ahd"], "output_ahd": after["ahd"]}


class _Log:
    """The per-iteration JSON-lines log of one run. Opened (truncated) at the first record, so a
    run that fails before its first iteration leaves no file; each line is flushed at once."""

    def __init__(self, path):
        self.path, self.file = (None if path is None else Path(path)), None

    def write(self, record: dict) -> None:
        if self.path is None:
            return
        if self.file is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.file = self.path.open("w")
        self.file.write(json.dumps(record) + "\n")
        self.file.flush()

    def close(self) -> None:
        if self.file is not None:
            self.file.close()


def lr_scheduler(optimizer: torch.optim.Optimizer, config: Config):
    """Constant learning rate (the paper), or a cosine decay to ``lr * lr_final`` at the last iteration."""
    if config.lr_schedule == "constant":
        return torch.optim.lr_scheduler.LambdaLR(optimizer, lambda it: 1.0)
    n = max(config.iterations - 1, 1)
    f = config.lr_final
    return torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda it: f + (1 - f) * 0.5 * (1 + math.cos(math.pi * min(it, n) / n)))


def precision_context(precision: str, device: torch.device):
    """Autocast for ``bf16``; ``tf32`` lets CUDA matmuls use TF32; ``fp32`` changes nothing.
    The losses always run in float32, outside this context."""
    if device.type == "cuda":
        torch.backends.cuda.matmul.allow_tf32 = precision == "tf32"
    if precision == "bf16":
        return torch.autocast(device_type=device.type, dtype=torch.bfloat16)
    return contextlib.nullcontext()


def release_freed_memory_promptly() -> bool:
    """Make glibc hand every freed block of 1 MiB or more back to the OS at once (Linux only).

    By default glibc raises its mmap threshold each time a large block is freed, after which blocks
    of that size come from the heap, whose free space is kept by the process; over a fit, whose
    activations come in many sizes, that held about 0.7-1 GB more at 50k faces (bench/NOTES.md).
    A fixed threshold turns the adjustment off: each activation gets its own mapping, unmapped when
    freed. The price is a page fault on every first touch (10-20 % per iteration here), so this is
    part of the opt-in low-memory mode (``checkpoint: true``). Process-wide, and not undone.
    """
    import ctypes
    try:
        libc = ctypes.CDLL(None)
        return bool(libc.mallopt(-3, 1 << 20))     # M_MMAP_THRESHOLD
    except (OSError, AttributeError):
        return False


def resolve_device(device: Optional[Union[str, torch.device]]) -> torch.device:
    if device is None or str(device) == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise InputError("device 'cuda' requested but CUDA is not available (use --device cpu)")
    return device


def as_mesh(mesh: Union[MeshLike, tuple]) -> Mesh:
    if isinstance(mesh, Mesh):
        return mesh
    if isinstance(mesh, tuple):
        from .mesh import validate
        m = Mesh(np.asarray(mesh[0], dtype=np.float64), np.asarray(mesh[1], dtype=np.int64), "<array mesh>")
        validate(m)
        return m
    return load(mesh)


def load_ground_truth(gt, mesh: Mesh) -> Optional[Mesh]:
    """``gt`` as a :class:`Mesh` with ``mesh``'s faces (checked), or ``None``."""
    if gt is None:
        return None
    gt_mesh = as_mesh(gt)
    check_same_connectivity(mesh.F, gt_mesh.F, gt_mesh.name)
    return gt_mesh


def run_baseline(name: str, mesh, gt=None, **params) -> DenoiseResult:
    """Run a classical baseline of :mod:`ddmp.baselines` with the same inputs and outputs as :func:`denoise`."""
    from . import baselines
    mesh = as_mesh(mesh)
    gt_mesh = load_ground_truth(gt, mesh)
    fn = baselines.get(name)
    work, keep = compact(mesh)
    start = time.perf_counter()
    try:
        V = fn(work, **params).V
    except (TypeError, ValueError) as exc:
        raise InputError(f"baseline {name}: {exc}") from None
    wall = time.perf_counter() - start
    out_V = mesh.V.copy()
    out_V[keep] = V
    out = Mesh(out_V, mesh.F.copy(), f"{mesh.name} ({name})")
    metrics = {"input": mesh.name, "method": name, "params": params, "wall_time_s": round(wall, 3),
               "n_vertices": mesh.n_vertices, "n_faces": mesh.n_faces, "versions": versions()}
    metrics.update(score(mesh, out, gt_mesh))
    return DenoiseResult(out, {"method": name, **params}, metrics)


def versions() -> dict:
    import igl
    import torch_geometric
    return {"ddmp": __version__, "torch": torch.__version__, "torch_geometric": torch_geometric.__version__,
            "libigl": getattr(igl, "__version__", "unknown"), "numpy": np.__version__,
            "python": platform.python_version()}


def denoise(mesh: Union[MeshLike, tuple], gt: Optional[Union[MeshLike, tuple]] = None, preset: Optional[str] = None,
            config: Optional[Union[Config, str, Path]] = None, *, device=None, progress: bool = False,
            eval_every: int = 10, save_every: int = 0, save_dir: Optional[Union[str, Path]] = None,
            callback: Optional[Callable[[int, dict], None]] = None, log_path: Optional[Union[str, Path]] = None,
            on_mesh: Optional[Callable[[int, np.ndarray, dict], None]] = None, mesh_every: int = 10,
            **overrides) -> DenoiseResult:
    """Denoise one mesh with DDMP.

    Args:
        mesh: a path, a :class:`Mesh`, or a ``(V, F)`` tuple.
        gt: optional ground truth with the same faces, used only to score (never to fit).
        preset: ``non-cad`` (default), ``cad`` or ``real-scan``.
        config: a :class:`Config`, or a YAML file overriding the preset.
        device: ``cpu``, ``cuda`` or ``None`` (auto).
        progress: show a tqdm bar with the loss (and AAD when ``gt`` is given).
        eval_every: with ``gt``, record AAD every this many iterations.
        save_every, save_dir: write the intermediate mesh every ``save_every`` iterations.
        callback: called as ``callback(iteration, record)`` after each iteration.
        log_path: append one JSON line per iteration (the record: loss, each E_ term, AAD when
            scored) to this file while fitting, for ``ddmp curves`` and for watching a long run.
            It is a log: a run that fails mid-fit leaves the lines it got to and a last line
            with the error.
        on_mesh: called as ``on_mesh(iteration, V, record)`` every ``mesh_every`` iterations (and
            at the last) with the current output positions ``V [N_v, 3]`` in the input's frame
            (the live viewer).
        overrides: any :class:`Config` field, e.g. ``iterations=200, seed=1``.
    """
    mesh = as_mesh(mesh)
    if isinstance(config, Config):
        cfg = config.replace(**{k: v for k, v in overrides.items() if v is not None}) if overrides else config
    else:
        cfg = load_config(preset, config, **overrides)
    gt_mesh = load_ground_truth(gt, mesh)
    if save_every and save_dir is None:
        raise InputError("save_every needs save_dir")
    if on_mesh is not None and mesh_every < 1:
        raise InputError(f"mesh_every must be at least 1, got {mesh_every}")
    device = resolve_device(device)
    if cfg.checkpoint:
        release_freed_memory_promptly()

    # Unreferenced vertices take no part in the fit and are written back unchanged.
    work, keep = compact(mesh)
    transform = Transform.fit(work.V, work.F)
    torch.manual_seed(cfg.seed)
    p = prepare(transform.apply(work.V), work.F, cfg, device)
    x_gt = None if gt_mesh is None else torch.as_tensor(transform.apply(gt_mesh.V[keep]), device=device)

    net_kw = dict(checkpoint=cfg.checkpoint)
    posnet = PosNet(cfg.code_dim, cfg.widths, cfg.negative_slope, **net_kw).to(device) \
        if cfg.networks != "normnet" else None
    normnet = NormNet(p.features.shape[1], cfg.widths, cfg.negative_slope, **net_kw).to(device) \
        if cfg.networks != "posnet" else None
    gen = torch.Generator().manual_seed(cfg.seed)
    z = torch.randn(work.n_vertices, cfg.code_dim, generator=gen).to(device)   # fixed code of PosNet
    optimizers = []
    if posnet is not None:
        optimizers.append(torch.optim.Adam(posnet.parameters(), lr=cfg.lr_pos, betas=cfg.betas))
    if normnet is not None:
        optimizers.append(torch.optim.Adam(normnet.parameters(), lr=cfg.lr_nrm, betas=cfg.betas))
    schedulers = [lr_scheduler(opt, cfg) for opt in optimizers]

    def output_positions(x_out: torch.Tensor, n_out: Optional[torch.Tensor]) -> torch.Tensor:
        """PosNet's positions, or NormNet's normals applied to them (or to the input) by Eq. (8)."""
        if cfg.output == "posnet":
            return x_out.detach()
        V = vertex_update(x_out.detach().cpu().double().numpy(), work.F,
                          n_out.detach().cpu().double().numpy(), cfg.vertex_update_iterations)
        return torch.as_tensor(V, device=device)

    def to_input_frame(x: torch.Tensor) -> np.ndarray:
        V = mesh.V.copy()
        V[keep] = transform.invert(x.detach().cpu().double().numpy())
        return V

    history = []
    log = _Log(log_path)
    start = time.perf_counter()
    bar = tqdm(range(cfg.iterations), disable=not progress, desc="ddmp", unit="it", dynamic_ncols=True)
    x_out, n_out, x_now, shown = p.x_in, None, None, {}
    for it in bar:
        with precision_context(cfg.precision, device):
            x_out = p.x_smooth + posnet(z, p.vertex_graph.adj_t).float() if posnet is not None else p.x_in
            n_out = normnet(p.features, p.face_graph.adj_t).float() if normnet is not None else None
        terms = loss_terms(x_out, n_out, p, cfg)
        k = weights(cfg, it)
        loss = sum(k[name] * value for name, value in terms.items())
        if not torch.isfinite(loss):
            problem = (f"loss became {loss.item()} at iteration {it} "
                       f"({', '.join(f'{n}={v.item():.4g}' for n, v in terms.items())})")
            log.write({"iteration": it + 1, "error": problem})
            log.close()
            raise FitError(f"{problem}; no mesh was written. "
                           "Try a lower learning rate, another seed, or check the input mesh")
        for opt in optimizers:
            opt.zero_grad(set_to_none=True)
        loss.backward()
        if normnet is not None:
            torch.nn.utils.clip_grad_norm_(normnet.parameters(), cfg.grad_clip_nrm)
        for opt, sched in zip(optimizers, schedulers):
            opt.step()
            sched.step()

        record = {"iteration": it + 1, "loss": loss.item(), **{f"E_{n}": v.item() for n, v in terms.items()}}
        last = it + 1 == cfg.iterations
        score_now = x_gt is not None and ((it + 1) % eval_every == 0 or last)
        save_now = bool(save_every) and ((it + 1) % save_every == 0 or last)
        show_now = on_mesh is not None and ((it + 1) % mesh_every == 0 or last)
        # the output once per iteration at most: with output=vertex_update it runs Eq. (8)
        x_now = output_positions(x_out, n_out) if score_now or save_now or show_now else None
        V_now = to_input_frame(x_now) if save_now or show_now else None
        if score_now:
            record["aad_deg"] = aad(x_now, x_gt, p.faces)
        history.append(record)
        log.write(record)
        if progress:
            shown.update({k: round(v, 3) for k, v in record.items() if k in ("loss", "aad_deg")})
            bar.set_postfix(shown, refresh=False)
        if save_now:
            save(Path(save_dir) / f"iter_{it + 1:05d}{Path(mesh.name).suffix or '.obj'}", V_now, mesh.F)
        if show_now:
            on_mesh(it + 1, V_now, record)
        if callback is not None:
            callback(it + 1, record)
    wall = time.perf_counter() - start
    log.close()

    final = x_now if x_now is not None else output_positions(x_out, n_out)
    out = Mesh(to_input_frame(final), mesh.F.copy(), name=f"{mesh.name} (denoised)")
    metrics = {"input": mesh.name, "preset": cfg.preset, "iterations": cfg.iterations, "seed": cfg.seed,
               "wall_time_s": round(wall, 3), "s_per_iteration": round(wall / max(cfg.iterations, 1), 4),
               "device": str(device), "threads": torch.get_num_threads(),
               "n_vertices": mesh.n_vertices, "n_faces": mesh.n_faces, "versions": versions()}
    metrics.update(score(mesh, out, gt_mesh))
    return DenoiseResult(out, cfg, metrics, history)
