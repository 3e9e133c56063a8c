"""Randomly generated crossing scenes: a held-out family for checking that planner defaults
generalise beyond the two scenes of the paper (no data needed).

Each scene (seeded, reproducible): the robot starts at the origin with a goal 6–10 m away in a
uniformly random direction. One to four pedestrians walk at constant velocity (0.5–1.5 m/s)
across the straight start→goal line: each reaches a point of that line at a random time in
[1.5, 6.5] s (close to where the straight-line robot would be then, ±0.3 m laterally), coming
from a random angle 30°–180° off the robot's heading; one scene in five also has a pedestrian
standing still near the line. Barrier radius 1 m, collision radius 0.7 m (as in ``ucy``).
"""

from __future__ import annotations

import numpy as np

from cobl.types import DT, HORIZON, Scenario

GOAL_DISTANCE = (6.0, 10.0)  # m
WALKERS = (1, 4)  # inclusive range of crossing pedestrians
WALK_SPEED = (0.5, 1.5)  # m/s
MEET_TIME = (1.5, 6.5)  # s, when a walker crosses the straight line
CROSSING_ANGLE = (np.pi / 6, np.pi)  # rad off the robot's heading
LATERAL_JITTER = 0.3  # m
STANDING_PROBABILITY = 0.2
BARRIER_RADIUS = 1.0  # m
COLLISION_RADIUS = 0.7  # m


def crossing_scenario(rng: np.random.Generator, name: str, dt: float = DT, horizon: int = HORIZON) -> Scenario:
    heading = rng.uniform(0, 2 * np.pi)
    direction = np.array([np.cos(heading), np.sin(heading)])
    normal = np.array([-direction[1], direction[0]])
    distance = rng.uniform(*GOAL_DISTANCE)
    goal = distance * direction
    speed = distance / (horizon * dt)  # m/s of the straight-line robot
    t = np.arange(horizon + 1) * dt  # [T+1] s
    obstacles = []
    for _ in range(rng.integers(WALKERS[0], WALKERS[1] + 1)):
        t_meet = rng.uniform(*MEET_TIME)
        meet = direction * speed * t_meet + normal * rng.normal(0.0, LATERAL_JITTER)
        angle = heading + rng.choice([-1, 1]) * rng.uniform(*CROSSING_ANGLE)
        velocity = rng.uniform(*WALK_SPEED) * np.array([np.cos(angle), np.sin(angle)])
        obstacles.append(meet[:, None] + velocity[:, None] * (t - t_meet)[None, :])
    if rng.random() < STANDING_PROBABILITY:
        spot = direction * rng.uniform(0.3, 0.7) * distance + normal * rng.normal(0.0, 1.0)
        obstacles.append(np.repeat(spot[:, None], horizon + 1, axis=1))
    return Scenario(
        name=name,
        start=np.zeros(2),
        goal=goal,
        obstacles=np.stack(obstacles),
        dt=dt,
        horizon=horizon,
        barrier_radius=BARRIER_RADIUS,
        collision_radius=COLLISION_RADIUS,
        metadata={"suite": "crossing"},
    )


def crossing_scenarios(n: int = 40, seed: int = 0) -> list[Scenario]:
    """``n`` scenes named ``crossing/{seed}-{k}``."""
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    rng = np.random.default_rng(seed)
    return [crossing_scenario(rng, f"crossing/{seed}-{k}") for k in range(n)]
