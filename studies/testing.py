"""Made-up fits for the studies' tests (``studies/<name>/test_<name>.py``)."""
import json
from pathlib import Path


def falling_curve_fit(folder: Path, moves: bool = False) -> Path:
    """A finished 1000-iteration fit in ``folder``: the loss falls by 0.01 per iteration to 6.0 at
    iteration 400, then stays; the AAD falls by 0.01 from 5.0 to 1.0 at 400. With ``moves``, the
    output moves 1e-3 mean edge lengths per iteration up to iteration 500, then 1e-4."""
    folder.mkdir(parents=True)
    its = [1] + list(range(10, 1001, 10))
    (folder / "curve.jsonl").write_text("".join(json.dumps(
        {"iteration": i, "loss": max(10 - 0.01 * i, 6.0), "aad_deg": round(max(5 - 0.01 * i, 1.0), 4),
         **({"move": 1e-3 if i <= 500 else 1e-4} if moves and i >= 20 else {})}) + "\n" for i in its))
    (folder / "metrics.json").write_text(json.dumps({"iterations": 1000, "s_per_iteration": 2.0, "setup_time_s": 1.0,
                                                     "output_aad_deg": 1.0, "precision": "fp32", "threads": 1}))
    return folder
