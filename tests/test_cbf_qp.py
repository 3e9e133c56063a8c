"""CBF-QP baseline: the QP against the closed-form projection, and the planner's guarantees."""

import itertools

import numpy as np
import pytest
import scipy.sparse as sp
from qpsolvers import solve_qp

from cobl.planners.base import rollout_np
from cobl.planners.cbf_qp import CBFQPPlanner, obstacles_at, project_single_constraint
from cobl.planners.registry import make_planner
from cobl.eval.metrics import centre_distances, episode_metrics
from cobl.scenarios.single_agent import single_agent_scenario
from cobl.types import Scenario


def test_projection_hand_cases():
    np.testing.assert_allclose(project_single_constraint([1.0, 0.0], [1.0, 0.0], 2.0), [2.0, 0.0])
    np.testing.assert_allclose(project_single_constraint([1.0, 5.0], [1.0, 0.0], 0.0), [1.0, 5.0])  # inactive
    # a = (1, 1), b = 2 from u_nom = 0: lands on the line at (1, 1).
    np.testing.assert_allclose(project_single_constraint([0.0, 0.0], [1.0, 1.0], 2.0), [1.0, 1.0])
    with pytest.raises(ValueError):
        project_single_constraint([0.0, 0.0], [0.0, 0.0], 1.0)


def test_qp_matches_projection_on_random_single_constraints():
    rng = np.random.default_rng(0)
    planner = CBFQPPlanner(max_speed=1e3)  # a box far away: the unbounded QP
    active = 0
    for _ in range(40):
        u_nom, a = rng.normal(size=2) * 3, rng.normal(size=2)
        b = float(rng.normal() * 3)
        expected = project_single_constraint(u_nom, a, b)
        active += a @ u_nom < b
        direct = solve_qp(sp.csc_matrix(np.eye(2)), -u_nom, sp.csc_matrix(-a[None, :]), np.array([-b]),
                          solver="osqp", eps_abs=1e-10, eps_rel=1e-10)
        np.testing.assert_allclose(direct, expected, atol=1e-6)
        u, feasible = planner.filter(u_nom, a[None, :], np.array([b]))
        assert feasible
        np.testing.assert_allclose(u, expected, atol=1e-6)
    assert 5 < active < 35  # both branches were exercised


def brute_force_qp(u_nom, A, b):
    """Exact 2-D ``argmin ‖u − u_nom‖² s.t. A u ≥ b`` by enumerating active sets of size ≤ 2."""
    candidates = [u_nom] + [project_single_constraint(u_nom, a, bb) for a, bb in zip(A, b)]
    for i, j in itertools.combinations(range(len(b)), 2):
        if abs(np.linalg.det(A[[i, j]])) > 1e-6:
            candidates.append(np.linalg.solve(A[[i, j]], b[[i, j]]))
    feasible = [c for c in candidates if np.all(A @ c >= b - 1e-9)]
    return min(feasible, key=lambda c: float(np.sum((c - u_nom) ** 2))) if feasible else None


def test_qp_matches_brute_force_on_random_multi_constraints():
    rng = np.random.default_rng(1)
    planner = CBFQPPlanner(obstacles="all", max_speed=1e3)
    checked = infeasible = 0
    for _ in range(60):
        m = int(rng.integers(2, 5))
        angles = rng.uniform(0, 2 * np.pi, size=m)
        A = np.stack([np.cos(angles), np.sin(angles)], axis=1) * rng.uniform(0.5, 3, size=(m, 1))
        b = rng.normal(size=m)
        u_nom = rng.normal(size=2) * 2
        expected = brute_force_qp(u_nom, A, b)
        u, feasible = planner.filter(u_nom, A, b)
        if expected is None:  # conflicting half-planes
            assert not feasible
            infeasible += 1
            continue
        assert feasible
        np.testing.assert_allclose(u, expected, atol=1e-6)
        checked += 1
    assert checked > 30


