"""Every command that writes goes through the one output layer: foreign folders are never
deleted, a second writer fails at once, links are followed, bad paths and a full disk end in one
line with the previous output intact, leftovers of a killed run are cleaned."""

from __future__ import annotations

import errno
import json
import os
import signal

import pytest

import cobl.output as output
from cobl.cli import main
from cobl.config import save_config
from cobl.output import MARKER, staged_output
from test_train_reliability import tiny

SIMULATE = ["simulate", "--scene", "circle", "--people", "1", "--planners", "straight", "--episodes", "1", "--no-progress"]
PLAN = ["plan", "--scenario", "single-agent", "--planner", "straight"]


@pytest.fixture
def train_args(tmp_path):
    config = tmp_path / "tiny.yaml"
    save_config(tiny(steps=2, checkpoint_every=2, val_every=2, log_every=2), config)
    return ["train", "--config", str(config), "--no-progress"]


def _commands(train_args):
    return {"plan": PLAN, "simulate": SIMULATE, "train": train_args,
            "benchmark": ["benchmark", "--suite", "single-agent", "--planners", "straight", "--no-figures"]}


def _user_error(capsys, argv, fragment):
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert fragment in err and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1 and err.startswith("cobl: error: "), err
    return err


def _tree(folder):
    return {str(p.relative_to(folder)): (p.read_bytes() if p.is_file() else None) for p in sorted(folder.rglob("*"))}


@pytest.mark.parametrize("command", ["plan", "simulate", "train", "benchmark"])
def test_a_folder_with_a_results_file_and_more_is_never_deleted(command, tmp_path, capsys, train_args):
    out = tmp_path / "d"
    out.mkdir()
    (out / "results.json").write_text("{}")
    (out / "thesis.tex").write_text("keep")
    fragment = "holds no training run" if command == "train" else "was not written by cobl"
    _user_error(capsys, _commands(train_args)[command] + ["--out", str(out)], fragment)
    assert (out / "thesis.tex").read_text() == "keep" and (out / "results.json").read_text() == "{}"


@pytest.mark.parametrize("command", ["plan", "simulate", "train", "benchmark"])
def test_a_second_writer_of_the_same_folder_fails_at_once(command, tmp_path, capsys, train_args):
    out = tmp_path / "run"
    with staged_output(out, "plan"):  # the first writer, still working
        _user_error(capsys, _commands(train_args)[command] + ["--out", str(out)], "another cobl process")
    assert not out.exists() or not (out / "results.json").exists()


@pytest.mark.parametrize("command", ["plan", "simulate"])
def test_a_linked_out_is_written_where_the_link_points(command, tmp_path, capsys, train_args):
    real = tmp_path / "disk" / "results"
    assert main(_commands(train_args)[command] + ["--out", str(real)]) == 0
    link = tmp_path / "link"
    link.symlink_to(real, target_is_directory=True)
    (real / "stale.txt").write_text("from an earlier run")
    (real / MARKER).write_text(json.dumps({"command": command}))
    assert main(_commands(train_args)[command] + ["--out", str(link), "--seed", "3"]) == 0
    capsys.readouterr()
    assert link.is_symlink() and os.readlink(link) == str(real)
    assert (real / MARKER).is_file() and not (real / "stale.txt").exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []
    assert sorted(p.name for p in (tmp_path / "disk").iterdir()) == ["results"]


@pytest.mark.parametrize("kind", ["dangling link", "long name", "full device"])
@pytest.mark.parametrize("command", ["plan", "simulate", "train", "benchmark"])
def test_bad_paths_are_refused_before_any_work(command, kind, tmp_path, capsys, monkeypatch, train_args):
    import cobl.eval.benchmark
    import cobl.sim.runner

    def no_work(*args, **kwargs):
        raise AssertionError("work started before --out was checked")

    monkeypatch.setattr(cobl.eval.benchmark, "run_planner", no_work)
    monkeypatch.setattr(cobl.eval.benchmark, "run_benchmark", no_work)
    monkeypatch.setattr(cobl.sim.runner, "run_episode", no_work)
    if kind == "dangling link":
        out = tmp_path / "link"
        out.symlink_to(tmp_path / "nowhere")
        fragment = "which does not exist"
    elif kind == "long name":
        out = tmp_path / ("x" * 300)
        fragment = "is 300 bytes; at most"
    else:
        out = tmp_path / "out"
        monkeypatch.setattr(output.shutil, "disk_usage", lambda path: _Usage(0))
        fragment = "no space left on the device"
    before = _tree(tmp_path)
    _user_error(capsys, _commands(train_args)[command] + ["--out", str(out)], fragment)
    assert _tree(tmp_path) == before


