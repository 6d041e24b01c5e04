"""Many meshes at once: one Ray task per mesh (the ``ray`` extra: ``pip install -e '.[ray]'`` in the checkout).

    ddmp batch FOLDER_OR_CONFIGS [--address ADDR] [--cpus-per-run 2] [--gpus-per-run 0.5] [-o OUT]

A folder of ``*_noise.<ext>`` meshes (each scored against the ``*_gt.<ext>`` beside it, where
there is one) runs into ``OUT/<name>/``, as ``ddmp denoise`` would write it; a folder of
experiment configs (``experiments/configs/table1``) runs through the reproduction runner. Each
finished mesh is a row of ``OUT/batch.csv``. A failed mesh (a broken file, a worker killed for
memory) becomes a row with its error and does not stop the others; a mesh whose result is
already complete is not run again.

Ray is only a scheduler here: :func:`run_many` takes any picklable ``fn(item, threads) -> dict``,
so the same code runs a table, a folder or a tuning study, on a laptop or a cluster.
"""
from __future__ import annotations

import sys
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional, Sequence

from ..errors import InputError
from ..io.files import write_csv_atomic
from .args import add_fit_args, add_ray_args, fit_kwargs, length_note

COLUMNS = ["name", "status", "error", "input", "input_aad_deg", "output_aad_deg", "input_ahd", "output_ahd",
           "iterations", "wall_time_s", "device", "out_dir"]


def _ray():
    try:
        import ray
    except ImportError:
        raise InputError("batch runs need Ray: in the ddmp checkout, pip install -e '.[ray]' "
                         "(or make install-extras)") from None
    return ray


def init_ray(address: Optional[str] = None, num_cpus: Optional[int] = None):
    """Join the cluster at ``address`` (``auto``, ``ray://host:10001``, ``host:6379``), or start a
    local Ray instance with ``num_cpus`` (default: all cores). Reuses a running connection."""
    import os
    ray = _ray()
    if ray.is_initialized():
        return ray
    address = address or os.environ.get("RAY_ADDRESS")
    kwargs = dict(include_dashboard=False, log_to_driver=False, configure_logging=False)
    if address:
        kwargs["address"] = address
    else:
        kwargs["num_cpus"] = num_cpus
        # a small object store: tasks return metrics, not meshes
        kwargs["object_store_memory"] = 256 * 2 ** 20
        # Ray starts workers at nice 15; on a shared machine that let any other process take
        # their cores (a 3-iteration fit went from 1.6 s to 34 s here beside two busy processes)
        kwargs["_system_config"] = {"worker_niceness": 0}
    try:
        ray.init(**kwargs)
    except ConnectionError as exc:
        raise InputError(f"cannot reach the Ray cluster at {address}: {exc}") from None
    return ray


def error_text(exc: BaseException) -> str:
    """``Type: message`` of what really went wrong: the cause inside a Ray error, without Ray's
    header lines and terminal colours."""
    import re
    cause = getattr(exc, "cause", None)
    if isinstance(cause, BaseException) and cause is not exc:
        exc = cause
    lines = [ln.strip() for ln in re.sub(r"\x1b\[[0-9;]*m", "", str(exc)).splitlines() if ln.strip()]
    return f"{type(exc).__name__}: {lines[-1] if lines else ''}".rstrip(": ")


def check_resources(ray, cpus: float, gpus: float, unit: str = "run") -> None:
    """Refuse what the cluster cannot ever give: Ray would otherwise wait forever for it."""
    have = ray.cluster_resources()
    for name, want in (("CPU", cpus), ("GPU", gpus)):
        if want > have.get(name, 0):
            raise InputError(f"each {unit} asks for {want:g} {name}(s) but the Ray cluster has {have.get(name, 0):g}"
                             + (" (is torch's CUDA build installed, and a GPU visible?)" if name == "GPU" else ""))


def _call(fn: Callable, item, threads: int) -> dict:
    """Run one item in a worker; an exception becomes an error row instead of a failed task."""
    import torch
    torch.set_num_threads(max(1, threads))
    try:
        return fn(item, threads)
    except Exception as exc:  # noqa: BLE001 -- reported per row; the batch goes on
        return {"status": "error", "error": error_text(exc), "traceback": traceback.format_exc(limit=3)}


