"""studies.first_reach"""
from studies.first_reach import study as first_reach


def test_the_first_iteration_at_the_paper_is_read_from_the_curve(tmp_path, quality_curve):
    assert first_reach.main(["--results", str(tmp_path), "--out", str(tmp_path / "out")]) == 0
    # paper 1.93: first at iteration 310 (AAD 1.90), 621 s there
    assert "| fandisk | 1.93 | quality (cad-hq) | 1 | 1000 | 310 | 31 % | 621 | 1.00 |" in \
        (tmp_path / "out" / "first_reach.md").read_text()
