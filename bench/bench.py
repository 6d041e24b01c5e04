"""Benchmark of one DDMP fit: stage times, s/iteration against the dense-matmul floor, peak memory.

    python -m bench.bench [--faces 5000 20000 50000] [--iters 20] [--threads 2] [--device cpu]
                          [--out bench/results/results.json]

It writes the JSON to ``--out`` and the table, with the command and the machine, beside it (``.md``).

Each mesh size runs in a fresh subprocess so that peak RSS is that size's own. The *floor* is the
time of the networks' dense matrix products alone (the same shapes as the 12 GCN layers and 2
linear layers of both networks, forward and backward) plus the Adam steps, measured in the same
process: what an iteration would cost if graph propagation, BatchNorm, activations and losses
were free. The *traffic floor* (``traffic_floor``) is the least memory traffic those need, even
fused into one kernel per block; ``bound x`` = (floor + traffic floor) / floor is the ratio that
no change short of fusing them into the matrix products can beat. Load averages are recorded
around each measurement because the machine is shared.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _sync(device):
    import torch
    if device.type == "cuda":
        torch.cuda.synchronize()


def _timed(fn, device):
    _sync(device)
    t = time.perf_counter()
    out = fn()
    _sync(device)
    return out, time.perf_counter() - t


def ring_for(faces: int):
    """The procedural part with about ``faces`` faces (faces grow as segments^2)."""
    from ddmp import shapes
    lo, hi = 8, 2048
    while lo < hi:                                   # smallest segment count reaching the target
        mid = (lo + hi) // 2
        if shapes.flanged_ring(mid)[1].shape[0] < faces:
            lo = mid + 1
        else:
            hi = mid
    return shapes.flanged_ring(lo)


def layer_shapes(n_v, n_f, cfg, head: bool):
    """``(rows, in, out)`` of each GCN layer of PosNet then NormNet (and of the two head layers)."""
    tail = [16, 3] if head else []
    dims_p, dims_n = [cfg.code_dim, *cfg.widths, *tail], [7, *cfg.widths, *tail]
    return [(n_v, a, b) for a, b in zip(dims_p[:-1], dims_p[1:])] + \
           [(n_f, a, b) for a, b in zip(dims_n[:-1], dims_n[1:])]


def floor_time(n_v, n_f, cfg, device, repeats):
    """Median time of the dense work of one iteration: X W forward, dX and dW backward, Adam."""
    import torch
    shapes_ = layer_shapes(n_v, n_f, cfg, head=True)
    Xs = [torch.randn(n, a, device=device) for n, a, _ in shapes_]
    Ws = [torch.randn(a, b, device=device, requires_grad=True) for _, a, b in shapes_]
    Gs = [torch.randn(n, b, device=device) for n, _, b in shapes_]
    opt = torch.optim.Adam(Ws, lr=1e-3)

    def step():
        for X, W, G in zip(Xs, Ws, Gs):
            _ = X @ W                 # forward
            _ = G @ W.detach().T      # dX
            W.grad = X.T @ G          # dW
        opt.step()

    for _ in range(3):
        step()
    times = [_timed(step, device)[1] for _ in range(repeats)]
    return statistics.median(times)


def traffic_floor(n_v, n_f, cfg, device, repeats):
    """Median time of the least memory traffic that the non-dense work of one iteration needs.

    The dense floor leaves out everything between the matrix products. Those operations are
    elementwise or row-gathers, so their cost is set by how often they sweep the activations. Even
    fused into one kernel per block, with ``h [n, C]`` a GCN layer's output:

    * BatchNorm + LeakyReLU: forward reads ``h`` for the statistics, then reads it again and writes
      the output; backward reads the incoming gradient and ``h`` for the two channel reductions,
      then both again and writes ``dL/dh``: 2 copies (read + write) and 4 read-only sweeps of ``h``.
    * ``Â X`` on the narrower side ``[n, c]``: reads ``X`` and writes the product, forward and
      backward: 2 copies of ``[n, c]`` (row gathers counted as if every neighbour row were cached).

    Both are timed here as real ``copy_`` and ``sum`` sweeps over tensors of those shapes; losses,
    the head and the allocator are left out, so this is a lower bound on what the non-dense part
    costs without fusing it into the matrix products themselves.
    """
    import torch
    bufs = []
    for n, a, b in layer_shapes(n_v, n_f, cfg, head=False):
        h = torch.randn(n, b, device=device)
        x = torch.randn(n, min(a, b), device=device)
        bufs.append((h, torch.empty_like(h), x, torch.empty_like(x)))

    def sweep():
        for h, h2, x, x2 in bufs:
            for _ in range(2):
                h2.copy_(h)
                x2.copy_(x)
            for _ in range(4):
                h.sum()

    for _ in range(2):
        sweep()
    return statistics.median(_timed(sweep, device)[1] for _ in range(repeats))


def run_one(target_faces: int, iters: int, device_name: str, warmup: int = 3, fast: bool = True,
            recompute: bool = False, prompt_release: bool = False) -> dict:
    import torch

    from ddmp.accel.engine import Engine
    from ddmp.accel.process import release_freed_memory_promptly
    from ddmp.config import load_config
    from ddmp.io.meshfile import load, save
    from ddmp.mesh import Transform
    from ddmp.method.networks import NormNet, PosNet
    from ddmp.method.objective import loss_terms, weights
    from ddmp.method.objective import total as total_loss
    from ddmp.method.problem import build_problem

    device = torch.device(device_name)
    cfg = load_config("cad")
    V, F = ring_for(target_faces)
    rec = {"faces": int(F.shape[0]), "vertices": int(V.shape[0]), "threads": torch.get_num_threads(),
           "device": str(device), "fast_path": fast, "low_memory": recompute, "precision": cfg.precision,
           "load_before": os.getloadavg()}
    # the low-memory mode of a fit (recompute: true) also returns freed memory at once; so does the bench
    rec["prompt_release"] = (recompute or prompt_release) and release_freed_memory_promptly()
    stage = {}
    with tempfile.TemporaryDirectory() as tmp:
        save(Path(tmp) / "m.obj", V, F)
        mesh, stage["load"] = _timed(lambda: load(Path(tmp) / "m.obj"), device)
    transform = Transform.fit(mesh.V, mesh.F)
    Vn = transform.apply(mesh.V)
    from ddmp.method.smoothing import smooth
    _, stage["normalize_and_smooth"] = _timed(
        lambda: smooth(Vn, mesh.F, cfg.smoothing, cfg.smoothing_iterations), device)
    from ddmp.method.graphs import face_graph, vertex_graph
    _, stage["graph_build"] = _timed(lambda: (vertex_graph(mesh.F, mesh.n_vertices), face_graph(mesh.F)), device)
    p, stage["prepare_total"] = _timed(lambda: build_problem(Vn, mesh.F, cfg, device), device)

    torch.manual_seed(0)
    posnet, normnet = PosNet().to(device), NormNet().to(device)
    engine = Engine(fast=fast, recompute=recompute)
    z = torch.randn(mesh.n_vertices, cfg.code_dim, device=device)
    opt_p = torch.optim.Adam(posnet.parameters(), lr=cfg.lr_pos)
    opt_n = torch.optim.Adam(normnet.parameters(), lr=cfg.lr_nrm)
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats()

    parts = {k: [] for k in ("posnet_forward", "normnet_forward", "losses", "backward", "optimizer_step", "iteration")}
    for it in range(warmup + iters):
        t_start = time.perf_counter()
        x_out, a = _timed(lambda: p.x_smooth + engine(posnet, z, p.vertex_graph.adj_t), device)
        n_out, b = _timed(lambda: engine(normnet, p.features, p.face_graph.adj_t), device)

        def losses():
            return total_loss(loss_terms(x_out, n_out, p, cfg), weights(cfg, 200))
        loss, c = _timed(losses, device)

        def backward():
            opt_p.zero_grad(set_to_none=True)
            opt_n.zero_grad(set_to_none=True)
            loss.backward()
        _, d = _timed(backward, device)

        def step():
            torch.nn.utils.clip_grad_norm_(normnet.parameters(), cfg.grad_clip_nrm)
            opt_p.step()
            opt_n.step()
        _, e = _timed(step, device)
        total = time.perf_counter() - t_start
        if it >= warmup:
            for key, val in zip(parts, (a, b, c, d, e, total)):
                parts[key].append(val)
    # peak memory of the fit itself, before the floor measurement allocates its own tensors
    rec["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    if device.type == "cuda":
        rec["peak_cuda_mb"] = round(torch.cuda.max_memory_allocated() / 2 ** 20, 1)
    rec["stages_s"] = {k: round(v, 4) for k, v in stage.items()}
    rec["iteration_s"] = {k: round(statistics.median(v), 4) for k, v in parts.items()}
    rec["iterations_timed"] = iters
    repeats = max(5, iters // 2)
    rec["floor_s"] = round(floor_time(mesh.n_vertices, mesh.n_faces, cfg, device, repeats), 4)
    rec["ratio_to_floor"] = round(rec["iteration_s"]["iteration"] / rec["floor_s"], 3)
    # what no rewrite short of fusing into the matrix products can go below (see traffic_floor)
    rec["traffic_floor_s"] = round(traffic_floor(mesh.n_vertices, mesh.n_faces, cfg, device, repeats), 4)
    rec["ratio_bound_unfused"] = round((rec["floor_s"] + rec["traffic_floor_s"]) / rec["floor_s"], 3)
    rec["baselines_s"] = {}
    from ddmp import baselines
    for name in baselines.NAMES:
        _, rec["baselines_s"][name] = _timed(lambda: baselines.get(name)(mesh), device)
        rec["baselines_s"][name] = round(rec["baselines_s"][name], 3)
    rec["load_after"] = os.getloadavg()
    return rec


def table(rows) -> str:
    head = ("faces", "build s", "it s", "posnet", "normnet", "losses", "backward", "step", "floor s", "x floor",
            "traffic s", "bound x", "RSS MB", "thr", "bnf/gnf s", "load before/after")
    from ddmp.io.files import markdown_table
    cells = []
    for r in rows:
        it = r["iteration_s"]
        build = r["stages_s"]["prepare_total"]
        cells.append([
            r["faces"], build, it["iteration"], it["posnet_forward"], it["normnet_forward"], it["losses"],
            it["backward"], it["optimizer_step"], r["floor_s"], r["ratio_to_floor"],
            r.get("traffic_floor_s", ""), r.get("ratio_bound_unfused", ""), r["peak_rss_mb"], r["threads"],
            f"{r['baselines_s']['bnf']}/{r['baselines_s']['gnf']}",
            f"{r['load_before'][0]:.2f}/{r['load_after'][0]:.2f}"])
    return markdown_table(head, cells).rstrip("\n")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--faces", type=int, nargs="+", default=[5000, 20000, 50000])
    ap.add_argument("--iters", type=int, default=20)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--out", default="bench/results/results.json")
    ap.add_argument("--reference-path", action="store_true", help="GCNConv.forward instead of the fast path")
    ap.add_argument("--low-memory", action="store_true", dest="recompute",
                    help="the low-memory mode: activations recomputed, freed memory returned at once")
    ap.add_argument("--prompt-release", action="store_true",
                    help="only return freed memory at once (glibc's mmap threshold fixed), no recomputation")
    ap.add_argument("--one", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    import torch
    torch.set_num_threads(args.threads)
    if args.one:
        print(json.dumps(run_one(args.one, args.iters, args.device, fast=not args.reference_path,
                                 recompute=args.recompute, prompt_release=args.prompt_release)))
        return 0
    rows = []
    for faces in args.faces:
        cmd = [sys.executable, "-m", "bench.bench", "--one", str(faces), "--iters", str(args.iters),
               "--threads", str(args.threads), "--device", args.device] + \
              (["--reference-path"] if args.reference_path else []) + (["--low-memory"] if args.recompute else []) + \
              (["--prompt-release"] if args.prompt_release else [])
        out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
        rows.append(json.loads(out.strip().splitlines()[-1]))
        print(f"{rows[-1]['faces']} faces: {rows[-1]['iteration_s']['iteration']} s/iteration "
              f"({rows[-1]['ratio_to_floor']} x floor)", file=sys.stderr)
    import ddmp
    from ddmp.accel.precision import has_fast_bf16
    from ddmp.runtime import cpu_model
    result = {"machine": {"platform": platform.platform(), "processor": platform.processor(), "cpu": cpu_model(),
                          "cpus": os.cpu_count(), "fast_bf16": has_fast_bf16(args.device), "torch": torch.__version__,
                          "ddmp": ddmp.__version__},
              "date": time.strftime("%Y-%m-%d %H:%M:%S"), "rows": rows}
    out = Path(args.out)
    from ddmp.io.files import write_text_atomic  # a killed run leaves the last result whole; makes the folder
    write_text_atomic(out, json.dumps(result, indent=2) + "\n")
    m = result["machine"]
    # the table beside its JSON, saying where and how it was measured
    write_text_atomic(out.with_suffix(".md"),
        f"`python -m bench.bench {' '.join(argv if argv is not None else sys.argv[1:])}`, {result['date']}, "
        f"{m['cpu'] or m['processor']} ({m['cpus']} CPUs, {m['platform']}, "
        f"{'with' if m['fast_bf16'] else 'without'} fast bf16), torch {m['torch']}, device {args.device}, "
        f"{', '.join(sorted({r['precision'] for r in rows}))}\n\n"
        + table(rows) + "\n")
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
