"""studies.movement_stop"""
from studies.movement_stop import study as movement_stop
from studies.testing import falling_curve_fit


def test_the_movement_study_reads_its_fits(tmp_path):
    """Made-up twelve and fandisk fits: the output moves 1e-3 edges per iteration to iteration
    500, then 1e-4; the AAD falls by 0.01 from 5.0 to 1.0 at 400."""
    for mesh in ("twelve", "fandisk"):
        falling_curve_fit(tmp_path / "out" / f"{mesh}-s0", moves=True)
    assert movement_stop.main(["collect", "--results", str(tmp_path), "--out", str(tmp_path / "out")]) == 0
    table = (tmp_path / "out" / "movement_stop.md").read_text()
    # tol 1e-3 stops every window at 510, the first sample of 1e-4 (window 200: 19 moves of 1e-3 and one
    # of 1e-4, mean 9.55e-4); a smaller tol stops later (5e-4 with window 200 at 620), so 510 is the most
    # saved; ties go to the smallest tol, then the largest window. The loss rule stops at 730 (early_stop's test).
    assert "window 200, tol 0.001" in table
    assert "| fandisk | confirm | 1.93 | 1000 | 1.00 | 510 | 1.00 | +0.00 | 730 | 1.00 | +0.00 |" in table
