"""Planner options (cobl.options): the same values accepted and refused by the Python API and by
every subcommand's flags, each refusal a one-line error naming the option before any work."""

from __future__ import annotations

import argparse
import pickle

import numpy as np
import pytest

import cobl.sim.controllers
from cobl.argtypes import seed
from cobl.cli import build_parser, main
from cobl.errors import ConfigError, OptionError
from cobl.options import DiffusionOptions, GuidedOptions, check_seed, planner_options
from cobl.planners.registry import DIFFUSION_PLANNERS, make_planner

COMMANDS = {
    "plan": ["plan", "--scenario", "single-agent", "--planner", "cobl"],
    "benchmark": ["benchmark", "--suite", "single-agent", "--planners", "straight,cobl"],
    "simulate": ["simulate", "--scene", "circle", "--episodes", "1", "--people", "1", "--planners", "cobl"],
    "demo": ["demo", "--planners", "straight,cobl"],
}
PLANNER_FLAGS = ("--checkpoint", "--sampler", "--steps", "--eta", "--device", "--precision", "--guidance", "--warm-start")
BAD_VALUES = [
    (["--steps", "101"], "--steps must be in [1, 100] for DDIM on this model of 100 diffusion steps, got 101"),
    (["--eta", "1e6"], "--eta must be a number in [0, 1], got 1000000.0"),
    (["--eta", "-1"], "--eta must be a number in [0, 1], got -1.0"),
    (["--guidance", "dcbf_alpha=2"], "--guidance dcbf_alpha must be in (0, 1]"),
    (["--guidance", "dcbf_alpha=0"], "--guidance dcbf_alpha must be in (0, 1]"),
]


def _one_line_error(capsys, argv, tmp_path) -> str:
    """The message of ``cobl ARGV --out TMP/nested/out``, which must exit 2 with one
    ``cobl: error:`` line, no traceback and nothing written."""
    rc = main(argv + ["--out", str(tmp_path / "nested" / "out")])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("cobl: error: "), err
    assert not (tmp_path / "nested").exists()
    return lines[0]


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize("flags, message", BAD_VALUES, ids=[" ".join(f) for f, _ in BAD_VALUES])
def test_a_bad_planner_option_is_a_one_line_error_naming_it(command, flags, message, tmp_path, capsys):
    assert message in _one_line_error(capsys, COMMANDS[command] + flags, tmp_path)


@pytest.mark.parametrize("command", COMMANDS)
def test_every_planner_command_has_the_same_planner_flags(command):
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)).choices[command]
    flags = {flag for action in sub._actions for flag in action.option_strings}
    assert set(PLANNER_FLAGS) <= flags


@pytest.mark.parametrize("command", ["plan", "benchmark", "demo"])
def test_warm_start_is_refused_where_nothing_is_replanned(command, tmp_path, capsys):
    line = _one_line_error(capsys, COMMANDS[command] + ["--warm-start", "3"], tmp_path)
    assert "--warm-start applies when replanning in the closed loop (cobl simulate)" in line


def test_an_option_no_listed_planner_takes_reads_the_same_in_every_command(tmp_path, capsys):
    expected = f"cobl: error: --eta applies to diffusion planners ({', '.join(DIFFUSION_PLANNERS)}); got vo"
    plan = ["plan", "--scenario", "single-agent", "--planner", "vo", "--eta", "0.5"]
    simulate = ["simulate", "--scene", "circle", "--episodes", "1", "--people", "1", "--planners", "vo", "--eta", "0.5"]
    assert _one_line_error(capsys, plan, tmp_path) == expected
    assert _one_line_error(capsys, simulate, tmp_path) == expected


def test_simulate_hands_its_planner_flags_to_the_controllers(monkeypatch, tmp_path, capsys):
    """--sampler, --eta and --guidance (over the preset's guidance) reach simulate's planners too."""
    made = {}

    def record(name, options, orca_options=None):
        made[name] = options
        raise ConfigError("recorded")

    monkeypatch.setattr(cobl.sim.controllers, "make_controller", record)
    argv = ["simulate", "--scene", "circle", "--episodes", "1", "--people", "1", "--planners", "cob",
            "--sampler", "ddim", "--eta", "0.5", "--guidance", "alpha=2", "--warm-start", "3"]
    assert "recorded" in _one_line_error(capsys, argv, tmp_path)
    assert made == {"cob": {"sampler": "ddim", "eta": 0.5, "warm_start": 3,
                            "guidance": {"safety": "cbf", "goal": "none", "alpha": 2.0}}}


def test_planner_options_give_each_planner_only_what_it_takes():
    args = build_parser().parse_args(["simulate", "--scene", "circle", "--planners", "cobl,diffuser,vo,orca",
                                      "--steps", "5", "--guidance", "goal_coef=0.01", "--warm-start", "2",
                                      "--refine", "close"])
    assert planner_options(args.planners, args, replanning=True) == {
        "cobl": {"steps": 5, "guidance": {"goal_coef": 0.01}, "warm_start": 2, "refine": "close"},
        "diffuser": {"steps": 5},
        "vo": {},
        "orca": {},
    }


