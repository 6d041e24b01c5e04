import json

import pytest

import experiments.run as runner
from experiments import judging
from experiments import rows as table_rows
from experiments.make_configs import paper_rows, variant_of
from experiments.variants import NOT_IMPLEMENTED, TABLES


@pytest.fixture
def results(tmp_path):
    return tmp_path / "results"


@pytest.fixture
def data(tmp_path, monkeypatch):
    """Procedural ground truths under the paper's mesh names (their inputs are synthesized from
    them), first on the data path: the runners run end to end on any clone, with or without the
    paper's meshes, in seconds."""
    from ddmp import shapes
    from ddmp.io.meshfile import save
    root = tmp_path / "data"
    V, F = shapes.flanged_ring(8)
    for mesh in ("twelve", "part-lp"):
        save(root / mesh / f"{mesh}_gt.obj", V, F)
    monkeypatch.setenv("DDMP_DATA", str(root))
    return root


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


def test_fast_mode_table_judges_the_target(results, tmp_path):
    """experiments.fast_mode puts each fast run beside the reference and says met only where the
    AAD is within 0.2 deg and the wall time at most half."""
    import experiments.fast_mode as fast_mode
    out = tmp_path / "fast"
    rows = {c["mesh"]: c for c in fast_mode.fast_rows()}
    assert rows["fandisk"]["fast_preset"] == "cad-fast" and rows["ankylosaurus"]["fast_preset"] == "non-cad-fast"
    assert "nut" not in rows                                  # no data here
    history = [{"iteration": 400, "aad_deg": 2.6}, {"iteration": 500, "aad_deg": 2.4}]
    for mesh, ref_aad, ref_wall, aad, wall in (("fandisk", 2.0, 1000, 2.15, 450),    # met
                                               ("block", 2.0, 1000, 2.25, 450),      # AAD too high
                                               ("part-lp", 2.0, 1000, 1.9, 600)):    # too slow
        d = results / "runs" / mesh / "ddmp"
        d.mkdir(parents=True)
        (d / "metrics.json").write_text(json.dumps({"output_aad_deg": ref_aad, "wall_time_s": ref_wall,
                                                     "s_per_iteration": ref_wall / 1000, "history": history}))
        out.mkdir(exist_ok=True)
        fast_mode.result_path(rows[mesh], out).write_text(json.dumps({"output_aad_deg": aad, "wall_time_s": wall,
                                                                 "iterations": 400, "s_per_iteration": wall / 400}))
    lines = {line.split(" | ")[0].strip("| "): line
             for line in fast_mode.table(list(rows.values()), results, out).splitlines()}
    # the reference's AAD is read at the fast run's own iteration count (400 here)
    assert lines["fandisk"].endswith("| 400 | 2.60 | 2.15 | +0.15 | 1000 | 450 | 0.45 | 1.00 / 1.12 | met |")
    assert lines["block"].endswith("| missed |") and lines["part-lp"].endswith("| missed |")
    assert "not run" in lines["trim-star"]
    # a reference from another device is no yardstick for wall time
    fast_mode.result_path(rows["fandisk"], out).write_text(json.dumps({"output_aad_deg": 2.15, "wall_time_s": 45,
                                                                       "s_per_iteration": 0.09, "device": "cuda"}))
    assert "not comparable" in fast_mode.table([rows["fandisk"]], results, out).splitlines()[-1]


def test_seeds_refits_a_row_with_other_seeds_and_noise_draws(results, data):
    """experiments.seeds: one line per fit; another noise draw is another input, another network
    seed the same input with another fit."""
    import experiments.seeds as seeds
    assert seeds.main(["--table", "3", "--mesh", "twelve", "--variant", "posnet-nolap", "--seeds", "0", "1",
                       "--noise-seeds", "1", "--iters", "2", "--results", str(results)]) == 0
    lines = [json.loads(x) for x in (results / "investigations" / "posnet-nolap_twelve_seeds.jsonl").open()]
    assert [(x["seed"], x["noise_seed"]) for x in lines] == [(0, 0), (1, 0), (0, 1)]
    assert lines[0]["input_aad_deg"] == lines[1]["input_aad_deg"] != lines[2]["input_aad_deg"]
    assert lines[0]["output_aad_deg"] != lines[1]["output_aad_deg"]
    assert all(x["iterations"] == 2 for x in lines)
    # another preset (a fast one) goes to its own file, and the line says which preset ran
    assert seeds.main(["--table", "3", "--mesh", "twelve", "--variant", "posnet-nolap", "--seeds", "1",
                       "--iters", "2", "--preset", "non-cad-fast", "--results", str(results)]) == 0
    fast_lines = results / "investigations" / "posnet-nolap_twelve_non-cad-fast_seeds.jsonl"
    (fast,) = [json.loads(x) for x in fast_lines.open()]
    assert fast["preset"] == "non-cad-fast" and lines[1]["preset"] != "non-cad-fast" and fast["iterations"] == 2
    assert seeds.main(["--table", "3", "--mesh", "sharp-sphere", "--variant", "ddmp", "--noise-seeds", "1"]) == 2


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


