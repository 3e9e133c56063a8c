"""Output folders: strict JSON, atomic replacement, no stale files, resumable reproduce."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import cobl.eval.benchmark
import cobl.eval.reproduce
from cobl.cli import main
from cobl.errors import OutputError
from cobl.output import MARKER, resolve_output, staged_output, strict_json_data, write_json


def test_write_json_is_strict_with_null_for_non_finite(tmp_path):
    data = {"a": math.nan, "b": [np.inf, -np.inf, np.float32(1.5)], "c": np.array([1.0, np.nan]),
            "d": {"e": np.int64(3), "f": np.bool_(True)}, "g": None, "h": "text"}
    path = write_json(tmp_path / "x.json", data)
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {"a": None, "b": [None, None, 1.5], "c": [1.0, None], "d": {"e": 3, "f": True},
                                "g": None, "h": "text"}
    assert strict_json_data((1, 2)) == [1, 2]
    assert list(tmp_path.iterdir()) == [path]  # no temporary file left


def test_staged_output_replaces_the_folder_only_when_the_block_completes(tmp_path):
    out = tmp_path / "out"
    with staged_output(out, "test") as tmp:
        (tmp / "a.txt").write_text("first")
        assert not out.exists()
    assert (out / "a.txt").read_text() == "first" and (out / MARKER).is_file()
    with pytest.raises(RuntimeError):
        with staged_output(out, "test") as tmp:
            (tmp / "b.txt").write_text("second")
            raise RuntimeError("boom")
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "a.txt"]  # untouched
    with staged_output(out, "test") as tmp:
        (tmp / "b.txt").write_text("second")
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "b.txt"]  # a.txt was stale: gone
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no backup or temporary folder left


def test_resolve_output_accepts_empty_and_cobl_folders(tmp_path):
    (tmp_path / "empty").mkdir()
    assert resolve_output(tmp_path / "empty") == tmp_path / "empty"
    assert resolve_output(tmp_path / "new" / "deep") == tmp_path / "new" / "deep"
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError, match="is a file"):
        resolve_output(tmp_path / "file", option="--foo")


def _demo(out, *extra):
    return main(["demo", "--planners", "straight,cbf-qp", "--out", str(out), "--no-progress", *extra])


def test_interrupted_demo_keeps_the_previous_complete_output(tmp_path, monkeypatch, capsys):
    out = tmp_path / "demo"
    assert _demo(out) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def interrupted_figures(*args, **kwargs):  # results.json, table.md, plans.npz are written by then
        raise KeyboardInterrupt

    monkeypatch.setattr(cobl.eval.benchmark, "save_figures", interrupted_figures)
    assert _demo(out, "--seed", "5") == 130
    assert "cobl: interrupted" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo"]


def test_rerun_drops_files_of_planners_no_longer_run(tmp_path, capsys):
    out = tmp_path / "bench"
    args = ["benchmark", "--suite", "single-agent", "--out", str(out), "--no-progress"]
    assert main(args + ["--planners", "straight,cbf-qp"]) == 0
    (out / "scene_cbf-qp.png").write_bytes(b"stale")  # e.g. from a suite with shared obstacles
    assert main(args + ["--planners", "straight", "--no-figures"]) == 0
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "plans.npz", "results.json", "table.md"]
    assert list(json.loads((out / "results.json").read_text())["planners"]) == ["straight"]
    with np.load(out / "plans.npz") as plans:
        assert {k.split("/")[0] for k in plans.files} == {"straight"}


@pytest.mark.data
def test_rerun_of_a_shared_obstacle_suite_drops_old_scene_figures(data_dir, tmp_path, capsys):
    out = tmp_path / "ucy"
    args = ["benchmark", "--suite", "ucy", "--data-dir", str(data_dir), "--out", str(out), "--no-progress"]
    assert main(args + ["--planners", "straight,cbf-qp"]) == 0
    assert (out / "scene_cbf-qp.png").is_file()
    assert main(args + ["--planners", "straight"]) == 0
    assert not (out / "scene_cbf-qp.png").exists() and (out / "scene_straight.png").is_file()


def _reproduce(out, data_dir, *extra):
    return main(["reproduce", "--quick", "--planners", "cbf-qp,vo", "--data-dir", str(data_dir), "--out", str(out),
                 "--no-progress", *extra])


@pytest.mark.data
def test_reproduce_writes_each_suite_atomically_and_resumes(data_dir, tmp_path, monkeypatch, capsys):
    out = tmp_path / "reproduce"
    real = cobl.eval.reproduce.run_benchmark

    def interrupt_on_ucy(suite, *args, **kwargs):
        if suite == "ucy":
            raise KeyboardInterrupt
        return real(suite, *args, **kwargs)

    monkeypatch.setattr(cobl.eval.reproduce, "run_benchmark", interrupt_on_ucy)
    assert _reproduce(out, data_dir) == 130
    # the finished suite is complete, the interrupted one absent, no summary of a mixture
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "single-agent"]
    settings = json.loads((out / "single-agent" / "settings.json").read_text())
    assert settings["seeds"] == [0] and settings["quick"] is True and settings["planners"] == ["cbf-qp", "vo"]
    monkeypatch.setattr(cobl.eval.reproduce, "run_benchmark", real)
    capsys.readouterr()
    assert _reproduce(out, data_dir) == 0
    assert "reused single-agent from an earlier run" in capsys.readouterr().out
    results = json.loads((out / "results.json").read_text())
    assert results["resumed"] == ["single-agent"] and set(results["suites"]) == {"single-agent", "ucy"}
    assert (out / "fig3.png").is_file() and (out / "fig4.png").is_file()
    assert "| CBF-QP |" in (out / "table1.md").read_text()
    # other settings: nothing reused, every suite replaced
    assert _reproduce(out, data_dir, "--seed", "1") == 0
    results = json.loads((out / "results.json").read_text())
    assert results["resumed"] == [] and results["seed"] == 1
    assert json.loads((out / "ucy" / "settings.json").read_text())["seeds"] == [1]


@pytest.mark.data
def test_reproduce_over_seeds_reports_mean_and_std(data_dir, tmp_path, capsys):
    out = tmp_path / "reproduce"
    from cobl.checkpoints import shipped

    rc = main(["reproduce", "--quick", "--planners", "dcol,vo", "--seeds", "0,1,2", "--data-dir", str(data_dir),
               "--checkpoint", str(shipped("cobl")), "--out", str(out), "--no-progress"])
    assert rc == 0
    results = json.loads((out / "results.json").read_text())
    assert results["seeds"] == [0, 1, 2]
    settings = json.loads((out / "ucy" / "settings.json").read_text())
    assert settings["checkpoint"] == str(shipped("cobl")) and settings["planners"] == ["dcol", "vo"]
    dcol = results["suites"]["single-agent"]["planners"]["dcol"]
    assert dcol["seeds"] == [0, 1, 2] and len(dcol["goal_error"]["per_seed"]) == 3
    assert set(results["suites"]) == {"single-agent", "ucy"}  # no knowledge rows without cobl
    assert results["suites"]["single-agent"]["planners"]["vo"]["seeds"] == [0]  # deterministic: once
    assert (out / "single-agent" / "seed-2" / "plans.npz").is_file()
    table1 = (out / "table1.md").read_text()
    assert "seeds 0,1,2" in table1
    row = next(line for line in table1.splitlines() if line.startswith("| DCoL |"))
    assert row.count("±") >= 4  # collision and goal error, single and multi: mean ± std across seeds
    assert (out / "fig3.png").is_file() and (out / "fig4.png").is_file()  # fig4: the first ucy planner
