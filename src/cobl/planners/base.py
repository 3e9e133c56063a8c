"""The planner protocol: ``plan(scenario, n_samples, seed) -> Plan``, and the robot's speed limit."""

from __future__ import annotations

import time
from typing import Callable, Protocol, Sequence

import numpy as np
import torch

from cobl.dynamics import SingleIntegrator
from cobl.errors import ConfigError, quoted
from cobl.types import Plan, Scenario

# m/s, the robot's speed limit ‖u_t‖ ≤ MAX_SPEED of the classical planners (straight, cbf-qp,
# vo): a brisk run, 1.6× the fastest straight line of the paper's scenes (1.25 m/s).
MAX_SPEED = 2.0

# Samples per scenario of one plan / plan_many call. A sample of T steps holds its controls
# [2, T] and states [2, T+1] in float64, 2.6 kB at T = 80, and planners keep a working copy or
# two: 100 000 samples take about 0.3-1 GB per scenario, far beyond any use (the benchmark draws
# 100) but still within a laptop's memory, where a million took 5 GB.
MAX_SAMPLES = 100_000

# ``progress(k)``: k more samples of the call are done.
Progress = Callable[[int], None]


def check_n_samples(n_samples) -> int:
    """``n_samples`` as an int, or :class:`ConfigError` unless it is an integer (not a bool
    or a float) in [1, :data:`MAX_SAMPLES`]."""
    if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) or not 1 <= n_samples <= MAX_SAMPLES:
        raise ConfigError(f"n_samples must be an integer in [1, {MAX_SAMPLES}], got {quoted(n_samples)}")
    return int(n_samples)


def check_request(n_samples, seed) -> tuple[int, int]:
    """``(n_samples, seed)`` as ints after :func:`check_n_samples` and
    :func:`cobl.options.check_seed` (the rule of ``--seed``); every planner's ``plan`` and
    ``plan_many`` check them before any work."""
    from cobl.options import check_seed  # cobl.options reads the planner registry

    return check_n_samples(n_samples), check_seed(seed)


class Planner(Protocol):
    """Anything that turns a :class:`Scenario` into a :class:`Plan`.

    ``deterministic`` planners return the same plan for every seed; the benchmark runs them
    once per scenario instead of ``n_samples`` times. ``plan_many`` may take a keyword
    ``progress`` (a :data:`Progress` callback, called as samples finish); callers check for it
    (:func:`plan_many_with_progress`).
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
    robots: tuple[str, ...] = ("single-integrator",)  # the robots it plans for (Robot.dynamics)

    def plan(self, scenario: Scenario, n_samples: int = 1, seed: int = 0) -> Plan:
        n_samples, seed = check_request(n_samples, seed)
        if scenario.robot.dynamics not in self.robots:
            raise ConfigError(f"{self.name} plans for a {' or '.join(self.robots)} robot; scenario {scenario.name!r} "
                              f"has a {scenario.robot.dynamics} robot")
        rng = np.random.default_rng(seed)
        t0 = time.perf_counter()
        controls = np.asarray(self._plan(scenario, n_samples, rng), dtype=np.float64)
        elapsed = time.perf_counter() - t0
        expected = (n_samples, 2, scenario.horizon)
        if controls.shape != expected:
            raise RuntimeError(f"{self.name} returned controls of shape {controls.shape}, expected {expected}")
        states = scenario.robot.positions(scenario.start, scenario.goal, controls, scenario.dt)
        return Plan(self.name, controls, states, np.full(n_samples, elapsed / n_samples))

    def plan_many(self, scenarios: Sequence[Scenario], n_samples: int = 1, seed: int = 0,
                  progress: Progress | None = None) -> list[Plan]:
        """``plan(scenarios[i], n_samples, (seed + i) mod 2**32)`` for every i;
        ``progress(n_samples)`` after each."""
        n_samples, seed = check_request(n_samples, seed)
        plans = []
        for i, s in enumerate(scenarios):
            plans.append(self.plan(s, n_samples, (seed + i) % 2**32))
            if progress is not None:
                progress(n_samples)
        return plans

    def _plan(self, scenario: Scenario, n_samples: int, rng: np.random.Generator) -> np.ndarray:
        raise NotImplementedError


def plan_many_with_progress(planner, scenarios: Sequence[Scenario], n_samples: int, seed: int,
                            progress: Progress | None) -> list[Plan]:
    """``planner.plan_many(scenarios, n_samples, seed)`` reporting finished samples to
    ``progress``: through the planner's own ``progress`` keyword when it has one, else all at
    once when the call returns."""
    import inspect

    if progress is not None and "progress" in inspect.signature(planner.plan_many).parameters:
        return planner.plan_many(scenarios, n_samples, seed, progress=progress)
    plans = planner.plan_many(scenarios, n_samples, seed)
    if progress is not None:
        progress(n_samples * len(scenarios))
    return plans


def check_speed_limit(max_speed) -> float:
    """``max_speed`` as a float, or :class:`ConfigError` unless it is a positive finite number."""
    if isinstance(max_speed, bool) or not isinstance(max_speed, (int, float)) or not (np.isfinite(max_speed) and max_speed > 0):
        raise ConfigError(f"max_speed must be a positive number of m/s, got {max_speed!r}")
    return float(max_speed)


def limit_speed(u: np.ndarray, max_speed: float) -> tuple[np.ndarray, bool]:
    """``u [2]`` m/s scaled down to norm ``max_speed`` if it is faster; returns ``(u, limited)``.
    A non-finite ``u`` is returned as it is, so the plan is flagged invalid by the metrics."""
    speed = float(np.hypot(u[0], u[1]))
    if np.isfinite(speed) and speed > max_speed:
        return u * (max_speed / speed), True
    return u, False


def rollout_np(start: np.ndarray, controls: np.ndarray, dt: float) -> np.ndarray:
    """Single-integrator rollout for NumPy callers: ``start [2]`` or ``[n, 2]`` m,
    ``controls [n, 2, T]`` m/s -> ``[n, 2, T+1]`` m (delegates to :class:`SingleIntegrator`)."""
    u = torch.as_tensor(np.asarray(controls, dtype=np.float64))
    x0 = torch.as_tensor(np.broadcast_to(np.asarray(start, dtype=np.float64), (u.shape[0], 2)).copy())
    return SingleIntegrator(dt=dt).rollout(x0, u).numpy()
