"""The single-agent environment of paper §V-B (Table I, left; Fig. 3).

The robot goes from (0, 0) to (10, 0) while one obstacle moves at constant velocity from
(10, 0) to (0, 0) over the 8 s horizon (head-on). Barrier radius 1 m, collision radius 1 m.
"""

from __future__ import annotations

import numpy as np

from cobl.types import DT, HORIZON, Scenario

START = (0.0, 0.0)  # m robot start
GOAL = (10.0, 0.0)  # m robot goal
OBSTACLE_START = (10.0, 0.0)  # m obstacle position at t = 0
OBSTACLE_END = (0.0, 0.0)  # m obstacle position at t = T·dt = 8 s
BARRIER_RADIUS = 1.0  # m, §V-A "we set the barrier radius to 1 m"
COLLISION_RADIUS = 1.0  # m, §V-A "... and the collision radius to 1 m"


def single_agent_scenario(dt: float = DT, horizon: int = HORIZON) -> Scenario:
    """The head-on scene: one obstacle ``[1, 2, horizon+1]`` moving (10,0) -> (0,0)."""
    s = np.linspace(0.0, 1.0, horizon + 1)  # [T+1] fraction of the way travelled
    a, b = np.asarray(OBSTACLE_START), np.asarray(OBSTACLE_END)
    obstacle = a[:, None] + (b - a)[:, None] * s[None, :]  # [2, T+1] m
    return Scenario(
        name="single-agent",
        start=np.asarray(START),
        goal=np.asarray(GOAL),
        obstacles=obstacle[None],
        dt=dt,
        horizon=horizon,
        barrier_radius=BARRIER_RADIUS,
        collision_radius=COLLISION_RADIUS,
        metadata={"suite": "single-agent"},
    )