def test_least_violating_fallback_hand_cases():
    # u_x >= 1 and u_x <= -1 conflict: ½(u−1)² + ½ρ[(1−u)² + (1+u)²] is least at u_x = 1/(1 + 2ρ).
    u, feasible = CBFQPPlanner().filter(np.array([1.0, 0.5]), np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([1.0, 1.0]))
    assert not feasible
    np.testing.assert_allclose(u, [1.0 / (1.0 + 2e6), 0.5], atol=1e-12)


def test_filter_with_box_and_infeasible_fallback():
    planner = CBFQPPlanner(max_speed=1.0)
    # u_x >= 0.5 with nominal (2, 3): the box clips to (1, 1).
    u, feasible = planner.filter(np.array([2.0, 3.0]), np.array([[1.0, 0.0]]), np.array([0.5]))
    assert feasible
    np.testing.assert_allclose(u, [1.0, 1.0], atol=1e-6)
    # u_x >= 2 cannot hold inside the box: least violation is u_x = 1 at the box edge.
    u, feasible = planner.filter(np.array([0.0, 0.3]), np.array([[1.0, 0.0]]), np.array([2.0]))
    assert not feasible
    np.testing.assert_allclose(u, [1.0, 0.3], atol=1e-5)


def test_constraint_rows_hand_computed():
    planner = CBFQPPlanner(alpha=2.0)
    A, b = planner.constraints(np.array([0.0, 0.0]), np.array([[3.0, 4.0]]), np.array([[1.0, 0.0]]), radius=1.0)
    # ∇h = 2(x − x_q) = (−6, −8); h = 25 − 1 = 24; b = ∇h·u_q − α h = −6 − 48.
    np.testing.assert_allclose(A, [[-6.0, -8.0]])
    np.testing.assert_allclose(b, [-54.0])


def test_obstacles_at_handles_absence_and_last_velocity():
    known = np.full((2, 2, 4), np.nan)
    known[0] = [[0.0, 1.0, 2.0, 3.0], [0.0, 0.0, 0.0, 0.0]]
    known[1, :, 1:3] = [[5.0, 5.0], [0.0, 2.0]]  # present at t = 1, 2 only, moving +y 2 m/step
    vel = np.diff(known, axis=-1) / 0.5
    pos, v = obstacles_at(known, vel, 0)
    np.testing.assert_allclose(pos, [[0.0, 0.0]])
    np.testing.assert_allclose(v, [[2.0, 0.0]])
    pos, v = obstacles_at(known, vel, 2)  # obstacle 1 leaves at t = 3: its previous velocity is used
    np.testing.assert_allclose(pos, [[2.0, 0.0], [5.0, 2.0]])
    np.testing.assert_allclose(v, [[2.0, 0.0], [0.0, 4.0]])


def barrier_values(plan, obstacles, radius):
    d = centre_distances(plan.states, obstacles)[0]  # [Q, T+1]
    return d**2 - radius**2


def test_single_agent_exact_qp_is_safe_and_deadlocks_head_on():
    sc = single_agent_scenario()
    planner = make_planner("cbf-qp", symmetry_breaking=0.0)
    assert planner.alpha == 1.0 and planner.obstacles == "nearest"
    plan = planner.plan(sc)
    np.testing.assert_allclose(plan.states, rollout_np(sc.start, plan.controls, sc.dt), atol=1e-12)
    m = episode_metrics(plan, sc)
    assert not m["collision"][0]
    h = barrier_values(plan, sc.obstacles, sc.barrier_radius)[0]
    # discrete-time consequence of ḣ ≥ −α h with α·dt = 0.1: h_{t+1} ≥ 0.9 h_t
    assert np.all(h[1:] >= 0.9 * h[:-1] - 1e-6)
    assert planner.last_infeasible_steps == []
    # The exact head-on QP has no lateral component (documented deadlock): the robot never
    # leaves the x-axis, so it does not reach the goal without symmetry breaking.
    np.testing.assert_array_equal(plan.states[0, 1], 0.0)
    assert m["goal_error"][0] > 5.0


