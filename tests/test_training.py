"""Trainer end to end on synthetic data: loss goes down, checkpoints round-trip, resume is exact."""

import dataclasses
import json
import math
import shutil

import pytest
import torch

from cobl.config import DataSourceConfig, DiffusionConfig, ModelConfig, TrainConfig, TrainRunConfig, load_config, save_config
from cobl.diffusion.checkpoint import CheckpointError, load_checkpoint
from cobl.diffusion.train import Trainer, load_training_data, train
from cobl.errors import OutputError

TINY = TrainRunConfig(
    data=DataSourceConfig(source="synthetic", synthetic_windows=400, horizon=16),
    model=ModelConfig(base_channels=8, channel_mults=(1, 2), embed_dim=16, groups=4),
    diffusion=DiffusionConfig(n_steps=20),
    train=TrainConfig(steps=40, batch_size=32, lr=2e-3, ema_start=5, val_every=20, checkpoint_every=20, log_every=10, num_threads=1),
)


def test_a_few_steps_lower_the_loss(tmp_path):
    data = load_training_data(TINY)
    trainer = Trainer(TINY, data, tmp_path)
    before = trainer.validate()["loss"]
    for _ in range(60):
        trainer.train_step()
    trainer.ema.load_state_dict(trainer.model.state_dict())
    assert trainer.validate()["loss"] < 0.8 * before


def test_validation_split_is_by_track_and_seeded():
    a, b = load_training_data(TINY), load_training_data(TINY)
    assert len(a.val) == 20 and len(a.train) == 380
    torch.testing.assert_close(torch.as_tensor(a.val), torch.as_tensor(b.val))


def test_checkpoint_round_trip_and_exact_resume(tmp_path):
    full = tmp_path / "full"
    result = train(TINY, full, progress=False)
    model, process, config, meta = load_checkpoint(full)
    assert meta["step"] == 40 and config == TINY
    assert meta["losses"]["val"]["loss"] == pytest.approx(result["val"]["loss"])
    assert meta["data_checksums"] == {"synthetic": "seed=0,n=400"}
    assert process.v[0] == 0.5 and process.schedule.n_steps == 20
    # interrupted at 20 steps then resumed: same weights as the uninterrupted run
    part = tmp_path / "part"
    train(dataclasses.replace(TINY, train=dataclasses.replace(TINY.train, steps=20)), part, progress=False)
    train(TINY, part, resume=True, progress=False)
    resumed, *_ = load_checkpoint(part)
    for (k, a), (_, b) in zip(model.state_dict().items(), resumed.state_dict().items()):
        torch.testing.assert_close(a, b, msg=k)
    with pytest.raises(OutputError, match="--resume"):
        train(TINY, part, progress=False)


def test_mismatched_config_fails_clearly(tmp_path):
    train(dataclasses.replace(TINY, train=dataclasses.replace(TINY.train, steps=2)), tmp_path, progress=False)
    other = dataclasses.replace(TINY, model=dataclasses.replace(TINY.model, base_channels=16))
    with pytest.raises(CheckpointError, match=r"model.base_channels: 16 != 8"):
        load_checkpoint(tmp_path, expected=other)
    with pytest.raises(CheckpointError, match="config differs"):
        train(other, tmp_path, resume=True, progress=False)
    plain = tmp_path / "plain"  # the public two files alone, as the shipped checkpoints are
    plain.mkdir()
    shutil.copy(tmp_path / "weights.safetensors", plain)
    meta = json.loads((tmp_path / "checkpoint.json").read_text())
    meta["config"]["model"]["base_channels"] = 16  # config no longer fits the weights
    (plain / "checkpoint.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="weights do not match"):
        load_checkpoint(plain)
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "nowhere")


def test_config_files_round_trip_and_reject_unknown_keys(tmp_path):
    path = tmp_path / "c.yaml"
    save_config(TINY, path)
    assert load_config(path) == TINY
    path.write_text("model: {base_channel: 8}\n")
    with pytest.raises(ValueError, match=r"TrainRunConfig.model: unknown keys \['base_channel'\]"):
        load_config(path)


