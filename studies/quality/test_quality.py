"""studies.quality"""
import json

import pytest

from studies import shared
from studies.quality import study as quality


def _fake_quality(root, mesh, candidate, seed, aad):
    d = root / mesh / f"{candidate}-s{seed}"
    d.mkdir(parents=True)
    (d / "metrics.json").write_text(json.dumps({"output_aad_deg": aad}))


def test_quality_fits_a_candidate_and_judges_the_median_against_the_paper(results, out, data):
    """studies.quality: a candidate's overrides reach the fit; the table judges the median
    of its full-length seeds against the paper's DDMP value (twelve 1.20, sharp-sphere 4.90)."""
    assert quality.main(["select", "--mesh", "twelve", "--candidates", "cosine-ema", "--iters", "2",
                         "--results", str(results), "--out", str(out)]) == 0
    fit = out / "twelve" / "cosine-ema-it2-s0"
    m = json.loads((fit / "metrics.json").read_text())
    assert m["iterations"] == 2 and m["candidate"]["output_ema"] == 0.98
    assert "lr_schedule: cosine" in (fit / "config.yaml").read_text()
    assert not (fit / "checkpoint.pt").exists() and not list(fit.glob("*.obj"))
    # the judgement, on full-length runs written by hand: median 1.20 <= 1.20 is met, 5.00 > 4.90 missed
    for mesh, seed, aad in (("twelve", 0, 1.10), ("twelve", 1, 1.30), ("sharp-sphere", 0, 5.00)):
        d = out / mesh / f"cosine-s{seed}"
        d.mkdir(parents=True)
        (d / "metrics.json").write_text(json.dumps({"output_aad_deg": aad}))
    lines = {ln.split("|")[1].strip(): ln for ln in quality.collect(results, out).splitlines()[2:]}
    assert "1.20 [1.10, 1.30], 2 seeds (met)" in lines["twelve"]
    assert "5.00, 1 seed (missed)" in lines["sharp-sphere"]
    assert "cosine-ema" not in quality.collect(results, out).splitlines()[0]     # the 2-iteration run is left out


def test_the_selection_rule_takes_the_smallest_worst_margin_then_the_mean(out):
    """paper DDMP: sharp-sphere 4.90, twelve 1.20. cosine-0.03 has the best mean but a worse
    worst margin; cosine-ema and cosine-warmup tie on the worst margin (-0.05), the mean decides."""
    fits = {"cosine": (4.70, 1.25), "cosine-0.03": (4.40, 1.30), "cosine-ema": (4.85, 1.15),
            "cosine-warmup": (4.50, 1.15), "cosine-bnf200": (5.00, 1.00)}
    for cand, (sphere, twelve) in fits.items():
        _fake_quality(out, "sharp-sphere", cand, 0, sphere)
        _fake_quality(out, "twelve", cand, 0, twelve)
    _fake_quality(out, "twelve", "ema", 0, 1.0)
    assert shared.choose(out)[0] is None                     # ema has no sharp-sphere fit yet
    _fake_quality(out, "sharp-sphere", "ema", 0, 4.95)
    _fake_quality(out, "sharp-sphere", "cosine", 1, 3.0)      # other seeds do not enter the choice
    name, margins = shared.choose(out)
    assert name == "cosine-warmup"
    assert margins["cosine"] == pytest.approx((0.05, -0.075))
    assert margins["cosine-0.03"] == pytest.approx((0.10, -0.20))


def test_the_quality_presets_are_the_chosen_candidate_on_the_paper_presets():
    """cad-hq / non-cad-hq = cad / non-cad + COMMON + the chosen candidate's overrides, so that the
    candidate's fits in studies/quality/results are the presets' fits; and the committed
    select fits choose that candidate by the rule."""
    from ddmp.config import load_config
    settings = {**shared.COMMON, **shared.CANDIDATES[shared.PRESET_CANDIDATE]}
    stop = ("stop_rule", "stop_window", "stop_tol")     # non-cad-hq's own stop: chosen in studies/stop_rules
    for base, hq in shared.HQ_PRESET.items():
        unstopped = {k: getattr(load_config(base), k) for k in stop}
        assert load_config(hq).replace(preset=base, **unstopped) == load_config(base, **settings)
        assert load_config(hq) != load_config(base).replace(preset=hq)
    if not (quality.OUT / "twelve").is_dir():
        pytest.skip("no committed select fits")
    assert shared.choose(quality.OUT)[0] == shared.PRESET_CANDIDATE
