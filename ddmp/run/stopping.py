"""What ends a fit before its last iteration: an early stop without ground truth (``stop_rule``: one
of the four rules below, or ``off``), or a failure (:func:`nonfinite_message`, :func:`out_of_memory_message`).

Every ``STOP_SAMPLE`` iterations (the iterations a saved curve keeps, so that a finished fit's
``curve.jsonl`` tells where a stop would have come) the fit records its loss ``E`` of Eq. (10)
and, where PosNet is fitted, how far its output moved since the last sample (``"move"``,
:func:`movement`). With ``w = stop_window / STOP_SAMPLE`` samples per window, at sample ``j``:

* ``loss``: stop when the last window's mean loss is less than ``stop_tol`` (relative) below the
  window before it,

      (mean(E_{j-2w+1..j-w}) - mean(E_{j-w+1..j})) / mean(E_{j-2w+1..j-w})  <  stop_tol;

* ``movement``: stop when the output moved less than ``stop_tol`` mean edge lengths per iteration
  over the last window, ``mean(move_{j-w+1..j}) < stop_tol``;

* ``whiteness``: stop when the output's residual against the noisy input has become white, its
  correlation between neighbouring vertices (:func:`residual_correlation`) at most ``stop_tol``
  over the last window, ``mean(rho_{j-w+1..j}) <= stop_tol``. Noise that is independent from
  vertex to vertex leaves a white residual where the output is the clean surface: before that the
  residual still holds the shape (``rho > 0``), after it the networks fit the noise and take its
  low frequencies out of the residual (``rho < 0``);

* ``validation`` (with ``holdout``, :mod:`ddmp.method.holdout`): stop once the sample of least
  held-out error is ``stop_window`` iterations old; the fit returns that sample's output.

Only windows after E_bnf's warm-up count (the term's arrival moves the loss and the output). A
stop only cuts the run short: the schedule is still that of ``iterations``, so a stopped fit is
the first part of the fixed-length one, bit for bit. Measured on finished fits in
``studies/early_stop/`` (``python -m studies.early_stop``) and ``studies/movement_stop/``.
"""
from __future__ import annotations

from typing import Sequence

import torch

from ..config import STOP_SAMPLE
from ..mesh import area_vertex_normals
from ..method.holdout import holdout_error, holdout_normal_error

#: the record field each rule reads
KEYS = {"loss": "loss", "movement": "move", "whiteness": "residual_corr", "validation": "holdout_error"}
#: the statistics a saved curve keeps unrounded (``ddmp.run.result.compact_curve``): the rules'
#: and the study's held-out normals. Near its minimum the held-out error moves in its 4th digit,
#: so a curve rounded to 4 would replay a stop elsewhere than the fit made it.
EXACT_KEYS = frozenset(KEYS.values()) | {"holdout_normal_error"}
#: what each rule's stop says in the end line and ``metrics.json`` (``stopped_by``)
LABELS = {"loss": "loss plateau", "movement": "output settled", "whiteness": "residual white",
          "validation": "held-out error past its minimum"}


def plateau(losses: Sequence[float], window: int, tol: float) -> bool:
    """Whether the mean of the last ``window`` values of ``losses`` is less than ``tol`` (relative)
    below the mean of the ``window`` values before them; ``False`` while there are fewer than ``2 window``."""
    if window < 1 or len(losses) < 2 * window:
        return False
    last, before = losses[-window:], losses[-2 * window:-window]
    a, b = sum(last) / window, sum(before) / window
    return (b - a) / abs(b) < tol if b else True


def settled(values: Sequence[float], window: int, tol: float, strict: bool = True) -> bool:
    """Whether the mean of the last ``window`` of ``values`` is below ``tol`` (at most ``tol`` where
    not ``strict``); ``False`` while there are fewer than ``window``."""
    if window < 1 or len(values) < window:
        return False
    mean = sum(values[-window:]) / window
    return mean < tol if strict else mean <= tol


def movement(now: torch.Tensor, then: torch.Tensor, mean_edge: float, steps: int) -> float:
    """How far the output moved per iteration, in mean edge lengths:

        mean_v ||now_v - then_v|| / (steps * mean_edge)

    for positions ``now, then [N_v, 3]`` ``steps`` iterations apart (so independent of the mesh's
    scale and resolution)."""
    return float((now - then).norm(dim=1).mean()) / (steps * mean_edge)


