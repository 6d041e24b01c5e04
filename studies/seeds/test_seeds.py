"""studies.seeds"""
import json

from studies.seeds import study as seeds


def test_seeds_refits_a_row_with_other_seeds_and_noise_draws(results, out, data):
    """studies.seeds: one line per fit; another noise draw is another input, another network
    seed the same input with another fit."""
    assert seeds.main(["--table", "3", "--mesh", "twelve", "--variant", "posnet-nolap", "--seeds", "0", "1",
                       "--noise-seeds", "1", "--iters", "2", "--results", str(results), "--out", str(out)]) == 0
    lines = [json.loads(x) for x in (out / "posnet-nolap_twelve_seeds.jsonl").open()]
    assert [(x["seed"], x["noise_seed"]) for x in lines] == [(0, 0), (1, 0), (0, 1)]
    assert lines[0]["input_aad_deg"] == lines[1]["input_aad_deg"] != lines[2]["input_aad_deg"]
    assert lines[0]["output_aad_deg"] != lines[1]["output_aad_deg"]
    assert all(x["iterations"] == 2 for x in lines)
    # another preset (a fast one) goes to its own file, and the line says which preset ran
    assert seeds.main(["--table", "3", "--mesh", "twelve", "--variant", "posnet-nolap", "--seeds", "1",
                       "--iters", "2", "--preset", "non-cad-fast", "--results", str(results), "--out", str(out)]) == 0
    fast_lines = out / "posnet-nolap_twelve_non-cad-fast_seeds.jsonl"
    (fast,) = [json.loads(x) for x in fast_lines.open()]
    assert fast["preset"] == "non-cad-fast" and lines[1]["preset"] != "non-cad-fast" and fast["iterations"] == 2
    assert seeds.main(["--table", "3", "--mesh", "sharp-sphere", "--variant", "ddmp", "--noise-seeds", "1"]) == 2
