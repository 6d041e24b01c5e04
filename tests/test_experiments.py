import json

import pytest

import experiments.run as runner
from experiments import rows as table_rows
from experiments.make_configs import paper_rows, variant_of
from experiments.variants import NOT_IMPLEMENTED, TABLES


@pytest.mark.parametrize("table", sorted(TABLES))
def test_every_paper_row_has_a_config_or_a_reason(table):
    have = {(c["mesh"], c["variant"]) for c in table_rows.configs(table)}
    for row in paper_rows(table):
        key = (row["model"], variant_of(table, row))
        assert key in have or key[1] in ("Input",) + NOT_IMPLEMENTED.get(table, ()), key


def test_collect_without_runs(results):
    rows = runner.collect(1, results)
    status = {(r["mesh"], r["variant"]): r["status"] for r in rows}
    assert status[("nut", "DDMP")] == "no data"
    assert status[("fandisk", "DNF")] == "not implemented"
    assert status[("fandisk", "DDMP")] == "not run"


def test_the_input_row_scores_the_rows_input_and_a_changed_file_again(results, data, monkeypatch, tmp_path):
    """The Input row is the noisy input (here synthesized: 0.2 x mean edge, seed 0) scored against
    its ground truth; the score is kept for the same files, a changed file is scored again, and a
    kept file that is not JSON of this kind is only a miss."""
    import ddmp.io.data
    import ddmp.metrics
    from ddmp import shapes
    from ddmp.io.meshfile import save
    from ddmp.noise import add_noise
    monkeypatch.setattr(ddmp.io.data, "search_path", lambda: [data])    # not the paper's meshes beside the checkout
    monkeypatch.setenv("DDMP_CACHE", str(tmp_path / "cache"))
    (tmp_path / "cache").mkdir()
    (tmp_path / "cache" / "input_scores.json").write_text('{"x": 1, "y": {"files": 5}}')
    evaluate, calls = ddmp.metrics.evaluate, []
    monkeypatch.setattr(ddmp.metrics, "evaluate", lambda *a: calls.append(1) or evaluate(*a))

    def input_row():
        return [r for r in runner.collect(1, results) if (r["mesh"], r["variant"]) == ("part-lp", "Input")][0]

    def expected(segments):
        V, F = shapes.flanged_ring(segments)
        return evaluate(add_noise(V, F, 0.2, "gaussian", 0), F, V, F)["aad_deg"]
    assert input_row()["status"] == "input" and input_row()["aad_deg"] == pytest.approx(expected(8))
    assert len(calls) == 1                                     # the second collect read it back
    V, F = shapes.flanged_ring(10)
    save(data / "part-lp" / "part-lp_gt.obj", V, F)
    assert input_row()["aad_deg"] == pytest.approx(expected(10)) != pytest.approx(expected(8))
    assert len(calls) == 2
    assert len(json.loads((tmp_path / "cache" / "input_scores.json").read_text())) == 1   # the dead ones dropped
    (tmp_path / "cache" / "input_scores.json").write_text("[1, 2]")
    assert input_row()["aad_deg"] == pytest.approx(expected(10)) and len(calls) == 3


def fake_run(results, mesh, slug, aad, iterations=1000, ahd=0.5e-3):
    d = results / "runs" / mesh / slug
    d.mkdir(parents=True)
    (d / "metrics.json").write_text(json.dumps({
        "output_aad_deg": aad, "output_ahd": ahd, "input_aad_deg": 28.4, "iterations": iterations,
        "wall_time_s": 1.0, "device": "cpu", "commit": "abc"}))


def test_check_tolerances(results, capsys):
    fake_run(results, "fandisk", "ddmp", 1.93 + 0.29)             # exact input: +0.3 allowed
    fake_run(results, "block", "ddmp", 2.90 + 0.31)               # misses
    fake_run(results, "trim-star", "ddmp", 4.71 + 0.55, ahd=2e-3)  # synthesized: +0.6 allowed; AHD flagged
    fake_run(results, "part-lp", "ddmp", 9.0, iterations=50)      # quick run: reported, not checked
    rows = {(r["mesh"], r["variant"]): r for r in runner.collect(1, results)}
    assert rows[("fandisk", "DDMP")]["status"] == "ok"
    assert rows[("block", "DDMP")]["status"] == "miss"
    assert rows[("trim-star", "DDMP")]["status"] == "ok" and rows[("trim-star", "DDMP")]["ahd_flag"] == "AHD high"
    assert rows[("part-lp", "DDMP")]["status"] == "quick run"
    assert runner.main(["--table", "1", "--collect-only", "--check", "--results", str(results)]) == 1
    err = capsys.readouterr().err
    assert "MISS table 1 block / DDMP" in err and "fandisk" not in err
    md = (results / "table1.md").read_text()
    assert "| fandisk | DDMP |" in md and "+0.29" in md


def test_quick_run_end_to_end(results, data):
    assert runner.main(["--table", "3", "--mesh", "twelve", "--variant", "NormNet", "--iters", "2", "--quiet",
                        "--results", str(results), "--precision", "bf16"]) == 0
    m = json.loads((results / "runs" / "twelve" / "normnet-it2" / "metrics.json").read_text())
    assert m["iterations"] == 2 and m["input_kind"] == "synthesized" and m["variant_config"]["networks"] == "normnet"
    assert m["precision"] == "bf16"
    line = [x for x in (results / "table3.md").read_text().splitlines() if x.startswith("| twelve | NormNet |")][0]
    assert "| 2 | bf16 |" in line                              # the row says it ran in bf16


