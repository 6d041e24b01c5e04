"""studies.base_shapes"""
import json

import pytest

from experiments import rows as table_rows
from studies.base_shapes import study as base_shapes


def test_base_shapes_scores_each_table4_base_and_the_bnf_grid(results, out, data, capsys):
    """studies.base_shapes: the AAD of each base is the smoother's output scored directly,
    and the BNF grid point at ``ddmp.method.smoothing``'s defaults is the BNF base."""
    from ddmp.method.smoothing import smooth
    from ddmp.metrics import aad
    assert base_shapes.main(["--mesh", "twelve", "--sigma-s", "0.35", "0.6", "--passes", "20",
                             "--updates", "10", "--results", str(results), "--out", str(out)]) == 0
    lines = [json.loads(x) for x in (out / "base_shapes_twelve.jsonl").open()]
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
    assert base_shapes.main(["--mesh", "block", "--results", str(results), "--out", str(out)]) == 2   # not in Table 4
