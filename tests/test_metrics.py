"""Metrics against hand-computed 3-step episodes (dt = 1 s so that controls = displacements)."""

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
    assert set(agg) == {"episodes", "collision_rate", "goal_error", "smoothness", "min_clearance",
                        "path_length", "plan_time_s"}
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
