"""Straight-line nominal and human replay planners."""

import numpy as np
import pytest

from cobl.eval.metrics import episode_metrics
from cobl.planners.base import rollout_np
from cobl.planners.human import HumanReplayPlanner
from cobl.planners.registry import PLANNERS, make_planner
from cobl.planners.straight import StraightLinePlanner
from cobl.scenarios.single_agent import single_agent_scenario
from cobl.types import Scenario


def test_straight_reaches_goal_exactly_at_constant_velocity():
    sc = single_agent_scenario()
    plan = make_planner("straight").plan(sc, n_samples=3, seed=7)
    assert plan.planner == "straight" and plan.controls.shape == (3, 2, 80) and plan.states.shape == (3, 2, 81)
    np.testing.assert_allclose(plan.controls, np.broadcast_to([[1.25], [0.0]], (3, 2, 80)), rtol=0, atol=1e-15)
    np.testing.assert_allclose(plan.states[:, :, -1], np.broadcast_to(sc.goal, (3, 2)), rtol=0, atol=1e-12)
    np.testing.assert_allclose(plan.states[0, 0], np.linspace(0.0, 10.0, 81), atol=1e-12)
    np.testing.assert_array_equal(plan.states[:, 1], 0.0)
    m = episode_metrics(plan, sc)
    # it drives straight through the oncoming obstacle (they meet at x = 5 at t = 4 s)
    assert m["collision"].all()
    np.testing.assert_allclose(m["min_clearance"], 0.0, atol=1e-12)
    np.testing.assert_allclose(m["goal_error"], 0.0, atol=1e-12)
    np.testing.assert_allclose(m["smoothness"], 0.0, atol=1e-12)
    np.testing.assert_allclose(m["path_length"], 10.0, atol=1e-12)


def test_straight_diagonal_and_timing():
    sc = Scenario("diag", start=(1.0, -2.0), goal=(4.0, 2.0), obstacles=np.zeros((0, 2, 11)), dt=0.5, horizon=10)
    plan = StraightLinePlanner().plan(sc, n_samples=2)
    np.testing.assert_allclose(plan.controls[:, :, 0], [[0.6, 0.8], [0.6, 0.8]])
    np.testing.assert_allclose(plan.states[:, :, -1], [[4.0, 2.0], [4.0, 2.0]], atol=1e-12)
    assert plan.plan_time_s.shape == (2,) and np.all(plan.plan_time_s >= 0)
    with pytest.raises(ValueError):
        StraightLinePlanner().plan(sc, n_samples=0)


def reference_scenario(reference):
    return Scenario("rec", start=reference[:, 0], goal=reference[:, -1], obstacles=np.zeros((0, 2, 6)),
                    dt=0.4, horizon=5, reference_states=reference)


REFERENCE = np.array([[0.0, 0.3, 0.7, 1.2, 1.6, 2.1], [0.0, 0.1, 0.1, 0.0, -0.2, -0.2]])


def test_human_replays_reference_bit_for_bit():
    sc = reference_scenario(REFERENCE)
    plan = make_planner("human").plan(sc, n_samples=2)
    assert plan.planner == "human"
    for i in range(2):
        np.testing.assert_array_equal(plan.states[i], REFERENCE)
    np.testing.assert_allclose(plan.controls[0], np.diff(REFERENCE, axis=-1) / 0.4, rtol=0, atol=1e-15)
    np.testing.assert_allclose(rollout_np(sc.start, plan.controls, sc.dt), plan.states, atol=1e-12)
    m = episode_metrics(plan, sc)
    np.testing.assert_allclose(m["goal_error"], 0.0)
    expected_length = np.sum(np.hypot(*np.diff(REFERENCE, axis=-1)))
    np.testing.assert_allclose(m["path_length"], expected_length, atol=1e-12)


def test_human_needs_a_finite_reference():
    with pytest.raises(ValueError, match="reference_states"):
        make_planner("human").plan(single_agent_scenario())
    bad = REFERENCE.copy()
    bad[1, 3] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        HumanReplayPlanner().plan(reference_scenario(bad))
    with pytest.raises(ValueError):
        HumanReplayPlanner().plan(reference_scenario(REFERENCE), n_samples=0)


def test_registry_names_and_unknown():
    assert set(PLANNERS) >= {"straight", "cbf-qp", "vo", "human"}
    for name in ("straight", "cbf-qp", "vo", "human"):
        planner = make_planner(name)
        assert planner.name == name and planner.deterministic
    with pytest.raises(ValueError, match="unknown planner"):
        make_planner("teleport")


@pytest.mark.parametrize("name", ["straight", "cbf-qp", "vo", "human", "diffuser"])
def test_planners_leave_global_random_and_thread_state_alone(name):
    import torch

    sc = single_agent_scenario() if name != "human" else reference_scenario(REFERENCE)
    planner = make_planner(name)
    threads, torch_state, np_state = torch.get_num_threads(), torch.random.get_rng_state(), np.random.get_state()
    planner.plan_many([sc], 2, seed=3)
    assert torch.get_num_threads() == threads
    assert torch.equal(torch.random.get_rng_state(), torch_state)
    assert all(np.array_equal(a, b) for a, b in zip(np.random.get_state(), np_state))


def test_straight_line_keeps_the_speed_limit():
    far = Scenario("far", start=(0.0, 0.0), goal=(100.0, 0.0), obstacles=np.zeros((0, 2, 81)))
    plan = make_planner("straight").plan(far)
    np.testing.assert_allclose(plan.controls[0, 0], 2.0)
    assert StraightLinePlanner(max_speed=20.0).plan(far).states[0, 0, -1] == pytest.approx(100.0)
