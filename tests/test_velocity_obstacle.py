"""Velocity Obstacle baseline: the cone test on hand cases and the planner's guarantees."""

import time

import numpy as np
import pytest

from cobl.eval.metrics import episode_metrics
from cobl.planners.base import rollout_np
from cobl.planners.cbf_qp import obstacles_at
from cobl.planners.registry import make_planner
from cobl.planners.velocity_obstacle import VelocityObstaclePlanner, in_velocity_obstacle, time_to_collision
from cobl.scenarios.single_agent import single_agent_scenario
from cobl.types import Scenario


def test_head_on_is_inside():
    assert in_velocity_obstacle([1.0, 0.0], [5.0, 0.0], [0.0, 0.0], radius=1.0, time_horizon=10.0)
    assert in_velocity_obstacle([1.0, 0.0], [5.0, 0.0], [-1.0, 0.0], radius=1.0, time_horizon=3.0)  # closing 2 m/s


def test_look_ahead_limits_the_cone():
    # closing at 1 m/s from 5 m: contact (4 m travelled) after 4 s, not within 2 s.
    assert not in_velocity_obstacle([1.0, 0.0], [5.0, 0.0], [0.0, 0.0], radius=1.0, time_horizon=2.0)
    assert in_velocity_obstacle([1.0, 0.0], [5.0, 0.0], [0.0, 0.0], radius=1.0, time_horizon=4.01)


def test_perpendicular_fast_is_outside():
    assert not in_velocity_obstacle([0.0, 5.0], [5.0, 0.0], [0.0, 0.0], radius=1.0, time_horizon=10.0)
    # obstacle coming at 1 m/s, robot crossing at 3 m/s: closest approach √22.5 m.
    assert not in_velocity_obstacle([0.0, 3.0], [5.0, 0.0], [-1.0, 0.0], radius=1.0, time_horizon=10.0)
    # receding is outside too
    assert not in_velocity_obstacle([-1.0, 0.0], [5.0, 0.0], [0.0, 0.0], radius=1.0, time_horizon=10.0)


def test_boundary_is_strict():
    # the ray along +x passes exactly 1 m from (3, 1): grazing is not inside; 0.999 m is.
    assert not in_velocity_obstacle([1.0, 0.0], [3.0, 1.0], [0.0, 0.0], radius=1.0, time_horizon=10.0)
    assert in_velocity_obstacle([1.0, 0.0], [3.0, 0.999], [0.0, 0.0], radius=1.0, time_horizon=10.0)


def test_same_velocity_and_overlap():
    # zero relative velocity: inside iff already overlapping
    assert not in_velocity_obstacle([1.0, 1.0], [2.0, 0.0], [1.0, 1.0], radius=1.0, time_horizon=10.0)
    assert in_velocity_obstacle([1.0, 1.0], [0.5, 0.0], [1.0, 1.0], radius=1.0, time_horizon=10.0)
    assert in_velocity_obstacle([-9.0, 0.0], [0.5, 0.0], [0.0, 0.0], radius=1.0, time_horizon=0.0)


def test_vectorised_matches_scalar_loop():
    rng = np.random.default_rng(0)
    v, p, uq = rng.normal(size=(7, 1, 2)) * 2, rng.normal(size=(1, 4, 2)) * 3, rng.normal(size=(1, 4, 2))
    inside = in_velocity_obstacle(v, p, uq, radius=1.0, time_horizon=2.0)
    assert inside.shape == (7, 4) and inside.dtype == bool
    for i in range(7):
        for j in range(4):
            assert inside[i, j] == in_velocity_obstacle(v[i, 0], p[0, j], uq[0, j], 1.0, 2.0)
    assert 0 < inside.sum() < inside.size


def test_time_to_collision_hand_cases():
    np.testing.assert_allclose(time_to_collision([1.0, 0.0], [5.0, 0.0], [0.0, 0.0], 1.0), 4.0)
    np.testing.assert_allclose(time_to_collision([1.0, 0.0], [5.0, 0.0], [-1.0, 0.0], 1.0), 2.0)
    assert time_to_collision([0.0, 0.0], [0.5, 0.0], [0.0, 0.0], 1.0) == 0.0  # overlapping
    assert time_to_collision([-1.0, 0.0], [5.0, 0.0], [0.0, 0.0], 1.0) == np.inf  # receding
    assert time_to_collision([1.0, 0.0], [3.0, 1.0], [0.0, 0.0], 1.0) == np.inf  # grazing