def should_stop(history: Sequence[dict], stop_window: int, stop_tol: float, warmup: int,
                rule: str = "loss") -> bool:
    """The rule ``rule`` of the module's docstring, after the record ``history[-1]`` (records are
    1-based ``{"iteration", "loss", "move", ...}``, one per step, as :func:`ddmp.run.loop.fit` keeps them)."""
    if rule == "off" or not history or history[-1]["iteration"] % STOP_SAMPLE:
        return False
    if rule == "validation":
        return past_minimum(history, stop_window, warmup)
    key, span = KEYS[rule], 2 * stop_window if rule == "loss" else stop_window
    last = history[-1]["iteration"]
    if last - span < warmup:
        return False
    value = {r["iteration"]: r[key] for r in history[-span:] if key in r}
    wanted = range(last - span + STOP_SAMPLE, last + 1, STOP_SAMPLE)
    if any(i not in value for i in wanted):
        return False
    values, w = [value[i] for i in wanted], stop_window // STOP_SAMPLE
    if rule == "loss":
        return plateau(values, w, stop_tol)
    return settled(values, w, stop_tol, strict=rule == "movement")


def best_sample(history: Sequence[dict]):
    """The record of least ``holdout_error`` (the first of equals), or ``None`` before the first sample."""
    sampled = [r for r in history if "holdout_error" in r]
    return min(sampled, key=lambda r: r["holdout_error"]) if sampled else None


def past_minimum(history: Sequence[dict], stop_window: int, warmup: int) -> bool:
    """``validation``: the held-out error's least sample is at least ``stop_window`` iterations
    old, and the fit is ``stop_window`` past E_bnf's warm-up (whose arrival moves the output)."""
    best, last = best_sample(history), history[-1]["iteration"]
    return best is not None and last - stop_window >= warmup and last - best["iteration"] >= stop_window


def residual_correlation(x: torch.Tensor, x_in: torch.Tensor, faces: torch.Tensor,
                         edge_index: torch.Tensor) -> float:
    """The correlation between neighbouring vertices of the output's residual along its normals:

        r_i = n_i . (x_in_i - x_i),     rho = mean_{(i, j) in E} r_i r_j / mean_i r_i^2

    for the output ``x`` and noisy input ``x_in`` ``[N_v, 3]``, ``n`` the output's vertex normals and
    ``E`` the vertex graph's edges ``edge_index [2, E]``. ``rho`` is 0 for a residual that is
    independent from vertex to vertex, whatever its size (a scale-free number in ``[-1, 1]``)."""
    x, x_in = x.double(), x_in.double()
    r = ((x_in - x) * area_vertex_normals(x, faces)).sum(dim=1)
    i, j = edge_index
    power = (r * r).mean()
    return float((r[i] * r[j]).mean() / power) if power > 0 else 0.0


def sample_statistics(state, record: dict) -> None:
    """Add to the record what the shipped rules read, whatever rule the fit itself uses (so that a
    finished fit's curve tells where each of them would have stopped), and keep this sample's
    output for the next (in the checkpoint, so that a resumed fit records the same):

    * ``move``: how far the output (PosNet's positions, their average where ``output_ema`` is on)
      moved per iteration since the last sample, in mean edge lengths (:func:`movement`);
    * ``residual_corr``: the neighbour correlation of the output's residual against the noisy input
      (:func:`residual_correlation`);
    * ``holdout_error``, with a hold-out: the output's error on it
      (:func:`ddmp.method.holdout.holdout_error`); the output of its least sample is kept
      (``progress.x_best``), which the validation stop returns;
    * ``holdout_normal_error``, with hold-out discs: the same on the normals of the faces inside
      them (:func:`ddmp.method.holdout.holdout_normal_error`; recorded for the stop study, read by
      no rule).

    A study that needs more adds it with a hook (``studies/stop_rules/statistics.py``).
    """
    pr, faces = state.progress, state.problem.faces
    x = pr.x_avg if pr.x_avg is not None else pr.x_out
    record["residual_corr"] = residual_correlation(x, state.problem.x_in, faces, state.problem.vertex_graph.edge_index)
    if state.problem.holdout is not None:
        record["holdout_error"] = holdout_error(x, state.problem)
        if state.problem.holdout_faces is not None:
            record["holdout_normal_error"] = holdout_normal_error(x, state.problem)
        best = best_sample(pr.history)
        if best is None or record["holdout_error"] < best["holdout_error"]:
            pr.x_best = x.clone()
    if pr.x_sampled is not None:
        record["move"] = movement(x, pr.x_sampled, state.mean_edge(), STOP_SAMPLE)
    pr.x_sampled = x.clone()


def out_of_memory_message(it: int, state) -> str:
    p, device = state.problem, state.problem.x_in.device
    hint = state.engine.out_of_memory_hint()
    return (f"out of memory at iteration {it} ({p.faces.shape[0]:,} faces on {device}); no mesh was written; "
            f"{hint}")


def nonfinite_message(it: int, record: dict, state) -> str:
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
