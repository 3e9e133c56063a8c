"""The nominal plan: constant velocity along the straight line from start to goal."""

from __future__ import annotations

import numpy as np

from cobl.planners.base import MAX_SPEED, BasePlanner, check_speed_limit, limit_speed
from cobl.types import Scenario


class StraightLinePlanner(BasePlanner):
    """Constant velocity ``u_t = (goal − start) / (T·dt)`` m/s for every step t, scaled down to
    norm ``max_speed`` (m/s, default :data:`~cobl.planners.base.MAX_SPEED`) when faster.

    Within the speed limit the rollout reaches the goal exactly at ``t = T`` (up to floating
    point); beyond it the robot stops short on the line. It ignores every obstacle; it is the
    nominal trajectory the other planners and the diffusion start from. Deterministic: every
    sample is the same.
    """

    name = "straight"
    deterministic = True

    def __init__(self, max_speed: float = MAX_SPEED) -> None:
        self.max_speed = check_speed_limit(max_speed)

    def _plan(self, scenario: Scenario, n_samples: int, rng: np.random.Generator) -> np.ndarray:
        velocity, _ = limit_speed((scenario.goal - scenario.start) / (scenario.horizon * scenario.dt), self.max_speed)
        return np.broadcast_to(velocity[None, :, None], (n_samples, 2, scenario.horizon)).copy()
