"""The network registry (ddmp.method.networks): a new variant is one module and one registry line.

The toy variant here is an MLP that ignores the graph: it is fitted, checkpointed and resumed by
the same loop, through the engine's path for networks it does not know, in the default and the
low-memory (``recompute``) mode.
"""
import numpy as np
import pytest
import torch
from test_resume import StopAt
from torch import nn

import ddmp
from ddmp import shapes
from ddmp.errors import InputError
from ddmp.method import networks
from ddmp.noise import gaussian_noise


class ToyNet(nn.Module):
    """Per-node MLP with a batch norm (whose running statistics must survive a resume)."""

    def __init__(self, in_channels: int, unit: bool):
        super().__init__()
        self.body = nn.Sequential(nn.Linear(in_channels, 24), nn.BatchNorm1d(24), nn.LeakyReLU(), nn.Linear(24, 3))
        self.unit = unit

    def forward(self, x, adj_t):
        h = self.body(x)
        return nn.functional.normalize(torch.tanh(h), dim=1) if self.unit else h


def build_toy(role, in_channels, config):
    return ToyNet(in_channels, unit=role == "normnet")


@pytest.fixture
def toy(monkeypatch):
    monkeypatch.setitem(networks.NETWORKS, "toy", build_toy)     # the one registry line


def noisy_part():
    V, F = shapes.flanged_ring(8)
    return gaussian_noise(V, F, 0.3, seed=0), F


@pytest.mark.parametrize("low_memory", [False, True])
def test_a_toy_network_fits_checkpoints_and_resumes(toy, tmp_path, low_memory):
    noisy = noisy_part()
    kw = dict(preset="cad", network="toy", iterations=6, recompute=low_memory, memory_check=False)
    whole = ddmp.denoise(noisy, **kw)
    assert all(np.isfinite(h["loss"]) for h in whole.history)
    assert whole.history[-1]["loss"] < whole.history[0]["loss"]
    ckpt = tmp_path / "c.pt"
    with pytest.raises(KeyboardInterrupt):
        ddmp.denoise(noisy, checkpoint=ckpt, checkpoint_every=1, hooks=[StopAt(3)], **kw)
    saved = torch.load(ckpt, weights_only=True)
    # StopAt ran before the checkpoint of iteration 3
    assert "body.1.running_mean" in saved["posnet"] and saved["iteration"] == 2
    resumed = ddmp.denoise(noisy, checkpoint=ckpt, checkpoint_every=1, **kw)
    assert resumed.metrics["resumed_at"] == [2]
    assert [h["loss"] for h in resumed.history] == [h["loss"] for h in whole.history]
    assert np.array_equal(resumed.mesh.V, whole.mesh.V)


def test_the_low_memory_mode_gives_a_toy_network_the_default_modes_gradients(toy):
    """Recomputed as a whole and run in two passes, the toy network's step is the default step."""
    noisy = noisy_part()
    runs = [ddmp.denoise(noisy, preset="cad", network="toy", iterations=3, recompute=r, memory_check=False)
            for r in (False, True)]
    np.testing.assert_allclose(runs[0].mesh.V, runs[1].mesh.V, rtol=0, atol=1e-5)


def test_an_unknown_network_is_refused_with_the_known_ones(tmp_path, cli):
    with pytest.raises(InputError, match="network must be one of gcn, got 'nope'"):
        ddmp.denoise(noisy_part(), preset="cad", network="nope", iterations=2)
    from ddmp.io.meshfile import save
    path = save(tmp_path / "m.obj", *noisy_part())
    (tmp_path / "c.yaml").write_text("network: nope\n")
    code, out, err = cli("denoise", path, "--config", tmp_path / "c.yaml", "-o", tmp_path / "out")
    assert code == 2 and "network must be one of gcn, got 'nope'" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()
