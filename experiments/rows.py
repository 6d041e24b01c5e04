"""The rows of the paper's tables and of the studies built on them: configs, inputs, paper values,
run folders and the fit of a row. What every experiments script reads; no script imports another.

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

import yaml

from ddmp.errors import InputError
from ddmp.io.data import find_mesh, relative_to_data
from ddmp.io.files import write_text_atomic
from ddmp.io.meshfile import load, save
from ddmp.mesh import Mesh
from ddmp.noise import add_noise
from ddmp.run.folder import fit_into

from .common import RESULTS
from .make_configs import paper_rows, variant_of

HERE = Path(__file__).parent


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


def fit_candidate(cfg: dict, candidate: str, settings: dict, seed: int, folder: Path, *, results: Path = RESULTS,
                  device=None, progress: bool = True) -> dict:
    """A study's candidate (``settings``: config overrides) on a row, into ``folder``: checkpointed
    every 25 iterations, a finished fit reused, only the metrics (with the candidate) kept."""
    def run(checkpoint):
        result = fit_row(cfg, device=device, progress=progress, results=results, seed=seed,
                         checkpoint=checkpoint, checkpoint_every=25, **settings)
        result.metrics["candidate"] = {"name": candidate, **settings}
        return result
    metrics, _ = fit_into(folder, run, stem=f"{cfg['mesh']}_{candidate}", reuse=True, keep_mesh=False)
    return metrics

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


def seed_values(cfg: dict, metrics: dict, results: Path = RESULTS) -> dict:
    """``{seed: AAD}`` of a full-length DDMP row: the row's own run, and the other network seeds
    that ``experiments.seeds`` fitted on the same input with the same preset and length."""
    seed0 = int(cfg.get("config", {}).get("seed", metrics.get("seed", 0)))
    out = {seed0: metrics["output_aad_deg"]}
    path = results / "investigations" / f"{cfg['slug']}_{cfg['mesh']}_seeds.jsonl"
    if path.is_file():
        for line in path.read_text().splitlines():
            r = json.loads(line)
            same_input = r.get("noise_seed") in (None, cfg.get("noise_seed", 0))
            same_fit = r.get("preset", cfg["preset"]) == cfg["preset"] and r["iterations"] == metrics["iterations"]
            if same_input and same_fit:
                out.setdefault(int(r["seed"]), r["output_aad_deg"])
    return out

# --------------------------------------------------------------------------- the quality preset's study


# overrides on the row's preset; the cosine decay is the fast presets' lever at full length
CANDIDATES = {
    "cosine": {"lr_schedule": "cosine", "lr_final": 0.1},
    "cosine-0.03": {"lr_schedule": "cosine", "lr_final": 0.03},
    "cosine-ema": {"lr_schedule": "cosine", "lr_final": 0.1, "output_ema": 0.98},
    "cosine-warmup": {"lr_schedule": "cosine", "lr_final": 0.1, "lr_warmup": 50},
    "cosine-bnf200": {"lr_schedule": "cosine", "lr_final": 0.1, "bnf_warmup": 200},
    "ema": {"output_ema": 0.98},           # averaging alone, at the paper's constant rate
}
COMMON = {"iterations": 1000, "precision": "auto"}
SELECT = ("sharp-sphere", "twelve")
# The candidate the shipped quality presets are made of (``ddmp/presets/<preset>-hq.yaml`` = the
# row preset + COMMON + its overrides, tested): the one judging.choose picks from the select fits.
PRESET_CANDIDATE = "cosine-ema"
HQ_PRESET = {"cad": "cad-hq", "non-cad": "non-cad-hq"}
FAST_PRESET = {"cad": "cad-fast", "non-cad": "non-cad-fast"}
# the quality schedule over the fewest iterations that reached the paper (experiments.fewest): CAD only
SHORT_PRESET = {"cad": "cad-hq-short"}


# The shortest-fit study (experiments.fewest): overrides on a CAD row's preset, the quality preset's
# schedule and average over fewer iterations. it300 (the schedule compressed) ended where the
# 1000-iteration fit is at its 300th (sharp-sphere 5.78 against 5.81). Larger steps were worse per
# iteration than the quality fit (twelve at 400: lr 0.03 2.82, at half width 3.19, against 1.84),
# and the cosine decay had already reached the paper sooner than the paper's constant rate, so the
# later candidates take smaller steps, or the quality schedule over 600 iterations. On fandisk the
# average lags in a short fit (cad-fast, without it, was at 1.87 deg at its 400th iteration, the
# quality fit at 2.45), so the last two are cad-fast's own settings (no average) and a shorter cad-fast.
_FAST = {"lr_schedule": "cosine", "lr_final": 0.1, "precision": "auto"}
_SHORT = {"lr_schedule": "cosine", "lr_final": 0.1, "output_ema": 0.98, "precision": "auto"}
HALF_WIDTHS = (16, 32, 64, 128, 128, 256, 256, 128, 128, 64, 32, 16)
FEWEST = {                                  # in the order they were fitted
    "it300": {**_SHORT, "iterations": 300},
    "narrow-lr3-it400": {**_SHORT, "iterations": 400, "lr_pos": 0.03, "lr_nrm": 0.03, "widths": HALF_WIDTHS},
    "narrow-lr2-it500": {**_SHORT, "iterations": 500, "lr_pos": 0.02, "lr_nrm": 0.02, "widths": HALF_WIDTHS},
    "lr3-it400": {**_SHORT, "iterations": 400, "lr_pos": 0.03, "lr_nrm": 0.03},
    "lr2-it500": {**_SHORT, "iterations": 500, "lr_pos": 0.02, "lr_nrm": 0.02},
    "lr05-it500": {**_SHORT, "iterations": 500, "lr_pos": 0.005, "lr_nrm": 0.005},
    "it600": {**_SHORT, "iterations": 600},
    "fast-it450": {**_FAST, "iterations": 450},
    "fast-it350": {**_FAST, "iterations": 350},
    # half width at the quality preset's own rate and length: 2.7x less per iteration on twelve (0.62
    # against 1.65-1.75 s), to tell the width from the larger rates above (it still lost: 1.34)
    "narrow-it1000": {**_SHORT, "iterations": 1000, "widths": HALF_WIDTHS},
    # the quality schedule over a length the 1000-iteration cad-hq fit had passed the paper at (its
    # 700th: twelve 0.97, sharp-sphere 4.52), since a compressed schedule ended where the long fit
    # was after as many iterations (it300, it600); and with the quality study's 50-iteration warm-up
    # of the rate, which was ahead of the plain cosine decay at 600 in that study (twelve 1.07
    # against 1.27, sharp-sphere 4.51 against 4.77)
    "it700": {**_SHORT, "iterations": 700},
    "warmup-it600": {**_SHORT, "iterations": 600, "lr_warmup": 50},
    # the warm-up at cad-fast's settings and shorter: in the quality study it put twelve at its 300th
    # iteration (1.72 deg) where the plain decay was at its 500th (1.69; 2.62 at its 300th), and
    # fandisk needed about 420 cad-fast iterations, where the 150 s target allows about 250
    "fast-warmup-it350": {**_FAST, "iterations": 350, "lr_warmup": 50},
    # which ended twelve at 1.43 deg (fast-it350: 2.04, cad-fast's 450: 1.52); so cad-fast's length with it
    "fast-warmup-it450": {**_FAST, "iterations": 450, "lr_warmup": 50},
    # fandisk only (the 150 s target's mesh; twelve missed at 350 already): how few iterations of
    # cad-fast with the warm-up end at the paper there (350 ended at 1.77, its curve 1.84 at 300)
    "fast-warmup-it300": {**_FAST, "iterations": 300, "lr_warmup": 50},
    "fast-warmup-it250": {**_FAST, "iterations": 250, "lr_warmup": 50},
}
#: the candidate the shipped ``cad-hq-short`` preset is made of (SHORT_PRESET), as ``select`` chose
FEWEST_PRESET = "warmup-it600"


def quality_rows(stage: str, mesh=None) -> list:
    """The DDMP rows a stage of the quality study fits: Table 3's on the selection meshes
    (``select``), or every row of Tables 1 and 3 with data (``confirm``)."""
    if stage == "select":
        return [c for c in configs(3, None, "ddmp") if c["mesh"] in SELECT and (mesh is None or c["mesh"] == mesh)]
    found = [c for c in configs(1, mesh, "ddmp") if c["input"] != "no data"]
    return found + [c for c in configs(3, mesh, "ddmp") if c["input"] != "no data"]


def quality_dir(cfg: dict, candidate: str, seed: int, results: Path, iters=None) -> Path:
    """``quality/<mesh>/<candidate>-s<seed>``; a shorter run (``--iters``, a smoke test)
    ``<candidate>-it<N>-s<seed>``, which the tables leave out."""
    short = f"-it{iters}" if iters is not None and iters != COMMON["iterations"] else ""
    return results / "quality" / cfg["mesh"] / f"{candidate}{short}-s{seed}"


def quality_fits(cfg: dict, candidate: str, results: Path) -> dict:
    """``{seed: metrics}`` of a candidate's full-length fits on a row."""
    found = sorted((results / "quality" / cfg["mesh"]).glob(f"{candidate}-s*/metrics.json"))
    return {int(p.parent.name.rsplit("-s", 1)[1]): json.loads(p.read_text()) for p in found}


