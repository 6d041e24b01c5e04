"""studies.subgraph"""
import json

from studies.subgraph import study as subgraph


def test_small_fits_each_variant_time_boxed_and_collect_tabulates_and_plots_them(results, out, data):
    assert subgraph.main(["small", "--mesh", "twelve", "--preset", "cad", "--budget", "3", "--only", "full",
                          "parts2-own", "--out", str(out), "--results", str(results)]) == 0
    full = json.loads((out / "small" / "twelve" / "full.json").read_text())
    parts = json.loads((out / "small" / "twelve" / "parts2-own.json").read_text())
    assert full["parts"] == 1 and parts["parts"] == 2
    for r in (full, parts):
        walls = [s["wall_s"] for s in r["samples"]]
        assert walls == sorted(walls) and r["samples"][0]["iteration"] == 1 and r["machine"] and r["threads"] == 1
        # stopped by its budget: the last iteration began before it ran out
        assert r["iterations"] >= 1 and all(s["aad_deg"] > 0 for s in r["samples"])
    assert subgraph.main(["collect", "--out", str(out)]) == 0
    table = (out / "small.md").read_text()
    assert "| twelve | full | 1 |" in table and "| twelve | parts2-own | 2 |" in table
    assert (out / "small_twelve.png").stat().st_size > 1000


def test_the_aad_at_a_wall_time_is_the_last_sample_before_it():
    samples = [{"wall_s": 10, "aad_deg": 5.0}, {"wall_s": 20, "aad_deg": 4.0}]
    assert subgraph.at(samples, 5) is None and subgraph.at(samples, 15) == 5.0 and subgraph.at(samples, 20) == 4.0


def test_the_ring_sets_each_choice_of_rows_beside_the_full_fit(monkeypatch):
    monkeypatch.setattr(subgraph, "RING", subgraph.RING[:1] + subgraph.RING[2:5])
    table = subgraph.ring(iterations=2)
    assert "| full fit, 40 iterations |" in table and "| 2 random halves of the nodes |" in table
    assert len([line for line in table.splitlines() if line.startswith("| ")]) == 1 + 4