def _raw(folder):
    from cobl.diffusion.checkpoint import read_run

    return torch.load(read_run(folder)[2], weights_only=True)


def test_device_flag_and_precision_on_the_cpu(tmp_path, capsys):
    """`--device cpu` overrides train.device; bf16 asks for CUDA autocast, so on the CPU it trains
    the very same fp32 run (and says so)."""
    from cobl.cli import main

    config = dataclasses.replace(TINY, train=dataclasses.replace(TINY.train, steps=4, val_every=2, checkpoint_every=2,
                                                                 device="cuda", precision="bf16"))
    save_config(config, tmp_path / "c.yaml")
    assert main(["train", "--config", str(tmp_path / "c.yaml"), "--out", str(tmp_path / "bf16"), "--device", "cpu",
                 "--no-progress"]) == 0
    assert "train.precision 'bf16' applies on CUDA only: training in fp32 on cpu" in capsys.readouterr().out
    assert load_checkpoint(tmp_path / "bf16")[2].train.device == "cpu"
    fp32 = dataclasses.replace(config, train=dataclasses.replace(config.train, device="cpu", precision="fp32"))
    train(fp32, tmp_path / "fp32", progress=False)
    a, b = _raw(tmp_path / "bf16"), _raw(tmp_path / "fp32")
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])
    if not torch.cuda.is_available():
        assert main(["train", "--config", str(tmp_path / "c.yaml"), "--out", str(tmp_path / "cuda"), "--device", "cuda"]) == 2
        assert "CUDA is not available here" in capsys.readouterr().err
    with pytest.raises(ValueError, match="train.precision: must be 'fp32' or 'bf16' or 'fp16', got 'fp8'"):
        train(dataclasses.replace(TINY, train=dataclasses.replace(TINY.train, precision="fp8")), tmp_path / "x", progress=False)


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("precision", ["fp32", "bf16", "fp16"])
def test_cuda_training_matches_the_cpu_draws_and_resumes(tmp_path, precision):
    """On CUDA the batches and noise are the CPU run's (drawn on the CPU), so fp32 weights agree
    closely; bf16/fp16 autocast trains (finite, lower loss), and an interrupted fp16 run resumes
    with its gradient scaler to the uninterrupted weights."""
    if precision == "bf16" and not torch.cuda.is_bf16_supported():
        pytest.skip("this GPU has no bf16")
    cuda = dataclasses.replace(TINY, train=dataclasses.replace(TINY.train, device="cuda", precision=precision))
    result = train(cuda, tmp_path / "cuda", progress=False)
    assert all(math.isfinite(v) for v in result["train"].values()) and result["val"]["loss"] < 1.0
    state = _raw(tmp_path / "cuda")
    assert all(t.dtype == torch.float32 and t.device.type == "cpu" for t in state["model"].values())
    assert ("scaler" in state) == (precision == "fp16")
    if precision == "fp32":
        cpu = dataclasses.replace(cuda, train=dataclasses.replace(cuda.train, device="cpu"))
        assert train(cpu, tmp_path / "cpu", progress=False)["val"]["loss"] == pytest.approx(result["val"]["loss"], rel=2e-2)
        reference = _raw(tmp_path / "cpu")  # cuDNN may use TF32: close, not equal
        for k in state["model"]:
            torch.testing.assert_close(state["model"][k], reference["model"][k], rtol=1e-2, atol=1e-2, msg=k)
    half = dataclasses.replace(cuda, train=dataclasses.replace(cuda.train, steps=20))
    train(half, tmp_path / "part", progress=False)
    train(cuda, tmp_path / "part", resume=True, progress=False)
    resumed = _raw(tmp_path / "part")
    for k in state["model"]:
        torch.testing.assert_close(resumed["model"][k], state["model"][k], rtol=1e-3, atol=1e-3, msg=k)  # cuDNN is not bit-deterministic
