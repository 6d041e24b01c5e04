"""The rows of the paper's tables: configs, inputs, paper values, run folders and the fit of a row.
What the reproduction's scripts (and the studies in ``studies/``) read; no script imports another.

A row config (``experiments/configs/table<N>/<mesh>__<slug>.yaml``, written by
``make_configs.py``) names the mesh, the variant, the method (``ddmp`` or a baseline), the input
(``exact``: the paper's own noisy file; ``synthesized``: Gaussian noise made here with a fixed
level and seed) and, for DDMP, the preset and the config fields of the variant.
"""
from __future__ import annotations

import functools
import hashlib
import json
import subprocess
import time
from pathlib import Path
from typing import Optional

import yaml

from ddmp.errors import InputError
from ddmp.io.data import find_mesh, relative_to_data
from ddmp.io.files import write_text_atomic
from ddmp.io.meshfile import load, save
from ddmp.mesh import Mesh
from ddmp.noise import add_noise

from .common import RESULTS
from .make_configs import paper_rows, variant_of

HERE = Path(__file__).parent
#: the two studies whose fits the tables show: the quality preset's (its column) and the other
#: network seeds' (the seed medians); read where they are, in the studies' results
QUALITY_FITS = HERE.parent / "studies" / "quality" / "results"
SEED_FITS = HERE.parent / "studies" / "seeds" / "results"
#: the candidate of the quality study that the shipped quality presets are made of: its fits are the column
PRESET_CANDIDATE = "cosine-ema"


def commit() -> str:
    """The short commit of this checkout, ``-dirty`` where ``ddmp/`` has uncommitted changes."""
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=HERE, capture_output=True, text=True,
                             check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "ddmp"], cwd=HERE.parent,
                               capture_output=True, text=True).stdout.strip()
        return rev + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def configs(table: int, mesh=None, variant=None, folder=None) -> list:
    """The row configs of a table (or of ``folder``), those of ``mesh`` and ``variant`` (a name or a slug)."""
    out = []
    for path in sorted(Path(folder or HERE / "configs" / f"table{table}").glob("*.yaml")):
        cfg = yaml.safe_load(path.read_text())
        cfg["slug"] = path.stem.split("__", 1)[1]
        if (mesh is None or cfg["mesh"] == mesh) and (variant is None or variant in (cfg["variant"], cfg["slug"])):
            out.append(cfg)
    return out


def inputs(cfg: dict, results: Path = RESULTS, keep: bool = True) -> tuple:
    """(noisy, gt) meshes of a row; synthesized inputs are made with a fixed seed and, with
    ``keep``, kept for inspection under ``results/inputs``."""
    if cfg["input"] == "no data":
        raise InputError(f"{cfg['mesh']}: mesh not available here (the official datasets.zip has it: make data)")
    gt = load(find_mesh(cfg["mesh"], "gt"))
    if cfg["input"] == "exact":
        return load(find_mesh(cfg["mesh"], "noise")), gt
    level, seed = cfg["noise_level"], cfg["noise_seed"]
    path = results / "inputs" / f"{cfg['mesh']}_noise_{level}_seed{seed}.obj"
    V = add_noise(gt.V, gt.F, level, "gaussian", seed)
    if keep and not path.exists():
        save(path, V, gt.F)
    return Mesh(V, gt.F, str(path)), gt