def test_check_judges_the_median_of_the_seeds(results):
    """A row with other seeds fitted is judged on the median of all its seeds: one unlucky seed
    does not make a miss, and a lucky one does not hide it."""
    fake_run(results, "fandisk", "ddmp", 1.93 + 0.5)                 # seed 0 alone: a miss (+0.3 allowed)
    inv = results / "investigations"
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


def test_bf16_table_sets_each_bf16_run_beside_its_fp32_run(results, tmp_path):
    import experiments.bf16 as bf16
    out, fast = tmp_path / "bf16", tmp_path / "fast"
    out.mkdir(), fast.mkdir()
    ref = results / "runs" / "fandisk" / "ddmp"
    ref.mkdir(parents=True)
    ref.joinpath("metrics.json").write_text(json.dumps({"output_aad_deg": 2.15, "s_per_iteration": 1.5}))
    fast.joinpath("block_cad-fast.json").write_text(json.dumps({"output_aad_deg": 2.90, "s_per_iteration": 1.4}))
    for mesh, preset, aad in (("fandisk", "cad", 2.10), ("block", "cad-fast", 3.00), ("block", "cad", 2.5)):
        bf16.result_path(mesh, preset, out).write_text(json.dumps({"output_aad_deg": aad, "iterations": 9,
                                                                    "s_per_iteration": 1.0, "cpu": "X"}))
    lines = bf16.table(out, results, fast).splitlines()[2:]
    assert len(lines) == 2                                   # block cad has no fp32 run here: left out
    assert "| fandisk | cad | 9 | 2.15 | 2.10 | -0.050 | yes |" in lines[0]
    assert "| block | cad-fast | 9 | 2.90 | 3.00 | +0.100 | no |" in lines[1]


def test_quality_fits_a_candidate_and_judges_the_median_against_the_paper(results, data):
    """experiments.quality: a candidate's overrides reach the fit; the table judges the median
    of its full-length seeds against the paper's DDMP value (twelve 1.20, sharp-sphere 4.90)."""
    import experiments.quality as quality
    assert quality.main(["select", "--mesh", "twelve", "--candidates", "cosine-ema", "--iters", "2",
                         "--results", str(results)]) == 0
    out = results / "quality" / "twelve" / "cosine-ema-it2-s0"
    m = json.loads((out / "metrics.json").read_text())
    assert m["iterations"] == 2 and m["candidate"]["output_ema"] == 0.98
    assert "lr_schedule: cosine" in (out / "config.yaml").read_text()
    assert not (out / "checkpoint.pt").exists() and not list(out.glob("*.obj"))
    # the judgement, on full-length runs written by hand: median 1.20 <= 1.20 is met, 5.00 > 4.90 missed
    for mesh, seed, aad in (("twelve", 0, 1.10), ("twelve", 1, 1.30), ("sharp-sphere", 0, 5.00)):
        d = results / "quality" / mesh / f"cosine-s{seed}"
        d.mkdir(parents=True)
        (d / "metrics.json").write_text(json.dumps({"output_aad_deg": aad}))
    lines = {ln.split("|")[1].strip(): ln for ln in quality.collect(results).splitlines()[2:]}
    assert "1.20 [1.10, 1.30], 2 seeds (met)" in lines["twelve"]
    assert "5.00, 1 seed (missed)" in lines["sharp-sphere"]
    assert "cosine-ema" not in quality.collect(results).splitlines()[0]     # the 2-iteration run is left out


