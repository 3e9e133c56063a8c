"""The planner protocol: ``plan(scenario, n_samples, seed) -> Plan``."""

from __future__ import annotations

import time
from typing import Protocol, Sequence

import numpy as np
import torch

from cobl.dynamics import SingleIntegrator

from cobl.types import Plan, Scenario


class Planner(Protocol):
    """Anything that turns a :class:`Scenario` into a :class:`Plan`.

    ``deterministic`` planners return the same plan for every seed; the benchmark runs them
    once per scenario instead of ``n_samples`` times.
    """

    name: str
    deterministic: bool

    def plan(self, scenario: Scenario, n_samples: int = 1, seed: int = 0) -> Plan: ...

    def plan_many(self, scenarios: Sequence[Scenario], n_samples: int = 1, seed: int = 0) -> list[Plan]: ...


class BasePlanner:
    """Shared plumbing: input checks, timing, and a default ``plan_many`` that loops.

    Subclasses implement ``_plan(scenario, n_samples, rng) -> controls [n, 2, T]`` (m/s); the
    base integrates them with the single integrator so that states are always the exact
    rollout of the controls. Batched planners override :meth:`plan_many` instead.
    """

    name: str = "base"
    deterministic: bool = True

    def plan(self, scenario: Scenario, n_samples: int = 1, seed: int = 0) -> Plan:
        if n_samples < 1:
            raise ValueError(f"n_samples must be >= 1, got {n_samples}")
        rng = np.random.default_rng(seed)
        t0 = time.perf_counter()
        controls = np.asarray(self._plan(scenario, n_samples, rng), dtype=np.float64)
        elapsed = time.perf_counter() - t0
        expected = (n_samples, 2, scenario.horizon)
        if controls.shape != expected:
            raise RuntimeError(f"{self.name} returned controls of shape {controls.shape}, expected {expected}")
        states = rollout_np(scenario.start, controls, scenario.dt)
        return Plan(self.name, controls, states, np.full(n_samples, elapsed / n_samples))

    def plan_many(self, scenarios: Sequence[Scenario], n_samples: int = 1, seed: int = 0) -> list[Plan]:
        return [self.plan(s, n_samples, seed + i) for i, s in enumerate(scenarios)]

    def _plan(self, scenario: Scenario, n_samples: int, rng: np.random.Generator) -> np.ndarray:
        raise NotImplementedError


def rollout_np(start: np.ndarray, controls: np.ndarray, dt: float) -> np.ndarray:
    """Single-integrator rollout for NumPy callers: ``start [2]`` or ``[n, 2]`` m,
    ``controls [n, 2, T]`` m/s -> ``[n, 2, T+1]`` m (delegates to :class:`SingleIntegrator`)."""
    u = torch.as_tensor(np.asarray(controls, dtype=np.float64))
    x0 = torch.as_tensor(np.broadcast_to(np.asarray(start, dtype=np.float64), (u.shape[0], 2)).copy())
    return SingleIntegrator(dt=dt).rollout(x0, u).numpy()
