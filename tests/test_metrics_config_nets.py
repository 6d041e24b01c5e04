import math

import numpy as np
import pytest
import torch

from ddmp import shapes
from ddmp.config import Config, load_config, preset_dict
from ddmp.errors import InputError
from ddmp.method.networks import WIDTHS, NormNet, PosNet
from ddmp.metrics import aad, ahd, evaluate

# --------------------------------------------------------------- metrics


def rot_x(deg):
    a = math.radians(deg)
    return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])


def test_aad_self_is_zero_and_rotation_is_known(ring):
    V, F = ring
    assert aad(V, V, F) == pytest.approx(0.0, abs=1e-6)
    G, FG = shapes.grid(4, 4)          # every normal is +z, so a rotation about x turns each by 30 deg
    assert aad(G @ rot_x(30).T, G, FG) == pytest.approx(30.0)


def test_ahd_self_zero_and_offset_known():
    V, F = shapes.grid(10, 10)
    assert ahd(V, F, V, F) == pytest.approx(0.0, abs=1e-12)
    diag = np.linalg.norm(V.max(0) - V.min(0))
    assert ahd(V + [0, 0, 0.25], F, V, F) == pytest.approx(0.25 / diag, rel=1e-9)


def test_evaluate_refuses_other_connectivity(ring, octa):
    V, F = ring
    with pytest.raises(InputError, match="connectivity differs"):
        evaluate(V, F, *octa)


# --------------------------------------------------------------- config


def test_presets_have_the_paper_values():
    cad, non = load_config("cad"), load_config("non-cad")
    assert (cad.k_pos, cad.k_lap, cad.k_nrm, cad.k_bnf, cad.k_con, cad.bnf_iterations) == (3, 0, 3, 4, 2, 5)
    assert (non.k_pos, non.k_lap, non.k_nrm, non.k_bnf, non.k_con, non.bnf_iterations) == (3, 4, 4, 4, 1, 1)
    assert load_config("real-scan").iterations == 50
    assert (non.lr_pos, non.lr_nrm, non.grad_clip_nrm, non.bnf_warmup, non.iterations) == (0.01, 0.01, 0.8, 100, 1000)
    assert Config() == load_config(None).replace(preset="non-cad")
    # the fast modes keep their base's weights; only the schedule and the length change
    for fast, base, iterations in (("cad-fast", cad, 450), ("non-cad-fast", non, 450)):
        f = load_config(fast)
        assert f.replace(iterations=1000, lr_schedule="constant", lr_final=base.lr_final, preset=base.preset,
                         precision="fp32", stop_rule=base.stop_rule, stop_window=base.stop_window,
                         stop_tol=base.stop_tol) == base
        assert (f.iterations, f.lr_schedule, f.precision) == (iterations, "cosine", "auto")
    # the paper's presets stay in fp32, for reproduction
    assert cad.precision == non.precision == load_config("real-scan").precision == "fp32"


def test_user_yaml_overrides(tmp_path):
    p = tmp_path / "mine.yaml"
    p.write_text("base: cad\nk_con: 5\nsmoothing: cotangent\nsmoothing_iterations: 3\n")
    c = load_config(None, p, iterations=7)
    assert (c.preset, c.k_con, c.k_nrm, c.smoothing, c.iterations) == ("cad", 5, 3.0, "cotangent", 7)
    assert load_config("non-cad", p).k_nrm == 4.0   # an explicit preset wins over the file's


@pytest.mark.parametrize("text,msg", [("k_typo: 1\n", "unknown config field"), ("[1, 2]\n", "mapping"),
                                      ("smoothing: magic\n", "smoothing must be"), ("a: [\n", "not valid YAML"),
                                      ("iterations: -3\n", "iterations must not be negative")])
def test_bad_config_files(tmp_path, text, msg):
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(InputError, match=msg):
        load_config(None, p)


def test_unknown_preset():
    with pytest.raises(InputError, match="unknown preset"):
        preset_dict("fancy")


