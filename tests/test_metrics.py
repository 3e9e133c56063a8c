"""Metrics against hand-computed 3-step episodes (dt = 1 s so that controls = displacements)."""

import dataclasses
import json
import math

import numpy as np
import pytest

from cobl.eval.metrics import METRIC_KEYS, aggregate, concat_metrics, episode_metrics
from cobl.types import Plan, Scenario

NAN = np.nan


def make_plan(states, plan_time=(0.5, 1.5)):
    states = np.asarray(states, dtype=np.float64)  # [n, 2, T+1]
    return Plan("hand", np.diff(states, axis=-1) / 1.0, states, np.asarray(plan_time[: states.shape[0]]))


# Sample 0: (0,0) (1,0) (2,0) (3,0): straight along x at 1 m/s.
# Sample 1: (0,0) (1,0.5) (2,1) (2,1): controls (1,.5) (1,.5) (0,0).
STATES = [
    [[0.0, 1.0, 2.0, 3.0], [0.0, 0.0, 0.0, 0.0]],
    [[0.0, 1.0, 2.0, 2.0], [0.0, 0.5, 1.0, 1.0]],
]
# Obstacle 0 sits at (1, 1). Obstacle 1 is present only at t = 3, at (3, 2) (2 m and √2 m from the
# samples' ends); at t = 1 only its x is finite (y NaN): it counts as absent there too. A NaN that
# leaked into the distances would turn min_clearance into NaN.
OBSTACLES = np.array(
    [
        [[1.0, 1.0, 1.0, 1.0], [1.0, 1.0, 1.0, 1.0]],
        [[NAN, 1.0, NAN, 3.0], [NAN, NAN, NAN, 2.0]],
    ]
)


def scenario(obstacles=OBSTACLES, collision_radius=1.0, goal=(3.0, 0.0)):
    return Scenario("hand", start=(0.0, 0.0), goal=goal, obstacles=obstacles, dt=1.0, horizon=3,
                    collision_radius=collision_radius)


def test_episode_metrics_hand_values():
    m = episode_metrics(make_plan(STATES), scenario())
    assert set(m) == set(METRIC_KEYS)
    assert all(v.shape == (2,) for v in m.values())
    # sample 0 touches obstacle 0 at exactly 1 m (t = 1): not a collision; sample 1 is 0.5 m away.
    assert m["collision"].dtype == bool
    assert m["collision"].tolist() == [False, True]
    np.testing.assert_allclose(m["min_clearance"], [1.0, 0.5], atol=1e-12)
    np.testing.assert_allclose(m["goal_error"], [0.0, math.sqrt(2.0)], atol=1e-12)
    # control differences: sample 0 none; sample 1 (0,0) then (-1,-0.5).
    np.testing.assert_allclose(m["smoothness"], [0.0, math.sqrt(1.25)], atol=1e-12)
    np.testing.assert_allclose(m["path_length"], [3.0, 2.0 * math.sqrt(1.25)], atol=1e-12)
    np.testing.assert_allclose(m["plan_time_s"], [0.5, 1.5])


def test_collision_boundary_is_strict():
    plan = make_plan(STATES[:1])
    assert not episode_metrics(plan, scenario(collision_radius=1.0))["collision"][0]
    assert episode_metrics(plan, scenario(collision_radius=1.0 + 1e-9))["collision"][0]


@pytest.mark.parametrize("t", [0, 3])
def test_collision_counts_first_and_last_step(t):
    obstacles = np.full((1, 2, 4), NAN)
    obstacles[0, :, t] = np.asarray(STATES[0])[:, t] + [0.0, 0.999]
    m = episode_metrics(make_plan(STATES[:1]), scenario(obstacles=obstacles))
    assert m["collision"][0]
    np.testing.assert_allclose(m["min_clearance"], [0.999])


def test_scored_against_true_not_known_obstacles():
    known = np.full_like(OBSTACLES[:1], 50.0)  # the planner believed the obstacle was far away
    sc = Scenario("hand", start=(0.0, 0.0), goal=(3.0, 0.0), obstacles=OBSTACLES[:1], known_obstacles=known,
                  dt=1.0, horizon=3)
    assert episode_metrics(make_plan(STATES), sc)["collision"].tolist() == [False, True]


