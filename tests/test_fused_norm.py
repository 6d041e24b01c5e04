"""Batch norm + LeakyReLU as one compiled operator (ddmp/accel/fused_norm.cpp) against the formula in
float64 and against torch's two operators."""
import pytest
import torch
from torch import nn

from ddmp import shapes
from ddmp.accel import fused_norm
from ddmp.accel.engine import Engine
from ddmp.method.graphs import vertex_graph
from ddmp.method.networks import PosNet


@pytest.fixture(scope="module", autouse=True)
def kernel():
    if not fused_norm.available():
        pytest.skip(f"the fused kernel is not available here: {fused_norm._KERNEL['why']}")


def norm_with(c: int, seed: int = 0) -> nn.BatchNorm1d:
    gen = torch.Generator().manual_seed(seed)
    norm = nn.BatchNorm1d(c)
    with torch.no_grad():
        norm.weight.copy_(torch.rand(c, generator=gen) + 0.5)
        norm.bias.copy_(torch.rand(c, generator=gen) - 0.5)
    return norm


def slow(h, weight, bias, eps, slope):
    """The formula, column by column, in float64."""
    mean = h.mean(0)
    var = ((h - mean) ** 2).mean(0)
    return nn.functional.leaky_relu((h - mean) / torch.sqrt(var + eps) * weight + bias, slope)


@pytest.mark.parametrize("n,c", [(1, 3), (2, 7), (300, 33), (1000, 64)])
def test_the_operator_is_the_formula_forward_and_backward(n, c):
    if n == 1:      # one row: no variance; the fused path leaves it to torch, which refuses it
        with pytest.raises(ValueError):
            fused_norm.batch_norm_leaky_relu(torch.randn(1, c), norm_with(c))
        return
    gen = torch.Generator().manual_seed(n)
    h = (torch.randn(n, c, generator=gen) * 3 + 1).requires_grad_()
    g = torch.randn(n, c, generator=gen)
    norm = norm_with(c)
    y = fused_norm.batch_norm_leaky_relu(h, norm, 0.2)
    dh, dw, db = torch.autograd.grad(y, (h, norm.weight, norm.bias), g)
    h64, w64, b64 = (t.detach().double().requires_grad_() for t in (h, norm.weight, norm.bias))
    y64 = slow(h64, w64, b64, norm.eps, 0.2)
    want = torch.autograd.grad(y64, (h64, w64, b64), g.double())
    torch.testing.assert_close(y.double(), y64, rtol=1e-5, atol=1e-5)
    for got, ref in zip((dh, dw, db), want):
        torch.testing.assert_close(got.double(), ref, rtol=1e-4, atol=1e-4)


def test_running_statistics_are_updated_as_torchs_batch_norm_does():
    h = torch.randn(500, 16) * 2 + 3
    ours, theirs = norm_with(16), norm_with(16)
    for _ in range(3):
        fused_norm.batch_norm_leaky_relu(h, ours)
        theirs(h)
    assert int(ours.num_batches_tracked) == 3
    torch.testing.assert_close(ours.running_mean, theirs.running_mean)
    torch.testing.assert_close(ours.running_var, theirs.running_var)
    before = ours.running_mean.clone()
    fused_norm.batch_norm_leaky_relu(h, ours, update_stats=False)
    assert torch.equal(ours.running_mean, before) and int(ours.num_batches_tracked) == 3


def test_a_mean_far_from_zero_keeps_its_variance():
    """The column sums are shifted by the first row: a mean of 1000 with unit spread does not cancel."""
    h = torch.randn(4000, 8, generator=torch.Generator().manual_seed(1)) + 1000
    y = fused_norm.batch_norm_leaky_relu(h, norm_with(8), 1.0)          # slope 1: the normalization alone
    ref = slow(h.double(), norm_with(8).weight.double(), norm_with(8).bias.double(), 1e-5, 1.0)
    torch.testing.assert_close(y.double(), ref, rtol=0, atol=2e-3)