def input_scores(cfg: dict) -> dict:
    """``ddmp.metrics.evaluate`` of a row's noisy input against its ground truth (the tables'
    Input rows), kept in ``input_scores.json`` of the build cache (``~/.cache/ddmp``): the
    Hausdorff distances of the 100k-face meshes take seconds, and every collect of a table asks
    for them all. The key holds the files' path, size and mtime, the noise and the sources of
    ``ddmp/metrics.py`` and ``ddmp/noise.py``, so that a changed mesh, metric or noise is scored
    again; the entries of changed or vanished files are dropped."""
    from ddmp import metrics, noise
    from ddmp.accel.build import cache_dir
    files = [find_mesh(cfg["mesh"], "gt")] + ([find_mesh(cfg["mesh"], "noise")] if cfg["input"] == "exact" else [])
    stamps = [(str(p.resolve()), p.stat().st_size, p.stat().st_mtime_ns) for p in files]
    ident = [cfg["mesh"], cfg["input"], cfg.get("noise_level"), cfg.get("noise_seed"), stamps,
             [hashlib.sha1(Path(m.__file__).read_bytes()).hexdigest() for m in (metrics, noise)]]
    key = hashlib.sha1(json.dumps(ident).encode()).hexdigest()
    path = cache_dir() / "input_scores.json"
    try:
        cache = json.loads(path.read_text())
    except (OSError, ValueError):
        cache = {}
    cache = cache if isinstance(cache, dict) else {}
    if not isinstance(cache.get(key), dict) or "scores" not in cache[key]:
        noisy, gt = inputs(cfg, keep=False)
        cache = {k: v for k, v in cache.items() if _alive(v)}
        cache[key] = {"files": stamps, "scores": metrics.evaluate(noisy.V, noisy.F, gt.V, gt.F)}
        try:
            write_text_atomic(path, json.dumps(cache))
        except OSError:
            pass                        # a read-only cache only costs the time again
    return cache[key]["scores"]


def _alive(entry) -> bool:
    """Whether a kept input score's files are all still there, unchanged (the others are dropped)."""
    try:
        stats = [(Path(path).stat(), size, mtime) for path, size, mtime in entry["files"]]
    except (OSError, TypeError, KeyError, ValueError):
        return False
    return all(s.st_size == size and s.st_mtime_ns == mtime for s, size, mtime in stats)


def full_iterations(cfg: dict):
    """The preset's iterations for a DDMP row, ``None`` for a baseline."""
    from ddmp.config import load_config
    return load_config(cfg["preset"]).iterations if cfg["method"] == "ddmp" else None


def run_dir(cfg: dict, iters=None, results: Path = RESULTS) -> Path:
    """``runs/<mesh>/<slug>`` for a full-length run, ``runs/<mesh>/<slug>-it<N>`` for a shorter one,
    so that a quick pass never overwrites a full-length result."""
    short = iters is not None and cfg["method"] == "ddmp" and iters != full_iterations(cfg)
    return results / "runs" / cfg["mesh"] / (f"{cfg['slug']}-it{iters}" if short else cfg["slug"])


def finished_run(cfg: dict, results: Path = RESULTS):
    """The run directory to report for a row: the full-length run, else the longest quick run."""
    full = run_dir(cfg, results=results)
    if (full / "metrics.json").exists():
        return full
    quick = sorted(full.parent.glob(f"{cfg['slug']}-it*/metrics.json"),
                   key=lambda p: int(p.parent.name.rsplit("-it", 1)[1]))
    return quick[-1].parent if quick else None


def provenance(cfg: dict, code: str, results: Path, metrics: dict) -> dict:
    """Commit, date and input kind; the mesh paths relative to the data folder (or the results)."""
    paths = {k: relative_to_data(metrics[k], also=results) for k in ("input", "ground_truth") if k in metrics}
    return {**paths, "commit": code, "date": time.strftime("%Y-%m-%d %H:%M:%S"), "input_kind": cfg["input"]}


def fit_row(cfg: dict, *, preset=None, device=None, progress: bool = False, results: Path = RESULTS, **overrides):
    """DDMP on a row's own input with the row's preset and config; ``preset`` and ``overrides``
    (config fields, e.g. ``seed``, ``iterations``, ``checkpoint``) replace the row's. Every script
    fits a row through this, so that all of them fit it the same way."""
    from ddmp.run.entry import denoise
    noisy, gt = inputs(cfg, results)
    code = commit()                     # the code that runs, not what HEAD is when it ends
    result = denoise(noisy, gt=gt, preset=preset or cfg["preset"], device=device, progress=progress,
                     **{**cfg.get("config", {}), **overrides})
    result.metrics.update(provenance(cfg, code, results, result.metrics))
    return result


