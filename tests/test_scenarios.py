"""Scenario builders: single-agent geometry, knowledge levels, JSON files, suites (without data);
the human suite's windows against the raw file (with data)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from cobl.scenarios import SUITES, ScenarioFormatError, get_suite, load_scenario, resolve_scenarios, save_scenario
from cobl.scenarios.io import scenario_from_dict
from cobl.scenarios.knowledge import LEVELS, extrapolate, known_index, with_knowledge
from cobl.scenarios.single_agent import single_agent_scenario
from cobl.types import Robot, Scenario


# ---------------------------------------------------------------- single agent
def test_single_agent_geometry():
    s = single_agent_scenario()
    assert s.name == "single-agent"
    np.testing.assert_array_equal(s.start, [0.0, 0.0])
    np.testing.assert_array_equal(s.goal, [10.0, 0.0])
    assert s.obstacles.shape == (1, 2, 81)
    np.testing.assert_allclose(s.obstacles[0, :, 0], [10.0, 0.0])
    np.testing.assert_allclose(s.obstacles[0, :, -1], [0.0, 0.0], atol=1e-12)
    # constant velocity -1.25 m/s along x (10 m in 8 s), y stays 0
    np.testing.assert_allclose(s.known_obstacle_velocities[0, 0], -1.25)
    np.testing.assert_allclose(s.known_obstacle_velocities[0, 1], 0.0)
    assert s.barrier_radius == 1.0 and s.collision_radius == 1.0
    assert s.dt == 0.1 and s.horizon == 80
    np.testing.assert_array_equal(s.known_obstacles, s.obstacles)


# ---------------------------------------------------------------- knowledge levels
def _turning_obstacle(dt=0.1, horizon=80):
    """+x at 1 m/s for 4 s, then +y at 2 m/s: [1, 2, T+1]."""
    t = np.arange(horizon + 1) * dt
    x = np.minimum(t, 4.0)
    y = 2.0 * np.maximum(t - 4.0, 0.0)
    return np.stack([x, y])[None]


def test_known_index_per_level():
    assert [known_index(level, 0.1, 80) for level in LEVELS] == [80, 40, 20, 0]
    with pytest.raises(ValueError, match="unknown knowledge level"):
        known_index("1s", 0.1, 80)


def test_extrapolate_four_seconds_keeps_going_straight():
    traj = _turning_obstacle()
    out = extrapolate(traj, 40, 0.1)
    np.testing.assert_allclose(out[:, :, :41], traj[:, :, :41])
    # after 4 s: constant +x at 1 m/s from (4, 0) instead of turning to +y
    t_after = np.arange(41) * 0.1
    np.testing.assert_allclose(out[0, 0, 40:], 4.0 + t_after, atol=1e-12)
    np.testing.assert_allclose(out[0, 1, 40:], 0.0, atol=1e-12)


def test_extrapolate_two_seconds_and_init():
    traj = _turning_obstacle()
    two = extrapolate(traj, 20, 0.1)
    np.testing.assert_allclose(two[0, :, -1], [2.0 + 6.0, 0.0], atol=1e-12)  # x_20 = 2, then 6 s at 1 m/s
    init = extrapolate(traj, 0, 0.1)
    np.testing.assert_allclose(init[0, :, -1], [8.0, 0.0], atol=1e-12)  # first control 1 m/s for 8 s
    np.testing.assert_allclose(init[0, :, 0], traj[0, :, 0])


def test_extrapolate_absent_obstacle_stays_unknown():
    traj = _turning_obstacle()
    traj[0, :, 30:] = np.nan  # leaves at 3 s
    out = extrapolate(traj, 40, 0.1)
    assert np.all(np.isnan(out[0, :, 40:]))
    np.testing.assert_array_equal(out[0, :, :30], traj[0, :, :30])


def test_with_knowledge_changes_only_known_obstacles():
    base = Scenario("turn", start=[0, 0], goal=[5, 0], obstacles=_turning_obstacle())
    partial = with_knowledge(base, "4s")
    np.testing.assert_array_equal(partial.obstacles, base.obstacles)
    assert not np.allclose(partial.known_obstacles, base.obstacles)
    assert partial.metadata["knowledge"] == "4s" and partial.metadata["known_index"] == 40
    full = with_knowledge(base, "full")
    np.testing.assert_array_equal(full.known_obstacles, base.obstacles)


# ---------------------------------------------------------------- JSON files
def _valid(**changes) -> dict:
    data = {
        "dt": 0.1,
        "horizon": 80,
        "start": [0.0, 0.0],
        "goal": [6.0, 1.0],
        "barrier_radius": 1.0,
        "collision_radius": 0.7,
        "obstacles": [
            {"trajectory": [[5.0 - 0.05 * t, 0.0] for t in range(81)]},
            {"position": [0.0, 5.0], "velocity": [0.0, -0.5]},
            {"trajectory": [[3.0, 3.0]] * 81},
        ],
        "name": "mine",
    }
    data.update(changes)
    return data


def _write(tmp_path, data, name="s.json"):
    path = tmp_path / name
    path.write_text(json.dumps(data) if not isinstance(data, str) else data)
    return path


def test_load_valid_file_expands_constant_velocity(tmp_path):
    s = load_scenario(_write(tmp_path, _valid()))
    assert s.name == "mine" and s.num_obstacles == 3 and s.collision_radius == 0.7
    t = np.arange(81) * 0.1
    np.testing.assert_allclose(s.obstacles[1, 0], 0.0)
    np.testing.assert_allclose(s.obstacles[1, 1], 5.0 - 0.5 * t)


def test_defaults_and_name_from_file_stem(tmp_path):
    data = {"start": [0, 0], "goal": [1, 0], "obstacles": []}
    s = load_scenario(_write(tmp_path, data, "tiny.json"))
    assert (s.name, s.dt, s.horizon, s.num_obstacles) == ("tiny", 0.1, 80, 0)


def _bad_trajectory_length():
    data = _valid()
    data["obstacles"].append({"trajectory": [[0.0, 0.0]] * 80})
    return data


def _nan_point():
    data = _valid()
    data["obstacles"][0]["trajectory"][5] = [float("nan"), 0.0]
    return data


@pytest.mark.parametrize(
    "data, field, fragment",
    [
        (_bad_trajectory_length(), "obstacles[3].trajectory", "expected 81 points, got 80"),
        ({k: v for k, v in _valid().items() if k != "start"}, "start", "missing"),
        ({k: v for k, v in _valid().items() if k != "obstacles"}, "obstacles", "missing"),
        (_valid(goal=[1.0]), "goal", "expected [x, y]"),
        (_valid(goal=[1.0, "a"]), "goal[1]", "expected a number"),
        (_valid(dt=-0.1), "dt", "must be positive"),
        (_valid(dt=0), "dt", "must be positive"),
        (_valid(barrier_radius=0.0), "barrier_radius", "must be positive"),
        (_valid(collision_radius=-1), "collision_radius", "must be positive"),
        (_valid(horizon=8.5), "horizon", "positive integer"),
        (_valid(speed=2), "(top level)", "unknown keys ['speed']"),
        (_valid(obstacles=[{"position": [0, 0]}]), "obstacles[0].velocity", "missing"),
        (_valid(obstacles=[{"position": [0, 0], "velocity": [0, 0], "radius": 1}]), "obstacles[0]", "unknown keys"),
        (_valid(obstacles=[{"shape": "circle"}]), "obstacles[0]", "expected a 'trajectory'"),
        (_valid(obstacles={"trajectory": []}), "obstacles", "expected a list"),
        (_valid(name=""), "name", "non-empty string"),
        (_valid(robot={"dynamics": "tank"}), "robot.dynamics", "expected one of"),
        (_valid(robot={"wheels": 2}), "robot", "unknown keys ['wheels']"),
        (_valid(robot={"heading": 7.0}), "robot.heading", "within ±2π"),
        (_valid(robot={"velocity": [2.5, 0.0]}), "robot.velocity", "above the robot's max_speed 2"),
        (_valid(robot={"max_speed": 0}), "robot.max_speed", "must be positive"),
        (_valid(robot={"dynamics": "unicycle", "turn_rate": 0.5}), "robot.turn_rate", "known only with its velocity"),
        (_valid(robot={"velocity": [1.0, 0.0], "turn_rate": 0.5}), "robot.turn_rate", "is a unicycle's"),
        (_valid(robot={"dynamics": "unicycle", "velocity": [1.0, 0.0], "turn_rate": 2.5}), "robot.turn_rate",
         "above the robot's omega_max 2"),
        (_valid(robot=[1]), "robot", "expected an object"),
        ([1, 2], "(top level)", "expected a JSON object"),
    ],
)
def test_invalid_files_name_the_field(tmp_path, data, field, fragment):
    path = _write(tmp_path, data)
    with pytest.raises(ScenarioFormatError) as info:
        load_scenario(path)
    assert info.value.field == field
    message = str(info.value)
    assert f"{field}: " in message and fragment in message
    assert str(path) in message
    assert isinstance(info.value, ValueError)


def test_nan_and_infinity_are_rejected(tmp_path):
    with pytest.raises(ScenarioFormatError, match="not allowed"):
        load_scenario(_write(tmp_path, json.dumps(_nan_point())))  # json.dumps writes NaN
    with pytest.raises(ScenarioFormatError, match="not valid JSON"):
        load_scenario(_write(tmp_path, "{not json"))
    with pytest.raises(ScenarioFormatError, match="cannot read"):
        load_scenario(tmp_path / "missing.json")
    # a direct dict with NaN (no JSON parsing) is caught by the number check
    with pytest.raises(ScenarioFormatError, match=r"obstacles\[0\].trajectory\[5\]\[0\]: must be finite"):
        scenario_from_dict(_nan_point())


def test_round_trip_keeps_everything(tmp_path):
    obstacles = np.random.default_rng(1).normal(size=(3, 2, 41))
    obstacles[1, :, 30:] = np.nan  # absent at the end -> null points
    s = Scenario("round/trip", start=[0.1, -0.2], goal=[4.0, 1.0 / 3.0], obstacles=obstacles, dt=0.2,
                 horizon=40, barrier_radius=1.25, collision_radius=0.7)
    path = tmp_path / "rt.json"
    save_scenario(s, path)
    back = load_scenario(path)
    assert (back.name, back.dt, back.horizon, back.barrier_radius, back.collision_radius) == (
        s.name, s.dt, s.horizon, s.barrier_radius, s.collision_radius)
    np.testing.assert_array_equal(back.start, s.start)
    np.testing.assert_array_equal(back.goal, s.goal)
    np.testing.assert_array_equal(back.obstacles, s.obstacles)  # NaN positions compare equal here
    assert json.loads(path.read_text())["obstacles"][1]["trajectory"][35] is None


def test_a_robot_round_trips_and_defaults_to_a_single_integrator_at_rest(tmp_path):
    robot = Robot(dynamics="unicycle", radius=0.25, max_speed=1.2, heading=-0.5, omega_max=3.0)
    s = Scenario("robot", start=[0.0, 0.0], goal=[4.0, 1.0], obstacles=np.zeros((0, 2, 81)), robot=robot)
    save_scenario(s, tmp_path / "r.json")
    assert load_scenario(tmp_path / "r.json").robot == robot
    di = Robot(dynamics="double-integrator", velocity=(0.5, -0.5), a_max=1.5)
    save_scenario(dataclasses.replace(s, robot=di), tmp_path / "d.json")
    assert load_scenario(tmp_path / "d.json").robot == di
    turning = Robot(dynamics="unicycle", heading=0.3, velocity=(0.8, 0.2), turn_rate=-0.4)
    save_scenario(dataclasses.replace(s, robot=turning), tmp_path / "t.json")
    assert load_scenario(tmp_path / "t.json").robot == turning
    save_scenario(dataclasses.replace(s, robot=Robot()), tmp_path / "s.json")
    assert "robot" not in json.loads((tmp_path / "s.json").read_text())
    assert load_scenario(tmp_path / "s.json").robot == Robot()


# ---------------------------------------------------------------- suites
def test_get_suite_single_agent_and_levels():
    assert SUITES == ("single-agent", "ucy", "knowledge", "human", "crossing", "crossing-dev", "crowd-dev", "crowd-dev-knowledge",
                      "crowd-dense-dev-knowledge", "crowd-test", "crowd-test-knowledge", "crowd-dense-test-knowledge",
                      "corridor", "doorway", "room", "corridor-dev", "doorway-dev", "room-dev")
    (s,) = get_suite("single-agent")
    assert s.name == "single-agent"
    (init,) = get_suite("single-agent", knowledge="init")
    np.testing.assert_allclose(init.known_obstacles, s.obstacles)  # constant velocity: exact
    assert init.metadata["knowledge"] == "init"
    with pytest.raises(ValueError, match="unknown suite"):
        get_suite("nope")
    with pytest.raises(ValueError, match="unknown knowledge level"):
        get_suite("single-agent", knowledge="5s")


def test_resolve_scenarios(tmp_path):
    assert [s.name for s in resolve_scenarios("single-agent")] == ["single-agent"]
    path = _write(tmp_path, _valid())
    assert [s.name for s in resolve_scenarios(str(path))] == ["mine"]
    with pytest.raises(ValueError, match="neither a suite"):
        resolve_scenarios(str(tmp_path / "absent.json"))


def test_documented_example_is_valid(tmp_path):
    from pathlib import Path

    guide = Path(__file__).resolve().parents[1] / "docs" / "guide" / "scenarios.md"
    text = guide.read_text(encoding="utf-8")
    block = text.split("```json", 1)[1].split("```", 1)[0]
    s = load_scenario(_write(tmp_path, block))
    assert s.name == "crossing" and s.num_obstacles == 2 and s.horizon == 4
    assert np.isnan(s.obstacles[1, 0, 3])


def test_crossing_scenes_are_seeded_and_cross_the_path():
    from cobl.scenarios import get_suite
    from cobl.scenarios.crossing import crossing_scenarios

    a, b = crossing_scenarios(12, seed=3), crossing_scenarios(12, seed=3)
    assert [s.name for s in a] == [f"crossing/3-{k}" for k in range(12)]
    for s, t in zip(a, b):
        np.testing.assert_array_equal(s.obstacles, t.obstacles)
        assert 6.0 <= np.linalg.norm(s.goal - s.start) <= 10.0
        assert 1 <= s.num_obstacles <= 5 and s.collision_radius == 0.7
        # the straight-line robot meets every walker within ~1 m at some time
        line = s.start[:, None] + (s.goal - s.start)[:, None] * np.linspace(0, 1, 81)
        closest = np.linalg.norm(s.obstacles - line[None], axis=1).min(axis=1)
        assert closest.min() < 1.5
    assert len(get_suite("crossing")) == 40 and len(get_suite("crossing-dev")) == 20
    assert get_suite("crossing-dev")[0].name == "crossing/100-0"


# ---------------------------------------------------------------- human suite (data)
@pytest.mark.parametrize("seed", [0, 1])
def test_every_human_window_is_covered_by_recorded_annotations(data_dir, seed):
    """Each chosen pedestrian's raw 2.5 Hz annotations cover the whole 8 s window
    without a missing annotation, so all 81 states are interpolated inside the recorded track."""
    from cobl.data.eth_ucy import FRAME_STEP, NATIVE_DT
    from cobl.scenarios.human import human_scenarios

    raw = np.loadtxt(data_dir / "students003.txt")
    scenarios = human_scenarios(data_dir, seed=seed)
    assert len(scenarios) == 200
    for s in scenarios:
        frames = set(raw[raw[:, 1] == s.metadata["pedestrian_id"], 0].astype(int).tolist())
        first = s.metadata["start_time_s"] / NATIVE_DT * FRAME_STEP  # fractional between annotations
        last = first + s.horizon * s.dt / NATIVE_DT * FRAME_STEP
        lo = int(np.floor(first / FRAME_STEP + 1e-9)) * FRAME_STEP
        hi = int(np.ceil(last / FRAME_STEP - 1e-9)) * FRAME_STEP
        assert set(range(lo, hi + 1, FRAME_STEP)) <= frames, s.name
        assert s.reference_states.shape == (2, 81) and np.all(np.isfinite(s.reference_states))