def test_time_to_result_fits_the_four_presets_of_a_cad_mesh_in_one_run(results, data):
    import experiments.time_to_result as ttr
    assert ttr.main(["--mesh", "part-lp", "--iters", "2", "--results", str(results)]) == 0
    text = (results / "time_to_result" / "time_to_result.md").read_text()
    assert "not recorded" not in text                          # each fit names its CPU, for a later --collect-only
    rows = [ln.split("|")[1:-1] for ln in text.splitlines() if ln.startswith("| part-lp")]
    assert [r[1].strip() for r in rows] == ["paper", "fast", "quality (cad-hq)", "short (cad-hq-short)"]
    assert [r[2].strip() for r in rows] == ["2"] * 4 and rows[0][3].strip() == "fp32"
    assert [r[5].strip() for r in rows] == ["1.78"] * 4          # the paper's Table 1 DDMP value for part-lp
    runs = (results / "time_to_result" / "part-lp").iterdir()
    got = {d.name: json.loads((d / "metrics.json").read_text()) for d in runs}
    assert [got[k]["preset"] for k in ("paper", "fast", "quality", "short")] == ["cad", "cad-fast", "cad-hq",
                                                                                "cad-hq-short"]
    assert got["paper"]["output_aad_deg"] != got["quality"]["output_aad_deg"]
    assert ttr.main(["--mesh", "nut", "--results", str(results)]) == 2       # no data: refused before any fit
    assert [p[1] for p in ttr.plans({"preset": "non-cad"})] == ["non-cad", "non-cad-fast", "non-cad-hq"]


def test_time_to_result_only_refits_the_named_presets_and_keeps_the_others(results, data):
    import experiments.time_to_result as ttr
    assert ttr.main(["--mesh", "part-lp", "--iters", "2", "--only", "paper", "--results", str(results)]) == 0
    first = json.loads((results / "time_to_result" / "part-lp" / "paper" / "metrics.json").read_text())
    assert sorted(d.name for d in (results / "time_to_result" / "part-lp").iterdir()) == ["paper"]
    assert ttr.main(["--mesh", "part-lp", "--iters", "2", "--only", "short", "--results", str(results)]) == 0
    again = json.loads((results / "time_to_result" / "part-lp" / "paper" / "metrics.json").read_text())
    assert again == first                                      # not refitted
    text = (results / "time_to_result" / "time_to_result.md").read_text()
    assert [ln.split("|")[2].strip() for ln in text.splitlines() if ln.startswith("| part-lp")] == \
        ["paper", "short (cad-hq-short)"]
    # a run on one mesh keeps the other meshes' finished fits in the table
    other = results / "time_to_result" / "fandisk" / "fast"
    other.mkdir(parents=True)
    other.joinpath("metrics.json").write_text(json.dumps({**first, "cpu": "elsewhere"}))
    assert ttr.main(["--mesh", "part-lp", "--collect-only", "--results", str(results)]) == 0
    text = (results / "time_to_result" / "time_to_result.md").read_text()
    assert [ln.split("|")[1].strip() for ln in text.splitlines() if ln.startswith("| ")][1:] == \
        ["fandisk", "part-lp", "part-lp"] and "| elsewhere |" in text


def _fake_quality(results, mesh, candidate, seed, aad):
    d = results / "quality" / mesh / f"{candidate}-s{seed}"
    d.mkdir(parents=True)
    (d / "metrics.json").write_text(json.dumps({"output_aad_deg": aad}))


def test_the_selection_rule_takes_the_smallest_worst_margin_then_the_mean(results):
    """paper DDMP: sharp-sphere 4.90, twelve 1.20. cosine-0.03 has the best mean but a worse
    worst margin; cosine-ema and cosine-warmup tie on the worst margin (-0.05), the mean decides."""
    fits = {"cosine": (4.70, 1.25), "cosine-0.03": (4.40, 1.30), "cosine-ema": (4.85, 1.15),
            "cosine-warmup": (4.50, 1.15), "cosine-bnf200": (5.00, 1.00)}
    for cand, (sphere, twelve) in fits.items():
        _fake_quality(results, "sharp-sphere", cand, 0, sphere)
        _fake_quality(results, "twelve", cand, 0, twelve)
    _fake_quality(results, "twelve", "ema", 0, 1.0)
    assert judging.choose(results)[0] is None                     # ema has no sharp-sphere fit yet
    _fake_quality(results, "sharp-sphere", "ema", 0, 4.95)
    _fake_quality(results, "sharp-sphere", "cosine", 1, 3.0)      # other seeds do not enter the choice
    name, margins = judging.choose(results)
    assert name == "cosine-warmup"
    assert margins["cosine"] == pytest.approx((0.05, -0.075))
    assert margins["cosine-0.03"] == pytest.approx((0.10, -0.20))


