"""Plans that start from the robot's velocity: the ramp's envelope by hand, which robots it
constrains, and a CoBL plan of a moving robot whose first control is within a_max·dt of it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cobl.dynamics import ramp_from
from cobl.planners.registry import make_planner
from cobl.scenarios.single_agent import single_agent_scenario
from cobl.sim.config import SimConfig
from cobl.types import Robot


def test_the_envelope_widens_by_one_step_a_step():
    u = np.zeros((1, 2, 4))
    u[0, 0] = 2.0  # wants 2 m/s along x from the first step on
    out = ramp_from(u, np.array([0.0, 0.0]), np.array([True, True]), 0.3)
    np.testing.assert_allclose(out[0, 0], [0.3, 0.6, 0.9, 1.2])
    np.testing.assert_allclose(out[0, 1], 0.0)
    u[0, 1] = 2.0  # diagonal: the bound is on the norm of the change
    out = ramp_from(u, np.array([0.0, 0.0]), np.array([True, True]), 0.3)
    np.testing.assert_allclose(np.hypot(out[0, 0], out[0, 1]), [0.3, 0.6, 0.9, 1.2])
    np.testing.assert_allclose(out[0, 0], out[0, 1])


def test_controls_inside_the_envelope_and_unramped_channels_are_kept():
    rng = np.random.default_rng(0)
    u = rng.normal(size=(3, 2, 20))
    out = ramp_from(u, np.array([0.5, 9.0]), np.array([True, False]), 0.2)
    np.testing.assert_array_equal(out[:, 1], u[:, 1])  # ω of a unicycle: free
    change = np.abs(out[:, 0] - 0.5)
    assert np.all(change <= 0.2 * np.arange(1, 21) + 1e-12)
    inside = np.abs(u[:, 0] - 0.5) <= 0.2 * np.arange(1, 21)
    np.testing.assert_array_equal(out[:, 0][inside], u[:, 0][inside])
    np.testing.assert_array_equal(ramp_from(u, np.zeros(2), np.array([False, False]), 0.2), u)
    with pytest.raises(ValueError, match="positive"):
        ramp_from(u, np.zeros(2), np.array([True, True]), 0.0)


def test_which_robots_are_ramped_and_from_what():
    assert Robot().start_ramp(0.1) is None  # velocity unknown
    current, ramped = Robot(velocity=(0.3, -0.4)).start_ramp(0.1)
    np.testing.assert_allclose(current, [0.3, -0.4])
    assert ramped.tolist() == [True, True]
    current, ramped = Robot(dynamics="unicycle", heading=np.pi / 2, velocity=(0.1, 0.8)).start_ramp(0.1)
    np.testing.assert_allclose(current, [0.8, 0.0])  # the speed along the heading
    assert ramped.tolist() == [True, False]
    current, _ = Robot(dynamics="unicycle", heading=0.0, velocity=(-0.5, 0.0)).start_ramp(0.1)
    assert current[0] == 0.0  # a forward-only robot moving backwards starts from standing
    assert Robot(dynamics="double-integrator", velocity=(1.0, 0.0)).start_ramp(0.1) is None  # its state
    np.testing.assert_allclose(Robot(dynamics="double-integrator").initial_state([1, 2], [5, 5]), [1, 2, 0, 0])


def test_the_simulator_tells_the_velocity_only_when_asked():
    assert SimConfig().robot(velocity=(1.0, 0.0)).velocity is None  # off by default
    told = SimConfig(start_from_velocity=True, max_speed=1.0).robot(velocity=(3.0, 4.0)).velocity
    np.testing.assert_allclose(told, [0.6, 0.8])  # rounded onto the speed limit


def test_a_moving_robots_plan_leaves_its_velocity_within_a_max():
    s = single_agent_scenario()
    moving = dataclasses.replace(s, robot=Robot(velocity=(0.0, 1.5), a_max=2.0))
    planner = make_planner("cobl", steps=5)
    free = planner.plan(s, 4, seed=0).controls
    plan = planner.plan(moving, 4, seed=0)
    assert np.linalg.norm(free[:, :, 0] - [0.0, 1.5], axis=1).min() > 0.2  # it would have jumped
    change = np.linalg.norm(plan.controls - np.array([0.0, 1.5])[None, :, None], axis=1)  # [n, T]
    assert np.all(change <= 2.0 * s.dt * np.arange(1, s.horizon + 1) + 1e-9)
    np.testing.assert_allclose(plan.states, moving.robot.positions(s.start, s.goal, plan.controls, s.dt), atol=1e-9)


def test_a_single_integrators_plans_keep_the_speed_limit_unless_run_as_the_paper():
    s = single_agent_scenario()
    slow = dataclasses.replace(s, robot=Robot(max_speed=0.8))
    paper = {"speed_limit": False, "limit_steps": False}
    free = make_planner("cobl", steps=5, guidance=paper).plan(slow, 4, seed=0).controls
    held = make_planner("cobl", steps=5).plan(slow, 4, seed=0)
    assert np.linalg.norm(free, axis=1).max() > 0.8  # the paper's sampler alone does not keep it
    assert np.linalg.norm(held.controls, axis=1).max() <= 0.8 + 1e-6  # float32 sampling
    np.testing.assert_allclose(held.states, slow.robot.positions(s.start, s.goal, held.controls, s.dt), atol=1e-9)


def test_a_plan_held_to_the_limit_at_every_step_differs_from_the_clipped_output():
    s = single_agent_scenario()
    slow = dataclasses.replace(s, robot=Robot(max_speed=0.8))
    clipped = make_planner("cobl", steps=5, guidance={"limit_steps": False}).plan(slow, 4, seed=0).controls
    held = make_planner("cobl", steps=5).plan(slow, 4, seed=0).controls
    assert np.linalg.norm(clipped, axis=1).max() <= 0.8 + 1e-6
    assert np.abs(held - clipped).max() > 0.05  # the sampler itself followed the limit
    paper = make_planner("cobl", steps=5, guidance={"speed_limit": False, "limit_steps": False}).plan(slow, 4, seed=0).controls
    alone = make_planner("cobl", steps=5, guidance={"speed_limit": False}).plan(slow, 4, seed=0).controls
    np.testing.assert_allclose(alone, paper)  # no speed limit: nothing to hold at the steps either