def test_bf16_is_torchs_batch_norm_to_bf16_rounding():
    gen = torch.Generator().manual_seed(2)
    h = (torch.randn(800, 32, generator=gen) * 2).bfloat16().requires_grad_()
    g = torch.randn(800, 32, generator=gen).bfloat16()
    y = fused_norm.batch_norm_leaky_relu(h, norm_with(32))
    (dh,) = torch.autograd.grad(y, h, g)
    assert y.dtype == dh.dtype == torch.bfloat16
    h32 = h.detach().float().requires_grad_()
    y32 = nn.functional.leaky_relu(norm_with(32)(h32), 0.01)
    (dh32,) = torch.autograd.grad(y32, h32, g.float())
    torch.testing.assert_close(y.float(), y32, rtol=2 ** -7, atol=2e-2)
    torch.testing.assert_close(dh.float(), dh32, rtol=2 ** -7, atol=2e-2)


def test_the_thread_count_does_not_change_a_bit():
    h = torch.randn(5000, 48, generator=torch.Generator().manual_seed(3)).requires_grad_()
    g = torch.randn(5000, 48)
    threads, out = torch.get_num_threads(), []
    try:
        for t in (1, 2):
            torch.set_num_threads(t)
            norm = norm_with(48)
            y = fused_norm.batch_norm_leaky_relu(h, norm)
            out.append((y, *torch.autograd.grad(y, (h, norm.weight), g)))
    finally:
        torch.set_num_threads(threads)
    assert all(torch.equal(a, b) for a, b in zip(*out))


def test_without_the_kernel_it_is_torchs_operators_to_the_bit(monkeypatch):
    h = torch.randn(300, 16)
    want = nn.functional.leaky_relu(norm_with(16)(h), 0.01)
    monkeypatch.setattr(fused_norm, "_KERNEL", {"ok": False, "why": "test"})
    assert torch.equal(fused_norm.batch_norm_leaky_relu(h, norm_with(16)), want)


def test_a_network_with_it_is_the_network_in_float64_to_float32_rounding():
    """PosNet with the fused blocks against the same weights in float64 (torch's operators), a linear
    loss so that the gradients are well conditioned: the output, and every layer's weight gradient to
    2e-5 of its largest entry (torch's own float32 path is 3e-6 to 5e-6 there)."""
    V, F = shapes.flanged_ring(16)
    adj = vertex_graph(F, V.shape[0]).adj_t
    gen = torch.Generator().manual_seed(4)
    x, t = torch.randn(V.shape[0], 16, generator=gen), torch.randn(V.shape[0], 3, generator=gen)
    torch.manual_seed(0)
    fused = PosNet()
    ref = PosNet().double()
    ref.load_state_dict(fused.state_dict())
    out, want = Engine(fused_norm=True)(fused, x, adj), ref(x.double(), adj.to_dense().double().to_sparse_csr())
    torch.testing.assert_close(out.double(), want, rtol=0, atol=1e-5)
    got = torch.autograd.grad((out * t).sum(), [c.lin.weight for c in fused.convs])
    exact = torch.autograd.grad((want * t.double()).sum(), [c.lin.weight for c in ref.convs])
    for i, (g, e) in enumerate(zip(got, exact)):
        assert (g.double() - e).abs().max() <= 2e-5 * e.abs().max(), f"layer {i}"
    # recomputed in the backward pass (the low-memory mode), the fused blocks give the same gradients to the bit
    again = PosNet()
    again.load_state_dict(fused.state_dict())
    out_again = Engine(fused_norm=True, recompute=True)(again, x, adj)
    recomputed = torch.autograd.grad((out_again * t).sum(), [c.lin.weight for c in again.convs])
    assert all(torch.equal(a, b) for a, b in zip(recomputed, got))


def test_the_command_line_fits_with_it_and_says_so(cli, pair, tmp_path):
    import json
    code, out, err = cli("denoise", pair[0], "-o", tmp_path / "out.obj", "--preset", "cad", "--iters", "3",
                         "--fused-norm", "--quiet")
    assert code == 0, err
    assert "fused_norm: true" in (tmp_path / "out_run" / "config.yaml").read_text()
    assert json.loads((tmp_path / "out_run" / "metrics.json").read_text())["fused_norm"] == "compiled"
