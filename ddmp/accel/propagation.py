"""Graph propagation ``Y = Â X``: the sparse product at the heart of every GCN layer.

Two implementations of the same arithmetic:

* torch's sparse CSR product (``Â @ X``); it has no bfloat16 kernel, so under bf16 ``X`` is
  converted to float32 and the result back, two extra passes over every propagated activation;
* ``torch.ops.ddmp.csr_spmm`` (``propagation.cpp``), a row-parallel loop compiled on this machine
  on first use (about 20 s with ``c++``, then cached in ``~/.cache/ddmp``, or ``$DDMP_CACHE``). It
  accumulates each row in float32 in the order of ``Â``'s entries, as torch's product does, and
  reads and writes ``X`` in its own dtype (float32 or bfloat16).

:func:`csr_product` uses the compiled kernel where it exists and, for the activation's dtype and
width, gives the same bits as torch's product on a probe (:func:`_probe`, once per process and
width), so switching it on changes no result.
Otherwise, or with ``DDMP_KERNELS=0``, or off the CPU, it is torch's product. The measured gain is
in bench/NOTES.md ("Graph propagation").
"""
from __future__ import annotations

import contextlib
import warnings
from pathlib import Path
from typing import Callable, Optional

import torch

from . import build

SOURCE = Path(__file__).with_name("propagation.cpp")
#: the dtypes of X the kernel reads and writes; any other goes to torch without building it
KERNEL_DTYPES = (torch.float32, torch.bfloat16)
_KERNEL: dict = {}          # "op": the compiled product or None, "why": why not
_SAME: dict = {}            # (dtype, width) -> whether the kernel gives torch's bits there


def torch_product(adj: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """``adj @ x`` by torch, in ``adj``'s dtype (its sparse kernels have no bf16), ``x``'s dtype out."""
    with torch.autocast(device_type=x.device.type, enabled=False):
        return (adj @ x.to(adj.dtype)).to(x.dtype)


def csr_product(adj: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """``adj @ x`` for a sparse CSR ``adj [n, m]`` (float32) and a dense ``x [m, c]`` -> ``[n, c]``
    in ``x``'s dtype; by the compiled kernel where it gives torch's bits for ``x``'s dtype and width
    (see the module's docstring)."""
    # the compiled op has no autograd formula of its own: a product that autograd must see is torch's
    # (ddmp.accel.engine.SymmetricSpMM calls this inside its own forward and backward, where it sees none)
    differentiable = torch.is_grad_enabled() and x.requires_grad
    if x.device.type == "cpu" and x.dim() == 2 and adj.dtype == torch.float32 and adj.layout == torch.sparse_csr \
            and adj.crow_indices().dtype == torch.int64 and x.shape[0] == adj.shape[1] and not differentiable \
            and x.dtype in KERNEL_DTYPES:
        op = compiled()
        if op is not None and _same_bits(op, x.dtype, x.shape[1]):
            return op(adj.crow_indices(), adj.col_indices(), adj.values(), x)
    return torch_product(adj, x)


def compiled() -> Optional[Callable]:
    """``torch.ops.ddmp.csr_spmm`` where it is built (or builds now), else ``None``."""
    if "op" not in _KERNEL:
        why = build.load_once(SOURCE, "propagation kernel", "propagating with torch's sparse product only")
        _KERNEL.update(op=torch.ops.ddmp.csr_spmm if why is None else None, why=why)
    return _KERNEL["op"]


def status() -> str:
    """``compiled`` where the kernel is there (it is used at the widths that pass the probe), else ``torch``."""
    return "compiled" if compiled() is not None else "torch"


@contextlib.contextmanager
def torch_only():
    """Within this block every product is torch's (for comparisons; ``DDMP_KERNELS=0`` does it for a process)."""
    compiled()
    saved, _KERNEL["op"] = _KERNEL["op"], None
    try:
        yield
    finally:
        _KERNEL["op"] = saved


def _same_bits(op: Callable, dtype: torch.dtype, width: int) -> bool:
    """Whether ``op`` gives torch's bits at this dtype and width, probed once per process.

    torch's product (MKL on x86) has its own code for some narrow widths (on the Intel Xeon without AMX:
    multiples of 4 up to 24), with another order of summation; those stay with torch. On the AMD
    EPYC (AVX2) it sums rows of more than 4 entries in another order at every width.

    bf16 needs the float32 probe too: torch's bf16 product is its float32 product rounded, so the
    kernel gives its bits for every input exactly where the float32 sums agree. Where they do not,
    the rounding hides most differences, and a bf16 probe alone passed while 0.1 % of a real
    graph's outputs differed (the AMD EPYC, ``tests/test_propagation.py``).
    """
    key = (dtype, width)
    if key not in _SAME:
        _SAME[key] = dtype in KERNEL_DTYPES and _probe(op, dtype, width) \
            and (dtype == torch.float32 or _same_bits(op, torch.float32, width))
    return _SAME[key]


def _probe(op: Callable, dtype: torch.dtype, width: int) -> bool:
    """``op`` against torch's product on a random graph of 400 nodes with rows of 0 to 12 entries."""
    gen = torch.Generator().manual_seed(width)
    n = 400
    counts = torch.randint(0, 13, (n,), generator=gen)
    rows = torch.repeat_interleave(torch.arange(n), counts)
    cols = torch.randint(0, n, (len(rows),), generator=gen)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")            # torch's "beta" notices about sparse tensors
        adj = torch.sparse_coo_tensor(torch.stack([rows, cols]), torch.rand(len(rows), generator=gen),
                                      (n, n)).coalesce().to_sparse_csr()
    x = torch.randn(n, width, generator=gen).to(dtype)
    return torch.equal(op(adj.crow_indices(), adj.col_indices(), adj.values(), x), torch_product(adj, x))
