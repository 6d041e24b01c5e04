"""studies.stop_rules"""
import json

import pytest
import torch

from ddmp import shapes
from ddmp.noise import gaussian_noise
from ddmp.run.entry import denoise
from studies.stop_rules import study as stop_rules
from studies.stop_rules.statistics import StudyStatistics, turn, windowed_variance


def test_a_fit_records_the_statistics_and_collect_reads_its_curve(results, out, data, monkeypatch):
    monkeypatch.setattr(stop_rules, "FITS", {"choose": {"twelve-n0.3": (3, "twelve", 0.3)}, "confirm": {}})
    assert stop_rules.main(["fit", "--iters", "60", "--results", str(results), "--out", str(out), "--quiet"]) == 0
    fit = out / "twelve-n0.3-it60-s0"
    m = json.loads((fit / "metrics.json").read_text())
    assert m["preset"] == "non-cad-hq" and m["iterations"] == 60 and m["seed"] == 0
    assert "noise_0.3_seed0" in m["input"]                          # the re-noised input, not the row's own
    curve = [json.loads(x) for x in (fit / "curve.jsonl").read_text().splitlines()]
    assert all(k in curve[-1] for k in ("move", "face_turn", "normal_turn", "wmv", "aad_deg", "E_con", "E_nrm"))
    assert stop_rules.main(["fit", "--only", "nope", "--out", str(out)]) == 2
    # collect: a made-up finished fit whose AAD is lowest at 300 and ends 0.3 above it, and whose
    # loss falls by 0.004 per iteration to iteration 500, then stays
    done = out / "twelve-n0.3-s0"
    done.mkdir()

    def aad(i):
        return 5 + (300 - i) / 100 if i < 300 else 5 + 0.3 * (i - 300) / 700
    done.joinpath("curve.jsonl").write_text("".join(
        json.dumps({"iteration": i, "loss": 10 - 0.004 * min(i, 500), "aad_deg": aad(i),
                    "residual_corr": (300 - i) / 1000, **({"wmv": 1 + abs(i - 300) / 100} if i >= 50 else {})})
        + "\n"
        for i in [1, *range(10, 1001, 10)]))
    done.joinpath("metrics.json").write_text(json.dumps({"iterations": 1000, "output_aad_deg": 5.3}))
    line = [x for x in stop_rules.collect(out).splitlines() if x.startswith("| twelve-n0.3 ")][0]
    cells = [c.strip() for c in line.split("|")[1:-1]]
    assert cells[2:4] == ["5.00 at 300", "5.30 at 1000"]
    stopped, at = cells[4].split(" at ")
    assert 500 < int(at) < 1000 and float(stopped) == round(aad(int(at)), 2)     # the plateau stop, replayed
    assert cells[5] == f"{float(stopped) - 5.0:+.2f}" and cells[6] == f"{100 - int(at) // 10} %"
    assert cells[7:10] == ["5.00 at 300", "+0.00", "70 %"]          # the residual is white at 300
    # the windowed variance is lowest at 300 (where the AAD is): with a patience of 5 samples the fit
    # stops at 350 and returns the output of 300, the curve's best, with 65 % of the iterations saved
    records = [json.loads(x) for x in done.joinpath("curve.jsonl").read_text().splitlines()]
    assert stop_rules.replay(records, "wmv", (5,), 100) == (350, 300)
    assert stop_rules.replay(records, "face_turn", (5,), 100) == (1000, 1000)      # not recorded: never stops
    assert stop_rules.judge({"twelve-n0.3": records}, "face_turn", (5,), 100) is None  # and is not judged
    # the residual's correlation reaches 0 at 300 too: stopping there saves 70 %, more than wmv's 65 %
    rule, params = stop_rules.choose({"twelve-n0.3": records}, 100)
    assert rule == "whiteness" and stop_rules.replay(records, rule, params, 100) == (300, 300)
    assert f"**whiteness {', '.join(f'{v:g}' for v in params)}**" in stop_rules.collect(out)


