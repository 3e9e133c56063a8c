"""`cobl train` against hostile use: finished runs, odd cadences, bad --out folders, a save
killed between its files, changed settings on resume, global torch state, the progress bar."""

import dataclasses
import hashlib
import io
import os
import shutil
from pathlib import Path

import pytest
import torch

import cobl.diffusion.checkpoint as checkpoint
import cobl.diffusion.train as training
from cobl.cli import main
from cobl.config import save_config
from cobl.diffusion.checkpoint import STATE, load_checkpoint, read_run
from cobl.diffusion.train import train
from cobl.errors import ConfigError, OutputError
from test_training import TINY

SHIPPED = Path(__file__).resolve().parents[1] / "src" / "cobl" / "checkpoints" / "cobl"


def tiny(**train_fields):
    """TINY for 4 steps with a checkpoint every 2, with ``train_fields`` replaced."""
    fields = {"steps": 4, "checkpoint_every": 2, "val_every": 2, "log_every": 2, **train_fields}
    return dataclasses.replace(TINY, train=dataclasses.replace(TINY.train, **fields))


def weights(folder):
    return load_checkpoint(folder)[0].state_dict()


def assert_identical(a, b):
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k


def raw_state(folder):
    """The committed raw weights and Adam state of a run."""
    state = torch.load(read_run(folder)[2], weights_only=True)
    return state["model"], state["optimizer"]["state"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted 4-step run."""
    folder = tmp_path_factory.mktemp("reference") / "run"
    train(tiny(), folder, progress=False)
    return folder


def run_cli(args, capsys):
    code = main(args)
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return code, out, err


@pytest.fixture
def config_file(tmp_path):
    path = tmp_path / "tiny.yaml"
    save_config(tiny(), path)
    return path


@pytest.fixture
def no_data(monkeypatch):
    """Fail the test if training gets as far as loading data."""
    def refuse(*args, **kwargs):
        raise AssertionError("training loaded data before refusing")

    monkeypatch.setattr(training, "load_training_data", refuse)


# ---------------------------------------------------------------------------- 1. finished runs, cadence
@pytest.mark.parametrize("via", ["library", "cli"])
def test_resuming_a_finished_run_reports_the_saved_losses(reference, tmp_path, config_file, capsys, via):
    run = tmp_path / "run"
    shutil.copytree(reference, run)
    meta = checkpoint.read_meta(run)
    if via == "library":
        result = train(tiny(), run, resume=True, progress=False)
        assert result == {"step": 4, "steps_run": 0, "train": meta["losses"]["train"], "val": meta["losses"]["val"]}
    else:
        code, out, _ = run_cli(["train", "--config", str(config_file), "--out", str(run), "--resume", "--no-progress"], capsys)
        assert code == 0
        assert f"val loss {meta['losses']['val']['loss']:.4f}" in out and "nothing to train" in out
    assert_identical(weights(run), weights(reference))


@pytest.mark.parametrize("via", ["library", "cli"])
def test_resuming_below_the_saved_step_is_a_config_error(reference, tmp_path, config_file, capsys, no_data, via):
    run = tmp_path / "run"
    shutil.copytree(reference, run)
    if via == "library":
        with pytest.raises(ConfigError, match=r"already at step 4; pass --steps 4 or more"):
            train(tiny(steps=3), run, resume=True, progress=False)
    else:
        args = ["train", "--config", str(config_file), "--out", str(run), "--resume", "--steps", "2", "--no-progress"]
        code, _, err = run_cli(args, capsys)
        assert code == 2 and err.startswith("cobl: error: ") and "already at step 4" in err


@pytest.mark.parametrize("val_every, log_every, checkpoint_every", [(1, 3, 4), (2, 5, 3), (3, 1, 1), (4, 4, 2)])
def test_cadences_are_independent(reference, tmp_path, val_every, log_every, checkpoint_every):
    config = tiny(val_every=val_every, log_every=log_every, checkpoint_every=checkpoint_every)
    result = train(config, tmp_path / "run", progress=False)
    assert result["step"] == 4 and {"loss", "simple", "traj"} <= result["train"].keys() and "loss" in result["val"]
    assert_identical(weights(tmp_path / "run"), weights(reference))  # cadence never changes the weights


@pytest.mark.parametrize("field, value, fragment", [
    ("val_every", 0, "train.val_every: must be >= 1, got 0"),
    ("log_every", -1, "train.log_every: must be >= 1, got -1"),
    ("batch_size", 0, "train.batch_size: must be >= 1, got 0"),
    ("lr", float("nan"), "train.lr: must be a finite number > 0"),
    ("val_fraction", 1.0, r"train.val_fraction: must be in \(0, 1\)"),
    ("device", "tpu9", "train.device: expected 'auto', 'cpu' or 'cuda"),
    ("model.groups", 3, "model: cannot build the network: .*divisible"),
    ("data.horizon", 15, r"data.horizon: must be a positive multiple of 2 \(model.channel_mults has 2 levels\), got 15"),
])
def test_invalid_values_fail_before_any_work(tmp_path, no_data, field, value, fragment):
    section, _, key = field.rpartition(".")
    config = dataclasses.replace(TINY, **{section or "train": dataclasses.replace(getattr(TINY, section or "train"), **{key: value})})
    with pytest.raises(ConfigError, match=fragment):
        train(config, tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()


# ---------------------------------------------------------------------------- 3. output folders
def _file(tmp_path):
    (tmp_path / "f").write_text("x")
    return tmp_path / "f", False


def _under_file(tmp_path):
    (tmp_path / "f").write_text("x")
    return tmp_path / "f" / "run", False


def _not_empty(tmp_path):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep me")
    return tmp_path / "mine", False


def _plain_checkpoint(tmp_path):  # a finished checkpoint folder with no training run
    shutil.copytree(SHIPPED, tmp_path / "ckpt")
    return tmp_path / "ckpt", False


def _shipped(tmp_path):
    return SHIPPED, False


def _shipped_resume(tmp_path):
    return SHIPPED, True


def _resume_nothing(tmp_path):
    return tmp_path / "new", True


def _resume_plain(tmp_path):
    return _plain_checkpoint(tmp_path)[0], True


@pytest.mark.parametrize("make, fragment", [
    (_file, "is a file, not a folder"),
    (_under_file, r"f is a file, not a folder"),
    (_not_empty, r"not empty and holds no training run \(it holds notes.txt\)"),
    (_plain_checkpoint, "it holds checkpoint.json, config.yaml, weights.safetensors"),
    (_shipped, "refusing to train into .*checkpoints/cobl: it is not empty"),
    (_shipped_resume, "cannot resume .*checkpoints/cobl: it holds no training run"),
    (_resume_nothing, "cannot resume .*new: it holds no training run"),
    (_resume_plain, "cannot resume .*ckpt: it holds no training run"),
])
def test_unusable_out_folders_are_refused_before_any_work(tmp_path, config_file, capsys, no_data, make, fragment):
    out, resume = make(tmp_path)
    before = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in SHIPPED.iterdir()}
    with pytest.raises(OutputError, match=fragment):
        train(tiny(), out, resume=resume, progress=False)
    code, _, err = run_cli(["train", "--config", str(config_file), "--out", str(out), "--no-progress"]
                           + ["--resume"] * resume, capsys)
    assert code == 2 and err.startswith("cobl: error: ") and err.count("\n") == 1
    assert {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in SHIPPED.iterdir()} == before


def test_a_run_needs_resume_and_an_unwritable_out_is_refused(reference, tmp_path, monkeypatch, no_data):
    with pytest.raises(OutputError, match="already holds a training run; pass --resume"):
        train(tiny(), reference, progress=False)
    monkeypatch.setattr(os, "access", lambda *args, **kwargs: False)  # as if read-only (root ignores modes)
    with pytest.raises(OutputError, match=r"cannot write in .* \(permission denied\)"):
        train(tiny(), tmp_path / "run", progress=False)


class Killed(Exception):
    """Stands for a kill in the middle of a save."""


@pytest.mark.parametrize("fail_at", [1, 2, 3, 4, 5, 6])  # the save's writes: state, weights, json, run.json, 2 copies
def test_a_save_interrupted_between_its_files_resumes_bit_identically(reference, tmp_path, monkeypatch, fail_at):
    write, calls = checkpoint._write, []

    def flaky(path, fn):
        calls.append(path)
        if len(calls) == 6 + fail_at:  # the first save (step 2) has 6 writes; fail inside the second
            raise Killed(path)
        write(path, fn)

    monkeypatch.setattr(checkpoint, "_write", flaky)
    run = tmp_path / "run"
    with pytest.raises(Killed):
        train(tiny(), run, progress=False)
    monkeypatch.setattr(checkpoint, "_write", write)
    committed = fail_at > 4  # run.json (the 4th write) was replaced before the failure
    assert read_run(run)[0]["step"] == (4 if committed else 2)
    assert load_checkpoint(run)[3]["step"] == (4 if committed else 2)
    result = train(tiny(), run, resume=True, progress=False)
    assert result["steps_run"] == (0 if committed else 2)
    assert_identical(weights(run), weights(reference))
    model, adam = raw_state(run)
    ref_model, ref_adam = raw_state(reference)
    assert_identical(model, ref_model)
    for k in ref_adam:
        assert_identical(adam[k], ref_adam[k])
    plain = tmp_path / "plain"  # the top-level public files alone are the same checkpoint again
    plain.mkdir()
    for name in ("checkpoint.json", "weights.safetensors"):
        shutil.copy(run / name, plain)
    assert_identical(weights(plain), weights(reference))
    assert len(list((run / "steps").iterdir())) == 1 and not (run / STATE).exists()


@pytest.mark.parametrize("field, value, fragment", [
    ("lr", 1e-3, r"train.lr: 0.001 != 0.002"),
    ("batch_size", 16, r"train.batch_size: 16 != 32"),
    ("betas", (0.8, 0.999), r"train.betas: \[0.8, 0.999\] != \[0.9, 0.999\]"),
    ("seed", 1, r"train.seed: 1 != 0"),
    ("val_every", 1, r"train.val_every: 1 != 2"),
])
def test_resume_refuses_changed_train_settings(reference, tmp_path, no_data, field, value, fragment):
    run = tmp_path / "run"
    shutil.copytree(reference, run)
    with pytest.raises(ConfigError, match=fragment + ".*only train.steps, train.device, train.num_threads may change"):
        train(tiny(steps=6, **{field: value}), run, resume=True, progress=False)


def test_resume_may_change_steps_device_and_threads(reference, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(reference, run)
    result = train(tiny(steps=6, num_threads=2, device="cpu"), run, resume=True, progress=False)
    assert result["steps_run"] == 2 and load_checkpoint(run)[3]["step"] == 6


# ---------------------------------------------------------------------------- 4. global torch state
def test_training_leaves_torch_global_state_alone_and_ignores_it(reference, tmp_path):
    previous = torch.get_num_threads()
    torch.set_num_threads(2)
    torch.manual_seed(999)  # a different global seed must not change the run
    rng = torch.random.get_rng_state()
    try:
        train(tiny(num_threads=1), tmp_path / "run", progress=False)
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(previous)
    assert torch.equal(torch.random.get_rng_state(), rng)
    assert_identical(weights(tmp_path / "run"), weights(reference))


# ---------------------------------------------------------------------------- 5. progress bar
class Terminal(io.StringIO):
    def isatty(self):
        return True


@pytest.mark.parametrize("terminal, progress, shown", [(True, True, True), (True, False, False), (False, True, False)])
def test_progress_bar_only_on_a_terminal_and_without_no_progress(tmp_path, monkeypatch, terminal, progress, shown):
    stderr = Terminal() if terminal else io.StringIO()
    monkeypatch.setattr("sys.stderr", stderr)
    train(tiny(steps=2), tmp_path / "run", progress=progress)
    assert ("train: 100%" in stderr.getvalue()) == shown