@pytest.mark.parametrize("obstacles", [np.zeros((0, 2, 4)), np.full((2, 2, 4), NAN)])
def test_no_present_obstacle_means_infinite_clearance(obstacles):
    m = episode_metrics(make_plan(STATES), scenario(obstacles=obstacles))
    assert np.all(np.isinf(m["min_clearance"]))
    assert not m["collision"].any()


def test_horizon_mismatch_raises():
    plan = make_plan(np.zeros((1, 2, 5)))
    with pytest.raises(ValueError, match="horizon"):
        episode_metrics(plan, scenario())


def test_aggregate_numbers_and_json():
    m = episode_metrics(make_plan(STATES), scenario())
    agg = aggregate(m)
    assert agg["episodes"] == 2
    assert agg["collision_rate"] == pytest.approx(50.0)
    r2 = math.sqrt(2.0)
    assert agg["goal_error"] == pytest.approx({"mean": r2 / 2, "std": r2 / 2})  # population std
    assert agg["smoothness"] == pytest.approx({"mean": math.sqrt(1.25) / 2, "std": math.sqrt(1.25) / 2})
    assert agg["min_clearance"] == pytest.approx({"mean": 0.75, "std": 0.25})
    assert agg["path_length"]["mean"] == pytest.approx((3.0 + 2.0 * math.sqrt(1.25)) / 2)
    assert agg["plan_time_s"] == pytest.approx({"mean": 1.0, "std": 0.5})
    assert set(agg) == {"episodes", "invalid", "invalid_rate", "collision_rate", "wall_collision_rate", "goal_error",
                        "smoothness", "min_clearance", "wall_clearance", "path_length", "path_length_ratio", "turning",
                        "loops", "plan_time_s", "out_of_limits_rate"}
    assert agg["wall_collision_rate"] == 0.0 and agg["wall_clearance"] == {"mean": None, "std": None}
    assert agg["invalid"] == 0 and agg["invalid_rate"] == 0.0
    assert json.loads(json.dumps(agg, allow_nan=False)) == agg


def test_aggregate_excludes_infinite_clearance():
    with_obstacle = episode_metrics(make_plan(STATES), scenario())
    without = episode_metrics(make_plan(STATES), scenario(obstacles=np.zeros((0, 2, 4))))
    both = concat_metrics([with_obstacle, without])
    agg = aggregate(both)
    assert agg["episodes"] == 4 and agg["collision_rate"] == pytest.approx(25.0)
    assert agg["min_clearance"] == pytest.approx({"mean": 0.75, "std": 0.25})
    none = aggregate(without)
    assert none["min_clearance"] == {"mean": None, "std": None}
    json.dumps(none, allow_nan=False)