def test_the_fast_preset_fits_into_its_own_folder_and_is_judged_by_the_quality_preset_stop(results, out, data,
                                                                                            monkeypatch):
    monkeypatch.setattr(stop_rules, "FITS", {"choose": {"twelve-n0.3": (3, "twelve", 0.3)}, "confirm": {}})
    assert stop_rules.main(["fit", "--preset", "non-cad-fast", "--iters", "20", "--results", str(results),
                            "--out", str(out), "--quiet"]) == 0
    m = json.loads((out / "non-cad-fast" / "twelve-n0.3-it20-s0" / "metrics.json").read_text())
    assert m["preset"] == "non-cad-fast" and m["iterations"] == 20 and not (out / "twelve-n0.3-it20-s0").exists()
    # a made-up finished fast fit: best at 200, ending 0.2 above; its residual reaches -0.065 at 250
    done = out / "non-cad-fast" / "twelve-n0.3-s0"
    done.mkdir()
    done.joinpath("curve.jsonl").write_text("".join(
        json.dumps({"iteration": i, "loss": 1.0, "aad_deg": 5 + abs(i - 200) / 1250,
                    "residual_corr": (185 - i) / 1000}) + "\n" for i in [1, *range(10, 451, 10)]))
    done.joinpath("metrics.json").write_text(json.dumps({"iterations": 450, "output_aad_deg": 5.2}))
    text = stop_rules.collect(out)
    section = text.split("## The same study with non-cad-fast")[1]
    line = [x for x in section.splitlines() if x.startswith("| twelve-n0.3 ")][0]
    cells = [c.strip() for c in line.split("|")[1:-1]]
    assert cells[2:4] == ["5.00 at 200", "5.20 at 450"]
    assert cells[4:7] == ["5.04 at 250", "+0.04", "44 %"]           # the quality preset's own stop, replayed
    assert "| whiteness 10, -0.065 | +0.04 | -0.16 | 44 % | 1 |" in section


def test_scan_fits_past_the_preset_and_renders_both_points(tmp_path, out, monkeypatch):
    import numpy as np

    from ddmp.io.meshfile import load, save
    from ddmp.noise import gaussian_noise
    from ddmp.run.entry import denoise
    from ddmp.shapes import flanged_ring
    from studies.stop_rules.scan import scan_stop
    V, F = flanged_ring(16)
    scan = tmp_path / "data" / "real" / "angel" / "angel_noise.obj"
    scan.parent.mkdir(parents=True)
    save(scan, gaussian_noise(V, F, 0.3, seed=1), F)
    monkeypatch.setenv("DDMP_DATA", str(tmp_path / "data"))
    assert stop_rules.main(["scan", "--mesh", "angel", "--iters", "130", "--out", str(out), "--quiet"]) == 0
    folder = out / "real" / "angel"
    records = [json.loads(x) for x in (folder / "curve.jsonl").read_text().splitlines()]
    assert records[-1]["iteration"] == 130 and all("residual_corr" in r for r in records if r["iteration"] % 10 == 0)
    stop = scan_stop(records)
    assert 110 <= stop <= 130                          # never inside E_bnf's warm-up (100) and its window
    for png in ("input", "it50", "stop"):
        assert (out / "figures" / f"real_angel_{png}.png").stat().st_size > 1000
    # the kept 50th iteration is the real-scan preset's own 50-iteration fit, bit for bit
    preset = denoise(load(scan), preset="real-scan", seed=0).mesh
    save(tmp_path / "preset.obj", preset.V, preset.F)
    assert np.array_equal(load(folder / "iterations" / "iter_00050.obj").V, load(tmp_path / "preset.obj").V)
    line = [x for x in (out / "stop_rules.md").read_text().splitlines() if x.startswith("| angel ")][0]
    cells = [c.strip() for c in line.split("|")[1:-1]]
    assert cells[1] == str(len(F))
    rho = {r["iteration"]: r["residual_corr"] for r in records if "residual_corr" in r}
    assert cells[2] == f"{rho[50]:+.3f}"


