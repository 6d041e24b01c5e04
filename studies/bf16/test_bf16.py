"""studies.bf16"""
import json

from studies.bf16 import study as bf16


def test_bf16_table_sets_each_bf16_run_beside_its_fp32_run(results, tmp_path):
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


def test_an_fp32_fit_beside_the_bf16_one_is_its_reference(results, tmp_path):
    """``--fit fp32`` puts an fp32 fit on the bf16 fit's chip into ``out``; it, not the reference run
    of another chip, is the fp32 side, and the table names both chips."""
    out, fast = tmp_path / "bf16", tmp_path / "fast"
    out.mkdir(), fast.mkdir()
    fast.joinpath("fandisk_cad-fast.json").write_text(json.dumps({"output_aad_deg": 1.87, "s_per_iteration": 1.0}))
    bf16.result_path("fandisk", "cad-fast", out).write_text(json.dumps(
        {"output_aad_deg": 1.99, "iterations": 450, "s_per_iteration": 0.7, "cpu": "B"}))
    assert "| 1.87 | 1.99 | +0.120 | no |" in bf16.table(out, results, fast)
    assert bf16.table(out, results, fast).rstrip().endswith("| B | not recorded |")
    bf16.result_path("fandisk", "cad-fast", out, "fp32").write_text(json.dumps(
        {"output_aad_deg": 1.97, "iterations": 450, "s_per_iteration": 1.1, "cpu": "B"}))
    assert "| 1.97 | 1.99 | +0.020 | yes | 1.1 | 0.7 | B | B |" in bf16.table(out, results, fast)


def test_the_seeds_table_pairs_each_seed_fitted_in_both_precisions(tmp_path):
    for seed, fp32, bf16_aad in ((0, 1.88, 1.99), (1, 2.00, 1.95), (2, 1.90, 1.90)):
        for precision, aad in (("fp32", fp32), ("bf16", bf16_aad)):
            bf16.result_path("fandisk", "cad-fast", tmp_path, precision, seed).write_text(
                json.dumps({"output_aad_deg": aad}))
    bf16.result_path("block", "cad-fast", tmp_path, "bf16", 1).write_text(json.dumps({"output_aad_deg": 3.0}))
    lines = bf16.seeds_table(tmp_path).splitlines()[2:]
    assert bf16.result_path("fandisk", "cad-fast", tmp_path, "fp32", 0).name == "fandisk_cad-fast_fp32.json"
    # block's bf16 fit has no fp32 one beside it: no row
    assert lines == ["| fandisk | cad-fast | 0 | 1.88 | 1.99 | +0.110 |",
                     "| fandisk | cad-fast | 1 | 2.00 | 1.95 | -0.050 |",
                     "| fandisk | cad-fast | 2 | 1.90 | 1.90 | +0.000 |",
                     "| fandisk | cad-fast | mean of 3 |  |  | +0.020 |"]
    assert bf16.seeds_table(tmp_path / "none") == ""


def test_the_seeds_are_read_from_the_fits_names(tmp_path):
    for seed in (0, 2, 12):
        bf16.result_path("fandisk", "cad", tmp_path, "fp32", seed).write_text("{}")
    bf16.result_path("fandisk", "cad-fast", tmp_path, "fp32", 1).write_text("{}")   # another preset: not cad's
    assert bf16.seeds_fitted("fandisk", "cad", tmp_path, "fp32") == [0, 2, 12]
    assert bf16.seeds_fitted("fandisk", "cad", tmp_path, "bf16") == []
