"""A run folder: the files of one fit, and the one way to fill it (fit, resume, or reuse).

A run folder holds the denoised mesh, ``metrics.json``, ``curve.jsonl``, ``config.yaml``
(:meth:`ddmp.run.result.DenoiseResult.save`), while it runs ``checkpoint.pt``, and for the command
line ``log.jsonl``. :func:`fit_into` is used by ``ddmp denoise``, ``ddmp batch`` and every
experiments script; :func:`read_log` reads any run folder back, :func:`finished_curve` a finished one's curve.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Callable, Optional, Union

from ..errors import InputError

#: the checkpoint's file name in a run folder; removed once the result is written
CHECKPOINT_NAME = "checkpoint.pt"
PathLike = Union[str, Path]


def holdout_fit_path(path: Optional[PathLike]) -> Optional[Path]:
    """Where ``holdout_refit``'s first fit, the one that finds the length, keeps its file beside the
    returned fit's: ``fit.pt`` -> ``fit.holdout.pt``, ``log.jsonl`` -> ``log.holdout.jsonl`` (``None``
    stays ``None``)."""
    return None if path is None else Path(path).with_name(f"{Path(path).stem}.holdout{Path(path).suffix}")


def finished(folder: PathLike, want: Optional[dict] = None) -> Optional[dict]:
    """The metrics of the finished run in ``folder`` (its ``metrics.json``), or ``None`` where there
    is none, it cannot be read, or it differs from ``want`` (``{key: value}`` it must have)."""
    path = Path(folder) / "metrics.json"
    if not path.is_file():
        return None
    try:
        metrics = json.loads(path.read_text())
    except json.JSONDecodeError:
        return None
    return metrics if all(metrics.get(k) == v for k, v in (want or {}).items()) else None


def finished_curve(folder: PathLike) -> Optional[list]:
    """The records of the finished run in ``folder`` (its ``curve.jsonl``, every 10th iteration), or
    ``None`` where it has not finished (:func:`finished`) or kept no curve."""
    if finished(folder) is None or not (Path(folder) / "curve.jsonl").is_file():
        return None
    return read_log(Path(folder) / "curve.jsonl")


def fit_into(folder: PathLike, fit: Callable, *, stem: str, suffix: str = ".obj", reuse: bool = False,
             checkpoint: bool = True, fresh: bool = False,
             keep_mesh: bool = True, mesh_path=None) -> tuple:
    """Fill the run folder ``folder`` with the result of ``fit(checkpoint_path)``; returns ``(metrics, paths)``.

    Args:
        fit: ``fit(checkpoint) -> DenoiseResult`` (a DDMP fit or a baseline); ``checkpoint`` is
            ``folder/checkpoint.pt`` (resumed from where it exists) or ``None`` without ``checkpoint``.
        stem, suffix: the mesh file's name, ``<stem><suffix>``.
        reuse: where a finished run is there (:func:`finished`), return its metrics
            and no paths instead of fitting.
        fresh: delete a checkpoint first, so that the fit starts from iteration 0.
        keep_mesh: ``False`` removes the mesh once written (for studies that keep only the metrics).
        mesh_path: write the mesh there instead of ``folder/<stem><suffix>``.
    """
    folder = Path(folder)
    ckpt = folder / CHECKPOINT_NAME
    if reuse:
        done = finished(folder)
        if done is not None:
            return done, {}
    if fresh:
        _remove_checkpoints(ckpt)
    result = fit(ckpt if checkpoint else None)
    paths = result.save(folder, stem=stem, suffix=suffix, mesh_path=mesh_path)
    _remove_checkpoints(ckpt)
    if not keep_mesh:
        paths.pop("mesh").unlink(missing_ok=True)
    return result.metrics, paths


def _remove_checkpoints(ckpt: Path) -> None:
    for path in (ckpt, holdout_fit_path(ckpt)):
        path.unlink(missing_ok=True)


def read_log(run: PathLike) -> list:
    """The records of a run: ``log.jsonl`` (every iteration), else ``curve.jsonl`` (every 10th, as
    saved with a result), else an older ``metrics.json``'s history; ``run`` is the folder or one of
    those files. The last line of a log still being written may be cut off: it is left out.
    Raises :class:`InputError` where there is no such file or it holds no records."""
    run = Path(run)
    candidates = [run] if run.is_file() else [run / "log.jsonl", run / "curve.jsonl", run / "metrics.json"]
    for path in candidates:
        if path.is_file():
            records = _records(path)
            if records and all(isinstance(r, dict) and "iteration" in r for r in records):
                return records
            raise InputError(f"{path}: no iteration records in it")
    raise InputError(f"{run}: no log.jsonl, curve.jsonl or metrics.json (is it the output folder of `ddmp denoise`?)")


def _records(path: Path) -> list:
    text = path.read_text()
    try:
        if path.suffix != ".jsonl":
            return json.loads(text).get("history", [])
        lines = [line for line in text.splitlines() if line.strip()]
        records = [json.loads(line) for line in lines[:-1]]
        try:
            records += [json.loads(lines[-1])] if lines else []
        except json.JSONDecodeError:
            pass                                # cut off while being written
        return records
    except (json.JSONDecodeError, AttributeError) as exc:
        raise InputError(f"{path}: not a ddmp log ({exc})") from None
