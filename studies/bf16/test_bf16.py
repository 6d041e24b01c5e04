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