def test_the_quality_preset_stops_by_the_rule_the_committed_fits_choose():
    """non-cad-hq's stop is the setting :func:`choose` picks on the committed choice fits; cad-hq and
    the paper presets stay fixed-length; --no-early-stop gives the fixed length back."""
    import pytest

    from ddmp.config import load_config
    cfg = load_config("non-cad-hq")
    assert cfg.stop_rule != "off" and load_config("non-cad-hq", early_stop=False).stop_rule == "off"
    assert load_config("non-cad-hq", early_stop=True) == cfg              # --early-stop: the preset's own rule
    for fixed in ("cad", "non-cad", "cad-hq", "real-scan"):
        assert load_config(fixed).stop_rule == "off"
    curves = stop_rules.curves_of(stop_rules.OUT, "choose")
    if len(curves) < len(stop_rules.FITS["choose"]):
        pytest.skip("the committed choice fits are not all there")
    chosen = stop_rules.choose(curves, cfg.bnf_warmup)
    assert chosen == (cfg.stop_rule, (cfg.stop_window, cfg.stop_tol))


def test_the_fast_preset_ships_the_quality_preset_stop_where_its_own_fits_show_it_holds():
    """non-cad-fast stops by non-cad-hq's rule, and on the committed fast fits that rule returns
    within the study's margins of each curve's best and of its fixed 450 (it is not chosen on them:
    their curves end too near their best for 30 % to be saved)."""
    import pytest

    from ddmp.config import load_config
    fast, hq = load_config("non-cad-fast"), load_config("non-cad-hq")
    assert (fast.stop_rule, fast.stop_window, fast.stop_tol) == (hq.stop_rule, hq.stop_window, hq.stop_tol)
    assert load_config("non-cad-fast", early_stop=False).stop_rule == "off"
    assert load_config("cad-fast").stop_rule == "off"
    curves = stop_rules.curves_of(stop_rules.OUT, "choose", "non-cad-fast")
    if len(curves) < len(stop_rules.FITS["choose"]):
        pytest.skip("the committed fast fits are not all there")
    j = stop_rules.judge(curves, fast.stop_rule, (fast.stop_window, fast.stop_tol), fast.bnf_warmup)
    assert j["n"] == len(curves) and j["best"] <= stop_rules.WITHIN_BEST and j["fixed"] <= stop_rules.OVER_FIXED


def test_a_held_out_mesh_is_decimated_renoised_and_reported(results, out, data, monkeypatch):
    from ddmp.io.meshfile import load
    from ddmp.metrics import evaluate
    from studies.stop_rules import heldout
    monkeypatch.setattr(heldout, "HELDOUT", {"twelve-60": ("twelve", 0.2)})
    monkeypatch.setattr(heldout, "FACES", 60)          # the test data's twelve has 94
    assert stop_rules.main(["heldout", "--iters", "20", "--out", str(out), "--quiet", "--threads", "1"]) == 0
    noisy, gt = (load(out / "heldout" / "inputs" / f"twelve-60_{k}.obj") for k in ("noise", "gt"))
    assert len(gt.F) == 60 and (noisy.F == gt.F).all() and len(gt.V) == gt.F.max() + 1   # none unreferenced
    # a fit of another length than the preset's has a folder of its own, and a row of its own
    m = json.loads((out / "heldout" / "twelve-60-it20" / "metrics.json").read_text())
    assert m["preset"] == "non-cad-hq" and m["iterations"] == 20 and m["seed"] == 0 and m["n_faces"] == 60
    assert abs(m["input_aad_deg"] - evaluate(noisy.V, noisy.F, gt.V, gt.F)["aad_deg"]) < 1e-6
    table = stop_rules.collect(out).splitlines()
    line = [x for x in table if x.startswith("| twelve-60-it20 ")][0]
    cells = [c.strip() for c in line.split("|")[1:-1]]
    assert cells[1:3] == ["twelve, 60 faces, noise 0.2", f"{m['input_aad_deg']:.2f}"]
    assert cells[4] == f"{m['output_aad_deg']:.2f} at 20"            # the fixed length: its last sample
    assert [x for x in table if x.startswith("| twelve-60 ")][0].split("|")[3].strip() == "not run"
    assert heldout.curves(out) == {}                                 # not the preset-length fit


