"""The resume file of a fit (``checkpoint.pt``): what it holds, and how a fit knows it is its own.

:func:`state_dict` is everything that changes during a fit (the networks with batch norm's running
statistics, Adam's moments, the schedules, the loop's progress and provenance); with the fixed
inputs, which the fit rebuilds from the mesh and the seed, :func:`load_state_dict` continues a fit
bit for bit. A checkpoint carries a :func:`fingerprint` of its fit, and one written for another
mesh, config or smoothed base is refused (:func:`check_fingerprint`).
"""
from __future__ import annotations

import dataclasses
import hashlib
from typing import Sequence

import numpy as np
import torch

from ..config import Config, upgraded
from ..errors import InputError


def state_dict(state) -> dict:
    """The checkpoint of a :class:`ddmp.run.loop.FitState` (tensors, numbers, strings only)."""
    m = state.model
    nets = {k: None if n is None else n.state_dict() for k, n in m.nets().items()}
    progress = {f.name: getattr(state.progress, f.name) for f in dataclasses.fields(state.progress)}
    provenance = {f.name: getattr(state.provenance, f.name) for f in dataclasses.fields(state.provenance)}
    return {"fingerprint": state.fingerprint(), **progress, **provenance, **nets,
            "optimizers": [o.state_dict() for o in m.optimizers],
            "schedulers": [s.state_dict() for s in m.schedulers]}


def load_state_dict(state, d: dict, source: str = "checkpoint") -> None:
    """Continue ``state`` from :func:`state_dict`. Raises :class:`InputError` when ``d`` was
    written for another mesh or another config (its result would be neither fit's)."""
    check_fingerprint(state.fingerprint(), d.get("fingerprint", {}), source)
    m, device = state.model, state.problem.x_in.device
    for key, net in m.nets().items():
        if net is not None:
            net.load_state_dict(d[key])
    for opt, sd in zip(m.optimizers, d["optimizers"]):
        opt.load_state_dict(sd)
    for sched, sd in zip(m.schedulers, d["schedulers"]):
        sched.load_state_dict(sd)
    progress = type(state.progress)
    # a checkpoint from before a tensor of the progress existed has none of it
    tensors = {k: None if d.get(k) is None else d[k].to(device) for k in progress.TENSORS}
    state.progress = progress(**tensors, iteration=d["iteration"], history=list(d["history"]))
    state.provenance = type(state.provenance).resumed(d, device)
    state.forget()


def fingerprint(state) -> dict:
    """What a checkpoint must agree on to be this fit's: the config, a hash of the fit's input
    (positions in the normalized frame, faces) and PosNet's base ``S(x_in)``, which the code makes
    from the two: an edit of the smoothing would otherwise resume onto another base. The base is
    kept as its mean and RMS displacement, compared to a tolerance (:func:`check_fingerprint`),
    since another chip rounds it in other bits."""
    p = state.problem
    h = hashlib.sha256(p.x_in.detach().cpu().numpy().tobytes())
    h.update(p.faces.cpu().numpy().tobytes())
    d = (p.x_smooth - p.x_in).detach().double().norm(dim=1)
    # the precision the engine resolved (auto resolves by chip): a fit resumes in the precision it began in
    config = {**state.config.to_dict(), "precision": state.engine.precision}
    return {"input": f"{p.x_in.shape[0]} vertices, {p.faces.shape[0]} faces, sha256 {h.hexdigest()[:16]}",
            "config": config, "base": [d.mean().item(), d.square().mean().sqrt().item()]}


def check_fingerprint(mine: dict, theirs: dict, source: str) -> None:
    """:class:`InputError` naming what differs where a checkpoint's fingerprint is not this fit's."""
    if theirs.get("input") != mine["input"]:
        raise InputError(f"{source} was written for another mesh ({theirs.get('input')}, this one is "
                         f"{mine['input']}); delete it to start afresh")
    # read as a config file is (a renamed field by its new name, a field it predates at its default,
    # which is what it ran at), so that only a real change counts
    ours, old = mine["config"], {**Config().to_dict(), **upgraded(theirs.get("config", {}))}
    changed = sorted(k for k in set(ours) | set(old) if ours.get(k) != old.get(k))
    if changed:
        diffs = ", ".join(f"{k}: {old.get(k)!r} -> {ours.get(k)!r}" for k in changed)
        raise InputError(f"{source} was written with another config ({diffs}); delete it to start afresh")
    if not np.allclose(theirs["base"], mine["base"], rtol=1e-4, atol=1e-12):
        raise InputError(f"{source} was written onto another smoothed base S(x_in) (mean, RMS displacement "
                         f"{_pair(theirs['base'])} -> {_pair(mine['base'])}: was the smoothing code changed?); "
                         "delete it to start afresh")


def _pair(values: Sequence[float]) -> str:
    return ", ".join(f"{v:.6g}" for v in values)


def read_checkpoint(path, device) -> dict:
    """A checkpoint written by :class:`ddmp.run.hooks.Checkpoint` (tensors, numbers, strings only:
    read with ``weights_only``, so a file from elsewhere cannot run code). Raises :class:`InputError`."""
    try:
        d = torch.load(path, map_location=device, weights_only=True)
    except Exception as exc:                    # torch raises many kinds for a file that is not its own
        raise InputError(f"checkpoint {path} cannot be read ({type(exc).__name__}: {str(exc).splitlines()[0][:200]}); "
                         "delete it to start afresh") from exc
    if not isinstance(d, dict) or "fingerprint" not in d:
        raise InputError(f"checkpoint {path} is not a ddmp checkpoint; delete it to start afresh")
    return d
