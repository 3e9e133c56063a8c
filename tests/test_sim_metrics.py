"""Closed-loop metrics on hand-made episodes."""

import json

import numpy as np
import pytest

from cobl.sim.metrics import (
    accelerations, approach_backtrack, approach_time, episode_metrics, intrusion, jerks, min_distance, path_length,
    summarize, velocities,
)
from cobl.sim.records import Episode


def _episode(robot_x, people=None, outcome="success", goal=(1.0, 0.0), replan_times=(0.1,), wall=1.0, robot_y=None):
    x = np.asarray(robot_x, dtype=float)
    y = np.zeros_like(x) if robot_y is None else np.asarray(robot_y, dtype=float)
    robot = np.stack([x, y])
    N = x.size - 1
    people = np.zeros((0, 2, N + 1)) if people is None else np.asarray(people, dtype=float)
    return Episode(scene="hand", planner="p", index=0, seed=0, outcome=outcome, dt=0.1, robot=robot,
                   controls=np.diff(robot, axis=-1) / 0.1, people=people, start=robot[:, 0], goal=np.asarray(goal, float),
                   robot_radius=0.3, human_radius=0.3, goal_tolerance=0.3, timeout_s=20.0, collision_time_s=None,
                   collision_ticks=0, replan_ticks=np.arange(len(replan_times)), replan_times_s=np.asarray(replan_times, float),
                   plans=np.zeros((len(replan_times), 2, 0)), wall_time_s=wall)


# x = 0, 0.1, 0.3, 0.6, 1.0 m every 0.1 s: v = 1, 2, 3, 4 m/s; a = 10 m/s² each; jerk 0
X = [0.0, 0.1, 0.3, 0.6, 1.0]


def test_kinematics():
    ep = _episode(X)
    np.testing.assert_allclose(velocities(ep)[0], [1, 2, 3, 4])
    np.testing.assert_allclose(accelerations(ep), [10, 10, 10])
    np.testing.assert_allclose(jerks(ep), [0, 0], atol=1e-9)
    assert path_length(ep) == pytest.approx(1.0)
    m = episode_metrics(ep)
    assert m["acceleration_mean"] == pytest.approx(10.0) and m["acceleration_max"] == pytest.approx(10.0)
    assert m["time_to_goal"] == pytest.approx(0.4)


def test_jerk_of_a_velocity_step():
    # v = 0, 0, 1, 1 m/s: a = 0, 10, 0 m/s²; jerk = 100, 100 m/s³
    ep = _episode([0.0, 0.0, 0.0, 0.1, 0.2])
    np.testing.assert_allclose(accelerations(ep), [0, 10, 0])
    np.testing.assert_allclose(jerks(ep), [100, 100])


def test_turning_of_a_right_angle_and_the_median_jerk():
    # east 0.2 m, then north 0.2 m: one turn of π/2; a straight path turns 0
    ep = _episode([0.0, 0.1, 0.2, 0.2, 0.2], robot_y=[0.0, 0.0, 0.0, 0.1, 0.2])
    assert episode_metrics(ep)["turning"] == pytest.approx(np.pi / 2)
    assert episode_metrics(_episode(X))["turning"] == pytest.approx(0.0)
    # per-episode mean jerks 0, 100 and 0 m/s³: the median is 0, the mean 33.3
    summary = summarize([_episode(X), _episode([0.0, 0.0, 0.0, 0.1, 0.2]), _episode(X)])
    assert summary["jerk"]["median"] == pytest.approx(0.0, abs=1e-9)
    assert summary["jerk"]["mean"] == pytest.approx(100 / 3)
    assert summary["turning"]["mean"] == pytest.approx(0.0)


def test_min_distance_between_ticks_and_intrusion():
    # a person standing at (0.5, 1.1): the robot passes under it between x = 0.3 and 0.6
    person = np.repeat(np.array([[0.5, 1.1]])[:, :, None], 5, axis=2)
    ep = _episode(X, people=person)
    assert min_distance(ep) == pytest.approx(1.1)
    # centre distances at the 5 points: 1.208, 1.170, 1.118, 1.105, 1.208 -> 3 of 5 below 1.2 m
    assert intrusion(ep) == pytest.approx(60.0)


def test_min_distance_ignores_absent_people_and_is_inf_alone():
    assert min_distance(_episode(X)) == np.inf
    person = np.full((1, 2, 5), np.nan)
    person[0, :, 4] = [1.0, 0.5]
    assert min_distance(_episode(X, people=person)) == pytest.approx(0.5)


def test_approach_backtrack_and_time():
    # distances to the goal at x = 1: 0.9, 0.5, 0.2, 0.4, 0.1 -> backed off 0.2 m after 0.5
    ep = _episode([0.1, 0.5, 0.8, 0.6, 0.9])
    assert approach_backtrack(ep) == pytest.approx(0.2)
    assert approach_time(ep) == pytest.approx(0.4)  # first within 1 m at t = 0, ended at 0.4 s
    assert approach_backtrack(_episode(X)) == pytest.approx(0.0)
    assert approach_backtrack(_episode([-5.0, -4.9], goal=(5.0, 0.0))) is None


def test_summarize_rates_percentiles_and_strict_json():
    a = _episode(X, replan_times=[0.1, 0.2], wall=0.2)
    b = _episode([0.0, 0.1, 0.2], outcome="collision", replan_times=[0.3, 0.4], wall=0.2)
    r = summarize([a, b])
    assert r["episodes"] == 2
    assert (r["success_rate"], r["collision_rate"], r["timeout_rate"], r["planner_failure_rate"]) == (50.0, 50.0, 0.0, 0.0)
    assert r["time_to_goal"] == {"mean": pytest.approx(0.4), "std": pytest.approx(0.0)}  # successes only
    assert r["replan_time_s"]["p50"] == pytest.approx(0.25)
    assert r["replan_time_s"]["p95"] == pytest.approx(0.385)  # numpy linear interpolation of 0.1 … 0.4
    assert r["realtime_factor"] == pytest.approx((0.4 + 0.2) / 0.4)
    assert r["min_distance"] == {"mean": None, "std": None, "min": None}  # nobody around: no finite distance
    assert r["acceleration"]["max"] == pytest.approx(10.0)
    json.dumps(r, allow_nan=False)  # strict JSON: undefined values are None, never NaN


def test_summarize_needs_episodes():
    with pytest.raises(ValueError):
        summarize([])
