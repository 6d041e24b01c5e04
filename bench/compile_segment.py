"""torch.compile of a block's batch norm + LeakyReLU against torch's eager operators and the hand-fused one.

    python -m bench.compile_segment [--rows 20000] [--widths 64 512] [--rounds 15]
                                    [--out bench/results/compile_segment_20k.json]

Issue 25 item 3 asks for ``torch.compile`` of the dense segments between two propagations (the
whole-network compile gave nothing: the sparse products break the graph). The part of a segment
that inductor can fuse is ``LeakyReLU(BN(h))`` with batch statistics, forward and backward (the
matrix product beside it goes to the same BLAS call either way), which is what
:func:`ddmp.accel.fused_norm.batch_norm_leaky_relu` does by hand. Timed here on one ``[rows, C]``
activation, forward + backward, the three paths interleaved round by round (medians), one thread,
with ``dynamic=False`` (one compile per shape: a network has 12 block shapes) and ``dynamic=True``
(one compile for all). The first call's time, the compile included, is recorded too.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=20000)
    ap.add_argument("--widths", type=int, nargs="+", default=[64, 512])
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default="bench/results/compile_segment_20k.json")
    args = ap.parse_args(argv)

    import torch
    from torch import nn

    from ddmp.accel.fused_norm import available, batch_norm_leaky_relu
    from ddmp.runtime import cpu_model
    torch.set_num_threads(args.threads)

    def eager(h, w, b, rm, rv):
        return nn.functional.leaky_relu(nn.functional.batch_norm(h, rm, rv, w, b, True, 0.1, 1e-5), 0.01)

    compiled = {"compile": torch.compile(eager, dynamic=False), "compile-dynamic": torch.compile(eager, dynamic=True)}
    rows = []
    for c in args.widths:
        torch.manual_seed(0)
        h0, g = torch.randn(args.rows, c), torch.randn(args.rows, c)
        norm = nn.BatchNorm1d(c)

        def run(kind):
            h = h0.clone().requires_grad_()
            if kind == "fused":
                y = batch_norm_leaky_relu(h, norm, 0.01, True)
            else:
                y = (eager if kind == "eager" else compiled[kind])(h, norm.weight, norm.bias, norm.running_mean,
                                                                  norm.running_var)
            y.backward(g)
            return h.grad
        rec = {"rows": args.rows, "width": c, "threads": args.threads, "cpu": cpu_model(),
               "fused_kernel": available(), "load_before": os.getloadavg()}
        for kind in compiled:
            t = time.perf_counter()
            run(kind)
            rec[f"first_call_s_{kind}"] = round(time.perf_counter() - t, 2)
        ref = run("eager")
        kinds = ("eager", "fused", *compiled)
        rec["max_abs_diff_dh"] = {k: float((run(k) - ref).abs().max()) for k in kinds[1:]}
        times = {k: [] for k in kinds}
        for _ in range(args.rounds):
            for k in kinds:
                t = time.perf_counter()
                run(k)
                times[k].append(time.perf_counter() - t)
        rec["ms_forward_backward"] = {k: round(1e3 * statistics.median(v), 2) for k, v in times.items()}
        rec["load_after"] = os.getloadavg()
        rows.append(rec)
        print(f"[{args.rows}, {c}]: " + ", ".join(f"{k} {v} ms" for k, v in rec["ms_forward_backward"].items())
              + f" (first calls: {rec['first_call_s_compile']} s, {rec['first_call_s_compile-dynamic']} s)",
              file=sys.stderr)
    with open(args.out, "w") as fh:
        json.dump({"command": "python -m bench.compile_segment " + " ".join(argv or sys.argv[1:]), "rows": rows},
                  fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
