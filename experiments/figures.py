"""Figures of a run: input / output / ground truth coloured by angular error (like the paper's
Fig. 4) and AAD against iteration (like Fig. 7), under experiments/results/figures/."""
from __future__ import annotations

import json
from pathlib import Path

from ddmp.apps.viz import plot_curves, render
from ddmp.io.meshfile import load
from ddmp.metrics import face_angle_errors
from ddmp.run.folder import read_log

HERE = Path(__file__).parent


def figures_for(cfg: dict, noisy, gt, run: Path, results: Path = HERE / "results") -> list:
    FIGURES = results / "figures"
    metrics = json.loads((run / "metrics.json").read_text())
    out = load(next(run.glob("*.obj")))
    panels = [dict(V=noisy.V, F=noisy.F, errors=face_angle_errors(noisy.V, gt.V, gt.F).numpy(),
                   title=f"input  {metrics['input_aad_deg']:.2f} deg"),
              dict(V=out.V, F=out.F, errors=face_angle_errors(out.V, gt.V, gt.F).numpy(),
                   title=f"{cfg['variant']}  {metrics['output_aad_deg']:.2f} deg"),
              dict(V=gt.V, F=gt.F, errors=None, title="ground truth")]
    # 3 inches a panel and 64 colours: the committed figures stay small (experiments/results < 3 MB)
    paths = [render(panels, FIGURES / f"{cfg['mesh']}_{cfg['slug']}.png", views=[(35, 25), (215, 25)],
                    size=(3.0, 3.0), colors=64)]
    curve = [(h["iteration"], h["aad_deg"]) for h in read_log(run) if "aad_deg" in h]
    if curve:
        reference = {}
        official = json.loads((HERE / "paper" / "official_curves.json").read_text())
        if cfg["slug"] == "ddmp" and cfg["mesh"] in official:
            ref = official[cfg["mesh"]]
            reference["official implementation"] = (ref["iterations"], ref["aad_deg"])
        x, y = zip(*curve)
        paths.append(plot_curves({f"ddmp ({cfg['variant']})": (x, y)}, FIGURES / f"{cfg['mesh']}_{cfg['slug']}_aad.png",
                                 reference=reference, title=f"{cfg['mesh']}: AAD against iteration"))
    return paths
