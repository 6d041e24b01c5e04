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
