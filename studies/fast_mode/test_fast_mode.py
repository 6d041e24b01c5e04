"""studies.fast_mode"""
import json

from studies.fast_mode import study as fast_mode


def test_fast_mode_table_judges_the_target(results, tmp_path):
    """studies.fast_mode puts each fast run beside the reference and says met only where the
    AAD is within 0.2 deg and the wall time at most half."""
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
