"""studies.vertex_update_sweep"""
import json

import pytest

from studies.vertex_update_sweep import study as sweep


def test_the_sweep_reapplies_the_fits_normals_and_its_own_count_is_the_fits_output(results, out, data, capsys):
    assert sweep.main(["--iters", "2", "--results", str(results), "--out", str(out)]) == 0
    got = json.loads((out / "ddmp-nocon_twelve_seed0.json").read_text())
    assert set(got) == {f"{start}-{k}" for start in ("posnet", "noisy") for k in sweep.COUNTS}
    # the row's own count (10) from PosNet's positions is what the fit returned (Eq. 8 is
    # translation- and scale-equivariant, so the input frame gives the fit's result)
    fitted = float(capsys.readouterr().out.split("fit: AAD ")[1].split(" deg")[0])
    assert got["posnet-10"][0] == pytest.approx(fitted, abs=0.01)
    assert got["posnet-10"] != got["posnet-200"]
