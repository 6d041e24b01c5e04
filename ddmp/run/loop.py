"""The fitting loop: the networks fitted to one noisy mesh, PosNet's positions out (Sec. 3, Fig. 2).

Read top to bottom:

* :func:`build_state` builds the :class:`Model` (the two networks of ``config.architecture``, PosNet's
  fixed code ``z``, the optimizers) for a :class:`~ddmp.method.problem.Problem` (the fixed inputs);
* :func:`step` is one iteration: forward, the loss of Eq. (10) (:mod:`ddmp.method.objective`),
  backward, Adam. The networks run through the fit's :class:`~ddmp.accel.engine.Engine`, which
  decides how (kernels, precision, recomputation); the step does not know;
* :func:`fit` calls :func:`step` until ``iterations`` steps are taken, or the early stop says so,
  and hands each record to the hooks (:mod:`ddmp.run.hooks`: score, log, progress bar, snapshots,
  checkpoints, the viewer, or your own).

:func:`ddmp.run.entry.denoise` does all of it for a file, in the input's own coordinate frame.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Optional, Sequence

import torch

from ..accel import Engine
from ..config import STOP_SAMPLE, Config
from ..errors import FitError
from ..method import objective
from ..method.filters import vertex_update
from ..method.holdout import hold_out
from ..method.networks import builder
from ..method.parts import make_parts, n_parts_for
from ..method.problem import Problem
from . import checkpoint, stopping
from .provenance import Provenance


@dataclass
class Model:
    """What is fitted: the networks (``None`` where a variant leaves one out), PosNet's fixed code
    ``z [N_v, code_dim]``, one Adam optimizer and one learning-rate schedule per network."""

    posnet: Optional[torch.nn.Module]
    normnet: Optional[torch.nn.Module]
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
    x_best: Optional[torch.Tensor] = None             # [N_v, 3] ... at the sample of least held-out error
    iteration: int = 0                                # steps taken
    history: list = field(default_factory=list)       # their records
    ended: bool = False                               # fit() returned (not checkpointed: a resumed fit sets it)
    last: int = 0                                     # the step fit() ends at: its length, or where its stop fell
    pending: Optional[Callable] = field(default=None, repr=False)  # computes (x_out, n_out) on first read

    TENSORS = ("x_out", "n_out", "x_avg", "x_sampled", "x_best")

    def defer(self, compute: Callable) -> None:
        """Leave ``x_out`` and ``n_out`` to ``compute() -> (x_out, n_out)``, run on their first read (if
        any) before the next step: the subgraph mode's whole-mesh output pass costs about 40 % of a
        step, and most rounds' outputs are never read."""
        self.pending = compute

    def settle(self) -> None:
        compute, self.pending = self.pending, None
        x_out, n_out = compute()
        self.x_out, self.n_out = x_out.detach(), None if n_out is None else n_out.detach()


def _deferred(name: str) -> property:
    """A :class:`Progress` output that a deferred output pass (:meth:`Progress.defer`) fills on first read."""
    def get(self):
        if self.__dict__.get("pending") is not None:
            self.settle()
        return self.__dict__[name]

    def put(self, value):
        self.__dict__[name] = value
    return property(get, put)


# set after the dataclass is made, so that its __init__ and the checkpoint keep the plain names
Progress.x_out, Progress.n_out = _deferred("x_out"), _deferred("n_out")


