"""``ddmp denoise`` and ``ddmp demo``: one fit into a run folder (:func:`ddmp.run.folder.fit_into`)."""
from __future__ import annotations

import sys
from pathlib import Path

from ..errors import InputError
from ..io.formats import names, suffixes
from .args import add_fit_args, fit_kwargs, length_note, summary


def register(sub) -> None:
    d = sub.add_parser("denoise", help="denoise one mesh")
    d.add_argument("noisy", help=f"noisy mesh ({names()})")
    d.add_argument("--gt", help="ground truth with the same faces, for scoring only")
    d.add_argument("-o", "--out", metavar="DIR|MESH",
                   help=f"output folder (default: ddmp_out/<name>), or a mesh file NAME.{suffixes()}: the mesh "
                        "is written there and the run's files (metrics, curve, config, log) in NAME_run/ beside it")
    d.add_argument("--save-every", type=int, default=0, metavar="N", help="also write the mesh every N iterations")
    d.add_argument("--checkpoint-every", type=int, default=0, metavar="N",
                   help="write OUT/checkpoint.pt every N iterations; a fit stopped (killed, Ctrl-C) continues "
                        "from it when run again with the same arguments; removed once the result is written")
    d.add_argument("--repair", action="store_true",
                   help="fit a repaired copy: degenerate, zero-area and repeated faces removed, non-manifold "
                        "edges and vertices cut apart, unreferenced vertices dropped (the output is that mesh; "
                        "input_vertices.txt says which input vertex each of its vertices is)")
    d.add_argument("--viewer", action="store_true",
                   help="live 3D view in the browser while fitting (needs the viewer extra)")
    d.add_argument("--port", type=int, default=8080, help="viewer port (0: any free port; default 8080)")
    d.add_argument("--host", default="127.0.0.1",
                   help="viewer interface (default 127.0.0.1, this machine only; 0.0.0.0 exposes it)")
    d.add_argument("--keep-viewer", action="store_true", help="keep serving the result after the fit, until Ctrl-C")
    add_fit_args(d)
    d.set_defaults(run=denoise_command)

    m = sub.add_parser("demo", help="make a noisy CAD-like part, denoise it, print AAD before and after")
    m.add_argument("-o", "--out", default="demo_out", metavar="DIR")
    m.add_argument("--segments", type=int, default=64, help="part resolution (64: 3,200 faces)")
    m.add_argument("--level", type=float, default=0.3, help="Gaussian noise level (mean edge lengths)")
    add_fit_args(m)
    m.set_defaults(iters=None, run=demo_command)


def denoise_command(args) -> int:
    from ..io.files import check_writable
    from ..run.folder import CHECKPOINT_NAME
    from ..run.result import as_mesh, load_ground_truth
    noisy = Path(args.noisy)
    out, mesh_path = output_paths(args.out, noisy)
    kwargs = fit_kwargs(args)
    for flag in ("save_every", "checkpoint_every"):
        if getattr(args, flag) < 0:
            raise InputError(f"--{flag.replace('_', '-')} must be at least 1 (or 0: never), got {getattr(args, flag)}")
    if args.viewer and args.repair:
        raise InputError("--viewer shows the input's own faces: it cannot be combined with --repair")
    if args.checkpoint_every and (out / CHECKPOINT_NAME).is_file():
        print(f"resuming from {out / CHECKPOINT_NAME}", file=sys.stderr)
    mesh = as_mesh(noisy, topology=not args.repair)
    gt = load_ground_truth(args.gt, mesh)
    check_writable(out)                         # before the fit, not after it
    if note := length_note(kwargs):             # after the input's checks: a bad input stays one line
        print(note, file=sys.stderr)
    viewer = _viewer(args, mesh, gt)
    try:
        metrics, paths = _fit(args, mesh, gt, out, mesh_path, viewer, kwargs)
        _report(metrics, paths, out)
        if viewer is not None and args.keep_viewer:
            viewer.serve_until_interrupted()
    finally:
        if viewer is not None:
            viewer.close()
    return 0


def output_paths(out, noisy: Path) -> tuple:
    """``(run folder, mesh path or None)`` of ``-o``: a folder, or a mesh file with ``NAME_run/`` beside it."""
    from ..io.meshfile import MESH_SUFFIXES
    if out is None:
        return Path("ddmp_out") / noisy.stem, None
    out = Path(out)
    if out.suffix.lower() not in MESH_SUFFIXES:
        return out, None
    if out.is_dir():
        raise InputError(f"-o {out}: a folder of that name exists; name another file, or the folder without "
                         "its mesh suffix")
    return out.with_name(f"{out.stem}_run"), out


def _viewer(args, mesh, gt):
    if not args.viewer:
        return None
    from .viewer import Viewer
    viewer = Viewer(mesh, gt, host=args.host, port=args.port)
    print(f"viewer: {viewer.url}", file=sys.stderr)
    return viewer


def _fit(args, mesh, gt, out: Path, mesh_path, viewer, kwargs: dict) -> tuple:
    from ..run.entry import denoise
    from ..run.folder import fit_into
    from ..run.hooks import SaveEvery
    noisy = Path(args.noisy)
    hooks = [SaveEvery(out / "iterations", args.save_every, noisy.suffix.lower())] if args.save_every else []
    hooks += [viewer.hook()] if viewer is not None else []

    def fit(checkpoint):
        return denoise(mesh, gt=gt, hooks=hooks, log_path=out / "log.jsonl", repair=args.repair,
                       checkpoint=checkpoint, checkpoint_every=args.checkpoint_every or 50, **kwargs)
    return fit_into(out, fit, stem=f"{noisy.stem}_ddmp", suffix=noisy.suffix.lower(),
                    checkpoint=bool(args.checkpoint_every), mesh_path=mesh_path)


def _report(metrics: dict, paths: dict, out: Path) -> None:
    from ..io.cleanup import describe
    print(summary(metrics))
    for key in ("cleanup", "repair"):
        if key in metrics:
            print(f"{key}: {describe(metrics[key])}")
    print(f"wrote {', '.join(str(p) for k, p in paths.items() if k != 'curve')}, {out / 'log.jsonl'}")


def demo_command(args) -> int:
    from ..io.files import check_writable
    from ..io.meshfile import save
    from ..noise import gaussian_noise
    from ..run.entry import denoise
    from ..shapes import flanged_ring
    out = check_writable(args.out)
    V, F = flanged_ring(args.segments)
    save(out / "part_gt.obj", V, F)
    save(out / "part_noise.obj", gaussian_noise(V, F, args.level, seed=0), F)
    kwargs = fit_kwargs(args)
    kwargs["preset"] = kwargs["preset"] or "cad"
    kwargs["iterations"] = kwargs["iterations"] or 300
    result = denoise(out / "part_noise.obj", gt=out / "part_gt.obj", **kwargs)
    paths = result.save(out, stem="part_ddmp")
    print(f"demo part: {F.shape[0]} faces, Gaussian noise {args.level} x mean edge length, "
          f"preset {result.config.preset}")
    print(summary(result.metrics))
    print(f"wrote {paths['mesh']} (input and ground truth beside it)")
    return 0
