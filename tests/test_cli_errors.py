"""Command-line error handling: one-line user errors with exit 2 and no output, bugs
with their traceback (exit 1), Ctrl-C with exit 130, and options that are checked before any work."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

import cobl.eval.benchmark
from cobl.checkpoints import shipped
from cobl.cli import main
from cobl.planners.base import BasePlanner
from cobl.planners.registry import PLANNERS
from test_benchmark_cli import _scenario_file


def _cli(capsys, argv):
    rc = main(argv)
    captured = capsys.readouterr()
    return rc, captured.out, captured.err


def _assert_user_error(rc, err, fragment):
    assert rc == 2, err
    assert fragment in err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("cobl: error: "), err



PLAN = ["plan", "--scenario", "single-agent", "--planner"]
BENCH = ["benchmark", "--suite", "single-agent", "--planners"]
DIFFUSION = "cobl, cob, dcobl, dcol, cobl-select, cobl-1m, cobl-minus, diffuser"
GUIDED = "cobl, cob, dcobl, dcol, cobl-select, cobl-1m, cobl-minus"

USER_ERRORS = [
    # --seed / --seeds: validated once by argparse, for every subcommand that takes them
    (["demo", "--planners", "straight", "--seed", "-1"], "argument --seed: expected an integer in [0, 2**32), got '-1'"),
    (["demo", "--planners", "straight", "--seed", str(2**32)], "argument --seed: expected an integer in [0, 2**32)"),
    (PLAN + ["vo", "--seed", "-1"], "argument --seed"),
    (PLAN + ["cbf-qp", "--seed", "1e30"], "argument --seed"),
    (BENCH + ["vo", "--seed", "-1"], "argument --seed"),
    (BENCH + ["cbf-qp", "--seed", str(2**40)], "argument --seed"),
    (BENCH + ["vo", "--seeds", "0,0"], "argument --seeds: expected distinct integers"),
    (BENCH + ["vo", "--seeds", "0,-1"], "argument --seeds"),
    (BENCH + ["vo", "--seed", "1", "--seeds", "0,1"], "not allowed with argument"),
    (["reproduce", "--seed", "-3"], "argument --seed"),
    # options that only some planners take
    (BENCH + ["vo", "--checkpoint", "x"], f"--checkpoint applies to diffusion planners ({DIFFUSION}); got vo"),
    (PLAN + ["straight", "--sampler", "ddpm"], "--sampler applies to diffusion planners"),
    (["demo", "--planners", "straight,cbf-qp", "--steps", "3"], "--steps applies to diffusion planners"),
    (BENCH + ["vo", "--eta", "0.5"], "--eta applies to diffusion planners"),
    (PLAN + ["diffuser", "--guidance", "alpha=2"], f"--guidance applies to guided diffusion planners ({GUIDED}); got diffuser"),
    # --guidance values
    (PLAN + ["cobl", "--guidance", "alpha=nan"], "--guidance alpha: expected a finite number, got 'nan'"),
    (PLAN + ["cobl", "--guidance", "safety_coef=inf"], "--guidance safety_coef: expected a finite number"),
    (PLAN + ["cobl", "--guidance", "alpha=fast"], "--guidance alpha: expected a float"),
    (PLAN + ["cobl", "--guidance", "alhpa=2"], "expected KEY=VALUE"),
    (PLAN + ["cobl", "--guidance", "safety=foo"], "--guidance safety must be one of"),
    (PLAN + ["cobl", "--eta", "nan"], "argument --eta: expected a finite number"),
    # suites, scenarios, planners
    (["benchmark", "--suite", "single-agent"], "--planners is required for scenario suites"),
    (["benchmark", "--suite", "timing", "--planners", "vo"], f"--suite timing needs diffusion planners ({DIFFUSION}); got vo"),
    (["benchmark", "--suite", "realism", "--planners", "diffuser"], "--suite realism needs guided diffusion planners"),
    (["benchmark", "--suite", "timing", "--seeds", "0,1"], "--seeds applies to scenario suites"),
    (["benchmark", "--suite", "nope", "--planners", "vo"], "argument --suite: invalid choice"),
    (BENCH + ["vo,vo"], "planner names must be unique"),
    (PLAN + ["teleport"], "unknown planner(s) teleport"),
    (PLAN + ["human"], "has no reference_states"),
    (PLAN + ["vo", "--knowledge", "5s"], "argument --knowledge: invalid choice: '5s'"),
    (["plan", "--scenario", "crossing/zzz", "--planner", "vo"], "no scenario named 'crossing/zzz' in suite 'crossing'"),
    (["plan", "--scenario", "no-such-scene", "--planner", "vo"], "neither a suite"),
    (PLAN + ["cobl", "--checkpoint", str(shipped("diffuser"))], "holds a 'diffuser' model; cobl needs 'cobl'"),
    (PLAN + ["diffuser", "--checkpoint", str(shipped("cobl"))], "holds a 'cobl' model; diffuser needs 'diffuser'"),
    (["reproduce", "--planners", "straight"], "--planners: reproduce runs"),
    (["reproduce", "--planners", "vo", "--checkpoint", "x"], "--checkpoint applies to cobl, cob, dcobl, dcol, cobl-select in reproduce; got vo"),
    # --device / --precision and --warm-start
    (PLAN + ["vo", "--device", "cpu"], f"--device applies to diffusion planners ({DIFFUSION}); got vo"),
    (PLAN + ["cobl", "--device", "cpu", "--precision", "bf16"], "--precision bf16 applies on CUDA only"),
    (BENCH + ["diffuser", "--device", "cpu", "--precision", "fp16"], "--precision fp16 applies on CUDA only"),
    (["reproduce", "--device", "cpu", "--precision", "fp16"], "--precision fp16 applies on CUDA only"),
    (PLAN + ["cobl", "--device", "gpu"], "argument --device: invalid choice"),
    (["simulate", "--scene", "circle", "--planners", "vo", "--device", "cpu"], "--device applies to diffusion planners"),
    (["simulate", "--scene", "circle", "--planners", "vo", "--warm-start", "5"], "--warm-start applies to guided diffusion planners"),
    (["simulate", "--scene", "circle", "--planners", "cobl", "--warm-start", "20"], "--warm-start must be an integer number of steps in [0, 19]"),
] + ([] if torch.cuda.is_available() else [
    (PLAN + ["cobl", "--device", "cuda"], "--device: 'cuda', but CUDA is not available here"),
    (["simulate", "--scene", "circle", "--planners", "cobl", "--device", "cuda"], "CUDA is not available here"),
])


@pytest.mark.parametrize("argv, fragment", USER_ERRORS, ids=[" ".join(a[:6]) for a, _ in USER_ERRORS])
def test_user_errors_are_one_line_exit_2_and_write_nothing(argv, fragment, tmp_path, capsys):
    out = tmp_path / "nested" / "out"
    rc, _, err = _cli(capsys, argv + ["--out", str(out)])
    _assert_user_error(rc, err, fragment)
    assert not (tmp_path / "nested").exists()  # no output, no temporary folder, no parents


def test_wrong_horizon_for_the_model_is_a_user_error(tmp_path, capsys):
    path = _scenario_file(tmp_path, horizon=4, obstacles=[])
    rc, _, err = _cli(capsys, ["plan", "--scenario", str(path), "--planner", "cobl", "--out", str(tmp_path / "o")])
    _assert_user_error(rc, err, "has horizon 4 and dt 0.1, but the model was trained for horizon 80")
    assert not (tmp_path / "o").exists()


def test_a_bug_keeps_its_traceback_and_exits_1():
    code = ("import cobl.cli as c\n"
            "c.SUBCOMMANDS['demo'] = (c.SUBCOMMANDS['demo'][0], lambda args: 1 / 0)\n"
            "raise SystemExit(c.main(['demo']))\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 1
    assert "Traceback" in done.stderr and "ZeroDivisionError" in done.stderr
    assert "cobl: error" not in done.stderr


def test_internal_value_errors_are_not_user_errors(monkeypatch, tmp_path):
    def broken(*args, **kwargs):
        raise ValueError("an internal bug")

    monkeypatch.setattr(cobl.eval.benchmark, "run_planner", broken)
    with pytest.raises(ValueError, match="an internal bug"):
        main(["demo", "--planners", "straight", "--out", str(tmp_path / "o")])
    assert not (tmp_path / "o").exists()


def _interrupt(*args, **kwargs):
    raise KeyboardInterrupt


@pytest.mark.parametrize("argv", [
    ["demo", "--planners", "straight"],
    ["plan", "--scenario", "single-agent", "--planner", "straight"],
    ["benchmark", "--suite", "single-agent", "--planners", "straight,vo", "--no-figures"],
])
def test_ctrl_c_exits_130_with_one_line_and_no_output(argv, monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(cobl.eval.benchmark, "run_planner", _interrupt)
    rc, out, err = _cli(capsys, argv + ["--out", str(tmp_path / "o")])
    assert rc == 130 and err == "cobl: interrupted\n"
    assert list(tmp_path.iterdir()) == []


class BrokenPlanner(BasePlanner):
    """Returns NaN controls for the second scenario of every call (a diverged sampler)."""

    name = "broken"
    deterministic = True

    def _plan(self, scenario, n_samples, rng):
        velocity = (scenario.goal - scenario.start) / (scenario.horizon * scenario.dt)
        controls = np.broadcast_to(velocity[None, :, None], (n_samples, 2, scenario.horizon)).copy()
        if scenario.name != "single-agent":
            controls[:, 0, 40] = np.nan
        return controls


def _strict(path):
    def no_constants(name):
        raise AssertionError(f"{path} is not strict JSON: {name}")

    return json.loads(path.read_text(), parse_constant=no_constants)


def test_invalid_plans_are_counted_as_collisions_and_warned_about(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(PLANNERS, "broken", ("test_cli_errors", "BrokenPlanner", {}))
    out = tmp_path / "bench"
    rc, printed, err = _cli(capsys, ["benchmark", "--suite", "crossing", "--planners", "broken,straight", "--out", str(out)])
    assert rc == 0
    assert "cobl: warning: broken: 40 of 40 plans are invalid (NaN or inf controls or states); they count as collisions" in err
    assert "Traceback" not in err
    broken = _strict(out / "results.json")["planners"]["broken"]
    assert broken["invalid"] == 40 and broken["invalid_rate"] == 100.0 and broken["collision_rate"] == 100.0
    assert broken["goal_error"] == {"mean": None, "std": None}
    assert "| broken | 100.0 | 100.0 | 100.0 | – | – | – | – |" in printed  # non-finite controls are out of limits too
    with np.load(out / "plans.npz") as plans:
        assert np.isnan(plans["broken/controls"]).any()
    # the plan command: strict metrics.json, the same warning
    rc, _, err = _cli(capsys, ["plan", "--scenario", "crossing/0-1", "--planner", "broken", "--out", str(tmp_path / "plan")])
    assert rc == 0 and "cobl: warning: broken: 1 of 1 plans are invalid" in err
    overall = _strict(tmp_path / "plan" / "metrics.json")["overall"]
    assert overall["invalid"] == 1 and overall["collision_rate"] == 100.0 and overall["smoothness"]["mean"] is None


OUT_COMMANDS = {
    "demo": ["demo", "--planners", "straight"],
    "plan": ["plan", "--scenario", "single-agent", "--planner", "straight"],
    "benchmark": ["benchmark", "--suite", "single-agent", "--planners", "straight"],
    "reproduce": ["reproduce", "--planners", "vo", "--data-dir", "/nonexistent"],
}


def _bad_out(kind, tmp_path):
    if kind == "file":
        (tmp_path / "taken").write_text("x")
        return tmp_path / "taken", "is a file, not a folder"
    if kind == "under a file":
        (tmp_path / "taken").write_text("x")
        return tmp_path / "taken" / "sub" / "out", f"{tmp_path / 'taken'} is a file, not a folder"
    if kind == "not cobl's":
        (tmp_path / "mine").mkdir()
        (tmp_path / "mine" / "notes.txt").write_text("keep me")
        return tmp_path / "mine", "exists and was not written by cobl (no .cobl-output file"
    raise AssertionError(kind)


@pytest.mark.parametrize("kind", ["file", "under a file", "not cobl's"])
@pytest.mark.parametrize("command", sorted(OUT_COMMANDS))
def test_bad_out_is_refused_before_any_work(command, kind, tmp_path, monkeypatch, capsys):
    def no_work(*args, **kwargs):
        raise AssertionError("planning started before --out was checked")

    monkeypatch.setattr(cobl.eval.benchmark, "run_planner", no_work)
    out, fragment = _bad_out(kind, tmp_path)
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    rc, _, err = _cli(capsys, OUT_COMMANDS[command] + ["--out", str(out)])
    _assert_user_error(rc, err, fragment)
    assert f"--out {out}" in err
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before


@pytest.mark.parametrize("command", sorted(OUT_COMMANDS))
def test_unwritable_out_is_refused_before_any_work(command, tmp_path, monkeypatch, capsys):
    import cobl.output

    real_access = os.access
    monkeypatch.setattr(cobl.output.os, "access", lambda path, mode: False if str(path) == str(tmp_path) else real_access(path, mode))
    rc, _, err = _cli(capsys, OUT_COMMANDS[command] + ["--out", str(tmp_path / "out")])
    _assert_user_error(rc, err, f"cannot write in {tmp_path} (permission denied)")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="needs a non-root POSIX user")
def test_read_only_parent_is_refused(tmp_path, capsys):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        rc, _, err = _cli(capsys, OUT_COMMANDS["demo"] + ["--out", str(locked / "out")])
    finally:
        locked.chmod(0o700)
    _assert_user_error(rc, err, "permission denied")