def test_concat_metrics_keeps_order():
    a = {"goal_error": np.array([1.0, 2.0]), "collision": np.array([True, False])}
    b = {"collision": np.array([True]), "goal_error": np.array([3.0])}
    out = concat_metrics([a, b])
    np.testing.assert_array_equal(out["goal_error"], [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(out["collision"], [True, False, True])
    with pytest.raises(ValueError):
        concat_metrics([a, {"goal_error": np.array([1.0])}])
    with pytest.raises(ValueError):
        concat_metrics([])


def test_aggregate_rejects_bad_input():
    m = episode_metrics(make_plan(STATES), scenario())
    with pytest.raises(ValueError, match="lack"):
        aggregate({k: v for k, v in m.items() if k != "smoothness"})
    with pytest.raises(ValueError, match="lengths"):
        aggregate({**m, "goal_error": np.zeros(3)})
    with pytest.raises(ValueError, match="zero"):
        aggregate({k: v[:0] for k, v in m.items()})


# ---------------------------------------------------------------- invalid plans
@pytest.mark.parametrize("where", ["controls", "states"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_non_finite_plan_is_invalid_and_a_collision(where, bad):
    states = np.array(STATES)
    plan = make_plan(states)
    controls = plan.controls.copy()
    if where == "controls":
        controls[1, 0, 1] = bad
    else:
        states[1, 1, 2] = bad
    plan = Plan("hand", controls, states, plan.plan_time_s)
    far = np.full((1, 2, 4), 50.0)  # nothing near: only invalidity can make a collision
    m = episode_metrics(plan, scenario(obstacles=far))
    assert m["invalid"].tolist() == [False, True]
    assert m["collision"].tolist() == [False, True]
    for key in ("goal_error", "smoothness", "min_clearance", "path_length", "path_length_ratio", "turning", "loops"):
        assert np.isfinite(m[key][0]) and np.isnan(m[key][1]), key
    agg = aggregate(m)
    assert agg["invalid"] == 1 and agg["invalid_rate"] == 50.0 and agg["collision_rate"] == 50.0
    assert agg["goal_error"] == {"mean": 0.0, "std": 0.0}  # the valid sample only
    assert agg["path_length"]["mean"] == pytest.approx(3.0)


def test_all_invalid_aggregates_to_none():
    states = np.full((2, 2, 4), np.nan)
    agg = aggregate(episode_metrics(make_plan(states), scenario()))
    assert agg["invalid"] == 2 and agg["collision_rate"] == 100.0
    assert agg["goal_error"] == {"mean": None, "std": None}
    assert agg["path_length_ratio"] == {"mean": None, "std": None, "median": None}


# ---------------------------------------------------------------- plan quality
def _path(points, dt=1.0):
    """A plan through ``points [T+1, 2]`` (one sample), its scenario from the first to the last point."""
    states = np.asarray(points, dtype=np.float64).T[None]  # [1, 2, T+1]
    plan = Plan("hand", np.diff(states, axis=-1) / dt, states, [0.0])
    sc = Scenario("path", start=states[0, :, 0], goal=states[0, :, -1], obstacles=np.zeros((0, 2, states.shape[-1])),
                  dt=dt, horizon=states.shape[-1] - 1)
    return episode_metrics(plan, sc)


def test_straight_line_has_ratio_one_and_no_turning():
    m = _path([[0, 0], [1, 0], [2, 0], [3, 0]])
    assert m["path_length_ratio"][0] == pytest.approx(1.0)
    assert m["turning"][0] == 0.0 and m["loops"][0] == 0.0


def test_full_circle_turns_two_pi():
    n = 80
    angle = np.linspace(0.0, 2 * np.pi, n + 1)
    points = np.stack([np.cos(angle), np.sin(angle)], axis=1)  # 0.785 m/s around a 1 m circle
    m = _path(points, dt=0.1)
    # n segments, n − 1 turns of 2π/n each
    assert m["turning"][0] == pytest.approx(2 * np.pi * (n - 1) / n, rel=1e-9)
    assert m["loops"][0] == 0.0  # 79/80 of a turn
    twice = _path(np.concatenate([points[:-1], points[:-1], points[-1:]]), dt=0.1)
    assert twice["turning"][0] == pytest.approx(2 * np.pi * (2 * n - 1) / n, rel=1e-9)
    assert twice["loops"][0] == 1.0


def test_square_path_turns_three_right_angles():
    # 1 m sides at 1 m/s: (0,0) -> (1,0) -> (1,1) -> (0,1) -> (0,0.5); goal 0.5 m from start
    m = _path([[0, 0], [1, 0], [1, 1], [0, 1], [0, 0.5]])
    assert m["turning"][0] == pytest.approx(3 * np.pi / 2)
    assert m["path_length"][0] == pytest.approx(3.5)
    assert m["path_length_ratio"][0] == pytest.approx(3.5 / 0.5)


def test_turning_ignores_stops_and_wraps_angles():
    # a stop (two equal points) between two legs: the heading change is counted once, not via a
    # zero-length segment; a left turn of 3π/2 is a right turn of π/2
    m = _path([[0, 0], [1, 0], [1, 0], [1, 0.01], [1, -1]], dt=1.0)
    # segment 3 (0.01 m/s) is below MOVING_SPEED: the turn is (1,0) -> (0,-1) = π/2
    assert m["turning"][0] == pytest.approx(np.pi / 2)


def test_back_and_forth_turns_pi_each_time():
    m = _path([[0, 0], [1, 0], [0, 0], [1, 0]])
    assert m["turning"][0] == pytest.approx(2 * np.pi)
    assert m["loops"][0] == 1.0


def test_ratio_is_undefined_when_the_goal_is_the_start():
    m = _path([[0, 0], [1, 0], [0, 0]])
    assert np.isnan(m["path_length_ratio"][0]) and not m["invalid"][0]
    agg = aggregate(m)
    assert agg["path_length_ratio"] == {"mean": None, "std": None, "median": None}
    json.dumps(agg, allow_nan=False)


def test_aggregate_reports_the_path_ratio_median():
    parts = [_path([[0, 0], [1, 0], [2, 0]]), _path([[0, 0], [1, 1], [2, 0]]), _path([[0, 0], [1, 3], [2, 0]])]
    agg = aggregate(concat_metrics(parts))
    ratios = [1.0, np.sqrt(2.0), np.sqrt(10.0)]
    assert agg["path_length_ratio"]["median"] == pytest.approx(np.sqrt(2.0))
    assert agg["path_length_ratio"]["mean"] == pytest.approx(np.mean(ratios))


def test_across_seeds_summarises_rates_and_means():
    from cobl.eval.metrics import across_seeds

    runs = [aggregate(episode_metrics(make_plan(STATES), scenario())) for _ in range(3)]
    runs[1] = {**runs[1], "collision_rate": 20.0}
    summary = across_seeds(runs)
    assert summary["episodes"] == 6 and summary["invalid"] == 0
    assert summary["collision_rate"]["per_seed"] == [50.0, 20.0, 50.0]
    assert summary["collision_rate"]["mean"] == pytest.approx(40.0)
    assert summary["collision_rate"]["std"] == pytest.approx(np.std([50, 20, 50], ddof=1))
    assert summary["goal_error"]["per_seed"] == [runs[0]["goal_error"]["mean"]] * 3
    assert summary["goal_error"]["std"] == pytest.approx(0.0)
    single = across_seeds(runs[:1])
    assert single["collision_rate"] == {"mean": 50.0, "std": None, "per_seed": [50.0]}


def test_wall_collisions_and_clearance_by_hand():
    """Two paths along y = 0.5 and y = 0.1 beside a wall on y = 0 (robot radius 0.3 m): the
    first keeps 0.2 m of clearance, the second touches (0.1 − 0.3 = −0.2 m); people collisions
    are not wall collisions."""
    from cobl.geometry import StaticGeometry
    from cobl.types import Robot

    T = 3
    states = np.stack([np.stack([np.linspace(0, 2, T + 1), np.full(T + 1, y)]) for y in (0.5, 0.1)])
    wall = StaticGeometry.build(walls=[[[-5.0, 0.0], [5.0, 0.0]]])
    s = dataclasses.replace(scenario(obstacles=np.zeros((0, 2, T + 1))), static=wall, robot=Robot(radius=0.3))
    m = episode_metrics(make_plan(states), s)
    assert m["wall_clearance"] == pytest.approx([0.2, -0.2])
    assert m["wall_collision"].tolist() == [False, True] and not m["collision"].any()
    agg = aggregate(m)
    assert agg["wall_collision_rate"] == 50.0 and agg["wall_clearance"]["mean"] == pytest.approx(0.0)


def test_controls_outside_the_robots_bounds_are_counted():
    from cobl.eval.metrics import out_of_limits
    from cobl.types import Robot

    s = Scenario("limits", start=[0, 0], goal=[1, 0], obstacles=np.zeros((0, 2, 4)), horizon=3)
    fast = np.array([[[1.0, 2.5, 1.0], [0.0, 0.0, 0.0]], [[1.0, 1.0, 1.0], [1.0, 1.0, 1.0]]])  # 2.5 m/s; √2 m/s
    np.testing.assert_array_equal(out_of_limits(fast, s), [True, False])
    uni = dataclasses.replace(s, robot=Robot(dynamics="unicycle", omega_max=1.0))
    turns = np.array([[[1.0, 1.0, 1.0], [0.5, 1.5, 0.0]], [[1.0, -0.1, 1.0], [0.0, 0.0, 0.0]], [[1.0, 1.0, 1.0], [1.0, -1.0, 0.0]]])
    np.testing.assert_array_equal(out_of_limits(turns, uni), [True, True, False])  # ω 1.5 > 1; v < 0; inside
    di = dataclasses.replace(s, robot=Robot(dynamics="double-integrator", a_max=2.0, max_speed=0.25))
    acc = np.array([[[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]], [[1.0, 1.0, 0.0], [0.0, 0.0, 0.0]]])  # v reaches 0.1, then 0.2 m/s
    np.testing.assert_array_equal(out_of_limits(acc, di), [False, False])
    np.testing.assert_array_equal(out_of_limits(acc * 3, di), [True, True])  # 3 m/s² > 2
    nan = np.full((1, 2, 3), np.nan)
    assert out_of_limits(nan, s)[0]
