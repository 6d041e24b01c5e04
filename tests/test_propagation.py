"""The compiled propagation kernel (ddmp/accel/propagation.cpp) against the dense formula and torch's product."""
import os
import subprocess
import sys

import pytest
import torch

from ddmp import shapes
from ddmp.accel import propagation
from ddmp.accel.engine import SymmetricSpMM
from ddmp.method.graphs import face_graph, vertex_graph

NETWORK_WIDTHS = (7, 16, 32, 64, 128, 256, 512)     # what the two networks propagate (the narrower side)


@pytest.fixture(scope="module")
def graphs():
    V, F = shapes.flanged_ring(32)
    return {"vertex": vertex_graph(F, V.shape[0]).adj_t, "face": face_graph(F).adj_t}


@pytest.fixture(scope="module")
def op():
    op = propagation.compiled()
    if op is None:
        pytest.skip(f"the kernel is not available here: {propagation._KERNEL['why']}")
    return op


def kernel(op, adj, x):
    return op(adj.crow_indices(), adj.col_indices(), adj.values(), x)


@pytest.mark.parametrize("width", [1, 3, 16, 33, 256])
@pytest.mark.parametrize("name", ["vertex", "face"])
def test_kernel_is_the_dense_product(op, graphs, name, width):
    adj = graphs[name]
    x = torch.randn(adj.shape[0], width, dtype=torch.float64).float()
    dense = adj.to_dense().double() @ x.double()
    torch.testing.assert_close(kernel(op, adj, x).double(), dense, rtol=1e-6, atol=1e-6)
    # bf16 in and out, float32 inside: within one bf16 rounding of the exact product of the rounded input
    xb = x.bfloat16()
    exact = adj.to_dense().double() @ xb.double()
    torch.testing.assert_close(kernel(op, adj, xb).double(), exact.bfloat16().double(), rtol=8e-3, atol=1e-6)


def test_kernel_reads_strided_and_empty_inputs(op, graphs):
    adj = graphs["face"]
    x = torch.randn(64, adj.shape[0]).t()            # not contiguous
    assert torch.equal(kernel(op, adj, x), kernel(op, adj, x.contiguous()))
    assert kernel(op, adj, torch.zeros(adj.shape[0], 0)).shape == (adj.shape[0], 0)


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_csr_product_gives_torchs_bits_at_every_width(graphs, dtype, threads):
    """The guarantee that lets the kernel be on by default: no result changes (where the kernel
    differs at a width, csr_product leaves that width to torch)."""
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        for adj in graphs.values():
            for width in NETWORK_WIDTHS:
                x = torch.randn(adj.shape[0], width).to(dtype)
                assert torch.equal(propagation.csr_product(adj, x), propagation.torch_product(adj, x)), width
    finally:
        torch.set_num_threads(before)


def test_gradient_is_the_same_either_way(graphs):
    adj = graphs["vertex"]
    x = torch.randn(adj.shape[0], 64, requires_grad=True)
    g = torch.randn(adj.shape[0], 64)
    SymmetricSpMM.apply(adj, x).backward(g)
    ours = x.grad.clone()
    x.grad = None
    with propagation.torch_only():
        SymmetricSpMM.apply(adj, x).backward(g)
    assert torch.equal(ours, x.grad)
    torch.testing.assert_close(ours, adj.to_dense().t() @ g)


def test_a_kernel_that_differs_is_not_used(graphs, op, monkeypatch):
    """The probe can fail: a kernel off by one rounding at some width is left out at that width."""
    monkeypatch.setattr(propagation, "_SAME", {})

    def off(crow, col, val, x):
        return op(crow, col, val, x) * (1 + 2 ** -20)
    monkeypatch.setitem(propagation._KERNEL, "op", off)
    adj = graphs["face"]
    x = torch.randn(adj.shape[0], 40)
    assert torch.equal(propagation.csr_product(adj, x), propagation.torch_product(adj, x))
    assert propagation._SAME[(torch.float32, 40)] is False


def _run(code: str, **env) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                          env={**os.environ, **env})


PRODUCT = ("import torch; from ddmp import shapes; from ddmp.accel import propagation; "
           "from ddmp.method.graphs import face_graph;"
           "a = face_graph(shapes.flanged_ring(8)[1]).adj_t; x = torch.randn(a.shape[0], 32);"
           "assert torch.equal(propagation.csr_product(a, x), propagation.torch_product(a, x));"
           "print(propagation.status())")


def test_without_a_compiler_torch_propagates_and_says_why(tmp_path):
    done = _run(PRODUCT, CXX="false", DDMP_CACHE=str(tmp_path))
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "torch"
    assert "propagating with torch's sparse product only: it did not build or load" in done.stderr
    assert not list(tmp_path.glob("*.so*"))           # nothing half-written left in the cache


def test_switched_off_by_the_environment():
    done = _run(PRODUCT, DDMP_KERNELS="0")
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "torch" and "propagating with torch" not in done.stderr


def test_a_product_autograd_must_see_stays_differentiable(graphs):
    adj = graphs["face"]
    x = torch.randn(adj.shape[0], 32, requires_grad=True)
    propagation.csr_product(adj, x).sum().backward()
    torch.testing.assert_close(x.grad, adj.to_dense().sum(0)[:, None].expand(-1, 32))


def test_a_shape_mismatch_is_torchs_error_not_a_stray_read(graphs):
    adj = graphs["face"]
    with pytest.raises(RuntimeError):
        propagation.csr_product(adj, torch.randn(adj.shape[0] - 1, 8))


def test_a_dtype_the_kernel_does_not_handle_neither_builds_nor_probes(graphs, monkeypatch):
    monkeypatch.setattr(propagation, "_KERNEL", {})
    monkeypatch.setattr(propagation, "_SAME", {})
    adj = graphs["face"]
    x = torch.randn(adj.shape[0], 32, dtype=torch.float64)
    torch.testing.assert_close(propagation.csr_product(adj, x), adj.to_dense().double() @ x)
    assert propagation._KERNEL == {} and propagation._SAME == {}