def test_the_quality_preset_stop_holds_on_the_committed_held_out_fits():
    """On the held-out fits (no rule was chosen on them), non-cad-hq's stop returns within the
    study's margins of each curve's best and of its fixed length."""
    import pytest

    from ddmp.config import load_config
    from studies.stop_rules import heldout
    done = heldout.curves(stop_rules.OUT)
    if len(done) < len(heldout.HELDOUT):
        pytest.skip("the committed held-out fits are not all there")
    cfg = load_config("non-cad-hq")
    j = stop_rules.judge({n: r for n, (_, r) in done.items()}, cfg.stop_rule, (cfg.stop_window, cfg.stop_tol),
                         cfg.bnf_warmup)
    assert j["n"] == len(done) and j["best"] <= stop_rules.WITHIN_BEST and j["fixed"] <= stop_rules.OVER_FIXED


def test_the_quality_preset_stop_holds_on_each_committed_confirm_fit():
    """On every confirm fit committed so far (the 68k-100k-face meshes kept out of the choice; they
    finish one at a time), non-cad-hq's stop returns within the study's margins of that curve's
    best and of its fixed length."""
    import pytest

    from ddmp.config import load_config
    curves = stop_rules.curves_of(stop_rules.OUT, "confirm")
    if not curves:
        pytest.skip("no confirm fit is committed yet")
    cfg = load_config("non-cad-hq")
    for name, records in curves.items():
        j = stop_rules.judge({name: records}, cfg.stop_rule, (cfg.stop_window, cfg.stop_tol), cfg.bnf_warmup)
        assert j["n"] == 1 and j["best"] <= stop_rules.WITHIN_BEST and j["fixed"] <= stop_rules.OVER_FIXED, name


def test_the_windowed_variance_and_the_turn_by_hand():
    # one vertex at x = 0, 1, 2, 3, 4 (edge 1): variance 2 in x, 0 in y and z; a second vertex still
    window = torch.zeros(5, 2, 3)
    window[:, 0, 0] = torch.arange(5.0)
    assert windowed_variance(window, 1.0) == pytest.approx(1.0)      # (2 + 0) / 2 vertices
    assert windowed_variance(window, 2.0) == pytest.approx(0.25)     # in squared mean edge lengths
    a = torch.tensor([[1.0, 0, 0], [0, 1.0, 0]])
    b = torch.tensor([[0, 1.0, 0], [0, 1.0, 0]])
    assert turn(a, b, 10) == pytest.approx((90 + 0) / 2 / 10)


def test_the_hook_adds_the_study_statistics_and_changes_nothing_of_the_fit():
    """face_turn and normal_turn from the second sample on, wmv once 5 samples are there; the
    fit's own records and output are those of the fit without the hook."""
    V, F = shapes.flanged_ring(8)
    noisy = (gaussian_noise(V, F, 0.3, seed=0), F)
    kw = dict(preset="non-cad-hq", iterations=70, precision="fp32", bnf_warmup=5, early_stop=False)
    plain, studied = denoise(noisy, **kw), denoise(noisy, hooks=[StudyStatistics()], **kw)
    samples = [r for r in studied.history if r["iteration"] % 10 == 0]
    assert "normal_turn" not in samples[0] and "face_turn" not in samples[0]
    assert all(k in r for r in samples[1:] for k in ("face_turn", "normal_turn"))
    assert ["wmv" in r for r in samples] == [False] * 4 + [True] * 3
    assert all(r["wmv"] > 0 and r["face_turn"] > 0 for r in samples[4:])
    extra = {"face_turn", "normal_turn", "wmv"}
    assert [{k: v for k, v in r.items() if k not in extra} for r in studied.history] == plain.history
    assert (studied.mesh.V == plain.mesh.V).all()


