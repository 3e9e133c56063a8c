"""Pedestrian-like synthetic trajectories, so the whole pipeline runs without ETH/UCY.

Each trajectory is a single integrator driven by a smoothly varying velocity: the speed
follows an Ornstein–Uhlenbeck process around a per-walker preferred speed (mean 1.25 m/s,
like the ETH/UCY walkers) and the heading turns with an OU angular rate, so paths are mostly
straight with gentle curves, as people walk. A few walkers stand almost still.
"""

from __future__ import annotations

import numpy as np

PREFERRED_SPEED = (1.25, 0.25)  # m/s mean and std of a walker's preferred speed
SPEED_RANGE = (0.3, 2.2)  # m/s clip of the preferred speed
STANDING_FRACTION = 0.08  # walkers whose preferred speed is ~0.1 m/s
SPEED_TIME_CONSTANT = 2.0  # s, OU relaxation of the speed
SPEED_NOISE = 0.15  # m/s, stationary std of the speed around the preferred one
TURN_RATE_STD = 0.25  # rad/s, stationary std of the angular rate
TURN_TIME_CONSTANT = 1.5  # s, OU relaxation of the angular rate


def _ou(rng: np.random.Generator, n: int, steps: int, dt: float, tau: float, std: float) -> np.ndarray:
    """``[n, steps]`` stationary OU samples with time constant ``tau`` s and std ``std``."""
    a = np.exp(-dt / tau)
    out = np.empty((n, steps))
    out[:, 0] = rng.normal(0.0, std, n)
    noise = rng.normal(0.0, std * np.sqrt(1.0 - a * a), (n, steps))
    for t in range(1, steps):
        out[:, t] = a * out[:, t - 1] + noise[:, t]
    return out


def synthetic_states(n: int, horizon: int = 80, dt: float = 0.1, seed: int = 0) -> np.ndarray:
    """``[n, 2, horizon+1]`` m trajectories starting at the origin, random initial heading."""
    if n < 0 or horizon < 1 or not dt > 0:
        raise ValueError(f"need n >= 0, horizon >= 1, dt > 0; got {n}, {horizon}, {dt}")
    rng = np.random.default_rng(seed)
    preferred = np.clip(rng.normal(*PREFERRED_SPEED, n), *SPEED_RANGE)
    preferred[rng.random(n) < STANDING_FRACTION] = 0.1
    speed = np.clip(preferred[:, None] + _ou(rng, n, horizon, dt, SPEED_TIME_CONSTANT, SPEED_NOISE), 0.0, None)
    turn = _ou(rng, n, horizon, dt, TURN_TIME_CONSTANT, TURN_RATE_STD)
    heading = rng.uniform(0.0, 2.0 * np.pi, n)[:, None] + np.cumsum(turn * dt, axis=1)
    controls = speed[:, None, :] * np.stack([np.cos(heading), np.sin(heading)], axis=1)  # [n, 2, T]
    states = np.concatenate([np.zeros((n, 2, 1)), np.cumsum(controls * dt, axis=-1)], axis=-1)
    return states
