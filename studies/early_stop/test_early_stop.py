"""studies.early_stop"""
from studies.early_stop import study as early_stop


def test_the_loss_stop_is_replayed_over_the_curve(tmp_path, quality_curve):
    assert early_stop.main(["--results", str(tmp_path), "--out", str(tmp_path / "out")]) == 0
    # window 200, tol 0.02: at 720 the windows' means are 6.14 and 6.0 (2.3 %), at 730 6.105 and 6.0 (1.7 %)
    assert "| fandisk | cad-hq | 0 | 1.93 | 730 | 27 % | 1.00 | 1.00 | +0.00 |" in \
        (tmp_path / "out" / "early_stop.md").read_text()
