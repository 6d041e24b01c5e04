"""An early stop without ground truth: stop once the loss has stopped falling (``stop_window > 0``).

Every ``SAMPLE`` iterations the loss ``E`` of Eq. (10) is sampled (the iterations a saved curve
keeps, so that a finished fit's ``curve.jsonl`` tells where the stop would have come). With ``w``
samples per window (``stop_window / SAMPLE``), at sample ``j`` the fit stops when

    (mean(E_{j-2w+1..j-w}) - mean(E_{j-w+1..j})) / mean(E_{j-2w+1..j-w})  <  stop_tol,

i.e. when the last window's mean loss is less than ``stop_tol`` (relative) below the window
before it. Only windows after E_bnf's warm-up count (the term's arrival moves the loss). The
stop only cuts the run short: the schedule is still that of ``iterations``, so a stopped fit is
the first part of the fixed-length one, bit for bit. Measured on the finished Table 1 fits in
``experiments/results/time_to_result/early_stop.md`` (``python -m experiments.early_stop``).
"""
from __future__ import annotations

from typing import Sequence

from .config import STOP_SAMPLE as SAMPLE


def plateau(losses: Sequence[float], window: int, tol: float) -> bool:
    """Whether the mean of the last ``window`` values of ``losses`` is less than ``tol`` (relative)
    below the mean of the ``window`` values before them; ``False`` while there are fewer than ``2 window``."""
    if window < 1 or len(losses) < 2 * window:
        return False
    last, before = losses[-window:], losses[-2 * window:-window]
    a, b = sum(last) / window, sum(before) / window
    return (b - a) / abs(b) < tol if b else True


def should_stop(history: Sequence[dict], stop_window: int, stop_tol: float, warmup: int) -> bool:
    """The rule of the module's docstring, after the record ``history[-1]`` (records are 1-based
    ``{"iteration", "loss", ...}``, one per step, as :func:`ddmp.fit.fit` keeps them)."""
    if stop_window <= 0 or not history or history[-1]["iteration"] % SAMPLE:
        return False
    last = history[-1]["iteration"]
    if last - 2 * stop_window < warmup:
        return False
    loss = {r["iteration"]: r["loss"] for r in history[-2 * stop_window:]}
    wanted = range(last - 2 * stop_window + SAMPLE, last + 1, SAMPLE)
    if any(i not in loss for i in wanted):
        return False
    return plateau([loss[i] for i in wanted], stop_window // SAMPLE, stop_tol)