def test_the_validation_rule_replayed_stops_a_window_past_its_least_sample_and_returns_it():
    from studies.stop_rules.validation import replay
    errors = [9, 8, 7, 6, 5, 4, 4.5, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17]
    records = [{"iteration": 10 * (k + 1), "holdout_error": e, "aad_deg": e} for k, e in enumerate(errors)]
    stop, best = replay(records, 50, warmup=0)
    assert best["iteration"] == 60 and stop == 110
    stop, best = replay(records, 50, warmup=100)          # not before the warm-up's window
    assert best["iteration"] == 60 and stop == 150
    stop, best = replay(records, 500, warmup=0)           # never stops: the last sample, the least one
    assert stop == 200 and best["iteration"] == 60
    # the same rule on the normals' error, where a fit recorded it: its own least sample
    from studies.stop_rules.validation import on_normals
    for r, e in zip(records, errors[5:] + errors[:5]):
        r["holdout_normal_error"] = e
    stop, best = replay(on_normals(records), 50, warmup=0)
    assert best["iteration"] == 10 and stop == 60         # its least is the first sample
    assert records[0]["holdout_error"] == 9               # the records are left as they were


def test_the_plateau_rule_stops_where_the_held_out_error_stops_falling_relative_to_its_own_fall():
    from studies.stop_rules.validation import plateau
    # falls by 1 a sample to 5, then by 0.001 a sample: the fall over 50 iterations (5 samples) is
    # 0.005 against 0.01 of the fall so far (about 0.05) from the 6th sample after the turn on
    errors = [10, 9, 8, 7, 6, 5] + [5 - 0.001 * k for k in range(1, 15)]
    records = [{"iteration": 10 * (k + 1), "holdout_error": e} for k, e in enumerate(errors)]
    stop, best = plateau(records, 50, 0.01)
    assert stop == 110 and best["iteration"] == 110       # the least so far is the stop's own sample
    # the same curve scaled: the level is the curve's own, so the stop does not move
    scaled = [{**r, "holdout_error": 1e-3 * r["holdout_error"]} for r in records]
    assert plateau(scaled, 50, 0.01)[0] == 110
    # a curve that keeps falling by a constant share never stops: the last sample, the least one
    steady = [{"iteration": 10 * (k + 1), "holdout_error": 0.9 ** k} for k in range(20)]
    assert plateau(steady, 50, 0.01) == (200, steady[-1])
    # a rise over the window stops it, returning the least sample before the rise
    bump = records[:6] + [{"iteration": 70, "holdout_error": 5.5}, {"iteration": 80, "holdout_error": 6}]
    assert plateau(bump, 20, 0.01) == (80, records[5])


def test_validation_fits_with_and_without_discs_are_tabulated_on_positions_and_on_normals(results, out, data,
                                                                                         monkeypatch):
    """The validation stage: a fit without a hold-out and one with discs of 2 rings; the disc fit's
    rule is replayed on its positions' error and on its normals' (a second row), each against its
    curve's best, beside the cost against the fit without."""
    from studies.stop_rules import heldout, validation
    monkeypatch.setattr(heldout, "HELDOUT", {"twelve-60": ("twelve", 0.2)})
    monkeypatch.setattr(heldout, "FACES", 60)
    args = ["--iters", "30", "--out", str(out), "--quiet", "--threads", "1"]
    assert stop_rules.main(["validation", "--only", "twelve-60", "--holdout", "0", "0.3", "--holdout-rings", "2",
                            *args]) == 0
    assert (out / "validation" / "twelve-60-h0.3-r2" / "config.yaml").is_file()
    rows = [[c.strip() for c in line.split("|")[1:-1]] for line in validation.table(out).splitlines()[2:]
            if line.startswith("| twelve")]
    held = [r for r in rows if r[2].startswith("0.3")]
    discs = "0.3, discs of 2 rings"
    assert [r[2] for r in held] == [discs, discs + ", scored on the normals inside the discs"]
    assert all("(stop " in r[7] and r[6] != "not run" and r[-1].endswith(")") for r in held)
    # the plateau rule as a length finder: its stop, then the fit without the hold-out to its return
    records = validation.samples(out / "validation" / "twelve-60-h0.3-r2")
    stop, returned = validation.plateau(records, *validation.PLATEAU)
    assert held[0][-1] == f"{stop} + {returned['iteration']} ({1 - (stop + returned['iteration']) / 30:.0%})"