def check_choices(planner, sc, plan):
    """Every step: the chosen velocity is outside every cone whenever some candidate is, and is
    the admissible candidate closest to u_pref; at fallback steps none is admissible."""
    T, dt = sc.horizon, sc.dt
    radius = sc.barrier_radius if planner.radius is None else planner.radius
    vel = sc.known_obstacle_velocities
    for t in range(T):
        x = plan.states[0, :, t]
        u = plan.controls[0, :, t]
        x_q, u_q = obstacles_at(sc.known_obstacles, vel, t)
        tau = (T - t) * dt if planner.time_horizon is None else planner.time_horizon
        u_pref = planner.preferred_velocity(x, sc.goal, T - t, dt)
        candidates = np.concatenate([u_pref[None], planner.grid])
        admissible = ~in_velocity_obstacle(candidates[:, None], (x_q - x)[None], u_q[None], radius, tau).any(axis=1)
        if t in planner.last_fallback_steps:
            assert not admissible.any()
            continue
        assert admissible.any()
        assert not in_velocity_obstacle(u[None], (x_q - x)[None], u_q[None], radius, tau).any()
        best = np.min(np.linalg.norm(candidates[admissible] - u_pref, axis=1))
        assert np.linalg.norm(u - u_pref) <= best + 1e-12


def test_single_agent_scene():
    sc = single_agent_scenario()
    planner = make_planner("vo")
    assert isinstance(planner, VelocityObstaclePlanner) and planner.deterministic
    t0 = time.perf_counter()
    plan = planner.plan(sc, n_samples=2)
    assert time.perf_counter() - t0 < 0.5  # ~0.015 s on a laptop core; generous for shared CI
    np.testing.assert_allclose(plan.states, rollout_np(sc.start, plan.controls, sc.dt), atol=1e-12)
    np.testing.assert_array_equal(plan.controls[0], plan.controls[1])
    m = episode_metrics(plan, sc)
    assert not m["collision"].any()
    assert np.all(m["goal_error"] < 0.35)  # paper Table I: 0.33
    assert np.all(np.linalg.norm(plan.controls, axis=1) <= planner.max_speed + 1e-12)
    assert np.abs(plan.states[0, 1]).max() > 0.5  # it went around
    assert planner.last_fallback_steps == []
    check_choices(planner, sc, plan)


def crossing_scenario(horizon=60):
    """Three pedestrians crossing the robot's line; one leaves early, one enters late."""
    s = np.arange(horizon + 1) * 0.1
    obs = np.full((3, 2, horizon + 1), np.nan)
    obs[0] = [4.0 + 0.0 * s, -3.0 + 1.0 * s]  # crossing upwards at x = 4
    obs[1, :, :40] = [7.0 - 0.5 * s[:40], 2.5 - 1.0 * s[:40]]  # crossing downwards, gone at t = 40
    obs[2, :, 20:] = [7.5 - 1.2 * (s[20:] - 2.0), 0.3 + 0.0 * s[20:]]  # head-on-ish from t = 20
    return Scenario("crossing", start=(0.0, 0.0), goal=(8.0, 0.0), obstacles=obs, horizon=horizon)


@pytest.mark.parametrize("options", [{}, {"time_horizon": 2.0}, {"radius": 1.2, "n_headings": 36}])
def test_crossing_scene_choices_are_outside_the_cones(options):
    sc = crossing_scenario()
    planner = VelocityObstaclePlanner(**options)
    plan = planner.plan(sc)
    assert np.all(np.isfinite(plan.controls))
    check_choices(planner, sc, plan)
    assert not episode_metrics(plan, sc)["collision"][0]


def test_obstacle_appearing_on_the_robot_uses_the_fallback():
    sc0 = single_agent_scenario(horizon=20)
    obs = np.full((1, 2, 21), np.nan)
    obs[0, 0, 5:], obs[0, 1, 5:] = 1.4, 0.3  # robot is at (1, 0) at t = 5 (2 m/s): 0.5 m away
    sc = Scenario("pop-up", start=sc0.start, goal=sc0.goal, obstacles=obs, horizon=20)
    planner = VelocityObstaclePlanner()
    plan = planner.plan(sc)
    np.testing.assert_allclose(plan.states[0, :, 5], [1.0, 0.0], atol=1e-12)
    assert planner.last_fallback_steps and planner.last_fallback_steps[0] == 5
    check_choices(planner, sc, plan)
    # it moves away from the obstacle and is clear of it within a few steps
    d = np.linalg.norm(plan.states[0, :, 5:8] - obs[0, :, 5:8], axis=0)
    assert d[1] > d[0] and d[2] > d[1]
    assert len(planner.last_fallback_steps) < 5


