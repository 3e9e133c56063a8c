"""``cobl simulate`` end to end (short episodes) and its argument checks."""

import json

import numpy as np
import pytest

from cobl.cli import main


def test_simulate_writes_results_table_and_episodes(tmp_path, capsys):
    out = tmp_path / "sim"
    code = main(["simulate", "--scene", "circle", "--humans", "orca", "--people", "3", "--planners", "straight,vo",
                 "--episodes", "2", "--seed", "1", "--out", str(out), "--no-progress"])
    assert code == 0
    printed = capsys.readouterr().out
    assert "| straight |" in printed and "| vo |" in printed
    results = json.loads((out / "results.json").read_text())  # strict JSON (no NaN literals)
    assert results["scene"] == "circle" and results["humans"] == "orca" and results["seed"] == 1
    for name in ("straight", "vo"):
        r = results["planners"][name]
        assert r["episodes"] == 2
        assert r["success_rate"] + r["collision_rate"] + r["timeout_rate"] + r["planner_failure_rate"] == pytest.approx(100.0)
        for key in ("time_to_goal", "path_length", "min_distance", "intrusion", "jerk", "replan_time_s", "realtime_factor"):
            assert key in r
    assert (out / "table.md").read_text().startswith("| Planner |")
    with np.load(out / "episodes.npz") as npz:
        robot = npz["vo/1/robot"]
        assert robot.shape[0] == 2 and npz["vo/1/people"].shape[:2] == (3, 2)
        np.testing.assert_allclose(robot[:, 0], [0, -4])
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # the temporary folder is gone


def test_same_seed_same_results(tmp_path):
    runs = []
    for name in ("a", "b"):
        out = tmp_path / name
        assert main(["simulate", "--scene", "square", "--people", "2", "--planners", "orca", "--episodes", "2",
                     "--seed", "4", "--out", str(out), "--no-progress"]) == 0
        with np.load(out / "episodes.npz") as npz:
            runs.append({k: npz[k] for k in npz.files})
    assert runs[0].keys() == runs[1].keys()
    for key in runs[0]:
        np.testing.assert_array_equal(runs[0][key], runs[1][key])


def test_animate_writes_a_gif(tmp_path):
    out = tmp_path / "anim"
    assert main(["simulate", "--scene", "circle", "--people", "1", "--planners", "orca", "--episodes", "1",
                 "--timeout", "1", "--out", str(out), "--animate", "--no-progress"]) == 0
    assert sorted(p.suffix for p in out.glob("episode_orca.*")) in ([".gif", ".png"], [".mp4", ".png"])


@pytest.mark.parametrize("argv, message", [
    (["--scene", "circle", "--humans", "replay"], "--humans replay"),
    (["--scene", "circle", "--predictor", "full"], "--predictor full"),
    (["--scene", "nowhere.json"], "--scene"),
    (["--scene", "circle", "--planners", "human"], "replays a recorded robot"),
    (["--scene", "circle", "--planners", "astar"], "unknown planner"),
    (["--scene", "circle", "--planners", "vo,vo"], "twice"),
    (["--scene", "circle", "--goal-tolerance", "0"], "--goal-tolerance"),
])
def test_bad_arguments_are_one_line_errors(tmp_path, capsys, argv, message):
    assert main(["simulate", *argv, "--out", str(tmp_path / "x"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cobl: error:") and message in err and err.count("\n") == 1


def test_replay_humans_on_a_file_scene_and_option_checks(tmp_path, capsys):
    scene = tmp_path / "walk.json"
    scene.write_text(json.dumps({"horizon": 80, "start": [0, 0], "goal": [3, 0],
                                 "obstacles": [{"position": [3, 2], "velocity": [0, -0.5]}]}))
    assert main(["simulate", "--scene", str(scene), "--planners", "straight", "--invisible",
                 "--out", str(tmp_path / "y"), "--no-progress"]) == 2
    assert "--invisible" in capsys.readouterr().err
    assert main(["simulate", "--scene", str(scene), "--planners", "straight", "--people", "3",
                 "--out", str(tmp_path / "y"), "--no-progress"]) == 2
    assert main(["simulate", "--scene", str(scene), "--humans", "replay", "--predictor", "full", "--planners", "straight",
                 "--out", str(tmp_path / "y"), "--no-progress"]) == 0
    results = json.loads((tmp_path / "y" / "results.json").read_text())
    assert results["planners"]["straight"]["episodes"] == 1


def test_refuses_a_foreign_output_folder(tmp_path, capsys):
    out = tmp_path / "busy"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert main(["simulate", "--scene", "circle", "--planners", "straight", "--out", str(out), "--no-progress"]) == 2
    assert "was not written by cobl" in capsys.readouterr().err and (out / "notes.txt").read_text() == "mine"
    assert (out / "notes.txt").read_text() == "mine"


def test_plans_start_from_the_robots_velocity_only_when_told():
    from cobl.cli import build_parser

    parse = build_parser().parse_args
    assert parse(["simulate", "--scene", "circle"]).start_from_velocity is None  # by the robot
    assert parse(["simulate", "--scene", "circle", "--start-from-velocity"]).start_from_velocity is True
