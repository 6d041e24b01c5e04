"""studies.fewest"""
import json

import pytest

from experiments import rows as table_rows
from studies import shared
from studies.fewest import study as fewest


def test_fewest_fits_a_narrow_candidate_and_chooses_the_quickest_that_meets_the_paper(results, out, data,
                                                                                       monkeypatch):
    """studies.fewest: the candidate's widths, rates and length reach the fit; the choice is the
    least wall time of the two select fits among the candidates at or below the paper on both."""
    monkeypatch.setattr(table_rows, "QUALITY_FITS", results / "quality")     # none yet
    assert fewest.main(["select", "--mesh", "twelve", "--candidates", "narrow-lr3-it400", "--iters", "2",
                        "--results", str(results), "--out", str(out)]) == 0
    fit = out / "twelve" / "narrow-lr3-it400-it2-s0"
    m = json.loads((fit / "metrics.json").read_text())
    assert m["iterations"] == 2 and tuple(m["candidate"]["widths"]) == shared.HALF_WIDTHS
    config = (fit / "config.yaml").read_text()
    assert "- 16" in config and "lr_pos: 0.03" in config and not (fit / "checkpoint.pt").exists()
    assert fewest.choose(out)[0] is None                         # the 2-iteration fit is not a select fit
    assert set(v for v, _ in fewest.judge(out).values()) == {"not run"}
    monkeypatch.setattr(fewest, "FEWEST_PRESET", None)
    assert fewest.main(["confirm", "--results", str(results), "--out", str(out)]) == 2   # nothing chosen yet

    def fake(mesh, cand, aad, wall):
        d = out / mesh / f"{cand}-s0"
        d.mkdir(parents=True, exist_ok=True)
        (d / "metrics.json").write_text(json.dumps({"output_aad_deg": aad, "wall_time_s": wall,
                                                    "s_per_iteration": wall / 300, "precision": "fp32"}))
    # paper DDMP: sharp-sphere 4.90, twelve 1.20
    fake("sharp-sphere", "it300", 5.78, 1100)                    # missed: its twelve fit is not needed
    fake("twelve", "narrow-lr3-it400", 1.00, 100)
    assert fewest.judge(out)["it300"] == ("missed", 1100)
    assert fewest.judge(out)["narrow-lr3-it400"] == ("pending", 100)
    assert fewest.choose(out)[0] is None                     # a candidate is half-way
    fake("sharp-sphere", "narrow-lr3-it400", 4.95, 300)          # quickest, but above the paper
    fake("twelve", "narrow-lr2-it500", 1.20, 150)
    fake("sharp-sphere", "narrow-lr2-it500", 4.90, 250)
    fake("twelve", "lr2-it500", 0.90, 200)
    fake("sharp-sphere", "lr2-it500", 4.00, 400)
    name, judged = fewest.choose(out)
    assert name == "narrow-lr2-it500" and judged["lr3-it400"] == ("not run", 0)
    assert judged["narrow-lr3-it400"] == ("missed", 400) and judged["narrow-lr2-it500"] == ("met", 400)
    lines = [ln.split("|")[1:-1] for ln in fewest.collect(out).splitlines()[2:]]
    got = {(c[0].strip(), c[6].strip()): [x.strip() for x in c] for c in lines}
    assert got[("`narrow-lr3-it400`", "sharp-sphere")][9:12] == ["4.95 (missed)", "", "300"]
    assert got[("`narrow-lr2-it500`", "twelve")][1:6] == ["500", "0.02", "0", "half", "0.98"]
    assert got[("`narrow-lr2-it500`", "twelve")][9:] == ["1.20", "", "150", "0.50", "fp32"]
    assert ("`lr3-it400`", "twelve") not in got
    # the quality fit's curve gives the AAD it had after as many iterations
    q = shared.quality_dir(table_rows.configs(3, "twelve", "ddmp")[0], shared.PRESET_CANDIDATE, 0, results / "quality")
    q.mkdir(parents=True)
    (q / "curve.jsonl").write_text("\n".join(json.dumps({"iteration": i, "aad_deg": 3.0 - i / 500})
                                             for i in (400, 500, 600)))
    got = {(c[0].strip(), c[6].strip()): c for c in
           (ln.split("|")[1:-1] for ln in fewest.collect(out).splitlines()[2:])}
    assert got[("`narrow-lr2-it500`", "twelve")][10].strip() == "2.00"


def test_the_short_quality_preset_is_the_chosen_fewest_candidate():
    """cad-hq-short = cad + the chosen candidate's overrides, so that its select and confirm fits in
    studies/fewest/results are the preset's fits; and the committed fits choose it by the rule."""
    from ddmp.config import load_config
    short = shared.SHORT_PRESET["cad"]
    assert load_config(short).replace(preset="cad") == load_config("cad", **shared.FEWEST[shared.FEWEST_PRESET])
    if not (fewest.OUT / "twelve").is_dir():
        pytest.skip("no committed select fits")
    assert fewest.choose(fewest.OUT)[0] == shared.FEWEST_PRESET


def test_the_fewest_candidate_with_cad_fasts_settings_is_the_cad_fast_preset():
    """So that its select fits are the shipped cad-fast's fits on the selection meshes."""
    from ddmp.config import load_config
    assert load_config("cad-fast").replace(preset="cad") == load_config("cad", **shared.FEWEST["fast-it450"])
    assert load_config("cad-fast").replace(preset="cad") != load_config("cad", **shared.FEWEST["fast-it350"])