# --------------------------------------------------------------- networks


# the official implementation's widths, written out (../shared/paper/README.md), not read from ddmp
OFFICIAL_WIDTHS = [32, 64, 128, 256, 256, 512, 512, 256, 256, 128, 64, 32]


def test_architecture_matches_official():
    net = PosNet()
    assert list(WIDTHS) == OFFICIAL_WIDTHS
    assert [c.out_channels for c in net.convs] == OFFICIAL_WIDTHS
    assert [c.in_channels for c in net.convs] == [16] + OFFICIAL_WIDTHS[:-1]
    assert net.convs[0].in_channels == 16 and NormNet().convs[0].in_channels == 7
    assert [m.out_features for m in net.head if isinstance(m, torch.nn.Linear)] == [16, 3]
    assert all(isinstance(n, torch.nn.BatchNorm1d) for n in net.norms)


def test_normnet_outputs_unit_normals(ring):
    from ddmp.method.graphs import face_graph
    V, F = ring
    g = face_graph(F)
    out = NormNet()(torch.randn(F.shape[0], 7), g.adj_t)
    assert out.shape == (F.shape[0], 3)
    torch.testing.assert_close(out.norm(dim=1), torch.ones(F.shape[0]))


@pytest.mark.parametrize("flags,want", [({"avx2", "fma"}, "fp32"), ({"avx2", "avx512f", "avx512_bf16"}, "fp32"),
                                        ({"avx512f", "avx512_bf16", "amx_tile", "amx_bf16"}, "bf16")])
def test_precision_auto_follows_the_chip(monkeypatch, flags, want):
    """``auto`` is bf16 only where the CPU has AMX-BF16: elsewhere bf16 is emulated and slower, or
    (AVX512-BF16 without AMX) faster but not measured to hold the result (``studies/bf16``)."""
    from ddmp import runtime
    from ddmp.accel.precision import resolve_precision
    monkeypatch.setattr(runtime, "cpu_flags", lambda: frozenset(flags))
    assert resolve_precision("auto", "cpu") == want
    assert resolve_precision("fp32", "cpu") == "fp32"      # an explicit choice is kept


def test_denoise_records_what_auto_resolved_to(monkeypatch, ring):
    from ddmp import runtime
    from ddmp.run.entry import denoise
    monkeypatch.setattr(runtime, "cpu_flags", lambda: frozenset({"avx2"}))
    V, F = ring
    m = denoise((V, F), preset="cad", iterations=1, precision="auto", device="cpu").metrics
    assert m["precision"] == "fp32" and m["precision_requested"] == "auto"
    assert "precision_requested" not in denoise((V, F), preset="cad", iterations=1, device="cpu").metrics


def test_the_config_groups_hold_every_field_once_in_the_dataclass_order():
    import dataclasses

    from ddmp.config import GROUPS, Config
    names = [f.name for f in dataclasses.fields(Config)]
    grouped = [n for group in GROUPS.values() for n in group]
    assert grouped == names


def test_the_presets_are_the_files_of_the_presets_folder(tmp_path, monkeypatch):
    """A new preset is one file: the list is read from the folder, not kept beside it."""
    from importlib import resources

    import ddmp.config
    folder = resources.files("ddmp").joinpath("presets")
    assert set(ddmp.config.presets()) == {p.name[:-5] for p in folder.iterdir() if p.name.endswith(".yaml")}
    fake = tmp_path / "ddmp" / "presets"
    fake.mkdir(parents=True)
    (fake / "mine.yaml").write_text("base: cad\niterations: 7\n")
    (fake / "cad.yaml").write_text((folder / "cad.yaml").read_text())
    monkeypatch.setattr(resources, "files", lambda package: tmp_path / "ddmp")
    assert ddmp.config.presets() == ("cad", "mine")
    cfg = ddmp.config.load_config("mine")
    assert cfg.iterations == 7 and cfg.k_lap == 0.0 and cfg.preset == "mine"
