"""What the two suites (tests/ and the studies' tests in studies/) share."""
import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import pytest  # noqa: E402


@pytest.fixture
def results(tmp_path):
    """The reproduction's results folder of a test (inputs, runs at the paper's settings, tables)."""
    return tmp_path / "results"


@pytest.fixture
def data(tmp_path, monkeypatch):
    """Procedural ground truths under the paper's mesh names (their inputs are synthesized from
    them), first on the data path: the runners run end to end on any clone, with or without the
    paper's meshes, in seconds."""
    from ddmp import shapes
    from ddmp.io.meshfile import save
    root = tmp_path / "data"
    V, F = shapes.flanged_ring(8)
    for mesh in ("twelve", "part-lp"):
        save(root / mesh / f"{mesh}_gt.obj", V, F)
    monkeypatch.setenv("DDMP_DATA", str(root))
    return root
