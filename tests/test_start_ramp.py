"""Plans that start from the robot's velocity: the ramp's envelope by hand, which robots it
constrains, and a CoBL plan of a moving robot whose first control is within a_max·dt of it;
with the robot's acceleration known, the jerk envelope by hand and a plan that keeps it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cobl.dynamics import ramp_from
from cobl.errors import ConfigError
from cobl.planners.registry import make_planner
from cobl.scenarios.single_agent import single_agent_scenario
from cobl.sim.config import SimConfig
from cobl.sim.scenes import Scene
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


def test_the_jerk_envelope_carries_the_acceleration_on_and_leaves_it_by_one_jerk_step_a_step():
    # at 0.5 m/s, speeding up by 1 m/s² (0.1 m/s a step); the plan wants to stop at once
    u = np.zeros((1, 2, 4))
    out = ramp_from(u, np.array([0.5, 0.0]), np.array([True, False]), 0.3, np.array([0.1, 0.0]), 0.1)
    # the slowest: changes of 0.1 − 0.1·(k+1) = 0, −0.1, −0.2, −0.3 a step: 0.5, 0.4, 0.2, −0.1
    np.testing.assert_allclose(out[0, 0], [0.5, 0.4, 0.2, 0.0])
    executed = np.concatenate([[0.4, 0.5], out[0, 0]])  # the two last executed speeds, then the plan
    assert np.abs(np.diff(executed, 2)).max() <= 0.1 + 1e-12  # j ≤ 0.1 / dt² = 10 m/s³
    without = ramp_from(u, np.array([0.5, 0.0]), np.array([True, False]), 0.3)
    np.testing.assert_allclose(without[0, 0], [0.2, 0.0, 0.0, 0.0])  # the acceleration's envelope alone


def test_the_jerk_envelope_keeps_the_change_a_step_within_a_max():
    u = np.full((1, 2, 3), 3.0)  # wants 3 m/s from a robot at 0.5 m/s speeding up by 5 m/s²
    out = ramp_from(u, np.array([0.5, 0.5]), np.array([True, False]), 0.3, np.array([0.5, 0.0]), 0.1)
    np.testing.assert_allclose(out[0, 0], [0.8, 1.1, 1.4])  # the change a step held to a_max·dt = 0.3
    np.testing.assert_array_equal(out[0, 1], u[0, 1])
    with pytest.raises(ValueError, match="jerk step"):
        ramp_from(u, np.zeros(2), np.array([True, True]), 0.3, np.zeros(2), None)


def test_which_robots_are_ramped_and_from_what():
    assert Robot().start_ramp(0.1) is None  # velocity unknown
    current, ramped, trend = Robot(velocity=(0.3, -0.4)).start_ramp(0.1)
    np.testing.assert_allclose(current, [0.3, -0.4])
    assert ramped.tolist() == [True, True] and trend is None  # acceleration unknown
    _, _, trend = Robot(velocity=(0.3, -0.4), acceleration=(2.0, -1.0)).start_ramp(0.1)
    np.testing.assert_allclose(trend, [0.2, -0.1])
    current, ramped, trend = Robot(dynamics="unicycle", heading=np.pi / 2, velocity=(0.1, 0.8),
                                   acceleration=(0.3, 2.0)).start_ramp(0.1)
    np.testing.assert_allclose(current, [0.8, 0.0])  # the speed along the heading
    np.testing.assert_allclose(trend, [0.2, 0.0])  # and its rate of change: the acceleration along it
    assert ramped.tolist() == [True, False]
    current, _, _ = Robot(dynamics="unicycle", heading=0.0, velocity=(-0.5, 0.0)).start_ramp(0.1)
    assert current[0] == 0.0  # a forward-only robot moving backwards starts from standing
    assert Robot(dynamics="double-integrator", velocity=(1.0, 0.0)).start_ramp(0.1) is None  # its state
    np.testing.assert_allclose(Robot(dynamics="double-integrator").initial_state([1, 2], [5, 5]), [1, 2, 0, 0])


def test_the_simulator_tells_the_velocity_only_when_asked():
    assert SimConfig().robot(velocity=(1.0, 0.0)).velocity is None  # off by default
    told = SimConfig(start_from_velocity=True, max_speed=1.0).robot(velocity=(3.0, 4.0)).velocity
    np.testing.assert_allclose(told, [0.6, 0.8])  # rounded onto the speed limit


def test_by_default_a_unicycles_plans_are_told_its_velocity_and_a_single_integrators_are_not():
    assert SimConfig(robot_dynamics="unicycle").tells_velocity
    assert not SimConfig().tells_velocity
    assert not SimConfig(robot_dynamics="unicycle", start_from_velocity=False).tells_velocity
    assert SimConfig(start_from_velocity=True).tells_velocity
    assert SimConfig(robot_dynamics="unicycle").robot(np.zeros(3), velocity=(0.5, 0.0)).velocity == (0.5, 0.0)
    with pytest.raises(ConfigError, match="start_from_velocity"):
        SimConfig(start_from_velocity="yes")


def test_the_simulator_tells_the_acceleration_of_the_last_tick():
    from cobl.sim.episode import make_world

    scene = Scene(name="open", start=np.zeros(2), goal=np.array([5.0, 0.0]), people_start=np.zeros((0, 2)),
                  people_goal=np.zeros((0, 2)), people_speed=np.ones(0), tracks=np.zeros((0, 2, 1)), dt=0.1)
    world = make_world(scene, "replay", SimConfig(start_from_velocity=True))
    np.testing.assert_allclose(world.observe().robot_acceleration, [0.0, 0.0])  # from rest
    world.step(np.array([0.5, 0.0]))
    world.step(np.array([0.7, 0.0]))
    obs = world.observe()
    np.testing.assert_allclose(obs.robot_acceleration, [2.0, 0.0])  # (0.7 − 0.5) / 0.1
    robot = SimConfig(start_from_velocity=True).robot(velocity=obs.robot_velocity, acceleration=obs.robot_acceleration)
    np.testing.assert_allclose(robot.acceleration, [2.0, 0.0])
    assert SimConfig().robot(velocity=obs.robot_velocity, acceleration=obs.robot_acceleration).acceleration is None
    with pytest.raises(ValueError, match="only with its velocity"):
        Robot(acceleration=(1.0, 0.0))


def test_a_plan_told_the_acceleration_leaves_it_within_j_max():
    s = single_agent_scenario()
    robot = Robot(velocity=(0.0, 1.0), acceleration=(0.0, 0.0), j_max=5.0)
    plan = make_planner("cobl", steps=5).plan(dataclasses.replace(s, robot=robot), 4, seed=0)
    t = np.arange(1, s.horizon + 1)
    # each axis: its change a step starts at 0 and moves by ≤ 5·0.01 a step, within a_max·dt = 0.3
    reach = np.cumsum(np.minimum(0.05 * t, 0.3))  # 0.05, 0.15, 0.30, 0.50, …
    change = np.abs(plan.controls - np.array([0.0, 1.0])[None, :, None])  # [n, 2, T]
    assert np.all(change <= reach + 1e-9)
    assert np.all(np.linalg.norm(change, axis=1) <= 0.3 * t + 1e-9)  # and the velocity's envelope
    assert change[:, :, 3].max() > 0.0  # the plan does leave it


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


def test_the_refinement_searches_only_plans_that_leave_the_robots_motion_as_executed():
    from cobl.planners.refine import Refinement, refine

    s = single_agent_scenario()
    robot = Robot(dynamics="unicycle", heading=0.0, velocity=(1.0, 0.0), acceleration=(-2.0, 0.0), j_max=5.0)
    moving = dataclasses.replace(s, robot=robot)
    wants = np.zeros((1, 2, s.horizon))
    wants[0, 0] = 2.0  # full speed at once, against a robot slowing down
    out = refine(wants, moving, None, 0.1, Refinement(16, 2, 0.5, 0.5, 0.9), seed=0)
    t = np.arange(1, s.horizon + 1)
    carried = 1.0 - 0.2 * t
    assert np.all(np.abs(out[0, 0] - carried) <= 5.0 * 0.01 * t * (t + 1) / 2 + 1e-6)  # float32 search
    assert np.all(out[0, 0] >= 0.0) and np.all(out[0, 0] <= 2.0)  # within v ∈ [0, max_speed] though carried below 0


def test_a_unicycles_turn_ramp_by_hand_and_its_validation():
    assert Robot(dynamics="unicycle", velocity=(0.5, 0.0)).turn_ramp(0.1) is None  # turn rate unknown
    now, step = Robot(dynamics="unicycle", velocity=(0.5, 0.0), turn_rate=0.4).turn_ramp(0.1)
    assert now == 0.4 and step == pytest.approx(10.0 * 0.1 / 2.0)  # j_max·dt / max_speed = 0.5 rad/s a step
    _, step = Robot(dynamics="unicycle", velocity=(0.5, 0.0), turn_rate=0.0, j_max=4.0, max_speed=1.0).turn_ramp(0.1)
    assert step == pytest.approx(0.4)
    assert Robot(dynamics="unicycle", velocity=(0.5, 0.0), turn_rate=9.0, omega_max=1.5).turn_rate == 1.5  # clipped
    with pytest.raises(ValueError, match="turn_rate is known only with its velocity"):
        Robot(dynamics="unicycle", turn_rate=0.1)
    with pytest.raises(ValueError, match="unicycle's"):
        Robot(velocity=(0.5, 0.0), turn_rate=0.1)
    with pytest.raises(ValueError, match="finite number of rad/s"):
        Robot(dynamics="unicycle", velocity=(0.5, 0.0), turn_rate=float("nan"))


def test_a_unicycles_plan_leaves_its_turn_rate_within_the_ramp():
    from cobl.dynamics import start_from

    robot = Robot(dynamics="unicycle", heading=0.0, velocity=(1.0, 0.0), turn_rate=0.5)
    u = np.zeros((1, 2, 5))
    u[0, 0], u[0, 1] = 1.0, -1.5  # wants a hard right turn at once, while turning left
    out = start_from(u, robot, 0.1)
    np.testing.assert_allclose(out[0, 1], [0.0, -0.5, -1.0, -1.5, -1.5])  # 0.5 rad/s a step from 0.5
    np.testing.assert_allclose(out[0, 0], 1.0)  # the speed: within its own envelope already
    unknown = start_from(u, dataclasses.replace(robot, turn_rate=None), 0.1)
    np.testing.assert_array_equal(unknown[0, 1], u[0, 1])  # no turn rate told: ω free, as before


def test_the_simulator_tells_a_unicycles_last_turn_rate():
    from cobl.sim.episode import make_world

    scene = Scene(name="open", start=np.zeros(2), goal=np.array([5.0, 0.0]), people_start=np.zeros((0, 2)),
                  people_goal=np.zeros((0, 2)), people_speed=np.ones(0), tracks=np.zeros((0, 2, 1)), dt=0.1)
    config = SimConfig(robot_dynamics="unicycle")
    world = make_world(scene, "replay", config)
    assert world.observe().robot_turn_rate == 0.0  # from rest
    world.step(np.array([0.5, 0.8]))
    obs = world.observe()
    assert obs.robot_turn_rate == pytest.approx(0.8)
    assert config.robot(obs.robot_state, obs.robot_velocity, obs.robot_acceleration, obs.robot_turn_rate).turn_rate \
        == pytest.approx(0.8)
    assert SimConfig(robot_dynamics="unicycle", start_from_velocity=False).robot(
        obs.robot_state, obs.robot_velocity, obs.robot_acceleration, obs.robot_turn_rate).turn_rate is None
    assert make_world(scene, "replay", SimConfig()).observe().robot_turn_rate is None  # not a unicycle


def test_a_cobl_unicycle_plan_told_its_turn_rate_keeps_the_ramp():
    s = single_agent_scenario()
    robot = Robot(dynamics="unicycle", heading=np.pi / 2, velocity=(0.0, 1.0), turn_rate=-1.0)
    planner = make_planner("cobl", steps=5)
    free = planner.plan(dataclasses.replace(s, robot=dataclasses.replace(robot, turn_rate=None)), 4, seed=0).controls
    plan = planner.plan(dataclasses.replace(s, robot=robot), 4, seed=0)
    t = np.arange(1, s.horizon + 1)
    assert np.abs(free[:, 1, 0] + 1.0).max() > 0.5  # without it, a replan would jump ω
    assert np.all(np.abs(plan.controls[:, 1] + 1.0) <= 0.5 * t + 1e-9)
    np.testing.assert_allclose(plan.states, robot.positions(s.start, s.goal, plan.controls, s.dt), atol=1e-9)
