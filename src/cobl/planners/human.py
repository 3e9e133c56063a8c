"""Replays the scenario's recorded pedestrian trajectory (the ``Human`` rows of Table I)."""

from __future__ import annotations

import time

import numpy as np

from cobl.errors import ConfigError
from cobl.planners.base import BasePlanner, check_request
from cobl.types import Plan, Scenario


class HumanReplayPlanner(BasePlanner):
    """Returns ``scenario.reference_states`` ``[2, T+1]`` m as the plan.

    ``states`` are the reference itself (bit-for-bit, not re-integrated from the controls), and
    ``controls = diff(reference_states) / dt`` m/s, so the rollout of the controls from
    ``reference_states[:, 0]`` reproduces the states up to floating-point rounding. Note that the
    plan starts at ``reference_states[:, 0]``, which a scenario builder normally makes equal to
    ``scenario.start``; the planner does not move it. Deterministic.

    Raises:
        ConfigError: if the scenario has no ``reference_states`` or they are not all finite.
    """

    name = "human"
    deterministic = True

    def plan(self, scenario: Scenario, n_samples: int = 1, seed: int = 0) -> Plan:
        n_samples, seed = check_request(n_samples, seed)
        t0 = time.perf_counter()
        reference = self._reference(scenario)
        controls = np.broadcast_to(np.diff(reference, axis=-1) / scenario.dt, (n_samples, 2, scenario.horizon)).copy()
        states = np.broadcast_to(reference, (n_samples, 2, scenario.horizon + 1)).copy()
        elapsed = time.perf_counter() - t0
        return Plan(self.name, controls, states, np.full(n_samples, elapsed / n_samples))

    @staticmethod
    def _reference(scenario: Scenario) -> np.ndarray:
        reference = scenario.reference_states
        if reference is None:
            raise ConfigError(
                f"scenario {scenario.name!r} has no reference_states: the 'human' planner can only "
                "replay scenarios built from a recorded trajectory (e.g. the ETH/UCY scenes)"
            )
        reference = np.asarray(reference, dtype=np.float64)
        if not np.all(np.isfinite(reference)):
            raise ConfigError(f"scenario {scenario.name!r} has non-finite reference_states")
        return reference
