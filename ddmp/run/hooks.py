"""What the fitting loop hands each iteration to: the score, the log, the progress bar, snapshots, checkpoints.

A hook is any callable ``hook(iteration, record, state)``, called after every optimizer step in
the order given, with

* ``iteration``: 1-based;
* ``record``: ``{"iteration", "loss", "E_pos", ...}`` of the step (a hook may add to it, as
  :class:`Score` adds ``aad_deg``; later hooks see the addition, and it lands in the history);
* ``state``: the :class:`ddmp.run.loop.FitState` (``state.model``: networks and optimizers;
  ``state.progress``: the last outputs and the history; ``state.output()``: the current output
  positions in the fit's frame, ``state.output_in_input_frame()``: in the input's).

A hook may also have ``close(error)``, called once when the loop ends (``error`` is the exception
that ended it, or ``None``). A new hook needs no change to the loop: pass it in ``denoise(hooks=[...])``.
"""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Callable, Optional, Sequence

import numpy as np
import torch

from ..io.meshfile import save
from ..metrics import aad


class Hook:
    """Base class (optional): a no-op ``close``."""

    def __call__(self, iteration: int, record: dict, state) -> None:
        raise NotImplementedError

    def close(self, error: Optional[BaseException]) -> None:
        pass


def _due(iteration: int, every: int, state) -> bool:
    """Every ``every`` iterations, and at the fit's last step: its length, a refit's found length,
    or the step its stop fell on (``state.progress.last``, set by :func:`ddmp.run.loop.fit`)."""
    return iteration % every == 0 or iteration == (state.progress.last or state.config.iterations)


class Score(Hook):
    """Adds ``aad_deg`` against the ground truth ``x_gt [N_v, 3]`` (fit frame) every ``every``
    iterations and at the last."""

    def __init__(self, x_gt: torch.Tensor, every: int = 10):
        self.x_gt, self.every = x_gt, every

    def __call__(self, iteration, record, state):
        if _due(iteration, self.every, state):
            record["aad_deg"] = aad(state.output(), self.x_gt, state.problem.faces)


class JsonlLog(Hook):
    """One JSON line per iteration in ``path``, flushed at once, for ``ddmp curves`` and ``tail -f``.

    Opened (truncated) at the first record, so a run that fails before its first iteration leaves
    no file; a run that fails later leaves the lines it reached and a last line with the error.
    A resumed fit passes the records it resumes with as ``earlier``: they are written first, so the
    log holds each step once, whatever the stopped run had written past its checkpoint.
    """

    def __init__(self, path, earlier: Sequence[dict] = ()):
        self.path, self.file, self.earlier = Path(path), None, list(earlier)
        self.iteration = self.earlier[-1]["iteration"] if self.earlier else 0

    def __call__(self, iteration, record, state):
        self._write(record)
        self.iteration = iteration

    def _write(self, record: dict) -> None:
        if self.file is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.file = self.path.open("w")
            self.file.writelines(json.dumps(r) + "\n" for r in self.earlier)
        self.file.write(json.dumps(record) + "\n")
        self.file.flush()

    def close(self, error):
        if error is not None and not isinstance(error, KeyboardInterrupt):
            self._write({"iteration": self.iteration + 1, "error": str(error)})
        if self.file is not None:
            self.file.close()


class ProgressBar(Hook):
    """A tqdm bar over the iterations, showing the loss (and AAD when scored); over rounds of
    ``parts`` steps each in the subgraph mode. A fit that its stop ends early closes the bar with
    ``stopped: <stop>`` (``stop``: what the rule's stop is called, :data:`ddmp.run.stopping.LABELS`)."""

    def __init__(self, total: int, desc: str = "ddmp", initial: int = 0, parts: int = 0,
                 stop: Optional[str] = None):
        from tqdm.auto import tqdm
        desc, unit = (f"{desc} ({parts} parts)", "round") if parts else (desc, "it")
        self.bar = tqdm(total=total, initial=initial, desc=desc, unit=unit, dynamic_ncols=True)
        self.shown, self.stop = {}, stop

    def __call__(self, iteration, record, state):
        self.shown.update({k: round(v, 3) for k, v in record.items() if k in ("loss", "aad_deg")})
        self.bar.set_postfix(self.shown, refresh=False)
        self.bar.update(1)

    def close(self, error):
        if error is None and self.stop and self.bar.n < self.bar.total:
            self.bar.set_postfix({**self.shown, "stopped": self.stop}, refresh=True)
        self.bar.close()


class SaveEvery(Hook):
    """Writes the current mesh (input frame) to ``folder/iter_<NNNNN><suffix>`` every ``every``
    iterations and at the last."""

    def __init__(self, folder, every: int, suffix: str = ".obj"):
        if every < 1:
            from ..errors import InputError
            raise InputError(f"save_every must be at least 1, got {every}")
        self.folder, self.every, self.suffix = Path(folder), every, suffix

    def __call__(self, iteration, record, state):
        if _due(iteration, self.every, state):
            info = state.frame.map.carried(state.frame.map.mesh.info)        # written as the input came in
            save(self.folder / f"iter_{iteration:05d}{self.suffix}", state.output_in_input_frame(), state.frame.faces,
                 info)


class Checkpoint(Hook):
    """Writes the fit's state (:meth:`ddmp.run.loop.FitState.state_dict`) to ``path`` every ``every``
    iterations and at the last, atomically (a kill during the write leaves the previous one), so
    that ``denoise(checkpoint=path)`` continues a stopped fit. Give it last in the hook list: it
    saves the history as the earlier hooks left it."""

    def __init__(self, path, every: int = 50):
        if every < 1:
            from ..errors import InputError
            raise InputError(f"checkpoint_every must be at least 1, got {every}")
        self.path, self.every = Path(path), every
        self.start = time.perf_counter()

    def __call__(self, iteration, record, state):
        if _due(iteration, self.every, state):
            from ..io.files import atomic_path
            d = state.state_dict()
            d["elapsed_s"] = state.provenance.elapsed_s + time.perf_counter() - self.start
            with atomic_path(self.path) as tmp:
                torch.save(d, tmp)


class OnMesh(Hook):
    """Calls ``fn(iteration, V [N_v, 3] in the input frame, record)`` every ``every`` iterations
    and at the last (the live viewer)."""

    def __init__(self, fn: Callable[[int, np.ndarray, dict], None], every: int = 10):
        if every < 1:
            from ..errors import InputError
            raise InputError(f"mesh_every must be at least 1, got {every}")
        self.fn, self.every = fn, every

    def __call__(self, iteration, record, state):
        if _due(iteration, self.every, state):
            self.fn(iteration, state.output_in_input_frame(), record)
