"""The nominal plan: constant velocity along the straight line from start to goal."""

from __future__ import annotations

import numpy as np

from cobl.planners.base import BasePlanner
from cobl.types import Scenario


class StraightLinePlanner(BasePlanner):
    """Constant velocity ``u_t = (goal − start) / (T·dt)`` m/s for every step t.

    The rollout reaches the goal exactly at ``t = T`` (up to floating point). It ignores every
    obstacle; it is the nominal trajectory the other planners and the diffusion start from.
    Deterministic: every sample is the same.
    """

    name = "straight"
    deterministic = True

    def _plan(self, scenario: Scenario, n_samples: int, rng: np.random.Generator) -> np.ndarray:
        velocity = (scenario.goal - scenario.start) / (scenario.horizon * scenario.dt)  # [2] m/s
        return np.broadcast_to(velocity[None, :, None], (n_samples, 2, scenario.horizon)).copy()
