"""Run one episode to its end (goal, collision or timeout) and record it as an :class:`Episode`.

Seeds: episode ``index`` of a run with seed ``seed`` draws its observation noise from
``default_rng([seed, index, 1])`` and gives its controller the seed ``[seed, index, 2]``
(from which every replan's planner seed follows), so the same seed gives the same episodes and
every planner of a run sees the same scenes and the same noise.
"""

from __future__ import annotations

import time

import numpy as np

from cobl.sim.config import SimConfig
from cobl.sim.people import make_people
from cobl.sim.records import Episode
from cobl.sim.world import World


def controller_seed(seed: int, index: int) -> int:
    return int(np.random.SeedSequence([int(seed), int(index), 2]).generate_state(1)[0] & 0x7FFFFFFF)


def make_world(scene, humans: str, config: SimConfig, seed: int = 0, index: int = 0, dynamics=None) -> World:
    """The :class:`World` of episode ``index`` (people of kind ``humans`` on ``scene``); the robot
    moves through ``dynamics`` (default: ``config.robot()``'s model)."""
    people = make_people(humans, scene, config.dt, config.human_radius, invisible=config.invisible)
    initial_state = None
    if dynamics is None:  # the config's robot, at rest at the start, facing the goal
        robot = config.robot()
        dynamics, initial_state = robot.model(config.dt), robot.initial_state(scene.start, scene.goal)
    return World(scene, people, config, dynamics=dynamics, initial_state=initial_state,
                 rng=np.random.default_rng([int(seed), int(index), 1]))


def record_episode(world: World, controller, index: int, seed: int, wall_time_s: float, humans: str = "") -> Episode:
    """The :class:`Episode` of a finished (or stopped) ``world`` driven by ``controller``."""
    robot, controls, people = world.trajectories()
    c = world.config
    failures = int(getattr(controller, "failures", 0))
    outcome = world.outcome or "timeout"
    if failures and outcome not in ("collision", "wall_collision"):
        outcome = "planner_failure"
    plans = [np.asarray(p) for p in getattr(controller, "plans", [])]
    plans_array = np.stack(plans) if plans else np.zeros((len(getattr(controller, "replan_ticks", [])), 2, 0))
    return Episode(
        scene=world.scene.name,
        planner=controller.name,
        index=int(index),
        seed=int(seed),
        outcome=outcome,
        dt=c.dt,
        robot=robot,
        controls=controls,
        people=people,
        start=np.asarray(world.scene.start, dtype=np.float64).copy(),
        goal=world.goal.copy(),
        robot_radius=c.robot_radius,
        human_radius=c.human_radius,
        goal_tolerance=c.goal_tolerance,
        timeout_s=world.timeout_s,
        collision_time_s=world.collision_time_s,
        collision_ticks=world.collision_ticks,
        appearance_overlaps=world.appearance_overlaps,
        replan_ticks=np.asarray(getattr(controller, "replan_ticks", []), dtype=np.int64),
        replan_times_s=np.asarray(getattr(controller, "replan_times_s", []), dtype=np.float64),
        plans=plans_array,
        planner_failures=failures,
        failure_message=getattr(controller, "failure_message", None),
        wall_time_s=float(wall_time_s),
        predictions=list(controller.predictions) if c.record_predictions and getattr(controller, "predictions", None) else None,
        metadata={**world.scene.metadata, "humans": humans, "invisible": c.invisible, "predictor": str(getattr(getattr(controller, "predictor", None), "name", c.predictor))},
        static=getattr(world.scene, "static", None),
        headings=world.headings(),
        people_radii=world.person_radii(),
    )


def run_episode(scene, controller, humans: str, config: SimConfig | None = None, seed: int = 0, index: int = 0,
                dynamics=None) -> Episode:
    """Run ``controller`` on ``scene`` with people of kind ``humans`` until the episode ends."""
    config = config or SimConfig()
    world = make_world(scene, humans, config, seed, index, dynamics)
    controller.reset(scene, config, seed=controller_seed(seed, index))
    t0 = time.perf_counter()
    while not world.done:
        world.step(controller.act(world.observe()))
    return record_episode(world, controller, index, seed, time.perf_counter() - t0, humans)