@dataclass
class FitState:
    """One fit: its config, the fixed inputs, the way back to the input's frame
    (:class:`ddmp.io.frame.InputFrame`), the :class:`Model`, the engine that runs it, the loop's
    :class:`Progress` and where it ran (:class:`~ddmp.run.provenance.Provenance`)."""

    config: Config
    problem: Problem
    frame: object
    model: Model
    engine: Engine
    progress: Progress
    provenance: Provenance
    parts: Optional[list] = None                      # the subgraph mode's parts (ddmp.method.parts); None: off
    _cache: dict = field(default_factory=dict)

    def state_dict(self) -> dict:
        """Everything that changes during a fit (:func:`ddmp.run.checkpoint.state_dict`)."""
        return checkpoint.state_dict(self)

    def load_state_dict(self, d: dict, source: str = "checkpoint") -> None:
        """Continue from :meth:`state_dict`, bit for bit (:func:`ddmp.run.checkpoint.load_state_dict`)."""
        checkpoint.load_state_dict(self, d, source)

    def fingerprint(self) -> dict:
        if "fingerprint" not in self._cache:
            self._cache["fingerprint"] = checkpoint.fingerprint(self)
        return self._cache["fingerprint"]

    def forget(self) -> None:
        self._cache.clear()

    def output(self) -> torch.Tensor:
        """The output positions ``[N_v, 3]`` of the last forward pass, in the fit's frame: PosNet's
        (or their moving average, ``config.output_ema``), or NormNet's normals applied to them by
        Eq. (8). Computed once per iteration (Eq. (8) is not free)."""
        if "x" not in self._cache:
            pr = self.progress
            x = pr.x_avg if pr.x_avg is not None else pr.x_out
            if pr.ended and self.config.stop_rule == "validation" and pr.x_best is not None:
                x = pr.x_best                         # the validation stop returns its best sample
            if self.config.output == "posnet":
                self._cache["x"] = x
            else:
                V = vertex_update(x.cpu().double().numpy(), self.problem.faces.cpu().numpy(),
                                  pr.n_out.cpu().double().numpy(), self.config.vertex_update_iterations)
                self._cache["x"] = torch.as_tensor(V, device=pr.x_out.device)
        return self._cache["x"]

    def mean_edge(self) -> float:
        """The input's mean edge length in the fit's frame (the unit of :func:`ddmp.run.stopping.movement`)."""
        if "edge" not in self._cache:
            i, j = self.problem.vertex_graph.edge_index
            self._cache["edge"] = float((self.problem.x_in[i] - self.problem.x_in[j]).norm(dim=1).mean())
        return self._cache["edge"]

    def output_in_input_frame(self):
        """:meth:`output` as ``[N, 3]`` float64 positions of the input mesh, in its own frame."""
        if "V" not in self._cache:
            self._cache["V"] = self.frame.to_input(self.output())
        return self._cache["V"]


def build_state(p: Problem, cfg: Config, frame, engine: Optional[Engine] = None) -> FitState:
    """Both networks (or the one a variant fits), the code ``z ~ N(0, 1)`` and one Adam each, run
    by ``engine`` (by default ``Engine.for_fit(cfg, device)``); with ``cfg.holdout``, on ``p`` with
    its validation set held out (:func:`ddmp.method.holdout.hold_out`).

    ``torch.manual_seed(cfg.seed)`` must have been called before this for a run to be
    reproducible: the networks' initial weights come from the global generator.
    """
    if cfg.holdout:
        p = hold_out(p, cfg.holdout, cfg.seed, cfg.holdout_rings, cfg.holdout_normals)
    device, build = p.x_in.device, builder(cfg.architecture)
    posnet = build("posnet", cfg.code_dim, cfg).to(device) if cfg.networks != "normnet" else None
    normnet = build("normnet", p.features.shape[1], cfg).to(device) if cfg.networks != "posnet" else None
    nets = [n for n in (posnet, normnet) if n is not None]
    gen = torch.Generator().manual_seed(cfg.seed)
    z = torch.randn(p.x_in.shape[0], cfg.code_dim, generator=gen).to(device)
    lrs = [cfg.lr_pos] * (posnet is not None) + [cfg.lr_nrm] * (normnet is not None)
    optimizers = [torch.optim.Adam(n.parameters(), lr=lr, betas=cfg.betas) for n, lr in zip(nets, lrs)]
    model = Model(posnet, normnet, z, optimizers, [lr_scheduler(o, cfg) for o in optimizers])
    engine = Engine.for_fit(cfg, device) if engine is None else engine
    engine.keep_apart(nets)
    n_parts = n_parts_for(p.faces.shape[0], cfg.part_faces)
    parts = make_parts(p, n_parts, cfg.part_halo, cfg.part_loss == "own", cfg.part_spread,
                       cfg.part_method) if n_parts > 1 else None
    return FitState(cfg, p, frame, model, engine, Progress(x_out=p.x_in), Provenance.here(device), parts)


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


