"""Walls in the closed loop: a robot touching one is a wall collision (not a collision with a
person), people do not walk through them (ORCA and social force), and ORCA told the walls keeps
off them."""

from __future__ import annotations


import numpy as np
import pytest

from cobl.config import GuidanceConfig
from cobl.geometry import StaticGeometry
from cobl.geometry.route import plan_route
from cobl.sim import SimConfig
from cobl.sim.controllers import ORCAPolicy, ScriptedController
from cobl.sim.episode import run_episode
from cobl.sim.metrics import summarize
from cobl.sim.people import make_people
from cobl.sim.runner import results_json, table_markdown, SimulationResult
from cobl.sim.scenes import Scene

WALL = StaticGeometry.build(walls=[[[2.0, -3.0], [2.0, 3.0]]])  # across the way at x = 2


def _scene(static=WALL, people_start=np.zeros((0, 2)), people_goal=np.zeros((0, 2))):
    return Scene(name="wall", start=np.array([0.0, 0.0]), goal=np.array([4.0, 0.0]),
                 people_start=np.asarray(people_start, float), people_goal=np.asarray(people_goal, float),
                 people_speed=np.ones(len(people_start)), tracks=None, dt=0.1, static=static)


def _constant(u, n=400):
    return ScriptedController(np.repeat(np.asarray(u, float)[:, None], n, axis=1))


def test_driving_into_a_wall_ends_the_episode_as_a_wall_collision():
    # 1 m/s toward the wall at x = 2 with a 0.3 m robot radius: the disc touches it at x = 1.7,
    # during the 18th tick (1.7 m after 1.7 s; checked along the tick)
    ep = run_episode(_scene(), _constant([1.0, 0.0]), "orca", SimConfig())
    assert ep.outcome == "wall_collision" and ep.collision_time_s is None
    assert ep.duration_s == pytest.approx(1.7)
    summary = summarize([ep])
    assert summary["wall_collision_rate"] == 100.0 and summary["collision_rate"] == 0.0
    result = SimulationResult("wall", "orca", 0, SimConfig(), {"scripted": [ep]}, walls=True)
    assert "| Wall collision (%) |" in table_markdown(results_json(result))


def test_the_same_path_without_the_wall_succeeds():
    ep = run_episode(_scene(static=None), _constant([1.0, 0.0]), "orca", SimConfig())
    assert ep.outcome == "success"
    assert "Wall collision" not in table_markdown(results_json(SimulationResult("open", "orca", 0, SimConfig(),
                                                                                  {"scripted": [ep]})))


@pytest.mark.parametrize("humans", ["orca", "sf"])
def test_people_do_not_walk_through_walls(humans):
    """Two people whose goals lie straight through the wall: they never cross it."""
    scene = _scene(people_start=[[0.5, 0.5], [0.5, -1.0]], people_goal=[[4.0, 0.5], [4.0, -1.0]])
    people = make_people(humans, scene, 0.1, invisible=True)
    xs = []
    from cobl.sim.records import RobotState

    state = RobotState(np.array([-5.0, 0.0]), np.zeros(2), 0.3, np.array([-5.0, 0.0]))
    for _ in range(150):
        positions, _ = people.step(0.1, state)
        xs.append(positions[:, 0].copy())
    xs = np.array(xs)
    assert xs.max() < 2.0 - 0.2, xs.max()  # kept on their side, at least most of a radius off the wall
    assert xs[-1].min() > 0.7  # they did walk toward it (from x = 0.5)


def test_orca_told_the_walls_keeps_off_them_and_follows_the_route_round_them():
    # the wall at x = 2 spans y in [-3, 3] across the way to the goal at (4, 0): heading straight
    # at the goal ORCA stops in front of it; heading along the route it goes round an end
    config = SimConfig(timeout_s=20.0)
    ep = run_episode(_scene(), ORCAPolicy(), "orca", config)
    assert ep.outcome == "success"
    assert WALL.distance_np(ep.robot.T).min() >= 0.3
    straight = run_episode(_scene(), ORCAPolicy(route=False), "orca", config)
    assert straight.outcome == "timeout" and WALL.distance_np(straight.robot.T).min() >= 0.3