def test_the_quality_preset_column_shows_its_seed_median_on_the_rows_it_was_fitted_on(results, monkeypatch):
    monkeypatch.setattr(table_rows, "PRESET_CANDIDATE", "cosine-warmup")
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


def test_the_quality_presets_are_the_chosen_candidate_on_the_paper_presets():
    """cad-hq / non-cad-hq = cad / non-cad + COMMON + the chosen candidate's overrides, so that the
    candidate's fits in experiments/results/quality are the presets' fits; and the committed
    select fits choose that candidate by the rule."""
    from ddmp.config import load_config
    settings = {**table_rows.COMMON, **table_rows.CANDIDATES[table_rows.PRESET_CANDIDATE]}
    for base, hq in table_rows.HQ_PRESET.items():
        assert load_config(hq).replace(preset=base) == load_config(base, **settings)
        assert load_config(hq) != load_config(base).replace(preset=hq)
    if not (runner.RESULTS / "quality" / "twelve").is_dir():
        pytest.skip("no committed select fits")
    assert judging.choose(runner.RESULTS)[0] == table_rows.PRESET_CANDIDATE


def test_fewest_fits_a_narrow_candidate_and_chooses_the_quickest_that_meets_the_paper(results, data, monkeypatch):
    """experiments.fewest: the candidate's widths, rates and length reach the fit; the choice is the
    least wall time of the two select fits among the candidates at or below the paper on both."""
    import experiments.fewest as fewest
    assert fewest.main(["select", "--mesh", "twelve", "--candidates", "narrow-lr3-it400", "--iters", "2",
                        "--results", str(results)]) == 0
    out = results / "fewest" / "twelve" / "narrow-lr3-it400-it2-s0"
    m = json.loads((out / "metrics.json").read_text())
    assert m["iterations"] == 2 and tuple(m["candidate"]["widths"]) == table_rows.HALF_WIDTHS
    config = (out / "config.yaml").read_text()
    assert "- 16" in config and "lr_pos: 0.03" in config and not (out / "checkpoint.pt").exists()
    assert fewest.choose(results)[0] is None                     # the 2-iteration fit is not a select fit
    assert set(v for v, _ in fewest.judge(results).values()) == {"not run"}
    monkeypatch.setattr(fewest, "FEWEST_PRESET", None)
    assert fewest.main(["confirm", "--results", str(results)]) == 2   # nothing chosen to confirm yet

    def fake(mesh, cand, aad, wall):
        d = results / "fewest" / mesh / f"{cand}-s0"
        d.mkdir(parents=True, exist_ok=True)
        (d / "metrics.json").write_text(json.dumps({"output_aad_deg": aad, "wall_time_s": wall,
                                                    "s_per_iteration": wall / 300, "precision": "fp32"}))
    # paper DDMP: sharp-sphere 4.90, twelve 1.20
    fake("sharp-sphere", "it300", 5.78, 1100)                    # missed: its twelve fit is not needed
    fake("twelve", "narrow-lr3-it400", 1.00, 100)
    assert fewest.judge(results)["it300"] == ("missed", 1100)
    assert fewest.judge(results)["narrow-lr3-it400"] == ("pending", 100)
    assert fewest.choose(results)[0] is None                     # a candidate is half-way
    fake("sharp-sphere", "narrow-lr3-it400", 4.95, 300)          # quickest, but above the paper
    fake("twelve", "narrow-lr2-it500", 1.20, 150)
    fake("sharp-sphere", "narrow-lr2-it500", 4.90, 250)
    fake("twelve", "lr2-it500", 0.90, 200)
    fake("sharp-sphere", "lr2-it500", 4.00, 400)
    name, judged = fewest.choose(results)
    assert name == "narrow-lr2-it500" and judged["lr3-it400"] == ("not run", 0)
    assert judged["narrow-lr3-it400"] == ("missed", 400) and judged["narrow-lr2-it500"] == ("met", 400)
    lines = [ln.split("|")[1:-1] for ln in fewest.collect(results).splitlines()[2:]]
    got = {(c[0].strip(), c[6].strip()): [x.strip() for x in c] for c in lines}
    assert got[("`narrow-lr3-it400`", "sharp-sphere")][9:12] == ["4.95 (missed)", "", "300"]
    assert got[("`narrow-lr2-it500`", "twelve")][1:6] == ["500", "0.02", "0", "half", "0.98"]
    assert got[("`narrow-lr2-it500`", "twelve")][9:] == ["1.20", "", "150", "0.50", "fp32"]
    assert ("`lr3-it400`", "twelve") not in got
    # the quality fit's curve gives the AAD it had after as many iterations
    q = table_rows.quality_dir(table_rows.configs(3, "twelve", "ddmp")[0], table_rows.PRESET_CANDIDATE, 0, results)
    q.mkdir(parents=True)
    (q / "curve.jsonl").write_text("\n".join(json.dumps({"iteration": i, "aad_deg": 3.0 - i / 500})
                                             for i in (400, 500, 600)))
    got = {(c[0].strip(), c[6].strip()): c for c in
           (ln.split("|")[1:-1] for ln in fewest.collect(results).splitlines()[2:])}
    assert got[("`narrow-lr2-it500`", "twelve")][10].strip() == "2.00"


