"""A unicycle or double-integrator robot in the closed loop: it moves through its own dynamics
within its bounds, velocity planners (ORCA, the straight line) are tracked by the standard
heading or acceleration controller, and a planner for another robot is refused."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cobl.dynamics import DoubleIntegrator, SingleIntegrator, Unicycle
from cobl.errors import ConfigError
from cobl.planners.registry import make_planner
from cobl.sim import SimConfig
from cobl.sim.controllers import ORCAPolicy, PlannerController
from cobl.sim.episode import make_world, run_episode
from cobl.sim.tracking import track_velocity

from test_sim_world import _constant, _scene


def test_the_unicycle_turns_toward_the_velocity_as_fast_as_it_may_and_drives_the_aligned_part():
    uni = Unicycle(0.1, omega_max=2.0)
    np.testing.assert_allclose(track_velocity([1.0, 0.0], [0, 0, 0.0], uni), [1.0, 0.0], atol=1e-12)
    # north while facing east: turn at the bound 2 rad/s; the heading half-way through the
    # turn is 0.1 rad, 1.4708 rad off north: v = cos(1.4708) = sin(0.1)
    np.testing.assert_allclose(track_velocity([0.0, 1.0], [0, 0, 0.0], uni), [math.sin(0.1), 2.0], atol=1e-12)
    # a small turn is made in one tick: 0.1 rad at 1 rad/s, then full speed along it
    v, omega = track_velocity([math.cos(0.1), math.sin(0.1)], [0, 0, 0.0], uni)
    assert omega == pytest.approx(1.0) and v == pytest.approx(math.cos(0.05))
    # facing away: no forward speed (v >= v_min = 0), only the turn
    v, omega = track_velocity([-1.0, 0.0], [0, 0, 0.0], uni)
    assert v == 0.0 and abs(omega) == pytest.approx(2.0)
    np.testing.assert_allclose(track_velocity([0.0, 0.0], [0, 0, 1.0], uni), [0.0, 0.0])


def test_the_double_integrator_accelerates_toward_the_velocity_within_its_bound():
    di = DoubleIntegrator(0.1, a_max=3.0)
    np.testing.assert_allclose(track_velocity([1.1, 0.0], [0, 0, 1.0, 0.0], di), [1.0, 0.0], atol=1e-12)
    a = track_velocity([0.0, 1.0], [0, 0, 1.0, 0.0], di)  # (-10, 10) m/s² wanted: 3 m/s² along it
    np.testing.assert_allclose(a, [-3 / math.sqrt(2), 3 / math.sqrt(2)], atol=1e-9)
    np.testing.assert_allclose(track_velocity([0.3, 0.4], [0, 0, 0, 0], SingleIntegrator(0.1)), [0.3, 0.4])


@pytest.mark.parametrize("robot", ["unicycle", "double-integrator"])
def test_a_robot_of_its_own_dynamics_stays_within_its_bounds(robot):
    config = SimConfig(robot_dynamics=robot, omega_max=1.0, a_max=2.0, max_speed=1.5)
    world = make_world(_scene([0, 0], [0, 5]), "replay", config)
    model = config.robot().model(config.dt)
    assert type(world.dynamics) is type(model) and world.state.shape == (model.state_dim,)
    if robot == "unicycle":
        assert world.state[2] == pytest.approx(math.pi / 2)  # at the start it faces the goal
    for _ in range(30):
        world.step([5.0, 5.0])  # beyond every bound
    controls = np.stack(world.controls)
    if robot == "unicycle":
        assert controls[:, 0].max() <= 1.5 + 1e-9 and np.abs(controls[:, 1]).max() <= 1.0 + 1e-9
    else:
        assert np.linalg.norm(controls, axis=1).max() <= 2.0 + 1e-9
        assert np.linalg.norm(world.state[2:]) <= 1.5 + 1e-9


@pytest.mark.parametrize("robot", ["unicycle", "double-integrator"])
@pytest.mark.parametrize("controller", ["orca", "straight"])
def test_velocity_planners_are_tracked_to_the_goal(robot, controller):
    # the goal behind the robot's back: the unicycle must turn round first
    config = SimConfig(robot_dynamics=robot)
    policy = ORCAPolicy() if controller == "orca" else PlannerController(make_planner("straight"))
    if controller == "orca":
        pytest.importorskip("pyrvo")
    episode = run_episode(_scene([0, 0], [-4, 1]), policy, "replay", config)
    assert episode.outcome == "success"
    if robot == "unicycle":
        assert np.abs(episode.controls[1]).max() <= config.omega_max + 1e-9
        assert episode.controls[0].min() >= 0.0


def test_a_planner_for_another_robot_is_refused():
    class UnicyclePlanner:
        name = "unicycle-planner"
        robots = ("unicycle",)

        def plan(self, scenario, n_samples=1, seed=0):
            raise AssertionError("never asked")

    with pytest.raises(ConfigError, match="plans for a unicycle robot; the robot here is a double-integrator"):
        run_episode(_scene([0, 0], [1, 0]), PlannerController(UnicyclePlanner()), "replay",
                    SimConfig(robot_dynamics="double-integrator"))


def test_the_single_integrator_world_is_unchanged():
    episode = run_episode(_scene([0, 0], [1.05, 0]), _constant([1.0, 0.0]), "replay", SimConfig())
    assert episode.outcome == "success" and episode.ticks == 8
    with pytest.raises(ConfigError, match="robot_dynamics"):
        SimConfig(robot_dynamics="tank")


def test_a_unicycle_episode_records_its_headings_and_draws_them(tmp_path):
    from cobl.sim.animate import animate_episode
    from cobl.sim.runner import SimulationResult, episode_arrays

    config = SimConfig(robot_dynamics="unicycle")
    ep = run_episode(_scene([0, 0], [0, 3]), _constant([1.0, 0.5], n=8), "replay", config)
    assert ep.headings.shape == (ep.ticks + 1,)
    turned = 0.05 * np.minimum(np.arange(ep.ticks + 1), 8)  # 0.5 rad/s for 8 ticks, then standing
    np.testing.assert_allclose(ep.headings, math.pi / 2 + turned, atol=1e-12)
    assert run_episode(_scene([0, 0], [0, 3]), _constant([1.0, 0.5], n=8), "replay", SimConfig()).headings is None
    arrays = episode_arrays(SimulationResult("s", "replay", 0, config, {"scripted": [ep]}))
    np.testing.assert_array_equal(arrays["scripted/0/heading"], ep.headings)
    path = animate_episode(ep, tmp_path / "uni", fmt="gif")
    assert path.stat().st_size > 0
