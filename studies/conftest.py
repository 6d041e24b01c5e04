import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import pytest  # noqa: E402
import torch  # noqa: E402

# One thread: a second busy process on a 2-core machine makes multi-threaded torch crawl.
torch.set_num_threads(1)


@pytest.fixture
def results(tmp_path):
    """The reproduction's results folder of a test (inputs, runs at the paper's settings)."""
    return tmp_path / "results"


@pytest.fixture
def out(tmp_path):
    """The study's own results folder of a test."""
    return tmp_path / "out"


@pytest.fixture
def data(tmp_path, monkeypatch):
    """Procedural ground truths under the paper's mesh names (their inputs are synthesized from
    them), first on the data path: the studies run end to end on any clone, in seconds."""
    from ddmp import shapes
    from ddmp.io.meshfile import save
    root = tmp_path / "data"
    V, F = shapes.flanged_ring(8)
    for mesh in ("twelve", "part-lp"):
        save(root / mesh / f"{mesh}_gt.obj", V, F)
    monkeypatch.setenv("DDMP_DATA", str(root))
    return root
