"""Scanner-like noise with ground truth (issue 60, item 2): a held-out mesh's ground truth with noise
correlated between neighbours (:func:`ddmp.noise.correlated_noise`), fitted with the real scans'
preset past its end, so that its residual's neighbour correlation can be set beside the real scans'
(the calibration), and then with hold-out discs (``holdout_rings``), where the validation stop falls.

``python -m studies.stop_rules correlated --only nicolo-15k-c1`` fits into
``results/correlated/<name>[-h<fraction>-r<rings>]/``; the table is in ``stop_rules.md``.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

from ddmp.apps.cli import main as ddmp
from ddmp.config import load_config
from ddmp.io.files import markdown_table, write_text_atomic
from ddmp.io.meshfile import load, save
from ddmp.noise import correlated_noise
from ddmp.run.folder import finished

from . import heldout, scan, validation

#: name -> (held-out mesh whose ground truth is used, noise level in mean edge lengths, rings of correlation)
CORRELATED = {"nicolo-15k-c0": ("nicolo-15k", 0.3, 0), "nicolo-15k-c1": ("nicolo-15k", 0.3, 1),
              "nicolo-15k-c2": ("nicolo-15k", 0.3, 2)}
#: the iterations of a calibration fit (the real scans' were fitted to scan.SCAN_ITERS), and where the
#: residual's correlation is compared
ITERS, READ_AT = scan.SCAN_ITERS, (50, 100, 200, 300)


def folder_of(out: Path, name: str, fraction: float = 0, rings: int = 0, seed: int = heldout.SEED) -> Path:
    return out / "correlated" / (name + (f"-h{fraction:g}-r{rings}" if fraction else "")
                                 + (f"-s{seed}" if seed != heldout.SEED else ""))


def make_input(name: str, out: Path) -> tuple[Path, Path]:
    """``(noisy, gt)`` OBJ files, made once into ``heldout/inputs/`` (not committed)."""
    base, level, rings = CORRELATED[name]
    _, gt = heldout.make_input(base, out)
    noisy = gt.parent / f"{name}_noise.obj"
    if not noisy.is_file():
        m = load(gt)
        save(noisy, correlated_noise(m.V, m.F, level, rings, seed=heldout.SEED), m.F)
    return noisy, gt


def fit(name: str, out: Path, fraction: float = 0, rings: int = 0, iters: int = ITERS, threads=None,
        quiet: bool = False, seed: int = heldout.SEED) -> int:
    """One fit with the real scans' preset for ``iters`` iterations, with hold-out discs of ``rings``
    rings covering ``fraction`` of the vertices (0: none), ``seed`` (the networks' and the discs'
    draw; the noise stays); resumed or reused; the exit status."""
    folder = folder_of(out, name, fraction, rings, seed)
    if finished(folder) is not None:
        return 0
    noisy, gt = make_input(name, out)
    config = out / "correlated" / "configs" / f"h{fraction:g}-r{rings}.yaml"
    write_text_atomic(config, f"base: {scan.SCAN_PRESET}\nholdout: {fraction:g}\nholdout_rings: {rings}\n"
                              "precision: fp32\n")
    args = ["denoise", str(noisy), "--gt", str(gt), "--config", str(config), "--seed", str(seed),
            "--iters", str(iters), "--no-early-stop", "--checkpoint-every", "25", "-o", str(folder)]
    return ddmp(args + ["--threads", str(threads)] * bool(threads) + ["--quiet"] * quiet)


def real_correlations(out: Path) -> dict:
    """The real scans' residual correlation at :data:`READ_AT` (``scan``'s fits), by scan."""
    found = {}
    for name in ("angel", "rabbit"):
        path = scan.scan_folder(out, name) / "curve.jsonl"
        if path.is_file():
            records = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
            found[name] = {r["iteration"]: r["residual_corr"] for r in records if "residual_corr" in r}
    return found


def table(out: Path) -> str:
    """The calibration (each fit's residual correlation beside the real scans') and, for the
    hold-out fits, where the validation rule stops against the curve's best."""
    head = ["fit", "noise (level, rings)", *[f"rho at {i}" for i in READ_AT], "AAD at 50", "curve's best",
            "validation, window 50", "on the normals inside the discs, window 50",
            "without the discs at either's return (- its best)"]
    lines = [[f"real scan {name}", "", *[f"{rho[i]:+.3f}" if i in rho else "" for i in READ_AT], "", "", "", "", ""]
             for name, rho in real_correlations(out).items()]
    for folder in sorted(f for f in (out / "correlated").glob("*") if f.is_dir() and f.name != "configs"):
        records = validation.samples(folder)
        if records is None:
            continue
        named = re.fullmatch(r"(.+?)(-h[0-9.e-]+-r\d+)?(-s\d+)?", folder.name)
        base, plain_name = named[1], named[1] + (named[3] or "")   # the fit without discs of the same seed
        _, level, rings = CORRELATED[base]
        rho = {r["iteration"]: r["residual_corr"] for r in records if "residual_corr" in r}
        aad = {r["iteration"]: r["aad_deg"] for r in records if "aad_deg" in r}
        best = min(aad, key=aad.get)
        stops, plain = [], validation.samples(out / "correlated" / plain_name) if named[2] else None
        plain_aad = {r["iteration"]: r["aad_deg"] for r in plain or () if "aad_deg" in r}
        moved = []
        for key, curve in (("holdout_error", records), ("holdout_normal_error", validation.on_normals(records))):
            if not any(key in r for r in records):
                stops.append("")
                continue
            at, returned = validation.replay(curve, 50, load_config(scan.SCAN_PRESET).bnf_warmup)
            stops.append(f"{returned['aad_deg']:.2f} at {returned['iteration']} (stop {at}; "
                         f"{returned['aad_deg'] - aad[best]:+.2f})")
            moved.append(validation.transferred(plain_aad, returned["iteration"]))
        stops.append(" / ".join(m for m in moved if m))
        lines.append([folder.name, f"{level:g}, {rings}", *[f"{rho[i]:+.3f}" if i in rho else "" for i in READ_AT],
                      f"{aad.get(50, float('nan')):.2f}", f"{aad[best]:.2f} at {best}", *stops])
    return markdown_table(head, lines)
