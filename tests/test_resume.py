"""A fit stopped part-way continues from its checkpoint to the same result, bit for bit."""
import json

import numpy as np
import pytest
import torch

from ddmp import Mesh, denoise, runtime, shapes
from ddmp.errors import InputError
from ddmp.noise import gaussian_noise

ITERS, EVERY, STOP = 10, 4, 6          # checkpoints at 4 and 8; the first run dies during step 7


class StopAt:
    """Dies after ``iteration`` steps, as a killed process would (no result written)."""

    def __init__(self, iteration):
        self.iteration = iteration

    def __call__(self, iteration, record, state):
        if iteration == self.iteration:
            raise KeyboardInterrupt


def part(seed=0):
    V, F = shapes.flanged_ring(12)
    return Mesh(gaussian_noise(V, F, 0.3, seed=seed), F, "noisy"), Mesh(V, F, "gt")


# cosine: torch's own schedule must resume where it was; warm-up + EMA: the closed-form schedule and
# the averaged output; bnf_warmup=5 switches E_bnf on after the resume point in every case;
# low_memory: checkpointed blocks and the one-network-at-a-time backward
CASES = {"cosine": {"lr_schedule": "cosine"},
         "warmup-ema": {"lr_schedule": "cosine", "lr_warmup": 6, "output_ema": 0.8},
         "low-memory": {"recompute": True, "saved_precision": "bf16"}}


