"""The closed loop: a robot that replans among people who may react to it.

One tick is 0.1 s (:mod:`cobl.sim.world`): the robot observes the people's current positions
and velocities (optionally noisy, within a sensing radius); a controller predicts their futures
(:mod:`cobl.sim.predictors`: constant velocity, or the true future for replays), replans every
``replan_every`` ticks through the unchanged :class:`~cobl.planners.base.Planner` protocol and
executes the plan's first controls through a :class:`~cobl.dynamics.Dynamics` object
(:mod:`cobl.sim.controllers`); the people take their step (:mod:`cobl.sim.people`: recorded
replays, ORCA, social force; one protocol ``step(dt, robot) -> positions, velocities``); the
episode ends at the goal, at a collision, or at the timeout (:mod:`cobl.sim.episode`) and is
recorded as an :class:`Episode`, which the metrics (:mod:`cobl.sim.metrics`) score.

Layers (data flows one way): config, records → scenes, people, predictors → world →
controllers → episode → metrics → runner → command (CLI). The simulator never imports a
planner class; only :func:`~cobl.sim.controllers.make_controller` goes through the registry.
"""

import importlib

# name -> module; imported on first use so that ``import cobl.sim.command`` (the CLI) stays light.
_EXPORTS = {
    "SimConfig": "config",
    "ORCAPolicy": "controllers", "PlannerController": "controllers", "ScriptedController": "controllers",
    "make_controller": "controllers",
    "make_world": "episode", "run_episode": "episode",
    "episode_metrics": "metrics", "summarize": "metrics",
    "HUMAN_KINDS": "people", "ORCAPeople": "people", "PeopleModelError": "people", "ReplayPeople": "people",
    "SocialForcePeople": "people",
    "make_people": "people",
    "ConstantVelocityPredictor": "predictors", "OraclePredictor": "predictors", "make_predictor": "predictors",
    "OUTCOMES": "records", "Episode": "records", "Observation": "records", "RobotState": "records",
    "Scene": "scenes", "circle_crossing": "scenes", "file_scene": "scenes", "make_scenes": "scenes",
    "replay_scenes": "scenes", "square_crossing": "scenes", "ucy_scenes": "scenes",
    "World": "world",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"cobl.sim.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'cobl.sim' has no attribute {name!r}")
