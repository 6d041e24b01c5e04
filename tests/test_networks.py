"""The network registry (ddmp.method.networks) and the seam (ddmp.seam): a variant is one module
and one ``register_network`` call, made here as a researcher's own package would (no edit to ddmp).

The toy variant is an MLP that ignores the graph and hands no block to the seam: it is fitted,
checkpointed and resumed by the same loop in the default and the low-memory (``recompute``) mode.
A subclass of the paper's network that overrides ``forward`` is run by its own ``forward``.
"""
import warnings

import numpy as np
import pytest
import torch
from test_resume import StopAt
from torch import nn

import ddmp
from ddmp import shapes
from ddmp.errors import InputError
from ddmp.method import networks
from ddmp.method.networks import NormNet, register_network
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
def toy():
    register_network("toy", build_toy)          # the one registration
    yield
    networks.unregister_network("toy")


def noisy_part():
    V, F = shapes.flanged_ring(8)
    return gaussian_noise(V, F, 0.3, seed=0), F


@pytest.mark.filterwarnings("ignore:ToyNet runs no block")
@pytest.mark.parametrize("low_memory", [False, True])
def test_a_toy_network_fits_checkpoints_and_resumes(toy, tmp_path, low_memory):
    noisy = noisy_part()
    kw = dict(preset="cad", architecture="toy", iterations=6, recompute=low_memory, memory_check=False)
    with warnings.catch_warnings(record=True) as said:
        warnings.simplefilter("always")
        whole = ddmp.denoise(noisy, **kw)
    # it runs no block through the seam, so the low-memory mode says that it recomputes nothing of it
    bypass = [w for w in said if "runs no block through ddmp.seam.blocks()" in str(w.message)]
    assert len(bypass) == (2 if low_memory else 0), [str(w.message) for w in said]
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
    """Run in two passes, the toy network's step is the default step."""
    noisy = noisy_part()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        runs = [ddmp.denoise(noisy, preset="cad", architecture="toy", iterations=3, recompute=r, memory_check=False)
                for r in (False, True)]
    np.testing.assert_allclose(runs[0].mesh.V, runs[1].mesh.V, rtol=0, atol=1e-5)


def test_an_unknown_network_is_refused_with_the_known_ones(tmp_path, cli):
    with pytest.raises(InputError, match="architecture must be one of gcn, got 'nope'"):
        ddmp.denoise(noisy_part(), preset="cad", architecture="nope", iterations=2)
    from ddmp.io.meshfile import save
    path = save(tmp_path / "m.obj", *noisy_part())
    (tmp_path / "c.yaml").write_text("architecture: nope\n")
    code, out, err = cli("denoise", path, "--config", tmp_path / "c.yaml", "-o", tmp_path / "out")
    assert code == 2 and "architecture must be one of gcn, got 'nope'" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_the_old_field_name_network_still_names_the_architecture():
    with pytest.warns(FutureWarning, match="'network' is now called 'architecture'"):
        assert ddmp.load_config("cad", network="gcn").architecture == "gcn"


def test_a_name_taken_is_refused():
    with pytest.raises(ValueError, match="'gcn' is registered already"):
        register_network("gcn", build_toy)


class Silenced(NormNet):
    """A researcher's variant: the paper's NormNet with its output overridden (here, zeroed)."""

    def forward(self, x, adj_t):
        return super().forward(x, adj_t) * 0


@pytest.mark.parametrize("engine_kw", [{}, {"recompute": True}, {"fused_norm": True}, {"precision": "bf16"}])
def test_the_engine_runs_a_subclass_by_its_own_forward(engine_kw):
    """Every mode of the engine runs the network's own forward: a subclass that overrides it is
    not bypassed (the engine's copy of the forward pass gave the unmodified output here)."""
    from ddmp.accel.engine import Engine
    from ddmp.method.graphs import face_graph
    V, F = shapes.flanged_ring(8)
    adj = face_graph(F).adj_t
    x = torch.randn(F.shape[0], 7, generator=torch.Generator().manual_seed(0))
    torch.manual_seed(0)
    plain, silenced = NormNet(), Silenced()
    silenced.load_state_dict(plain.state_dict())
    engine = Engine(**engine_kw)
    with engine.autocast():
        out, ref = engine(silenced, x, adj), engine(plain, x, adj)
    assert torch.equal(silenced(x, adj), torch.zeros_like(out)) and torch.equal(out, torch.zeros_like(out))
    assert ref.abs().sum() > 0


def test_a_subclass_registered_from_outside_changes_the_fit(tmp_path):
    """Registered from here, the subclass's forward decides the fit: its NormNet normals are those
    of the overridden forward, and the fit's output differs from the paper network's."""
    class Flipped(NormNet):
        def forward(self, x, adj_t):
            return -super().forward(x, adj_t)

    def build(role, in_channels, config):
        net = networks.build_gcn(role, in_channels, config)
        if role == "normnet":
            flipped = Flipped(in_channels, config.widths, config.negative_slope)
            flipped.load_state_dict(net.state_dict())
            return flipped
        return net
    register_network("flipped", build)
    try:
        noisy = noisy_part()
        kw = dict(preset="cad", iterations=3, memory_check=False)
        mine, paper = ddmp.denoise(noisy, architecture="flipped", **kw), ddmp.denoise(noisy, **kw)
    finally:
        networks.unregister_network("flipped")
    assert mine.history[0]["E_pos"] == paper.history[0]["E_pos"]          # PosNet is the paper's
    assert mine.history[0]["E_nrm"] != paper.history[0]["E_nrm"]          # NormNet's forward is the subclass's
    assert not np.array_equal(mine.mesh.V, paper.mesh.V)