def _fit_key(cfg: dict) -> str:
    """A row's input and base settings: rows with the same key are one fit for the quality preset."""
    return json.dumps([cfg.get(k) for k in ("mesh", "input", "noise_level", "noise_seed", "preset", "config")],
                      sort_keys=True)


@functools.lru_cache(maxsize=None)
def _confirmed_fits() -> frozenset:
    return frozenset(_fit_key(c) for c in quality_rows("confirm"))


def preset_aads(cfg: dict, results: Path):
    """``{seed: AAD}`` of the quality preset's fits on a table row (empty while none has
    finished), where the row is one that ``confirm`` (or ``select``) fits, i.e. the same input
    and base settings; None for any other row."""
    if _fit_key(cfg) not in _confirmed_fits():
        return None
    return {seed: m["output_aad_deg"] for seed, m in quality_fits(cfg, PRESET_CANDIDATE, results).items()}


def reference_rows() -> list:
    """The DDMP row of every mesh with data and a paper AAD, one per mesh: Table 1's, else Table 3's.
    The rows whose finished curves the time-to-result studies read."""
    out, seen = [], set()
    for cfg in configs(1, variant="ddmp") + configs(3, variant="ddmp"):
        if cfg["input"] == "no data" or paper_aad(cfg) is None or cfg["mesh"] in seen:
            continue
        seen.add(cfg["mesh"])
        out.append(cfg)
    return out


def curve_runs(cfg: dict, results: Path = RESULTS) -> tuple:
    """``(quality, reference)``: the run folders of the quality preset's finished fits on the row
    that kept a curve (by seed), and the row's own run at the paper's settings (``None`` without
    a finished curve)."""
    def finished(f: Path) -> bool:
        return (f / "curve.jsonl").is_file() and (f / "metrics.json").is_file()
    quality = [f for f in sorted((results / "quality" / cfg["mesh"]).glob(f"{PRESET_CANDIDATE}-s*")) if finished(f)]
    ref = run_dir(cfg, results=results)
    return quality, (ref if finished(ref) else None)
