"""The commands around a fit: ``noise``, ``eval``, ``baseline``, ``render`` and ``curves``."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

from ..errors import InputError
from .args import summary


def register(sub) -> None:
    n = sub.add_parser("noise", help="add synthetic noise along vertex normals")
    n.add_argument("clean")
    n.add_argument("--level", type=float, required=True, help="standard deviation in mean edge lengths")
    n.add_argument("--kind", choices=["gaussian", "impulsive", "correlated"], default="gaussian",
                   help="correlated: scanner-like, smoothed over --rings rings")
    n.add_argument("--fraction", type=float, default=0.1, help="impulsive: fraction of vertices displaced")
    n.add_argument("--rings", type=int, default=2, help="correlated: rings the noise is smoothed over")
    n.add_argument("--seed", type=int, default=0)
    n.add_argument("-o", "--out", required=True, metavar="NOISY", help="output mesh file")
    n.set_defaults(run=noise_command)

    b = sub.add_parser("baseline", help="run a classical denoiser (bnf, gnf, ...: see ddmp baseline -h)",
                       description="Extra options --NAME VALUE set the baseline's parameters, e.g. "
                                   "--sigma-s 0.35 --normal-iterations 20 (see ddmp.baselines).")
    b.add_argument("method", metavar="METHOD", help="one of the registered baselines (ddmp.baselines.BASELINES)")
    b.add_argument("noisy")
    b.add_argument("--gt")
    b.add_argument("-o", "--out", metavar="DIR", help="output folder (default: ddmp_out/<name>_<method>)")
    b.set_defaults(run=baseline_command, takes_extra=True)

    e = sub.add_parser("eval", help="AAD and AHD of a mesh against its ground truth")
    e.add_argument("output")
    e.add_argument("gt")
    e.add_argument("--json", action="store_true", help="print JSON instead of text")
    e.set_defaults(run=eval_command)

    r = sub.add_parser("render", help="offscreen PNG of a mesh, faces coloured by error against a ground truth")
    r.add_argument("mesh")
    r.add_argument("--gt", help="ground truth with the same faces: colour faces by angular error (0-30 deg)")
    r.add_argument("--views", type=int, default=3, choices=[1, 2, 3], help="standard viewpoints, side by side")
    r.add_argument("--front", action="store_true",
                   help="one view from where the faces point (the scanner's side of a scan) instead of --views")
    r.add_argument("--up", default="y", choices=["x", "y", "z", "-x", "-y", "-z"],
                   help="with --front: the world axis shown pointing up (default y)")
    r.add_argument("--size", type=int, nargs=2, metavar=("W", "H"),
                   help="image size in pixels (default 400 x 400 a view)")
    r.add_argument("--title", help="title over the image (default: the file name, and AAD with --gt)")
    r.add_argument("-o", "--out", required=True, metavar="PNG")
    r.set_defaults(run=render_command)

    c = sub.add_parser("curves", help="plot the loss terms (and AAD) of a denoise run against iteration")
    c.add_argument("run_dir", metavar="RUN_DIR",
                   help="output folder of `ddmp denoise` (or its log.jsonl / metrics.json)")
    c.add_argument("-o", "--out", required=True, metavar="PNG")
    c.set_defaults(run=curves_command)


def noise_command(args) -> int:
    from ..io.meshfile import load, save
    from ..noise import add_noise
    mesh = load(args.clean)
    try:
        V = add_noise(mesh.V, mesh.F, args.level, args.kind, args.seed, args.fraction, args.rings)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    print(f"wrote {save(args.out, V, mesh.F)}")
    return 0


def eval_command(args) -> int:
    from ..io.meshfile import load
    from ..metrics import check_same_connectivity, evaluate
    out, gt = load(args.output), load(args.gt)
    check_same_connectivity(out.F, gt.F, args.gt)       # so the error names the file
    m = evaluate(out.V, out.F, gt.V, gt.F)
    print(json.dumps(m) if args.json else f"AAD {m['aad_deg']:.3f} deg  AHD {m['ahd'] * 1e3:.3f} e-3")
    return 0


def baseline_params(method: str, extra: Sequence[str]) -> dict:
    """``--sigma-s 0.4 --weights cotangent`` -> ``{"sigma_s": 0.4, "weights": "cotangent"}``, typed by the defaults."""
    import inspect

    from .. import baselines
    sig = inspect.signature(baselines.get(method)).parameters
    known = [p for p in sig if p != "mesh"]
    params, items = {}, list(extra)
    while items:
        flag = items.pop(0)
        name = flag.lstrip("-").replace("-", "_")
        if not flag.startswith("--") or name not in known:
            options = ", ".join("--" + k.replace("_", "-") for k in known)
            raise InputError(f"baseline {method}: unknown parameter '{flag}' (known: {options})")
        if not items:
            raise InputError(f"baseline {method}: '{flag}' needs a value")
        value, default = items.pop(0), sig[name].default
        try:
            kind = str if isinstance(default, str) else int if isinstance(default, int) else float
            params[name] = kind(value)
        except ValueError:
            raise InputError(f"baseline {method}: '{flag}' expects a number, got '{value}'") from None
    return params


def baseline_command(args, extra: Sequence[str] = ()) -> int:
    from ..baselines import run_baseline
    from ..io.files import check_writable
    from ..run.folder import fit_into
    noisy = Path(args.noisy)
    params = baseline_params(args.method, extra)
    out = check_writable(Path(args.out) if args.out else Path("ddmp_out") / f"{noisy.stem}_{args.method}")
    metrics, paths = fit_into(out, lambda _: run_baseline(args.method, noisy, gt=args.gt, **params),
                              stem=f"{noisy.stem}_{args.method}", suffix=noisy.suffix.lower(), checkpoint=False)
    print(f"{args.method}: {summary(metrics)}")
    print(f"wrote {paths['mesh']}, {paths['metrics']}, {paths['config']}")
    return 0


def render_command(args) -> int:
    import numpy as np

    from ..io.meshfile import load
    from ..metrics import check_same_connectivity, face_angle_errors
    from .viz import VIEWS, front_view, render
    mesh = load(args.mesh)
    errors, title = None, args.title or Path(args.mesh).name
    if args.gt:
        gt = load(args.gt)
        check_same_connectivity(mesh.F, gt.F, args.gt)
        errors = face_angle_errors(mesh.V, gt.V, mesh.F).numpy()
        title = args.title or f"{Path(args.mesh).name}: AAD {errors.mean():.2f} deg"
    if args.size and min(args.size) < 16:
        raise InputError(f"--size must be at least 16 x 16 pixels, got {args.size[0]} x {args.size[1]}")
    up = np.eye(3)["xyz".index(args.up[-1])] * (-1 if args.up.startswith("-") else 1)
    views = [front_view(mesh.V, mesh.F, up)] if args.front else VIEWS[:args.views]
    pixels = tuple(args.size) if args.size else (400 * len(views) + (100 if errors is not None else 0), 400)
    path = render([dict(V=mesh.V, F=mesh.F, errors=errors, title=title)], args.out, views=views, pixels=pixels)
    print(f"wrote {path}")
    return 0


def curves_command(args) -> int:
    from ..run.folder import read_log
    from .viz import plot_log
    records = read_log(args.run_dir)
    path = plot_log(records, args.out, title=str(args.run_dir))
    print(f"wrote {path} ({len(records)} iterations)")
    return 0
