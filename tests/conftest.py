import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import pytest  # noqa: E402
import torch  # noqa: E402

from ddmp import shapes  # noqa: E402
from ddmp.io.meshfile import save  # noqa: E402

# One thread: a second busy process on a 2-core machine makes multi-threaded torch crawl.
torch.set_num_threads(1)


@pytest.fixture
def octa():
    return shapes.octahedron()


@pytest.fixture
def ring():
    return shapes.flanged_ring(32)


@pytest.fixture
def paper_pair():
    """``paper_pair(name) -> (noisy, gt)`` of the paper's own inputs; skips where the data is absent."""
    from ddmp.errors import InputError
    from ddmp.io.data import find_mesh
    from ddmp.io.meshfile import load

    def _pair(name):
        try:
            return load(find_mesh(name, "noise")), load(find_mesh(name, "gt"))
        except InputError as exc:
            pytest.skip(f"paper data not present ({exc})")
    return _pair


@pytest.fixture
def pair(tmp_path):
    """``(noisy, gt)`` files of a 24-segment procedural part, Gaussian noise 0.3 x mean edge, seed 0."""
    from ddmp.noise import gaussian_noise
    V, F = shapes.flanged_ring(24)
    gt = save(tmp_path / "part_gt.obj", V, F)
    noisy = save(tmp_path / "part_noise.obj", gaussian_noise(V, F, 0.3, seed=0), F)
    return noisy, gt


@pytest.fixture
def cli(capsys):
    """``cli(*argv) -> (exit code, stdout, stderr)`` of the ``ddmp`` command, in process."""
    from ddmp.apps.cli import main

    def _run(*argv):
        code = main([str(a) for a in argv])
        out, err = capsys.readouterr()
        return code, out, err
    return _run


pytest_plugins = ["cpu_times"]         # --cpu-times FILE (tests/cpu_times.py; `make test-times`)