def test_single_agent_unlimited_breaks_symmetry_and_reaches_goal():
    sc = single_agent_scenario()
    plan = CBFQPPlanner(max_speed=1e3).plan(sc, n_samples=2)
    m = episode_metrics(plan, sc)
    assert not m["collision"].any()
    assert np.all(m["goal_error"] < 0.05)
    assert np.all(np.abs(plan.states[:, 1]).max(axis=-1) > 1.0)  # it went around
    np.testing.assert_array_equal(plan.controls[0], plan.controls[1])  # deterministic samples
    # ... by a sidestep at 10 m/s at the last moment, which the default 2 m/s limit forbids:
    # the robot still passes safely but has no time left to reach the goal
    assert np.linalg.norm(plan.controls[0], axis=0).max() > 10.0
    limited = CBFQPPlanner().plan(sc)
    m = episode_metrics(limited, sc)
    assert not m["collision"][0] and m["goal_error"][0] > 5.0
    assert np.linalg.norm(limited.controls[0], axis=0).max() <= 2.0 + 1e-12
    assert limited.info["qp_infeasible_steps"] == 0 and limited.info["speed_limited_steps"] > 0


def pinch_scenario(gap=0.9, horizon=40):
    """Two static obstacles at (3, ±gap): no way between them for radius 1."""
    obs = np.zeros((2, 2, horizon + 1))
    obs[:, 0] = 3.0
    obs[0, 1], obs[1, 1] = gap, -gap
    return Scenario("pinch", start=(0.0, 0.0), goal=(6.0, 0.0), obstacles=obs, horizon=horizon)


def test_all_obstacles_option_respects_every_barrier_where_nearest_does_not():
    sc = pinch_scenario()
    nearest = episode_metrics(CBFQPPlanner(obstacles="nearest").plan(sc), sc)
    all_planner = CBFQPPlanner(obstacles="all")
    plan_all = all_planner.plan(sc)
    everything = episode_metrics(plan_all, sc)
    assert nearest["collision"][0]  # ignoring the second obstacle walks into it
    assert not everything["collision"][0]
    h = barrier_values(plan_all, sc.obstacles, sc.barrier_radius)
    assert np.all(h[:, 1:] >= 0.9 * h[:, :-1] - 1e-6)
    assert all_planner.last_infeasible_steps == []


def test_nan_obstacles_are_ignored():
    sc0 = single_agent_scenario(horizon=20)
    obs = np.concatenate([sc0.obstacles, np.full((1, 2, 21), np.nan)])
    obs[1, :, 5:8] = [[2.0, 2.1, 2.2], [3.0, 3.0, 3.0]]  # briefly present, far away
    sc = Scenario("nan", start=sc0.start, goal=sc0.goal, obstacles=obs, horizon=20)
    plan = CBFQPPlanner(obstacles="all").plan(sc)
    assert np.all(np.isfinite(plan.controls))
    assert not episode_metrics(plan, sc)["collision"][0]


@pytest.mark.parametrize("kwargs", [{"alpha": 0.0}, {"obstacles": "some"}, {"max_speed": -1.0},
                                    {"slack_weight": 0.0}, {"symmetry_breaking": -0.1}])
def test_rejects_bad_options(kwargs):
    with pytest.raises(ValueError):
        CBFQPPlanner(**kwargs)