def test_the_short_quality_preset_is_the_chosen_fewest_candidate():
    """cad-hq-short = cad + the chosen candidate's overrides, so that its select and confirm fits in
    experiments/results/fewest are the preset's fits; and the committed fits choose it by the rule."""
    import experiments.fewest as fewest
    from ddmp.config import load_config
    short = table_rows.SHORT_PRESET["cad"]
    assert load_config(short).replace(preset="cad") == load_config("cad", **table_rows.FEWEST[table_rows.FEWEST_PRESET])
    if not (runner.RESULTS / "fewest" / "twelve").is_dir():
        pytest.skip("no committed select fits")
    assert fewest.choose(runner.RESULTS)[0] == table_rows.FEWEST_PRESET


def test_the_fewest_candidate_with_cad_fasts_settings_is_the_cad_fast_preset():
    """So that its select fits are the shipped cad-fast's fits on the selection meshes."""
    from ddmp.config import load_config
    assert load_config("cad-fast").replace(preset="cad") == load_config("cad", **table_rows.FEWEST["fast-it450"])
    assert load_config("cad-fast").replace(preset="cad") != load_config("cad", **table_rows.FEWEST["fast-it350"])


def test_base_shapes_scores_each_table4_base_and_the_bnf_grid(results, data, capsys):
    """experiments.base_shapes: the AAD of each base is the smoother's output scored directly,
    and the BNF grid point at ``ddmp.method.smoothing``'s defaults is the BNF base."""
    import experiments.base_shapes as base_shapes
    from ddmp.method.smoothing import smooth
    from ddmp.metrics import aad
    assert base_shapes.main(["--mesh", "twelve", "--sigma-s", "0.35", "0.6", "--passes", "20",
                             "--updates", "10", "--results", str(results)]) == 0
    lines = [json.loads(x) for x in (results / "investigations" / "base_shapes_twelve.jsonl").open()]
    cfgs = table_rows.configs(4, mesh="twelve")
    methods = base_shapes.bases(cfgs)
    assert methods == {"No smooth": ("none", 30), "BNF": ("bnf", 30), "LS-CW (3 itr.)": ("cotangent", 3),
                       "LS-no-CW (30 itr.)": ("uniform", 30)}
    assert [x["base"] for x in lines] == list(methods) + ["BNF", "BNF"]
    noisy, gt = table_rows.inputs(cfgs[0], results)
    for x, (method, k) in zip(lines, methods.values()):
        assert x["aad_deg"] == pytest.approx(aad(smooth(noisy.V, noisy.F, method, k), gt.V, gt.F), abs=1e-4)
    named = {x["base"]: x["aad_deg"] for x in lines if x["sigma_s"] is None}
    assert named["No smooth"] > named["LS-CW (3 itr.)"]   # smoothing the noisy ring helps
    assert lines[-2]["aad_deg"] == named["BNF"] and lines[-1]["aad_deg"] != named["BNF"]
    assert "twelve LS-CW (3 itr.): AAD" in capsys.readouterr().out
    assert base_shapes.main(["--mesh", "block", "--results", str(results)]) == 2   # not in Table 4


def test_the_threads_column_names_each_part_where_a_resumed_fit_changed_them():
    """The wall time beside it sums the parts, so ``2`` alone would overstate a 1+2-thread fit's speed."""
    from experiments.run import _threads
    assert _threads({"threads": 2}) == "2"
    assert _threads({"threads": 2, "threads_per_part": [2, 2]}) == "2"
    assert _threads({"threads": 2, "threads_per_part": [1, 2, 2]}) == "1+2+2"
    assert _threads({"threads": 2, "threads_per_part": ["not recorded", 2]}) == "?+2"
    assert _threads({}) == ""
