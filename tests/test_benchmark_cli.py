"""Benchmark runner, report tables, figures and the command line (no data needed)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from matplotlib.figure import Figure

from cobl.cli import DEMO_PLANNERS, main
from cobl.eval.benchmark import plan_arrays, run_benchmark, save_benchmark
from cobl.eval.report import PAPER_TABLE1, PAPER_TABLE2, format_table
from cobl.planners.base import BasePlanner
from cobl.planners.registry import make_planner
from cobl.scenarios.single_agent import single_agent_scenario
from cobl.types import Scenario
from cobl.viz import plot_scene, plot_trajectories

AGGREGATE_KEYS = {"episodes", "invalid", "invalid_rate", "collision_rate", "wall_collision_rate", "out_of_limits_rate", "goal_error",
                  "smoothness", "min_clearance", "wall_clearance", "path_length", "path_length_ratio", "turning", "loops",
                  "plan_time_s"}


class NoisyPlanner(BasePlanner):
    """A stochastic test planner: straight line plus seeded noise; counts plan_many calls."""

    name = "noisy"
    deterministic = False

    def __init__(self):
        self.calls = []

    def plan_many(self, scenarios, n_samples=1, seed=0):
        self.calls.append((len(scenarios), n_samples, seed))
        return super().plan_many(scenarios, n_samples, seed)

    def _plan(self, scenario, n_samples, rng):
        velocity = (scenario.goal - scenario.start) / (scenario.horizon * scenario.dt)
        noise = 0.1 * rng.standard_normal((n_samples, 2, scenario.horizon))
        return velocity[None, :, None] + noise


def _two_scenarios():
    one = single_agent_scenario()
    far = np.full((3, 2, 81), 50.0)
    far[2, :, 40:] = np.nan
    two = Scenario("three-far", start=[0, 0], goal=[0, 5], obstacles=far, collision_radius=0.7)
    return [one, two]


def test_run_benchmark_calls_plan_many_once_and_counts_episodes():
    noisy = NoisyPlanner()
    result = run_benchmark("single-agent", _two_scenarios(), ["straight", noisy], episodes=4, seed=3, progress=False)
    assert noisy.calls == [(2, 4, 3)]
    assert result.planners["straight"].n_samples == 1
    assert result.planners["straight"].aggregate["episodes"] == 2
    assert result.planners["noisy"].aggregate["episodes"] == 8
    assert set(result.planners["noisy"].aggregate) == AGGREGATE_KEYS
    assert result.planners["straight"].aggregate["collision_rate"] == 50.0  # head-on hit, far ones miss
    arrays = plan_arrays(result)
    assert arrays["noisy/controls"].shape == (8, 2, 80)
    assert arrays["noisy/states"].shape == (8, 2, 81)
    assert arrays["noisy/obstacles"].shape == (8, 3, 2, 81)  # padded to the largest Q
    assert np.all(np.isnan(arrays["noisy/obstacles"][:4, 1:]))  # single-agent has Q = 1
    np.testing.assert_array_equal(arrays["noisy/goals"][4:], [[0.0, 5.0]] * 4)
    np.testing.assert_array_equal(arrays["noisy/scenario_index"], [0, 0, 0, 0, 1, 1, 1, 1])


def test_default_episodes_per_suite():
    noisy = NoisyPlanner()
    run_benchmark("single-agent", [single_agent_scenario()], [noisy], progress=False)
    run_benchmark("ucy", [single_agent_scenario()], [noisy], progress=False)
    run_benchmark("human", [single_agent_scenario()], [noisy], progress=False)
    assert [c[1] for c in noisy.calls] == [50, 25, 1]
    with pytest.raises(ValueError, match="unique"):
        run_benchmark("ucy", [single_agent_scenario()], ["straight", "straight"], progress=False)


def test_format_table_layout_and_paper_values():
    aggregate = {"episodes": 1, "collision_rate": 12.5, "goal_error": {"mean": 0.4, "std": 0.2},
                 "smoothness": {"mean": 1.0, "std": 0.0}}
    table = format_table({"cbf-qp": aggregate})
    assert table.splitlines()[0] == ("| Method | Collision (%) | Invalid (%) | Out of limits (%) | Goal error (m) | "
                                     "Smoothness | Path ratio (median) | Turning (rad) |")
    assert "| CBF-QP | 12.5 | – | – | 0.40 ± 0.20 | 1.00 ± 0.00 | – | – |" in table
    full = {**aggregate, "invalid_rate": 25.0, "out_of_limits_rate": 50.0,
            "path_length_ratio": {"mean": 1.3, "std": 0.1, "median": 1.25}, "turning": {"mean": 3.0, "std": 1.0}}
    assert "| CBF-QP | 12.5 | 25.0 | 50.0 | 0.40 ± 0.20 | 1.00 ± 0.00 | 1.25 | 3.00 ± 1.00 |" in format_table({"cbf-qp": full})
    with_paper = format_table({"cbf-qp": aggregate, "vo": aggregate}, PAPER_TABLE1["single-agent"])
    assert "| 12.5 (0) | – | – | 0.40 ± 0.20 (0.13) | 1.00 ± 0.00 (10.78) | – | – |" in with_paper
    assert "1.00 ± 0.00 (2.00)" in with_paper
    names = {"cobl", "dcobl", "cob", "dcol", "cobl-minus", "cbf-qp", "vo", "diffuser", "human"}
    assert set(PAPER_TABLE1["single-agent"]) == names and set(PAPER_TABLE1["ucy"]) == names
    assert PAPER_TABLE1["ucy"]["cbf-qp"]["collision_rate"] == 62.5
    assert PAPER_TABLE1["ucy"]["cobl"]["goal_error"] == (0.41, 0.20)
    assert PAPER_TABLE1["single-agent"]["cobl-minus"] is None
    assert PAPER_TABLE2["init"]["cobl"]["collision_rate"] == 19.5


def test_figures_are_returned():
    result = run_benchmark("x", _two_scenarios(), ["straight", NoisyPlanner()], episodes=3, progress=False)
    fig = plot_trajectories({n: r.plans[0] for n, r in result.planners.items()}, result.scenarios[0])
    panels = [a for a in fig.axes if a.get_visible() and a.get_label() != "<colorbar>"]
    assert isinstance(fig, Figure) and len(panels) == 2
    fig = plot_trajectories(result.planners["noisy"].plans[1], result.scenarios[1].obstacles, collision_radius=0.7)
    assert isinstance(fig, Figure)
    shared = [single_agent_scenario(), single_agent_scenario()]
    fig = plot_scene(shared, [result.planners["noisy"].plans[0]] * 2)
    assert isinstance(fig, Figure)
    with pytest.raises(ValueError, match="plans for"):
        plot_scene(shared, [result.planners["noisy"].plans[0]])


def test_save_benchmark_writes_shared_scene_figures(tmp_path):
    shared = [single_agent_scenario(), single_agent_scenario()]
    paths = save_benchmark(run_benchmark("ucy", shared, ["straight"], progress=False), tmp_path)
    assert {"results", "table", "plans", "trajectories", "scene", "scene_straight"} <= set(paths)


def test_cli_demo_writes_documented_outputs(tmp_path, capsys):
    assert {"straight", "cbf-qp", "vo"} <= set(DEMO_PLANNERS)
    out = tmp_path / "demo"
    assert main(["demo", "--planners", "straight,cbf-qp", "--out", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "| Method | Collision (%) | Invalid (%) | Out of limits (%) | Goal error (m) | Smoothness |" in printed
    results = json.loads((out / "results.json").read_text())
    assert results["suite"] == "single-agent" and results["seed"] == 0 and isinstance(results["hardware"], str)
    assert list(results["planners"]) == ["straight", "cbf-qp"]
    assert set(results["planners"]["straight"]) == AGGREGATE_KEYS
    assert set(results["planners"]["cbf-qp"]) == AGGREGATE_KEYS | {"qp_infeasible_steps", "speed_limited_steps"}
    for aggregate in results["planners"].values():
        assert set(aggregate["goal_error"]) == {"mean", "std"}
    assert results["planners"]["straight"]["collision_rate"] == 100.0
    assert "CBF-QP" in (out / "table.md").read_text()
    assert (out / "trajectories.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with np.load(out / "plans.npz") as plans:
        assert plans["cbf-qp/controls"].shape == (1, 2, 80)
        assert plans["cbf-qp/states"].shape == (1, 2, 81)
        assert plans["cbf-qp/obstacles"].shape == (1, 1, 2, 81)
        assert plans["straight/goals"].tolist() == [[10.0, 0.0]]
        assert plans["straight/starts"].tolist() == [[0.0, 0.0]]


def _scenario_file(tmp_path, **changes):
    data = {"start": [0, 0], "goal": [6, 0], "collision_radius": 0.7,
            "obstacles": [{"position": [3, 3], "velocity": [0, -0.5]}]}
    data.update(changes)
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(data))
    return path


def test_cli_plan_with_json_scenario(tmp_path, capsys):
    out = tmp_path / "plan"
    rc = main(["plan", "--scenario", str(_scenario_file(tmp_path)), "--planner", "straight", "--out", str(out)])
    assert rc == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["planner"] == "straight" and metrics["overall"]["episodes"] == 1
    assert metrics["overall"]["goal_error"]["mean"] == pytest.approx(0.0, abs=1e-9)
    assert (out / "trajectories.png").is_file() and (out / "plans.npz").is_file()
    assert "scene" in capsys.readouterr().out
    with np.load(out / "plans.npz") as plans:  # the benchmark's layout
        assert plans["straight/controls"].shape == (1, 2, 80)
        assert plans["straight/scenario_index"].tolist() == [0]
        assert plans["straight/goals"].tolist() == [[6.0, 0.0]]


def test_cli_errors_return_2_without_traceback(tmp_path, capsys):
    bad = _scenario_file(tmp_path, dt=-1)
    assert main(["plan", "--scenario", str(bad), "--planner", "straight", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "dt: must be positive" in err and "Traceback" not in err
    assert main(["plan", "--scenario", "no-such-scene", "--planner", "straight"]) == 2
    assert "neither a suite" in capsys.readouterr().err
    assert main(["plan", "--scenario", "single-agent", "--planner", "nope"]) == 2
    assert "unknown planner" in capsys.readouterr().err
    assert main(["benchmark", "--suite", "single-agent", "--planners", "nope"]) == 2
    assert main(["benchmark", "--suite", "ucy", "--planners", "straight", "--data-dir", str(tmp_path / "none")]) == 2
    assert "ETH/UCY data not found" in capsys.readouterr().err


def test_cli_data_check(tmp_path, capsys):
    rows = []
    for frame in range(0, 400, 10):  # two pedestrians, 40 annotations = 15.6 s each
        rows.append(f"{frame}\t1\t{0.02 * frame:.3f}\t1.0")
        rows.append(f"{frame}\t2\t5.0\t{0.01 * frame:.3f}")
    (tmp_path / "students001.txt").write_text("\n".join(rows) + "\n")
    (tmp_path / "biwi_eth.txt").write_text("0\t1\t1.0\t2.0\n10\t1\t1.1\t2.0\n20\t1\t1.2\n")
    assert main(["data", "check", "--data-dir", str(tmp_path)]) == 1
    captured = capsys.readouterr()
    assert f"{tmp_path / 'biwi_eth.txt'}:3:" in captured.err
    line = next(l for l in captured.out.splitlines() if l.startswith("students001.txt"))
    assert line.split()[1:3] == ["2", "2"]  # pedestrians, tracks
    assert int(line.split()[3]) > 0  # windows
    (tmp_path / "biwi_eth.txt").unlink()
    assert main(["data", "check", "--data-dir", str(tmp_path)]) == 0
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["data", "check", "--data-dir", str(empty)]) == 2
    assert "holds none of the expected files" in capsys.readouterr().err


def test_python_dash_m_cobl():
    done = subprocess.run([sys.executable, "-m", "cobl", "--help"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0
    for command in ("demo", "plan", "benchmark", "data"):
        assert command in done.stdout


# ---------------------------------------------------------------- several seeds
def test_run_benchmark_seeds_reruns_only_stochastic_planners():
    from cobl.eval.benchmark import run_benchmark_seeds, summarise_seeds

    noisy = NoisyPlanner()
    by_seed = run_benchmark_seeds("x", _two_scenarios(), ["straight", noisy], episodes=2, seeds=[0, 1, 2], progress=False)
    assert [c[2] for c in noisy.calls] == [0, 1, 2]
    assert by_seed[0].planners["straight"] is by_seed[2].planners["straight"]  # planned once
    summary = summarise_seeds(by_seed)
    assert summary["straight"]["seeds"] == [0] and summary["straight"]["collision_rate"]["std"] is None
    assert summary["noisy"]["seeds"] == [0, 1, 2] and len(summary["noisy"]["goal_error"]["per_seed"]) == 3
    assert summary["noisy"]["episodes"] == 3 * 4
    assert "±" in format_table(summary).splitlines()[3]


def test_cli_benchmark_over_seeds(tmp_path, capsys):
    out = tmp_path / "seeds"
    rc = main(["benchmark", "--suite", "single-agent", "--planners", "straight,cobl", "--seeds", "0,1,2",
               "--episodes", "2", "--steps", "2", "--no-figures", "--out", str(out)])
    assert rc == 0
    results = json.loads((out / "results.json").read_text())
    assert results["seeds"] == [0, 1, 2] and "seed" not in results
    cobl_row = results["planners"]["cobl"]
    assert cobl_row["seeds"] == [0, 1, 2] and cobl_row["episodes"] == 6
    assert set(cobl_row["goal_error"]) == {"mean", "std", "per_seed"} and len(cobl_row["goal_error"]["per_seed"]) == 3
    assert cobl_row["goal_error"]["mean"] == pytest.approx(np.mean(cobl_row["goal_error"]["per_seed"]))
    assert cobl_row["goal_error"]["std"] == pytest.approx(np.std(cobl_row["goal_error"]["per_seed"], ddof=1))
    assert results["planners"]["straight"]["seeds"] == [0]
    for seed in (0, 1, 2):
        per_seed = json.loads((out / f"seed-{seed}" / "results.json").read_text())
        assert per_seed["seed"] == seed and per_seed["planners"]["cobl"]["episodes"] == 2
    table = (out / "table.md").read_text()
    assert "seeds 0,1,2" in table and "mean ± std across seeds" in table
    row = next(line for line in table.splitlines() if line.startswith("| CoBL |"))
    assert row.split(" | ")[1].count("±") == 1 and "(0)" in row  # "mean ± std (paper)"


# ---------------------------------------------------------------- suite registry
def test_a_registered_suite_is_everywhere(tmp_path, monkeypatch, capsys):
    from cobl.eval.benchmark import default_episodes
    from cobl.scenarios import SUITE_REGISTRY, SuiteSpec, get_suite, resolve_scenarios

    def tiny(data_dir):
        return [Scenario(f"tiny/{k}", start=[0, 0], goal=[4, k], obstacles=np.zeros((0, 2, 81))) for k in range(2)]

    monkeypatch.setitem(SUITE_REGISTRY, "tiny", SuiteSpec(tiny, 3, False, "two empty scenes"))
    assert default_episodes("tiny") == 3
    assert [s.name for s in get_suite("tiny")] == ["tiny/0", "tiny/1"]
    assert [s.name for s in resolve_scenarios("tiny/1")] == ["tiny/1"]
    out = tmp_path / "tiny"
    assert main(["benchmark", "--suite", "tiny", "--planners", "straight,cobl", "--steps", "2", "--out", str(out)]) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["settings"]["episodes_per_scenario"] == {"straight": 1, "cobl": 3}
    assert main(["plan", "--scenario", "tiny/0", "--planner", "vo", "--out", str(tmp_path / "plan")]) == 0
    assert "two empty scenes" in " ".join(main_help(capsys, ["benchmark", "--help"]).split())


def main_help(capsys, argv):
    capsys.readouterr()
    assert main(argv) == 0
    return capsys.readouterr().out


# ---------------------------------------------------------------- progress and logging
def test_plan_many_reports_progress_through_the_hook():
    from cobl.planners.base import plan_many_with_progress

    done = []
    plans = plan_many_with_progress(make_planner("straight"), _two_scenarios(), 3, 0, done.append)
    assert len(plans) == 2 and done == [3, 3]  # BasePlanner.plan_many: after each scenario
    done.clear()
    plan_many_with_progress(NoisyPlanner(), _two_scenarios(), 2, 0, done.append)  # no progress keyword
    assert done == [4]


@pytest.mark.parametrize("flags", [["-q"], ["--quiet"], ["-v"], []])
@pytest.mark.parametrize("before", [True, False])
def test_global_flags_before_or_after_the_subcommand(flags, before, tmp_path, capsys):
    command = ["plan", "--scenario", "single-agent", "--planner", "straight", "--out", str(tmp_path / "o")]
    assert main(flags + command if before else command + flags) == 0
    err = capsys.readouterr().err
    if flags == ["-v"]:
        assert "cobl: info: straight: 1 scenario(s) x 1 sample(s), seed 0" in err
    else:
        assert err == ""  # stderr is no terminal here: no progress bars either


def test_progress_bars_can_be_forced(capsys):
    from cobl.eval.benchmark import run_planner

    run_planner(NoisyPlanner(), _two_scenarios(), 2, progress=True)
    assert "noisy" in capsys.readouterr().err
    run_planner(NoisyPlanner(), _two_scenarios(), 2, progress=False)
    assert capsys.readouterr().err == ""


# ---------------------------------------------------------------- structure
def test_viz_does_not_import_eval():
    code = "import sys, cobl.viz; bad = [m for m in sys.modules if m.startswith('cobl.eval')]; assert not bad, bad"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr


def test_figures_mark_the_given_collisions():
    result = run_benchmark("x", _two_scenarios(), ["straight"], progress=False)
    run = result.planners["straight"]
    fig = plot_trajectories({"straight": run.plans[0]}, result.scenarios[0], collided=run.collided()[:1])
    assert "100% collide" in fig.axes[0].get_title()
    with pytest.raises(ValueError, match="collision flags must have shape"):
        plot_trajectories(run.plans[0], result.scenarios[0], collided=[np.zeros(3, bool)])


def test_plan_writes_the_benchmark_layout(tmp_path):
    from cobl.eval.benchmark import read_plans

    out = tmp_path / "plan"
    assert main(["plan", "--scenario", "crossing/0-1", "--planner", "vo", "--samples", "2", "--out", str(out)]) == 0
    with np.load(out / "plans.npz") as arrays:
        assert sorted(arrays.files) == sorted(f"vo/{k}" for k in ("controls", "states", "obstacles", "goals", "starts",
                                                                  "scenario_index", "plan_time_s"))
        assert arrays["vo/controls"].shape == (2, 2, 80) and arrays["vo/scenario_index"].tolist() == [0, 0]
    (plan,) = read_plans(out / "plans.npz", 1)["vo"]
    assert plan.n_samples == 2 and plan.states.shape == (2, 2, 81)
