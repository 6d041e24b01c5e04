"""Graph propagation ``Â X`` (forward and backward) by each available path, on the face graph.

    python -m bench.propagation [--faces 20000] [--widths 32 256 512] [--threads 1] [--repeats 20]
                                [--dtype fp32|bf16] [--out bench/results/propagation.json]

Paths: ``csr`` (``Â`` as a torch CSR tensor and torch's product, :class:`ddmp.accel.engine.SymmetricSpMM`
under :func:`ddmp.accel.propagation.torch_only`), ``compiled`` (the same with the compiled kernel, the
default where it builds; a width it does not match torch's bits at stays with torch), ``pyg`` (PyG's
message passing on ``edge_index`` with edge weights, its own scatter), ``torch_scatter`` (gather
the neighbour rows, weight them, ``torch_scatter.segment_csr``; only where torch-scatter is
installed, the ``scatter`` extra), and ``index_add`` (gather + ``index_add_``). Each time is the
median of ``--repeats`` calls of forward plus backward with respect to ``X``.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time


def _propagate_class(MessagePassing):
    class Propagate(MessagePassing):
        """PyG's own path: weighted messages ``w_ij x_j``, summed by its scatter."""

        def __init__(self):
            super().__init__(aggr="add")

        def forward(self, x, edge_index, edge_weight):
            return self.propagate(edge_index, x=x, edge_weight=edge_weight)

        def message(self, x_j, edge_weight):
            return edge_weight.view(-1, 1) * x_j
    return Propagate


def paths(adj_t):
    import torch
    from torch_geometric.nn import MessagePassing

    from ddmp.accel import propagation
    from ddmp.accel.engine import SymmetricSpMM

    def torchs(x):
        with propagation.torch_only():
            return SymmetricSpMM.apply(adj_t, x)

    crow, col, val = adj_t.crow_indices(), adj_t.col_indices(), adj_t.values()
    row = torch.repeat_interleave(torch.arange(adj_t.shape[0]), crow[1:] - crow[:-1])
    edge_index = torch.stack([col, row])          # PyG: messages flow source (col) -> target (row)

    pyg = _propagate_class(MessagePassing)()
    out = {"csr": torchs,
           "compiled": lambda x: SymmetricSpMM.apply(adj_t, x),
           "pyg": lambda x: pyg(x, edge_index, val),
           "index_add": lambda x: torch.zeros_like(x).index_add_(0, row, val.to(x.dtype)[:, None] * x[col])}
    try:
        import torch_scatter
        out["torch_scatter"] = lambda x: torch_scatter.segment_csr(val[:, None] * x[col], crow, reduce="sum")
    except ImportError:
        pass
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--faces", type=int, default=20000)
    ap.add_argument("--widths", type=int, nargs="+", default=[32, 256, 512])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--dtype", choices=("fp32", "bf16"), default="fp32")
    ap.add_argument("--out", default="bench/results/propagation.json")
    args = ap.parse_args(argv)
    import torch
    torch.set_num_threads(args.threads)
    from bench.bench import ring_for
    from ddmp.method.graphs import face_graph

    V, F = ring_for(args.faces)
    adj_t = face_graph(F).adj_t
    fns = paths(adj_t)
    dtype = {"fp32": torch.float32, "bf16": torch.bfloat16}[args.dtype]
    from ddmp.runtime import cpu_model
    rec = {"faces": int(F.shape[0]), "threads": args.threads, "repeats": args.repeats, "dtype": args.dtype,
           "cpu": cpu_model(),
           "load_before": os.getloadavg(), "ms": {}}
    for width in args.widths:
        x = torch.randn(F.shape[0], width).to(dtype).requires_grad_()
        g = torch.randn(F.shape[0], width).to(dtype)
        ref = fns["csr"](x).detach()
        for name, fn in fns.items():
            tol = dict(rtol=1e-4, atol=1e-5) if dtype == torch.float32 else dict(rtol=2e-2, atol=2e-2)
            torch.testing.assert_close(fn(x).detach().to(ref.dtype), ref, **tol)   # all compute Â X

            def step():
                x.grad = None
                fn(x).backward(g)
            step()
            times = []
            for _ in range(args.repeats):
                t = time.perf_counter()
                step()
                times.append(time.perf_counter() - t)
            rec["ms"].setdefault(name, {})[width] = round(1e3 * statistics.median(times), 2)
    rec["load_after"] = os.getloadavg()
    names = list(rec["ms"])
    lines = ["| path | " + " | ".join(f"width {w}" for w in args.widths) + " |", "|---|" + "---|" * len(args.widths)]
    lines += [f"| {n} | " + " | ".join(f"{rec['ms'][n][w]} ms" for w in args.widths) + " |" for n in names]
    print("\n".join(lines))
    print(f"{rec['faces']} faces, {args.threads} thread(s), load {rec['load_before']} -> {rec['load_after']}",
          file=sys.stderr)
    with open(args.out, "w") as fh:
        json.dump(rec, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