@pytest.mark.parametrize("name, options, message", [
    ("cobl", {"steps": 101}, "steps must be in [1, 100]"),
    ("diffuser", {"steps": 101}, "steps must be in [1, 100]"),
    ("cobl", {"steps": 2.0}, "steps must be an integer >= 1, got 2.0"),
    ("cobl", {"eta": 2}, "eta must be a number in [0, 1], got 2"),
    ("diffuser", {"eta": -0.1}, "eta must be a number in [0, 1], got -0.1"),
    ("cobl", {"eta": float("nan")}, "eta must be a number in [0, 1], got nan"),
    ("cobl", {"sampler": "euler"}, "sampler must be one of ddim, ddpm, got 'euler'"),
    ("cobl", {"guidance": {"dcbf_alpha": 2}}, "guidance.dcbf_alpha must be in (0, 1]"),
    ("dcobl", {"guidance": {"dcbf_alpha": 0.0}}, "guidance.dcbf_alpha must be in (0, 1]"),
    ("cobl", {"guidance": {"alhpa": 2}}, "unknown keys ['alhpa']"),
    ("cobl", {"warm_start": -1}, "warm_start must be an integer number of steps >= 0, got -1"),
    ("cobl", {"warm_start": 20}, "warm_start must be an integer number of steps in [0, 19] for ddim with 20 steps"),
])
def test_the_api_refuses_what_the_command_line_refuses(name, options, message):
    with pytest.raises(ConfigError) as caught:
        make_planner(name, **options)
    assert message in str(caught.value)


def test_the_api_accepts_the_ends_of_each_range():
    planner = make_planner("dcobl", steps=100, eta=0, warm_start=99, guidance={"dcbf_alpha": 1})
    assert (len(planner.sampler.timesteps), planner.eta, planner.guidance_config.dcbf_alpha) == (100, 0, 1.0)
    assert make_planner("cobl", steps=1, eta=1.0).steps == 1
    with pytest.raises(OptionError, match=r"eta must be a number in \[0, 1\], got 3"):
        planner.variant(eta=3)


def test_option_values_are_checked_without_a_model():
    assert DiffusionOptions().keywords() == {}
    assert DiffusionOptions(steps=np.int64(5), eta=0.0).keywords() == {"steps": 5, "eta": 0.0}
    with pytest.raises(OptionError, match="steps must be an integer >= 1, got 0"):
        DiffusionOptions(steps=0)
    with pytest.raises(OptionError, match="eta"):
        DiffusionOptions(eta=True)
    with pytest.raises(OptionError, match="warm_start"):
        GuidedOptions(warm_start=1.5)
    with pytest.raises(OptionError, match="refine must be one of never, static, close, always, got 'sometimes'"):
        GuidedOptions(refine="sometimes")
    with pytest.raises(OptionError, match="guidance.iterations must be >= 0, got -1"):
        GuidedOptions(guidance={"iterations": -1})


def test_an_option_error_names_the_keyword_or_the_flag_and_survives_pickling():
    error = pickle.loads(pickle.dumps(OptionError("guidance", "must be in (0, 1], got 2.0", key="dcbf_alpha")))
    assert str(error) == "guidance.dcbf_alpha must be in (0, 1], got 2.0"
    assert error.flag_message() == "--guidance dcbf_alpha must be in (0, 1], got 2.0"
    assert OptionError("warm_start", "must be >= 0").flag_message() == "--warm-start must be >= 0"


@pytest.mark.parametrize("value", [1.5, 2**32, True, -1, "3", np.float64(3.0)])
def test_check_seed_refuses_what_is_not_a_seed(value):
    with pytest.raises(ConfigError, match=r"seed must be an integer in \[0, 2\*\*32\)"):
        check_seed(value)


def test_check_seed_takes_python_and_numpy_integers():
    assert check_seed(np.int64(3)) == 3 and type(check_seed(np.int64(3))) is int
    assert check_seed(0) == 0 and check_seed(2**32 - 1) == 2**32 - 1
    with pytest.raises(ConfigError, match="replan_seed must be"):
        check_seed(-1, name="replan_seed")


def test_the_command_line_seed_follows_the_same_rule(tmp_path, capsys):
    assert seed(str(2**32 - 1)) == 2**32 - 1
    for text in ("1.5", str(2**32), "-1"):
        with pytest.raises(argparse.ArgumentTypeError):
            seed(text)
    argv = ["simulate", "--scene", "circle", "--episodes", "1", "--planners", "vo", "--seed", "-1"]
    assert "argument --seed: expected an integer in [0, 2**32)" in _one_line_error(capsys, argv, tmp_path)


@pytest.mark.parametrize("name", ["straight", "vo", "human", "cobl", "diffuser"])
@pytest.mark.parametrize("seed", [1.5, 2**32, -1, True, "3"])
def test_planners_refuse_the_seeds_the_command_line_refuses(name, seed):
    from cobl.planners.registry import make_planner
    from cobl.scenarios import get_suite

    scenario = get_suite("single-agent")[0]
    planner = make_planner(name)
    for call in (lambda: planner.plan(scenario, 1, seed), lambda: planner.plan_many([scenario], 1, seed)):
        with pytest.raises(ConfigError, match=r"seed must be an integer in \[0, 2\*\*32\)"):
            call()


def test_consecutive_seeds_of_plan_many_wrap_at_the_seed_limit():
    from cobl.planners.registry import make_planner
    from cobl.scenarios import get_suite

    scenario = get_suite("single-agent")[0]
    assert len(make_planner("vo").plan_many([scenario, scenario], 1, 2**32 - 1)) == 2