def test_quick_pass_does_not_overwrite_a_full_run(results):
    fake_run(results, "twelve", "normnet", 1.5)
    cfg = [c for c in table_rows.configs(3, "twelve", "NormNet")][0]
    assert table_rows.run_dir(cfg, 2, results).name == "normnet-it2"
    assert table_rows.run_dir(cfg, 1000, results).name == "normnet"
    assert table_rows.finished_run(cfg, results).name == "normnet"


def test_the_committed_row_configs_are_what_make_configs_writes(tmp_path):
    """experiments/configs is generated: regenerating it must change nothing (no hand edits, no
    stale files)."""
    from pathlib import Path

    from experiments.make_configs import main as make_configs
    make_configs(tmp_path)
    committed = Path(runner.__file__).parent / "configs"
    names = sorted(p.relative_to(committed).as_posix() for p in committed.rglob("*.yaml"))
    assert names == sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*.yaml"))
    for name in names:
        assert (tmp_path / name).read_text() == (committed / name).read_text(), name


def test_check_judges_the_median_of_the_seeds(results, monkeypatch):
    """A row with other seeds fitted (studies.seeds) is judged on the median of all its seeds: one
    unlucky seed does not make a miss, and a lucky one does not hide it."""
    fake_run(results, "fandisk", "ddmp", 1.93 + 0.5)                 # seed 0 alone: a miss (+0.3 allowed)
    inv = results / "seeds"
    monkeypatch.setattr(table_rows, "SEED_FITS", inv)
    inv.mkdir(parents=True)
    lines = [{"seed": s, "noise_seed": None, "preset": "cad", "output_aad_deg": a, "iterations": 1000}
             for s, a in ((1, 2.0), (2, 2.1))]
    lines.append({"seed": 3, "noise_seed": None, "preset": "cad-fast", "output_aad_deg": 9.0, "iterations": 450})
    (inv / "ddmp_fandisk_seeds.jsonl").write_text("".join(json.dumps(x) + "\n" for x in lines))
    row = {(r["mesh"], r["variant"]): r for r in runner.collect(1, results)}[("fandisk", "DDMP")]
    assert row["seeds"] == "0 1 2" and row["median_aad_deg"] == pytest.approx(2.1)   # the fast run is left out
    assert row["min_aad_deg"] == pytest.approx(2.0) and row["max_aad_deg"] == pytest.approx(2.43)
    assert row["status"] == "ok"
    runner.write(1, [row], results)
    assert "2.10 (seeds 0 1 2) [2.00, 2.43]" in (results / "table1.md").read_text()


def _fake_quality(results, mesh, candidate, seed, aad):
    d = results / "quality" / mesh / f"{candidate}-s{seed}"
    d.mkdir(parents=True)
    (d / "metrics.json").write_text(json.dumps({"output_aad_deg": aad}))


def test_the_quality_preset_column_shows_its_seed_median_on_the_rows_it_was_fitted_on(results, monkeypatch):
    """The column reads the quality study's fits of the shipped candidate (studies.quality)."""
    monkeypatch.setattr(table_rows, "PRESET_CANDIDATE", "cosine-warmup")
    monkeypatch.setattr(table_rows, "QUALITY_FITS", results / "quality")
    fake_run(results, "twelve", "ddmp", 1.17)
    fake_run(results, "twelve", "smooth-none", 1.50)
    r = [r for r in runner.collect(3, results) if (r["mesh"], r["variant"]) == ("twelve", "DDMP")][0]
    assert r["hq_status"] == "not run" and "hq_median_aad_deg" not in r
    _fake_quality(results, "twelve", "cosine-warmup", 0, 1.10)
    r = [r for r in runner.collect(3, results) if (r["mesh"], r["variant"]) == ("twelve", "DDMP")][0]
    assert r["hq_status"] == "met, 1 seed of 2"                  # the judgement wants seeds 0 and 1
    _fake_quality(results, "twelve", "cosine-warmup", 1, 1.28)
    _fake_quality(results, "twelve", "cosine", 0, 0.5)            # another candidate: not the column
    for table, variant in ((3, "DDMP"), (4, "LS-no-CW (30 itr.)")):
        rows = {r["variant"]: r for r in runner.collect(table, results) if r["mesh"] == "twelve"}
        r = rows[variant]
        assert (r["hq_median_aad_deg"], r["hq_min_aad_deg"], r["hq_max_aad_deg"]) == pytest.approx((1.19, 1.10, 1.28))
        assert r["hq_status"] == "met" and r["hq_seeds"] == "0 1"
    assert "hq_median_aad_deg" not in rows["No smooth"]           # another config: the preset was not fitted there
    md = runner.write(4, runner.collect(4, results), results)[1].read_text()
    assert "1.19 (seeds 0 1) [1.10, 1.28], met" in md
    _fake_quality(results, "twelve", "cosine-warmup", 2, 1.40)    # median 1.28 > 1.20
    r = [r for r in runner.collect(3, results) if (r["mesh"], r["variant"]) == ("twelve", "DDMP")][0]
    assert r["hq_status"] == "missed"


def test_the_threads_column_names_each_part_where_a_resumed_fit_changed_them():
    """The wall time beside it sums the parts, so ``2`` alone would overstate a 1+2-thread fit's speed."""
    from experiments.run import _threads
    assert _threads({"threads": 2}) == "2"
    assert _threads({"threads": 2, "threads_per_part": [2, 2]}) == "2"
    assert _threads({"threads": 2, "threads_per_part": [1, 2, 2]}) == "1+2+2"
    assert _threads({"threads": 2, "threads_per_part": ["not recorded", 2]}) == "?+2"
    assert _threads({}) == ""
