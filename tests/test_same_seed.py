"""A refactor of the fitting code must not change what a fixed seed gives.

``tests/data/golden/`` holds, per kind of chip (:func:`golden.chip`), the outputs that
``tests/golden.py`` recorded: the Intel Xeon with AMX before the fitting loop was split into
prepare / step / hooks, the AMD EPYC (AVX2) in session 21 from the code that still gave the Xeon's
numbers on both Xeons, the AMD EPYC with AVX-512 (and AVX512-BF16) in session 35, from the code of
58c6913. On a chip with a recording the outputs must be identical to the bit.

On a chip without one, torch's kernels sum in another order, and these fits are chaotic: on the
AMD EPYC a relative change of 1e-7 in the input moved the loss by 6 % at iteration 6, the same
size as the AMX recording's distance from the AMD one. Only the first two losses (the first
forward pass and the one after a single Adam step) are then comparable, to float32 round-off;
and the fit made twice must give the same bits, which is what a recording would hold it to.
"""
import golden
import numpy as np
import pytest

RECORDINGS = golden.recordings()


def test_there_is_a_recording_and_each_is_named_by_its_chip():
    assert RECORDINGS, f"no recording in {golden.FOLDER}"
    assert golden.chip()
    for chip in RECORDINGS:
        assert golden.path_for(chip).is_file(), chip


@pytest.mark.parametrize("name", list(golden.CASES))
def test_same_seed_gives_the_recorded_output(name):
    V, losses = golden.fit_case(name)
    here = RECORDINGS.get(golden.chip())
    if here is not None:
        assert np.array_equal(losses, here[f"{name}/loss"]), f"{name}: losses differ from this chip's recording"
        assert np.array_equal(V, here[f"{name}/V"]), f"{name}: max |dV| {np.abs(V - here[f'{name}/V']).max():.3g}"
        return
    for chip, rec in RECORDINGS.items():
        np.testing.assert_allclose(losses[:2], rec[f"{name}/loss"][:2], rtol=1e-4, err_msg=chip)
    V_again, losses_again = golden.fit_case(name)
    assert np.array_equal(losses, losses_again) and np.array_equal(V, V_again), f"{name}: not reproducible here"