def baseline_row(cfg: dict, results: Path = RESULTS):
    """A baseline row (BNF, GNF, ...) on its own input."""
    from ddmp.baselines import run_baseline
    code = commit()
    result = run_baseline(cfg["method"], *inputs(cfg, results))
    result.metrics.update(provenance(cfg, code, results, result.metrics))
    return result


@functools.lru_cache(maxsize=None)
def paper(table: int) -> dict:
    """``{(mesh, variant): the paper's row}`` of a table."""
    return {(r["model"], variant_of(table, r)): r for r in paper_rows(table)}


def paper_aad(cfg: dict):
    """The paper's AAD of a row of Table 1 or 3 (``None`` where it has none)."""
    want = {**paper(3), **paper(1)}.get((cfg["mesh"], cfg["variant"]), {}).get("aad_deg")
    return float(want) if want not in (None, "") else None


def seed_values(cfg: dict, metrics: dict, seeds: Optional[Path] = None) -> dict:
    """``{seed: AAD}`` of a full-length DDMP row: the row's own run, and the other network seeds
    that ``studies.seeds`` fitted on the same input with the same preset and length (in ``seeds``,
    by default :data:`SEED_FITS`)."""
    seed0 = int(cfg.get("config", {}).get("seed", metrics.get("seed", 0)))
    out = {seed0: metrics["output_aad_deg"]}
    path = (seeds or SEED_FITS) / f"{cfg['slug']}_{cfg['mesh']}_seeds.jsonl"
    if path.is_file():
        for line in path.read_text().splitlines():
            r = json.loads(line)
            same_input = r.get("noise_seed") in (None, cfg.get("noise_seed", 0))
            same_fit = r.get("preset", cfg["preset"]) == cfg["preset"] and r["iterations"] == metrics["iterations"]
            if same_input and same_fit:
                out.setdefault(int(r["seed"]), r["output_aad_deg"])
    return out



def preset_rows(mesh=None) -> list:
    """The rows the quality preset was fitted on: every DDMP row of Tables 1 and 3 with data."""
    found = [c for c in configs(1, mesh, "ddmp") if c["input"] != "no data"]
    return found + [c for c in configs(3, mesh, "ddmp") if c["input"] != "no data"]


def quality_fits(cfg: dict, candidate: str, quality: Optional[Path] = None) -> dict:
    """``{seed: metrics}`` of a quality-study candidate's full-length fits on a row (in ``quality``,
    by default :data:`QUALITY_FITS`: ``<mesh>/<candidate>-s<seed>/``)."""
    found = sorted(((quality or QUALITY_FITS) / cfg["mesh"]).glob(f"{candidate}-s*/metrics.json"))
    return {int(p.parent.name.rsplit("-s", 1)[1]): json.loads(p.read_text()) for p in found}


def _fit_key(cfg: dict) -> str:
    """A row's input and base settings: rows with the same key are one fit for the quality preset."""
    return json.dumps([cfg.get(k) for k in ("mesh", "input", "noise_level", "noise_seed", "preset", "config")],
                      sort_keys=True)


@functools.lru_cache(maxsize=None)
def _preset_fits() -> frozenset:
    return frozenset(_fit_key(c) for c in preset_rows())


def preset_aads(cfg: dict, quality: Optional[Path] = None):
    """``{seed: AAD}`` of the quality preset's fits on a table row (empty while none has
    finished), where the row is one that it was fitted on, i.e. the same input and base settings;
    None for any other row."""
    if _fit_key(cfg) not in _preset_fits():
        return None
    return {seed: m["output_aad_deg"] for seed, m in quality_fits(cfg, PRESET_CANDIDATE, quality).items()}