def test_overlap_fallback_leaves_soonest():
    planner = VelocityObstaclePlanner()
    # obstacle centre 0.5 m ahead, R = 1: backing off at 2 m/s exits after (−1 + 2)/4 = 0.25 s.
    u, admissible = planner.choose(np.array([1.0, 0.0]), np.array([[0.5, 0.0]]), np.zeros((1, 2)), 1.0, 8.0)
    assert not admissible
    np.testing.assert_allclose(u, [-2.0, 0.0], atol=1e-12)


def test_fallback_maximises_time_to_collision():
    planner = VelocityObstaclePlanner()
    u_pref = np.array([1.0, 0.0])
    p, uq = np.array([[1.5, 0.0]]), np.array([[-10.0, 0.0]])  # too fast to dodge within τ = 8 s
    u, admissible = planner.choose(u_pref, p, uq, radius=1.0, time_horizon=8.0)
    assert not admissible
    candidates = np.concatenate([u_pref[None], planner.grid])
    ttc = time_to_collision(candidates, p, uq, 1.0)
    np.testing.assert_allclose(time_to_collision(u, p[0], uq[0], 1.0), ttc.max())
    assert ttc.max() > time_to_collision(u_pref, p[0], uq[0], 1.0)


def test_no_obstacle_follows_preferred_velocity_clipped():
    planner = VelocityObstaclePlanner(max_speed=1.0)
    u, admissible = planner.choose(np.array([0.3, 0.4]), np.zeros((0, 2)), np.zeros((0, 2)), 1.0, 1.0)
    assert admissible
    np.testing.assert_array_equal(u, [0.3, 0.4])
    np.testing.assert_allclose(planner.preferred_velocity(np.zeros(2), np.array([3.0, 4.0]), 5, 0.1), [0.6, 0.8])
    sc = Scenario("empty", start=(0.0, 0.0), goal=(2.0, 1.0), obstacles=np.zeros((0, 2, 21)), horizon=20)
    plan = VelocityObstaclePlanner().plan(sc)
    np.testing.assert_allclose(plan.states[0, :, -1], [2.0, 1.0], atol=1e-12)


@pytest.mark.parametrize("kwargs", [{"max_speed": 0.0}, {"n_speeds": 0}, {"n_headings": 2.5},
                                    {"radius": -1.0}, {"time_horizon": 0.0}])
def test_rejects_bad_options(kwargs):
    with pytest.raises(ValueError):
        VelocityObstaclePlanner(**kwargs)


def test_vo_keeps_off_a_wall_across_its_way():
    """A wall across the straight line (x = 2, y in [-1, 1]): VO's path approaches it but keeps
    the robot's disc (radius 0.3) the margin (0.1) from it. (A greedy VO does not go round: the
    admissible velocity nearest the preferred one is a slowing approach, a local minimum.)"""
    from cobl.geometry import StaticGeometry
    from cobl.planners.velocity_obstacle import VelocityObstaclePlanner
    from cobl.types import Scenario

    wall = StaticGeometry.build(walls=[[[2.0, -1.0], [2.0, 1.0]]])
    scenario = Scenario("wall", start=[0.0, 0.0], goal=[4.0, 0.0], obstacles=np.zeros((0, 2, 81)), static=wall)
    plan = VelocityObstaclePlanner().plan(scenario)
    clearance = wall.distance_np(plan.states[0].T) - scenario.robot.radius
    assert clearance.min() >= 0.1 - 1e-9
    assert plan.states[0, 0, -1] > 1.5
    blind = VelocityObstaclePlanner().plan(Scenario("open", start=[0.0, 0.0], goal=[4.0, 0.0], obstacles=np.zeros((0, 2, 81))))
    assert (wall.distance_np(blind.states[0].T) - scenario.robot.radius).min() < 0
