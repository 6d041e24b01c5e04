import pytest
import torch

# One thread: a second busy process on a 2-core machine makes multi-threaded torch crawl.
torch.set_num_threads(1)


@pytest.fixture
def out(tmp_path):
    """The study's own results folder of a test."""
    return tmp_path / "out"


@pytest.fixture
def quality_curve(tmp_path, monkeypatch):
    """The quality study's results with one made-up fit, fandisk seed 0 (:func:`studies.testing.falling_curve_fit`)."""
    from experiments import rows
    from studies.testing import falling_curve_fit
    monkeypatch.setattr(rows, "QUALITY_FITS", tmp_path / "quality")
    return falling_curve_fit(tmp_path / "quality" / "fandisk" / "cosine-ema-s0")