def test_validation_folders_name_their_fraction_seed_and_normals():
    from pathlib import Path

    from studies.stop_rules.validation import folder_of, parse
    for fraction, seed, normals, rings in ((0, 0, "dropped", 0), (0.05, 0, "dropped", 0), (0.025, 3, "dropped", 0),
                                           (0, 12, "dropped", 0), (0.05, 0, "filled", 0), (0.02, 1, "filled", 0),
                                           (0.1, 0, "filled", 2), (0.1, 4, "dropped", 3)):
        folder = folder_of(Path("/r"), "nicolo-15k", fraction, seed, normals, rings)
        assert parse(folder) == ("nicolo-15k", fraction, seed, normals, rings)
    # without a hold-out there is nothing to fill: the one fit without one
    assert folder_of(Path("/r"), "nicolo-15k", 0, 0, "filled") == folder_of(Path("/r"), "nicolo-15k", 0, 0)


def test_correlated_noise_fits_calibrate_and_hold_out_discs(results, out, data, monkeypatch):
    """The scanner-like stage: its input is the held-out mesh's ground truth with correlated noise,
    a fit records the residual's correlation, a hold-out fit of discs records its held-out error,
    and the table sets both beside each other."""
    from ddmp.io.meshfile import load
    from studies.stop_rules import correlated, heldout
    monkeypatch.setattr(heldout, "HELDOUT", {"twelve-60": ("twelve", 0.2)})
    monkeypatch.setattr(heldout, "FACES", 60)
    monkeypatch.setattr(correlated, "CORRELATED", {"twelve-60-c1": ("twelve-60", 0.3, 1)})
    monkeypatch.setattr(correlated, "READ_AT", (10, 20))
    args = ["--iters", "20", "--out", str(out), "--quiet", "--threads", "1"]
    assert stop_rules.main(["correlated", "--holdout", "0", "0.2", "--holdout-rings", "1", "--seeds", "0", "1",
                            *args]) == 0
    noisy, gt = (load(out / "heldout" / "inputs" / f"twelve-60{k}.obj") for k in ("-c1_noise", "_gt"))
    assert (noisy.F == gt.F).all() and not (noisy.V == gt.V).all()
    plain, held = ([json.loads(x) for x in (out / "correlated" / f / "curve.jsonl").read_text().splitlines()]
                   for f in ("twelve-60-c1", "twelve-60-c1-h0.2-r1"))
    sampled = [r for r in plain if r["iteration"] % 10 == 0]
    assert len(sampled) == 2 and all("residual_corr" in r for r in sampled)
    assert not any("holdout_error" in r for r in plain)
    assert [r["iteration"] for r in held if "holdout_error" in r] == [10, 20]
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[1:-1]]
            for line in correlated.table(out).splitlines()[2:]}
    rho = {r["iteration"]: r["residual_corr"] for r in sampled}
    assert rows["twelve-60-c1"][1] == "0.3, 1" and rows["twelve-60-c1"][2:4] == [f"{rho[10]:+.3f}", f"{rho[20]:+.3f}"]
    assert rows["twelve-60-c1"][-3:] == ["", "", ""] and "(stop " in rows["twelve-60-c1-h0.2-r1"][-3]
    # discs of one ring score their centres alone, which share no face: no normals' column
    assert rows["twelve-60-c1-h0.2-r1"][-2] == ""
    # the fit without discs, at the iteration the rule returned: its AAD there against its best
    from studies.stop_rules.validation import samples
    plain_aad = {r["iteration"]: r["aad_deg"] for r in samples(out / "correlated" / "twelve-60-c1") if "aad_deg" in r}
    returned = int(rows["twelve-60-c1-h0.2-r1"][-3].split(" at ")[1].split()[0])
    want = f"{plain_aad[returned]:.2f} ({plain_aad[returned] - min(plain_aad.values()):+.2f})"
    assert rows["twelve-60-c1-h0.2-r1"][-1] == want
    # another seed: its own pair of fits, the disc fit set beside the fit without discs of its seed
    seed1 = {r["iteration"]: r["aad_deg"] for r in samples(out / "correlated" / "twelve-60-c1-s1") if "aad_deg" in r}
    assert seed1 != plain_aad
    returned = int(rows["twelve-60-c1-h0.2-r1-s1"][-3].split(" at ")[1].split()[0])
    gap = seed1[returned] - min(seed1.values())
    assert rows["twelve-60-c1-h0.2-r1-s1"][-1] == f"{seed1[returned]:.2f} ({gap:+.2f})"