def step(state: FitState, iteration: int) -> torch.Tensor:
    """One iteration (0-based ``iteration``): :func:`descend` on the whole mesh, then the
    learning-rate schedule. In the subgraph mode (``config.part_faces``) one iteration is a round:
    :func:`descend` on each part in a shuffled order, the schedule; the round's output is a forward
    pass without a graph (:func:`output_pass`: over the whole mesh, or part by part), run when it is first read
    (:meth:`Progress.defer`), or at once where the output average (``output_ema``) needs every round's.

    Returns the detached ``[1 + T]`` tensor ``(E, E_1, ..., E_T)`` on the device, in the order of
    :func:`ddmp.method.objective.active_terms` (a round's: the mean over its parts); reading it is
    the step's only host synchronization.
    """
    cfg, m = state.config, state.model
    ema = cfg.output_ema if m.posnet is not None else 0.0
    state._cache.pop("x", None), state._cache.pop("V", None)
    if not state.parts:
        values, x_out, n_out = descend(state, [(state.problem, m.z)], iteration)
    else:
        # the order depends on the seed and the round alone, so a resumed fit takes the same
        shuffle = torch.Generator().manual_seed(cfg.seed * 100_003 + iteration)
        order = torch.randperm(len(state.parts), generator=shuffle)
        # each part's problem is built when its turn comes, so that one is alive at a time
        parts = [lambda part=state.parts[k]: (part.problem(state.problem), m.z[part.vertices]) for k in order.tolist()]
        if cfg.part_step == "each":
            values = torch.stack([descend(state, [part], iteration)[0] for part in parts]).mean(dim=0)
        else:
            values = descend(state, parts, iteration)[0]
        x_out, n_out = output_pass(state) if ema else (None, None)     # None: the pass waits for a read
    for sched in m.schedulers:
        sched.step()
    if x_out is None:
        state.progress.defer(lambda: output_pass(state))
    else:
        _track(state.progress, x_out, n_out, ema)
    return values


def descend(state: FitState, pairs: list, iteration: int) -> tuple:
    """One descent step on ``pairs``, a list of ``(problem, code)``: the whole mesh's problem with
    PosNet's code ``z``, or a part's with its rows of ``z`` (or a function that builds that pair
    when its turn comes). For each, forward both networks and the
    loss of Eq. (10), and backward; then gradient clipping (NormNet) and one Adam step each. With
    several pairs (the parts of a round under ``part_step: sum``) the gradient is that of the mean
    of their losses, one part's graph alive at a time: the single-machine form of one data-parallel
    step with a part per worker. Returns the detached mean values ``(E, E_1, ..., E_T)`` and both
    networks' outputs on the last pair."""
    cfg, m, run = state.config, state.model, state.engine
    for opt in m.optimizers:
        opt.zero_grad(set_to_none=True)
    values = []
    for pair in pairs:
        prob, code = pair() if callable(pair) else pair
        with run.autocast():                        # Eq. (2), PosNet's output added to the base
            x_out = prob.x_in if m.posnet is None else prob.x_smooth + run(m.posnet, code, prob.vertex_graph.adj_t)
            n_out = None if m.normnet is None else run(m.normnet, prob.features, prob.face_graph.adj_t)
        terms = objective.loss_terms(x_out, n_out, prob, cfg)
        loss = objective.total(terms, objective.weights(cfg, iteration))
        run.backward(loss / len(pairs))
        values.append(torch.stack([loss.detach(), *(v.detach() for v in terms.values())]))
    if m.normnet is not None:
        torch.nn.utils.clip_grad_norm_(m.normnet.parameters(), cfg.grad_clip_nrm)
    for opt in m.optimizers:
        opt.step()
    return torch.stack(values).mean(dim=0), x_out, n_out


def output_pass(state: FitState) -> tuple:
    """Both networks' outputs on the whole mesh, without a graph, with the whole mesh's batch
    statistics (as a full fit's forward pass has them); the running statistics are left as they are.
    With ``part_output: parts`` (:func:`output_by_parts`), each part's own nodes from a pass over it."""
    p, m, run = state.problem, state.model, state.engine
    if state.parts and state.config.part_output == "parts":
        return output_by_parts(state)
    with torch.no_grad(), run.autocast():
        x_out = p.x_in if m.posnet is None else p.x_smooth + run.forward(m.posnet, m.z, p.vertex_graph.adj_t,
                                                                         update_stats=False).float()
        n_out = None if m.normnet is None else run.forward(m.normnet, p.features, p.face_graph.adj_t,
                                                           update_stats=False).float()
    return x_out, n_out


