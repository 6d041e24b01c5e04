"""The statistics this study weighs beside the shipped rules' (``move``, ``residual_corr``, which
every fit records): added to a fit's samples by a hook, so that the fitting loop carries none of them.

* ``face_turn``, ``normal_turn``: how far the output's face normals, and NormNet's normals, turned
  per iteration since the last sample, in degrees (:func:`turn`);
* ``wmv``: the windowed variance of the output over the last :data:`WINDOW` samples
  (:func:`windowed_variance`, after ES-WMV), once there are that many.

The hook keeps what it compares against itself, not in the fit's checkpoint: a resumed fit's first
sample has no turn, and its ``wmv`` starts again after :data:`WINDOW` samples.
"""
from __future__ import annotations

from typing import Optional

import torch

from ddmp.config import STOP_SAMPLE
from ddmp.mesh import face_normals

#: samples in the windowed moving variance of the output (``wmv``): 5 samples, 50 iterations
WINDOW = 5


def turn(now: torch.Tensor, then: torch.Tensor, steps: int) -> float:
    """The mean angle between unit vectors ``now`` and ``then`` ``[M, 3]``, in degrees per iteration."""
    cos = (now * then).sum(dim=1).clamp(-1.0, 1.0)
    return float(torch.rad2deg(torch.acos(cos)).mean()) / steps


def windowed_variance(window: torch.Tensor, mean_edge: float) -> float:
    """ES-WMV's statistic (Wang et al., "Early Stopping for Deep Image Prior") for positions
    ``window [W, N_v, 3]``: the variance of each coordinate over the window, summed over x, y, z and
    averaged over the vertices, in squared mean edge lengths."""
    return float(window.double().var(dim=0, unbiased=False).sum(dim=1).mean()) / mean_edge ** 2


class StudyStatistics:
    """A hook (``denoise(..., hooks=[StudyStatistics()])``) that adds the module's statistics to
    every sample of a fit with PosNet."""

    def __init__(self):
        self.x: Optional[torch.Tensor] = None          # the output at the last sample
        self.n: Optional[torch.Tensor] = None          # NormNet's normals there
        self.window: Optional[torch.Tensor] = None     # [<= WINDOW, N_v, 3] the output at the last samples

    def __call__(self, iteration: int, record: dict, state) -> None:
        if iteration % STOP_SAMPLE or state.model.posnet is None:
            return
        pr, faces = state.progress, state.problem.faces
        x = pr.x_avg if pr.x_avg is not None else pr.x_out
        if self.x is not None:
            record["face_turn"] = turn(face_normals(x, faces), face_normals(self.x, faces), STOP_SAMPLE)
        if pr.n_out is not None and self.n is not None:
            record["normal_turn"] = turn(pr.n_out, self.n, STOP_SAMPLE)
        window = x[None].clone() if self.window is None else torch.cat([self.window[1 - WINDOW:], x[None]])
        if window.shape[0] == WINDOW:
            record["wmv"] = windowed_variance(window, state.mean_edge())
        self.x, self.window = x.clone(), window
        self.n = None if pr.n_out is None else pr.n_out.clone()