def test_the_shipped_office_map_is_what_the_code_draws(tmp_path):
    from cobl.scenarios.maps import MAPS_DIR, write_office

    write_office(tmp_path)
    for name in ("office.pgm", "office.yaml"):
        assert (tmp_path / name).read_bytes() == (MAPS_DIR / name).read_bytes(), "rewrite: python -m cobl.scenarios.maps"


@pytest.mark.parametrize("kind", ["corridor", "doorway", "room", "office"])
def test_indoor_scenes_are_valid_and_seeded(kind):
    from cobl.sim.scenes import make_scenes

    config = SimConfig()
    scenes = make_scenes(kind, 3, seed=5, people=10, config=config)
    again = make_scenes(kind, 3, seed=5, people=10, config=config)
    for scene, twin in zip(scenes, again):
        np.testing.assert_array_equal(scene.people_start, twin.people_start)
        assert scene.num_people == 10 and scene.static is not None
        ends = np.stack([scene.start, scene.goal])
        assert scene.static.distance_np(ends).min() > config.robot_radius
        gaps = np.linalg.norm(scene.people_start[:, None] - ends[None], axis=-1)
        assert gaps.min() >= config.robot_radius + config.human_radius
        assert scene.static.distance_np(scene.people_start).min() > 0  # nobody starts inside a wall


def test_simulate_runs_an_office_episode_with_orca_told_the_map(tmp_path, capsys):
    from cobl.cli import main

    out = tmp_path / "office"
    assert main(["simulate", "--scene", "office", "--people", "4", "--planners", "orca", "--episodes", "1",
                 "--out", str(out), "--no-progress"]) == 0
    table = (out / "table.md").read_text()
    assert "| Wall collision (%) |" in table and "| orca | 100.0 | 0.0 | 0.0 |" in table


def test_the_carrot_lies_along_the_route_when_a_wall_hides_the_goal():
    """In front of a wall at x = 2 (a door at y in [-0.6, 0.6] by hand) the planners' carrot is
    on the route through the door, not 8 m straight through the wall; in line of sight it is the
    straight carrot as without walls when nothing is behind the goal."""
    from cobl.sim.controllers import planning_goal

    door = StaticGeometry.build(walls=[[[2.0, -10.0], [2.0, -0.6]], [[2.0, 0.6], [2.0, 10.0]]])
    config = SimConfig()
    position, goal = np.array([0.0, -3.0]), np.array([4.0, -3.0])
    carrot = planning_goal(position, goal, config, door)
    route = plan_route(door, position, goal, config.robot_radius + GuidanceConfig().static_margin).vertices
    length = np.linalg.norm(np.diff(route, axis=0), axis=1).sum()
    assert len(route) > 2 and length < 8.0  # through the door, shorter than the carrot distance
    last = (route[-1] - route[-2]) / np.linalg.norm(route[-1] - route[-2])
    np.testing.assert_allclose(carrot, goal + last * (8.0 - length), atol=1e-9)  # on past the goal
    far = np.array([30.0, -3.0])
    carrot = planning_goal(position, far, config, door)
    assert carrot[0] > 2.0 and abs(carrot[1]) < 3.0  # through the door, on toward the far goal
    open_goal = np.array([-1.0, -3.0])  # in line of sight, and nothing behind it
    np.testing.assert_allclose(planning_goal(position, open_goal, config, door), planning_goal(position, open_goal, config))


def test_the_carrot_past_the_goal_stops_where_the_robot_still_fits():
    """A wall at x = 4 behind a goal at (3, 0): the straight carrot would lie 8 m from the robot
    at (8, 0), behind the wall; it stops where the robot's disc and the wall margin still fit,
    x = 4 − (0.3 + margin), within the 5 cm the extent is checked at."""
    from cobl.sim.controllers import planning_goal

    wall = StaticGeometry.build(walls=[[[4.0, -10.0], [4.0, 10.0]]])
    config = SimConfig()
    clearance = config.robot_radius + GuidanceConfig().static_margin
    carrot = planning_goal(np.array([0.0, 0.0]), np.array([3.0, 0.0]), config, wall)
    assert carrot[1] == 0.0 and 4.0 - clearance - 0.05 <= carrot[0] <= 4.0 - clearance
    np.testing.assert_allclose(planning_goal(np.array([0.0, 0.0]), np.array([3.0, 0.0]), config), [8.0, 0.0])
