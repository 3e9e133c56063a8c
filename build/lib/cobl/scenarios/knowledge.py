"""Partial knowledge of the obstacles' future (paper Table II).

Level ``full`` gives the planner the true trajectories. The others keep the true trajectory
up to a known index ``k`` and extrapolate the last known position at constant velocity:

===========  =====  ==================================================================
level        k      velocity used after k
===========  =====  ==================================================================
``full``     80     (none: the whole true trajectory is known)
``4s``       40     (x_40 - x_39) / dt
``2s``       20     (x_20 - x_19) / dt
``init``     0      (x_1 - x_0) / dt, i.e. the obstacle's first control (its velocity at 0)
===========  =====  ==================================================================

so ``known[:, :, k + j] = x_k + j·dt·v`` for ``j >= 0``. An obstacle that is absent (NaN)
at the known index stays unknown to the planner (NaN) from there on; if its velocity there
cannot be formed (a NaN neighbour point) it is held at its last known position (v = 0).
Only ``known_obstacles`` changes; the metrics keep scoring against the true ``obstacles``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from cobl.types import Scenario

KNOWN_SECONDS: dict[str, float | None] = {"full": None, "4s": 4.0, "2s": 2.0, "init": 0.0}
LEVELS: tuple[str, ...] = tuple(KNOWN_SECONDS)
# Table II's row names, for reports.
PAPER_NAMES: dict[str, str] = {"full": "FullTraj", "4s": "FourSecTraj", "2s": "TwoSecTraj", "init": "InitTraj"}


def known_index(level: str, dt: float, horizon: int) -> int:
    """The last index of the true trajectory the planner sees at ``level``."""
    if level not in KNOWN_SECONDS:
        raise ValueError(f"unknown knowledge level {level!r}; known: {', '.join(LEVELS)}")
    seconds = KNOWN_SECONDS[level]
    if seconds is None:
        return horizon
    return min(horizon, int(round(seconds / dt)))


def extrapolate(trajectories: np.ndarray, k: int, dt: float) -> np.ndarray:
    """``trajectories [Q, 2, T+1]`` m -> same shape: true up to index ``k``, then constant
    velocity from ``x_k`` with ``v = (x_k - x_{k-1}) / dt`` (``(x_1 - x_0) / dt`` if k = 0)."""
    traj = np.asarray(trajectories, dtype=np.float64)
    T1 = traj.shape[-1]
    if not 0 <= k < T1:
        raise ValueError(f"known index must be in [0, {T1 - 1}], got {k}")
    out = traj.copy()
    if k == T1 - 1:
        return out
    if k == 0:
        velocity = (traj[:, :, 1] - traj[:, :, 0]) / dt  # [Q, 2] m/s
    else:
        velocity = (traj[:, :, k] - traj[:, :, k - 1]) / dt
    velocity = np.where(np.isfinite(velocity), velocity, 0.0)  # held still if undefined
    j = np.arange(T1 - k, dtype=np.float64)  # [T+1-k] steps after k
    out[:, :, k:] = traj[:, :, k, None] + velocity[:, :, None] * dt * j[None, None, :]
    return out  # NaN at x_k propagates: an obstacle absent at k stays unknown


def with_knowledge(scenario: Scenario, level: str) -> Scenario:
    """A copy of ``scenario`` whose ``known_obstacles`` reflect knowledge ``level``."""
    k = known_index(level, scenario.dt, scenario.horizon)
    known = extrapolate(scenario.obstacles, k, scenario.dt) if k < scenario.horizon else scenario.obstacles.copy()
    metadata = {**scenario.metadata, "knowledge": level, "known_index": k}
    return dataclasses.replace(scenario, known_obstacles=known, metadata=metadata)
