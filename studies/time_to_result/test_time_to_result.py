"""studies.time_to_result"""
import json

from studies.time_to_result import study as ttr


def test_time_to_result_fits_the_four_presets_of_a_cad_mesh_in_one_run(results, out, data):
    assert ttr.main(["--mesh", "part-lp", "--iters", "2", "--results", str(results), "--out", str(out)]) == 0
    text = (out / "time_to_result.md").read_text()
    assert "not recorded" not in text                          # each fit names its CPU, for a later --collect-only
    rows = [ln.split("|")[1:-1] for ln in text.splitlines() if ln.startswith("| part-lp")]
    assert [r[1].strip() for r in rows] == ["paper", "fast", "quality (cad-hq)", "short (cad-hq-short)"]
    assert [r[2].strip() for r in rows] == ["2"] * 4 and rows[0][3].strip() == "fp32"
    assert [r[5].strip() for r in rows] == ["1.78"] * 4          # the paper's Table 1 DDMP value for part-lp
    runs = (out / "part-lp").iterdir()
    got = {d.name: json.loads((d / "metrics.json").read_text()) for d in runs}
    assert [got[k]["preset"] for k in ("paper", "fast", "quality", "short")] == ["cad", "cad-fast", "cad-hq",
                                                                                "cad-hq-short"]
    assert got["paper"]["output_aad_deg"] != got["quality"]["output_aad_deg"]
    # no data: refused before any fit
    assert ttr.main(["--mesh", "nut", "--results", str(results), "--out", str(out)]) == 2
    assert [p[1] for p in ttr.plans({"preset": "non-cad"})] == ["non-cad", "non-cad-fast", "non-cad-hq"]


def test_time_to_result_only_refits_the_named_presets_and_keeps_the_others(results, out, data):
    where = ["--results", str(results), "--out", str(out)]
    assert ttr.main(["--mesh", "part-lp", "--iters", "2", "--only", "paper", *where]) == 0
    first = json.loads((out / "part-lp" / "paper" / "metrics.json").read_text())
    assert sorted(d.name for d in (out / "part-lp").iterdir()) == ["paper"]
    assert ttr.main(["--mesh", "part-lp", "--iters", "2", "--only", "short", *where]) == 0
    again = json.loads((out / "part-lp" / "paper" / "metrics.json").read_text())
    assert again == first                                      # not refitted
    text = (out / "time_to_result.md").read_text()
    assert [ln.split("|")[2].strip() for ln in text.splitlines() if ln.startswith("| part-lp")] == \
        ["paper", "short (cad-hq-short)"]
    # a run on one mesh keeps the other meshes' finished fits in the table
    other = out / "fandisk" / "fast"
    other.mkdir(parents=True)
    other.joinpath("metrics.json").write_text(json.dumps({**first, "cpu": "elsewhere"}))
    assert ttr.main(["--mesh", "part-lp", "--collect-only", *where]) == 0
    text = (out / "time_to_result.md").read_text()
    assert [ln.split("|")[1].strip() for ln in text.splitlines() if ln.startswith("| ")][1:] == \
        ["fandisk", "part-lp", "part-lp"] and "| elsewhere |" in text