@pytest.mark.parametrize("case", list(CASES))
def test_a_resumed_fit_is_the_fit_never_stopped(case, tmp_path):
    noisy, gt = part()
    kw = dict(gt=gt, preset="cad", iterations=ITERS, bnf_warmup=5, eval_every=2, **CASES[case])
    whole = denoise(noisy, **kw)
    ckpt = tmp_path / "checkpoint.pt"
    with pytest.raises(KeyboardInterrupt):
        denoise(noisy, checkpoint=ckpt, checkpoint_every=EVERY, hooks=[StopAt(STOP)], log_path=tmp_path / "log.jsonl",
                **kw)
    assert torch.load(ckpt, weights_only=False)["iteration"] == EVERY
    resumed = denoise(noisy, checkpoint=ckpt, checkpoint_every=EVERY, log_path=tmp_path / "log.jsonl", **kw)
    assert np.array_equal(resumed.mesh.V, whole.mesh.V)
    assert resumed.history == whole.history                 # losses and the scored AAD, each step once
    assert resumed.metrics["resumed_at"] == [EVERY] and "resumed_at" not in whole.metrics
    assert resumed.metrics["output_aad_deg"] == whole.metrics["output_aad_deg"]
    # the log holds each step once, though the stopped run had logged steps 5 and 6 past its checkpoint
    logged = [json.loads(line)["iteration"] for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    assert logged == list(range(1, ITERS + 1))
    assert torch.load(ckpt, weights_only=False)["iteration"] == ITERS   # written at the last step too


def test_a_checkpoint_of_a_finished_fit_gives_its_result_without_fitting(tmp_path):
    noisy, _ = part()
    ckpt = tmp_path / "c.pt"
    first = denoise(noisy, preset="cad", iterations=4, checkpoint=ckpt, checkpoint_every=100)
    again = denoise(noisy, preset="cad", iterations=4, checkpoint=ckpt, checkpoint_every=100)
    assert np.array_equal(first.mesh.V, again.mesh.V)
    assert again.metrics["resumed_at"] == [4] and len(again.history) == 4


def test_the_metrics_name_the_machine_of_each_part_of_a_resumed_fit(tmp_path, monkeypatch):
    """Timings are only comparable on one chip, and a stopped fit may go on on another machine."""
    import ddmp.run.provenance
    noisy, _ = part()
    ckpt = tmp_path / "c.pt"
    with pytest.raises(KeyboardInterrupt):
        denoise(noisy, preset="cad", iterations=4, checkpoint=ckpt, checkpoint_every=1, hooks=[StopAt(2)])
    old = torch.load(ckpt, weights_only=False)
    assert old["machines"] == [runtime.machine("cpu")]
    monkeypatch.setattr(ddmp.run.provenance, "machine", lambda device: "another chip [AVX2]")
    resumed = denoise(noisy, preset="cad", iterations=4, checkpoint=ckpt, checkpoint_every=1)
    assert resumed.metrics["machine"] == "another chip [AVX2]"
    assert resumed.metrics["machines"] == [runtime.machine("cpu"), "another chip [AVX2]"]
    assert resumed.metrics["resumed_at"] == [1]      # the stop came in step 2, before its checkpoint
    fresh = denoise(noisy, preset="cad", iterations=2)
    assert fresh.metrics["machine"] == "another chip [AVX2]" and "machines" not in fresh.metrics


def test_the_metrics_name_the_threads_of_each_part_of_a_resumed_fit(tmp_path):
    """A resumed fit's wall time is the sum of its parts, so each part's thread count is kept."""
    noisy, _ = part()
    ckpt = tmp_path / "c.pt"
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        with pytest.raises(KeyboardInterrupt):
            denoise(noisy, preset="cad", iterations=4, checkpoint=ckpt, checkpoint_every=1, hooks=[StopAt(2)])
        assert torch.load(ckpt, weights_only=False)["threads"] == [1]
        torch.set_num_threads(2)
        resumed = denoise(noisy, preset="cad", iterations=4, checkpoint=ckpt, checkpoint_every=1)
        assert resumed.metrics["threads_per_part"] == [1, 2] and resumed.metrics["threads"] == 2
        assert "threads_per_part" not in denoise(noisy, preset="cad", iterations=2).metrics
    finally:
        torch.set_num_threads(before)


def test_a_checkpoint_of_another_config_or_mesh_is_refused(tmp_path):
    noisy, _ = part()
    ckpt = tmp_path / "c.pt"
    denoise(noisy, preset="cad", iterations=3, checkpoint=ckpt, checkpoint_every=1)
    with pytest.raises(InputError, match=r"another config \(seed: 0 -> 1\)"):
        denoise(noisy, preset="cad", iterations=3, seed=1, checkpoint=ckpt)
    with pytest.raises(InputError, match="another mesh"):
        denoise(part(seed=1)[0], preset="cad", iterations=3, checkpoint=ckpt)
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(InputError, match="junk.pt cannot be read"):
        denoise(noisy, preset="cad", iterations=3, checkpoint=tmp_path / "junk.pt")
    torch.save({"weights": torch.zeros(2)}, tmp_path / "other.pt")
    with pytest.raises(InputError, match="other.pt is not a ddmp checkpoint"):
        denoise(noisy, preset="cad", iterations=3, checkpoint=tmp_path / "other.pt")
    with pytest.raises(InputError, match="checkpoint_every must be at least 1"):
        denoise(noisy, preset="cad", iterations=3, checkpoint=tmp_path / "d.pt", checkpoint_every=0)


def test_a_checkpoint_onto_another_smoothed_base_is_refused(tmp_path, monkeypatch):
    """Input and config agree, but the smoothing code that makes PosNet's base from them changed."""
    import ddmp.method.problem
    noisy, _ = part()
    ckpt = tmp_path / "c.pt"
    with pytest.raises(KeyboardInterrupt):
        denoise(noisy, preset="cad", iterations=4, checkpoint=ckpt, checkpoint_every=1, hooks=[StopAt(2)])
    smooth = ddmp.method.problem.smooth
    monkeypatch.setattr(ddmp.method.problem, "smooth", lambda V, F, kind, n: V + 1.01 * (smooth(V, F, kind, n) - V))
    with pytest.raises(InputError, match=r"another smoothed base .*smoothing code changed"):
        denoise(noisy, preset="cad", iterations=4, checkpoint=ckpt)


def test_cli_resumes_a_stopped_fit_and_removes_the_checkpoint(tmp_path, cli, pair):
    noisy, gt = pair
    out = tmp_path / "out"
    # the stopped run, with the settings the command line gives (its default preset, 4 iterations)
    with pytest.raises(KeyboardInterrupt):
        denoise(noisy, iterations=4, checkpoint=out / "checkpoint.pt", checkpoint_every=2, hooks=[StopAt(3)])
    code, _, stderr = cli("denoise", noisy, "--gt", gt, "--iters", 4, "--checkpoint-every", 2, "-o", out, "--quiet")
    assert code == 0 and "resuming from" in stderr
    assert json.loads((out / "metrics.json").read_text())["resumed_at"] == [2]
    assert not (out / "checkpoint.pt").exists()
    code, _, stderr = cli("denoise", noisy, "--checkpoint-every", -1, "-o", out)
    assert code != 0 and "--checkpoint-every must be at least 1" in stderr


def test_a_batch_job_resumes_its_stopped_fit(tmp_path, pair):
    """ddmp batch's worker function (called here without Ray) continues from the mesh's checkpoint."""
    from ddmp.apps.batch import Job, denoise_job
    from ddmp.run.folder import CHECKPOINT_NAME as CHECKPOINT
    noisy, gt = pair
    out = tmp_path / "part"
    job = Job("part", str(noisy), str(gt), str(out), preset="cad", overrides={"iterations": 4})
    with pytest.raises(KeyboardInterrupt):
        denoise(noisy, preset="cad", iterations=4, checkpoint=out / CHECKPOINT, checkpoint_every=1, hooks=[StopAt(3)])
    row = denoise_job(job, 1)
    # the stop came in step 3 before its checkpoint was written (the checkpoint hook runs last)
    assert row["status"] == "ok" and json.loads((out / "metrics.json").read_text())["resumed_at"] == [2]
    assert not (out / CHECKPOINT).exists()


@pytest.mark.parametrize("old", ["low_memory", "checkpoint"])
def test_a_checkpoint_written_under_an_old_field_name_resumes(tmp_path, old):
    """A checkpoint from before ``recompute`` was named so (its config says ``low_memory`` or, older,
    ``checkpoint``) is the same fit's, and continues it."""
    noisy, _ = part()
    ckpt = tmp_path / "c.pt"
    kw = dict(preset="cad", iterations=4, recompute=True)
    whole = denoise(noisy, **kw)
    with pytest.raises(KeyboardInterrupt):
        denoise(noisy, checkpoint=ckpt, checkpoint_every=1, hooks=[StopAt(3)], **kw)
    saved = torch.load(ckpt, weights_only=True)
    config = saved["fingerprint"]["config"]
    config[old] = config.pop("recompute")
    torch.save(saved, ckpt)
    resumed = denoise(noisy, checkpoint=ckpt, **kw)
    assert resumed.metrics["resumed_at"] == [2] and np.array_equal(resumed.mesh.V, whole.mesh.V)


@pytest.mark.parametrize("age", ["before part_step", "stop_window 0"])
def test_a_checkpoint_from_before_a_field_or_with_its_old_spelling_resumes(tmp_path, age):
    """A checkpoint whose config predates a field (read at the field's default), or says "no stop" as
    ``stop_window: 0``, is the same fit's; a field it predates set to another value is still refused."""
    noisy, _ = part()
    ckpt = tmp_path / "c.pt"
    kw = dict(preset="cad", iterations=4)
    whole = denoise(noisy, **kw)
    with pytest.raises(KeyboardInterrupt):
        denoise(noisy, checkpoint=ckpt, checkpoint_every=1, hooks=[StopAt(3)], **kw)
    saved = torch.load(ckpt, weights_only=True)
    config = saved["fingerprint"]["config"]
    if age == "before part_step":
        del config["part_step"]
    else:
        del config["stop_rule"], config["stop_window"]
        config["stop_window"] = 0
    torch.save(saved, ckpt)
    resumed = denoise(noisy, checkpoint=ckpt, **kw)
    assert resumed.metrics["resumed_at"] == [2] and np.array_equal(resumed.mesh.V, whole.mesh.V)
    if age == "before part_step":
        with pytest.raises(InputError, match=r"part_step: 'each' -> 'sum'"):
            denoise(noisy, checkpoint=ckpt, part_step="sum", **kw)