def test_a_cad_row_fits_the_given_noisy_input_with_the_cad_preset_and_is_tabulated(results, out, data, monkeypatch):
    """A CAD row (``validation.CAD``) is fitted on the noisy file beside its ground truth, not on a
    decimated copy, with its own preset, whose warm-up its replay reads."""
    from ddmp.io.meshfile import load, save
    from ddmp.metrics import evaluate
    from ddmp.noise import gaussian_noise
    from studies.stop_rules import validation
    gt = load(data / "twelve" / "twelve_gt.obj")
    save(data / "twelve" / "twelve_noise.obj", gaussian_noise(gt.V, gt.F, 0.2, seed=3), gt.F)
    monkeypatch.setattr(validation, "CAD", {"twelve": "cad-hq"})
    args = ["--only", "twelve", "--iters", "30", "--out", str(out), "--quiet", "--threads", "1"]
    assert stop_rules.main(["validation", "--holdout", "0", "0.3", *args]) == 0
    noisy = load(data / "twelve" / "twelve_noise.obj")
    for tag in ("h0", "h0.3"):
        m = json.loads((out / "validation" / f"twelve-{tag}" / "metrics.json").read_text())
        assert m["n_faces"] == len(gt.F) and m["iterations"] == 30
        assert abs(m["input_aad_deg"] - evaluate(noisy.V, noisy.F, gt.V, gt.F)["aad_deg"]) < 1e-6
    assert "base: cad-hq" in (out / "validation" / "configs" / "cad-hq-h0.3.yaml").read_text()
    assert not (out / "heldout" / "inputs").exists()                 # nothing decimated
    rows = [[c.strip() for c in line.split("|")[1:-1]] for line in validation.table(out).splitlines()
            if line.startswith("| twelve ")]
    held = [r for r in rows if r[2] == "0.3"]
    assert len(held) == 1 and "(stop " in held[0][7]
    plain = json.loads((out / "validation" / "twelve-h0" / "metrics.json").read_text())
    assert ["twelve", "0", f"{plain['output_aad_deg']:.2f} at 30", f"{plain['output_aad_deg']:.2f}", "off"] in rows