def output_by_parts(state: FitState) -> tuple:
    """Both networks' outputs on the whole mesh, part by part: each part's own vertices and faces from a
    pass over the part and its halo without a graph, with the part's own batch statistics (as its
    step has them), so that no pass holds more than the largest part. Where two parts meet, their
    statistics differ; the seams are the study's to score (``studies/subgraph``)."""
    p, m, run = state.problem, state.model, state.engine
    x_out = p.x_in if m.posnet is None else torch.empty_like(p.x_smooth)
    n_out = None if m.normnet is None else torch.empty_like(p.n_in)
    with torch.no_grad(), run.autocast():
        for part in state.parts:
            sub = part.problem(p)
            if m.posnet is not None:
                d = run.forward(m.posnet, m.z[part.vertices], sub.vertex_graph.adj_t, update_stats=False)
                x_out[part.own_vertices] = (sub.x_smooth + d.float())[part.own_vertex_rows]
            if m.normnet is not None:
                n = run.forward(m.normnet, sub.features, sub.face_graph.adj_t, update_stats=False)
                n_out[part.own_faces] = n.float()[part.own_face_rows]
    return x_out, n_out


def _track(progress: Progress, x_out: torch.Tensor, n_out: Optional[torch.Tensor], ema: float) -> None:
    """Keep the step's outputs, and their moving average with decay ``ema`` where that is on."""
    progress.x_out = x_out.detach()
    progress.n_out = None if n_out is None else n_out.detach()
    if ema:
        # started at the first positions, so no bias correction; their weight is d^t by step t
        x, avg = progress.x_out, progress.x_avg
        progress.x_avg = x.clone() if avg is None else avg.mul_(ema).add_(x, alpha=1 - ema)


def fit(state: FitState, hooks: Sequence = (), until: Optional[int] = None) -> list:
    """Take steps until ``state.config.iterations`` are taken (from ``state.progress.iteration``: 0,
    or where a resumed fit stopped), or ``until`` where that is less (the schedule is still that of
    ``iterations``), or until the early stop says so (:mod:`ddmp.run.stopping`; a resumed fit that
    had stopped takes no more); after each, call every hook with ``(iteration, record, state)``.
    Returns the records of all steps (``state.progress.history``).

    Raises :class:`FitError` when the loss becomes non-finite or memory runs out; each hook's
    ``close(error)`` is called in any case.
    """
    names = [f"E_{t.name}" for t in objective.active_terms(state.config)]
    cfg, pr, error = state.config, state.progress, None
    last = cfg.iterations if until is None else min(until, cfg.iterations)
    if stopping.should_stop(pr.history, cfg.stop_window, cfg.stop_tol, cfg.bnf_warmup, cfg.stop_rule):
        last = pr.iteration                         # a checkpoint written at the stop
    pr.last = last
    try:
        for it in range(pr.iteration, last):
            try:
                values = step(state, it).tolist()
            except (MemoryError, torch.cuda.OutOfMemoryError) as exc:
                raise FitError(stopping.out_of_memory_message(it, state)) from exc
            record = {"iteration": it + 1, "loss": values[0], **dict(zip(names, values[1:]))}
            if not math.isfinite(values[0]):
                raise FitError(stopping.nonfinite_message(it, record, state))
            if state.model.posnet is not None and (it + 1) % STOP_SAMPLE == 0:
                stopping.sample_statistics(state, record)
            # counted before the hooks run, so that a checkpoint written by one includes this step
            pr.iteration = it + 1
            pr.history.append(record)
            # decided before the hooks (it reads only the statistics above), so that they see the last step
            stop = stopping.should_stop(pr.history, cfg.stop_window, cfg.stop_tol, cfg.bnf_warmup, cfg.stop_rule)
            if stop:
                pr.last = it + 1
            for hook in hooks:
                hook(it + 1, record, state)
            if stop:
                break
        pr.ended = True
        state.forget()
    except BaseException as exc:
        error = exc
        raise
    finally:
        for hook in hooks:
            close = getattr(hook, "close", None)
            if close is not None:
                close(error)
    return pr.history