class _Usage:
    def __init__(self, free):
        self.total, self.used, self.free = 1 << 30, 1 << 30, free


@pytest.mark.parametrize("command", ["plan", "simulate", "train"])
def test_a_full_disk_ends_in_one_line_and_keeps_the_previous_output(command, tmp_path, capsys, monkeypatch, train_args):
    """ENOSPC faked in the one low-level writer (:func:`cobl.output.write_bytes`)."""
    out = tmp_path / "out"
    argv = _commands(train_args)[command] + ["--out", str(out)]
    if command != "train":
        assert main(argv) == 0
    before = _tree(out) if out.exists() else None
    capsys.readouterr()
    real = output.write_bytes
    writes = []

    def full(path, data, durable=False):
        writes.append(path)
        if len(writes) >= 2:  # the first file fits, then the disk is full
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(path, data, durable)

    for module in ("cobl.output", "cobl.diffusion.checkpoint", "cobl.viz.plots", "cobl.data.deviations"):
        if hasattr(__import__(module, fromlist=["x"]), "write_bytes"):
            monkeypatch.setattr(f"{module}.write_bytes", full)
    err = _user_error(capsys, argv + ["--seed", "4"] if command != "train" else argv, "No space left on device")
    assert f"--out {out}" in err
    if command == "train":  # nothing was committed: no partial step folder, no run
        assert not out.exists() or not (out / "steps").exists() or list((out / "steps").iterdir()) == []
        assert not (out / "run.json").exists()
    else:
        assert _tree(out) == before
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_leftovers_of_a_killed_benchmark_are_recovered_by_the_rerun(tmp_path, capsys):
    out = tmp_path / "bench"
    args = ["benchmark", "--suite", "single-agent", "--planners", "straight", "--no-figures", "--no-progress", "--out", str(out)]
    assert main(args) == 0
    before = _tree(out)
    os.rename(out, tmp_path / ".bench.old-k1ll3d00")  # killed between the two renames of a swap
    partial = tmp_path / ".bench.tmp-k1ll3d01"  # and a staging folder killed while it was written
    partial.mkdir()
    (partial / MARKER).write_text("{}")
    (partial / "results.json").write_text("{\"trunc")
    with staged_output(out, "benchmark") as staging:  # any later opening restores, then replaces
        assert _tree(out) == before and not partial.exists()
        (staging / "x").write_text("new")
    assert main(args) == 0
    capsys.readouterr()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bench"]


def test_simulate_output_is_marked_and_replaceable_by_another_command(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(SIMULATE + ["--out", str(out)]) == 0
    assert json.loads((out / MARKER).read_text())["command"] == "simulate"
    assert main(PLAN + ["--out", str(out)]) == 0
    assert (out / "metrics.json").is_file() and not (out / "episodes.npz").exists()


def test_a_training_run_is_never_replaced_by_another_command(tmp_path, capsys, train_args):
    out = tmp_path / "run"
    assert main(train_args + ["--out", str(out)]) == 0
    before = _tree(out)
    _user_error(capsys, PLAN + ["--out", str(out)], "holds a training run")
    assert _tree(out) == before


@pytest.mark.parametrize("command", ["plan", "simulate"])
def test_output_permissions_follow_the_umask(command, tmp_path, capsys, train_args):
    previous = os.umask(0o022)
    try:
        assert main(_commands(train_args)[command] + ["--out", str(tmp_path / "out")]) == 0
    finally:
        os.umask(previous)
    assert (tmp_path / "out").stat().st_mode & 0o777 == 0o755
    assert {p.stat().st_mode & 0o777 for p in (tmp_path / "out").iterdir()} == {0o644}


def test_ctrl_c_during_the_swap_completes_the_new_output(tmp_path, capsys, monkeypatch):
    out = tmp_path / "out"
    assert main(SIMULATE + ["--out", str(out)]) == 0
    real = output._swap_in

    def interrupted(staging, target):
        os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C while the new output is being swapped in
        real(staging, target)

    monkeypatch.setattr(output, "_swap_in", interrupted)
    assert main(SIMULATE + ["--out", str(out), "--seed", "9"]) == 0
    err = capsys.readouterr().err
    assert "interrupted while the output was being swapped in; it was completed first" in err
    assert json.loads((out / "results.json").read_text())["seed"] == 9
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    with pytest.raises(KeyboardInterrupt):  # inside a longer command, the interrupt stops it after the swap
        with staged_output(out, "reproduce", final=False) as staging:
            (staging / "a.txt").write_text("a")
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "a.txt"]