def run_many(fn: Callable, items: Sequence, names: Sequence[str], *, cpus_per_run: float = 2,
             gpus_per_run: float = 0, address: Optional[str] = None, progress: bool = True,
             on_row: Optional[Callable[[dict], None]] = None) -> list:
    """Run ``fn(item, threads)`` for every item as a Ray task; rows (dicts with ``name`` and
    ``status``) in the order they finish. A task that dies (OOM, a crashed worker) is an
    ``error`` row too."""
    from tqdm.auto import tqdm
    if cpus_per_run <= 0 or gpus_per_run < 0:
        raise InputError(f"--cpus-per-run must be > 0 and --gpus-per-run >= 0 (got {cpus_per_run}, {gpus_per_run})")
    ray = init_ray(address)
    check_resources(ray, cpus_per_run, gpus_per_run)
    task = ray.remote(num_cpus=cpus_per_run, num_gpus=gpus_per_run, max_retries=0)(_call)
    threads = max(1, int(cpus_per_run))
    pending = {task.remote(fn, item, threads): name for item, name in zip(items, names)}
    rows = []
    with tqdm(total=len(pending), disable=not progress, desc="batch", unit="mesh") as bar:
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            name = pending.pop(done[0])
            try:
                row = ray.get(done[0])
            except ray.exceptions.RayError as exc:     # the worker itself died
                row = {"status": "error", "error": error_text(exc)}
            row = {"name": name, **row}
            rows.append(row)
            if on_row is not None:
                on_row(row)
            bar.update(1)
            bar.set_postfix(errors=sum(r["status"] == "error" for r in rows), refresh=False)
    return rows


# --------------------------------------------------------------------------- a folder of meshes


@dataclass
class Job:
    """One mesh of a folder batch: denoise ``noisy`` (scored against ``gt``) into ``out_dir``."""

    name: str
    noisy: str
    gt: Optional[str]
    out_dir: str
    preset: Optional[str] = None
    config: Optional[str] = None
    overrides: dict = field(default_factory=dict)
    device: Optional[str] = None
    memory_check: bool = True


def folder_jobs(folder, out, preset=None, config=None, device=None, memory_check: bool = True,
                **overrides) -> list:
    """A :class:`Job` for every ``*_noise.<ext>`` in ``folder`` (sorted)."""
    from ..io.formats import suffixes
    from ..io.meshfile import MESH_SUFFIXES
    folder = Path(folder)
    noisy = sorted(p for p in folder.iterdir() if p.suffix.lower() in MESH_SUFFIXES and p.stem.endswith("_noise"))
    if not noisy:
        raise InputError(f"{folder}: no *_noise.<{suffixes()}> meshes in it")
    jobs = []
    for p in noisy:
        name = p.stem[: -len("_noise")]
        gt = p.with_name(f"{name}_gt{p.suffix}")
        # absolute: a worker (or another node) need not share the driver's working directory
        jobs.append(Job(name, str(p.resolve()), str(gt.resolve()) if gt.exists() else None,
                        str((Path(out) / name).resolve()), preset,
                        None if config is None else str(Path(config).resolve()),
                        {k: v for k, v in overrides.items() if v is not None}, device, memory_check))
    return jobs


def complete(job: Job) -> Optional[dict]:
    """The metrics of a finished run of ``job`` with the same preset and iterations, else None."""
    from ..config import load_config
    from ..run.folder import finished
    try:
        want = load_config(job.preset, job.config, **job.overrides)
    except InputError:
        return None
    return finished(job.out_dir, {"iterations": want.iterations, "preset": want.preset})


def row_of(metrics: dict, status: str, out_dir) -> dict:
    row = {k: metrics.get(k) for k in COLUMNS if k in metrics}
    return {**row, "status": status, "out_dir": str(out_dir)}


