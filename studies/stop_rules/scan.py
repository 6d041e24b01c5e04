"""The real scans of ``experiments.real_scans`` (no ground truth), fitted with their preset past its
end, and where the quality preset's own stop would end them."""
from __future__ import annotations

from pathlib import Path

from ddmp.apps.cli import main as ddmp
from ddmp.config import load_config
from ddmp.io.data import find_mesh
from ddmp.io.files import markdown_table
from ddmp.run.folder import finished, read_log
from experiments import real_scans

from .rules import PRESET, label_of, replay, shipped_stop

#: the real scans: fitted with their preset to SCAN_ITERS, the mesh kept every SCAN_EVERY iterations,
#: and stopped (in the replay) by the quality preset's own rule
SCAN_PRESET, SCAN_ITERS, SCAN_EVERY = "real-scan", 300, 10


def scan_folder(out: Path, name: str) -> Path:
    return out / "real" / name


def fit_scan(name: str, out: Path, iters: int = SCAN_ITERS, device=None, quiet: bool = False) -> int:
    """Fit the real scan ``name`` (resumed from its checkpoint, reused where finished) and render it
    at the preset's 50 iterations and where :func:`shipped_stop` stops it; the exit status."""
    noisy = find_mesh(f"real/{name}", "noise")
    folder = scan_folder(out, name)
    if finished(folder) is None:
        code = ddmp(["denoise", str(noisy), "--preset", SCAN_PRESET, "--iters", str(iters), "--no-early-stop",
                     "--save-every", str(SCAN_EVERY), "--checkpoint-every", "25", "-o", str(folder)]
                    + ["--device", str(device)] * bool(device) + ["--quiet"] * quiet)
        if code:
            return code
    preset = load_config(SCAN_PRESET).iterations
    records = read_log(folder / "curve.jsonl")
    stop, rule = scan_stop(records), f"{PRESET}'s stop, {label_of(*shipped_stop())}"
    said = rule if stop < records[-1]["iteration"] else f"the last: {rule}, has not come"
    shots = ((noisy, "input (real scan)", "input"),
             (folder / "iterations" / f"iter_{preset:05d}{noisy.suffix}", f"DDMP at {preset} (the real-scan preset)",
              f"it{preset}"),
             (folder / "iterations" / f"iter_{stop:05d}{noisy.suffix}", f"DDMP at {stop} ({said})", "stop"))
    for mesh, title, png in shots:
        code = real_scans.render(name, mesh, title, out / "figures" / f"real_{name}_{png}.png")
        if code:
            return code
    return 0


def scan_stop(records: list) -> int:
    """Where :func:`shipped_stop` stops a scan's curve (its last iteration where it does not)."""
    rule, params = shipped_stop()
    return replay(records, rule, params, load_config(SCAN_PRESET).bnf_warmup)[1]


def scan_table(out: Path) -> str:
    """Each fitted scan: its size, the residual's correlation at the preset's end, and where the rules stop."""
    preset = load_config(SCAN_PRESET).iterations
    lines = []
    for name in real_scans.SCANS:
        folder = scan_folder(out, name)
        metrics = finished(folder)
        if metrics is None:
            lines.append([name, "not run", "", "", ""])
            continue
        records = read_log(folder / "curve.jsonl")
        rho = {r["iteration"]: r["residual_corr"] for r in records if "residual_corr" in r}
        stop = scan_stop(records)
        last = records[-1]["iteration"]
        said = f"{stop} (rho {rho[stop]:+.3f})" if stop < last else f"no stop by {last} (rho {rho[last]:+.3f})"
        ran = f"{metrics.get('machine', '')}, {metrics['threads']} thread(s), {metrics.get('precision', '')}"
        lines.append([name, f"{metrics['n_faces']}", f"{rho[preset]:+.3f}", said, ran])
    # no speed: these fits share the machine with others (their wall time is not a timing)
    head = ["scan", "faces", f"rho at {preset} (the preset's end)", f"{label_of(*shipped_stop())} stops at", "machine"]
    return markdown_table(head, lines)