def test_filter_sequence_tracks_a_safe_nominal_and_corrects_an_unsafe_one():
    sc = single_agent_scenario()
    planner = CBFQPPlanner()
    # a nominal that stays 3 m to the side is already safe: tracked exactly
    nominal = np.zeros((2, sc.horizon))
    nominal[1, :15] = 2.0
    nominal[0, 15:] = 10.0 / 6.5
    np.testing.assert_allclose(planner.filter_sequence(sc, nominal), nominal, atol=1e-7)
    # the straight line through the obstacle is modified and no longer collides
    straight = np.tile([[10.0 / 8.0], [0.0]], (1, sc.horizon))
    safe = planner.filter_sequence(sc, straight)
    states = rollout_np(sc.start, safe[None], sc.dt)[0]
    assert np.linalg.norm(states - sc.obstacles[0], axis=0).min() >= sc.collision_radius - 1e-6
    with pytest.raises(ValueError, match="nominal controls"):
        planner.filter_sequence(sc, straight[:, :5])


# ---------------------------------------------------------------- speed limit
def test_start_inside_a_huge_barrier_keeps_the_speed_limit_and_counts_infeasible_steps():
    import dataclasses
    import warnings

    sc = dataclasses.replace(single_agent_scenario(), barrier_radius=1e6)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)  # OSQP's "primal infeasible": counted instead
        plan = make_planner("cbf-qp").plan(sc, n_samples=2)
    assert np.linalg.norm(plan.controls, axis=1).max() <= 2.0 + 1e-12
    assert plan.info == {"qp_infeasible_steps": 2 * 80, "speed_limited_steps": 2 * 80}
    slow = CBFQPPlanner(max_speed=0.5).plan(sc)
    assert np.linalg.norm(slow.controls, axis=1).max() <= 0.5 + 1e-12


@pytest.mark.parametrize("max_speed", [0.0, -1.0, np.nan, np.inf, None, "2"])
def test_speed_limit_must_be_a_positive_number(max_speed):
    from cobl.errors import ConfigError

    with pytest.raises(ConfigError, match="max_speed"):
        CBFQPPlanner(max_speed=max_speed)


def test_infeasible_steps_reach_results_json(tmp_path, capsys):
    import json

    from cobl.cli import main

    scene = {"start": [0, 0], "goal": [6, 0], "barrier_radius": 100, "collision_radius": 0.7,
             "obstacles": [{"position": [3, 0.5], "velocity": [0, 0]}]}
    path = tmp_path / "inside.json"
    path.write_text(json.dumps(scene))
    assert main(["plan", "--scenario", str(path), "--planner", "cbf-qp", "--out", str(tmp_path / "plan")]) == 0
    overall = json.loads((tmp_path / "plan" / "metrics.json").read_text())["overall"]
    assert overall["qp_infeasible_steps"] > 0 and overall["speed_limited_steps"] > 0
    with np.load(tmp_path / "plan" / "plans.npz") as plans:
        assert np.linalg.norm(plans["cbf-qp/controls"], axis=1).max() <= 2.0 + 1e-12
    assert "Warning" not in capsys.readouterr().err


def test_the_cbf_qp_keeps_a_point_out_of_a_wall():
    """The straight line to the goal crosses a wall (x = 2, y in [-3, 3]); the filter stops the
    robot's disc (radius 0.3) at least wall_margin (0.1) short of it, within rounding."""
    from cobl.geometry import StaticGeometry
    from cobl.planners.cbf_qp import CBFQPPlanner
    from cobl.types import Scenario

    wall = StaticGeometry.build(walls=[[[2.0, -3.0], [2.0, 3.0]]])
    scenario = Scenario("wall", start=[0.0, 0.0], goal=[4.0, 0.0], obstacles=np.zeros((0, 2, 81)), static=wall)
    plan = CBFQPPlanner().plan(scenario)
    assert plan.states[0, 0].max() <= 2.0 - 0.3 - 0.1 + 1e-6
    assert plan.states[0, 0, -1] > 1.5  # it still approaches as far as allowed
    blind = CBFQPPlanner().plan(Scenario("open", start=[0.0, 0.0], goal=[4.0, 0.0], obstacles=np.zeros((0, 2, 81))))
    assert blind.states[0, 0, -1] == pytest.approx(4.0)