def denoise_job(job: Job, threads: int) -> dict:
    """Denoise one mesh of a folder batch (runs in a Ray worker)."""
    from ..run.entry import denoise
    from ..run.folder import fit_into
    noisy = Path(job.noisy)
    out = Path(job.out_dir)

    def fit(checkpoint):
        # a batch stopped part-way (a killed worker, a lost node) continues each mesh where it was
        return denoise(noisy, gt=job.gt, preset=job.preset, config=job.config, device=job.device,
                       log_path=out / "log.jsonl", checkpoint=checkpoint, checkpoint_every=25,
                       memory_check=job.memory_check, **job.overrides)
    metrics, _ = fit_into(out, fit, stem=f"{noisy.stem}_ddmp", suffix=noisy.suffix.lower())
    return row_of(metrics, "ok", out)


def write_csv(rows: Sequence[dict], path) -> Path:
    """``rows`` sorted by name, in :data:`COLUMNS` order (written atomically)."""
    return write_csv_atomic(Path(path), sorted(rows, key=lambda r: r["name"]), COLUMNS)


def batch_folder(folder, out, *, force: bool = False, cpus_per_run: float = 2, gpus_per_run: float = 0,
                 address: Optional[str] = None, progress: bool = True, **job_kwargs) -> list:
    """Denoise every ``*_noise`` mesh of ``folder`` on Ray; returns the rows written to ``out/batch.csv``."""
    from ..run.folder import CHECKPOINT_NAME as CHECKPOINT
    jobs = folder_jobs(folder, out, **job_kwargs)
    rows, todo = [], []
    for job in jobs:
        if force:
            (Path(job.out_dir) / CHECKPOINT).unlink(missing_ok=True)     # rerun from the start
        done = None if force else complete(job)
        if done is not None:
            rows.append({"name": job.name, **row_of(done, "done", job.out_dir)})
        else:
            todo.append(job)
    if todo:
        rows += run_many(denoise_job, todo, [j.name for j in todo], cpus_per_run=cpus_per_run,
                         gpus_per_run=gpus_per_run, address=address, progress=progress)
    write_csv(rows, Path(out) / "batch.csv")
    return rows


# --------------------------------------------------------------------------- the command


def register(sub) -> None:
    bt = sub.add_parser("batch", help="denoise many meshes as Ray tasks (needs the ray extra)",
                        description="For the paper's tables as Ray tasks use `make table1 RAY=1`.")
    bt.add_argument("source", metavar="FOLDER", help="a folder of *_noise meshes (ground truth *_gt beside them)")
    bt.add_argument("-o", "--out", metavar="DIR", help="output folder (default: ddmp_out/batch)")
    bt.add_argument("--force", action="store_true", help="rerun meshes whose results are complete")
    add_ray_args(bt, "run")
    add_fit_args(bt)
    bt.set_defaults(run=batch_command)


def batch_command(args) -> int:
    """``ddmp batch``: one line per mesh, exit 1 where a mesh failed."""
    source = Path(args.source)
    if not source.is_dir():
        raise InputError(f"{source}: not a folder")
    kwargs = fit_kwargs(args)
    kwargs.pop("progress")
    if note := length_note(kwargs):
        print(note, file=sys.stderr)
    args.out = args.out or "ddmp_out/batch"
    rows = batch_folder(source, args.out, force=args.force, cpus_per_run=args.cpus, gpus_per_run=args.gpus,
                        address=args.address, progress=not args.quiet, **kwargs)
    for r in sorted(rows, key=lambda r: r["name"]):
        if r["status"] == "error":
            print(f"{r['name']}: error: {r['error']}")
        else:
            score = (f"AAD {r['input_aad_deg']:.2f} -> {r['output_aad_deg']:.2f} deg"
                     if r.get("output_aad_deg") is not None else "no ground truth")
            print(f"{r['name']}: {score}{' (already complete)' if r['status'] == 'done' else ''}")
    errors = sum(r["status"] == "error" for r in rows)
    print(f"{len(rows) - errors} of {len(rows)} meshes done; wrote {Path(args.out) / 'batch.csv'}")
    return 1 if errors else 0
