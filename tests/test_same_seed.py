"""A refactor of the fitting code must not change what a fixed seed gives.

``tests/data/golden.npz`` holds outputs recorded by ``tests/golden.py`` before the fitting loop
was split into prepare / step / hooks. On a CPU with the same vector instruction sets the
outputs must be identical to the bit. On another chip, torch's kernels may sum in another order,
so there they must agree to float32 round-off accumulated over 12 iterations (rtol 1e-4).
"""
import golden
import numpy as np
import pytest

RECORDED = np.load(golden.PATH)


@pytest.mark.parametrize("name", list(golden.CASES))
def test_same_seed_gives_the_recorded_output(name):
    V, losses = golden.fit_case(name)
    want_V, want_loss = RECORDED[f"{name}/V"], RECORDED[f"{name}/loss"]
    if str(RECORDED["cpu"]) == golden.cpu_model():
        assert np.array_equal(losses, want_loss), f"{name}: losses differ from the recorded run"
        assert np.array_equal(V, want_V), f"{name}: max |dV| {np.abs(V - want_V).max():.3g}"
    else:
        np.testing.assert_allclose(losses, want_loss, rtol=1e-4)
        np.testing.assert_allclose(V, want_V, rtol=1e-4, atol=1e-4 * np.abs(want_V).max())