def test_a_validation_only_mesh_is_made_as_a_held_out_one_but_fitted_only_by_the_validation_stage(results, out,
                                                                                                   data, monkeypatch):
    from ddmp.io.meshfile import load
    from studies.stop_rules import heldout, validation
    monkeypatch.setattr(heldout, "HELDOUT", {})
    monkeypatch.setattr(heldout, "VALIDATION_ONLY", {"twelve-60": ("twelve", 0.2)})
    monkeypatch.setattr(heldout, "FACES", 60)
    monkeypatch.setattr(validation, "CAD", {})
    args = ["--iters", "10", "--out", str(out), "--quiet", "--threads", "1"]
    assert stop_rules.main(["heldout", *args]) == 0 and not (out / "heldout" / "twelve-60-it10").exists()
    assert validation.meshes() == ("twelve-60",)
    assert stop_rules.main(["validation", "--holdout", "0", *args]) == 0
    assert len(load(out / "heldout" / "inputs" / "twelve-60_gt.obj").F) == 60
    m = json.loads((out / "validation" / "twelve-60-h0" / "metrics.json").read_text())
    assert m["n_faces"] == 60 and m["iterations"] == 10
    # the plain fit records what non-cad-hq's whiteness stop reads, so its row replays it (still in
    # E_bnf's warm-up at 10: no stop, the last sample returned)
    row = next(line for line in validation.table(out).splitlines() if line.startswith("| twelve-60 | 0 |"))
    assert row.split("|")[5].strip() == f"{m['output_aad_deg']:.2f} at 10 (+0.00; 0% saved)"


def test_the_plain_rows_own_stop_is_the_whiteness_rule_replayed_over_the_curve(monkeypatch):
    """``own_stop`` against the rule written out: the first sample past warm-up + window where the
    mean neighbour correlation of the window's samples is at most the level, the AAD returned there."""
    from studies.stop_rules import validation
    corr = [0.1, 0.05, 0.0, -0.02, -0.05, -0.08, -0.09, -0.07, -0.1, -0.12]
    aad = [9.0, 8.0, 7.5, 7.2, 7.0, 6.9, 7.05, 7.1, 7.2, 7.3]
    records = [{"iteration": 10 * (k + 1), "residual_corr": c, "aad_deg": a} for k, (c, a) in enumerate(zip(corr, aad))]
    for window, tol, warmup in [(10, -0.065, 20), (20, -0.065, 20), (30, -0.09, 0), (10, -0.5, 0), (20, 0.0, 50)]:
        stop = next((r["iteration"] for k, r in enumerate(records) if r["iteration"] - window >= warmup
                     and k + 1 >= window // 10
                     and sum(x["residual_corr"] for x in records[k + 1 - window // 10:k + 1]) / (window // 10) <= tol),
                    100)
        got = aad[stop // 10 - 1]
        monkeypatch.setattr(validation, "shipped_stop", lambda preset, w=window, t=tol: ("whiteness", (w, t)))
        cell = validation.own_stop(records, "non-cad-hq", warmup)
        assert cell == f"{got:.2f} at {stop} ({got - 6.9:+.2f}; {1 - stop / 100:.0%} saved)", (window, tol, warmup)
    monkeypatch.undo()
    assert validation.own_stop(records, "cad-hq", 100) == "off"
    assert validation.own_stop([{k: v for k, v in r.items() if k != "residual_corr"} for r in records],
                               "non-cad-hq", 100) == ""


def test_a_made_shape_is_decimated_and_noised_like_the_table_meshes(out, monkeypatch):
    """A validation-only mesh whose source is a shape of ``heldout.MADE``, not a file of ../shared."""
    import numpy as np

    from ddmp import shapes
    from ddmp.io.meshfile import load
    from studies.stop_rules import heldout
    monkeypatch.setattr(heldout, "MADE", {"lumpy": lambda: shapes.lumpy_sphere(3)})
    monkeypatch.setattr(heldout, "VALIDATION_ONLY", {"lumpy-600": ("lumpy", 0.2)})
    monkeypatch.setattr(heldout, "FACES", 600)
    noisy, gt = (load(p) for p in heldout.make_input("lumpy-600", out))
    assert len(gt.F) == 600 and (noisy.F == gt.F).all()
    radius = np.linalg.norm(gt.V, axis=1)
    V, _ = shapes.lumpy_sphere(3)
    assert radius.min() >= np.linalg.norm(V, axis=1).min() - 1e-3        # decimated from the made shape
    assert 0 < np.abs(noisy.V - gt.V).max() < 0.5 * radius.min()
