"""Plans that start from the robot's current motion: the first controls of a plan are held
within an acceleration bound of the control the robot has now, widening by ``a_max·dt`` a step,
so that replanning does not jump the commanded velocity, and, where the robot's acceleration is
known, within what a control can reach from it whose acceleration starts at the robot's and
changes by at most ``j_max·dt`` a step, so that it does not jump the acceleration either
(:meth:`cobl.types.Robot.start_ramp`); a unicycle's turn rate, where it is known, is held the
same way within a bound of the one it has (:meth:`cobl.types.Robot.turn_ramp`), since a jump of
ω is a jump of the acceleration across its heading."""

from __future__ import annotations

import numpy as np


def ramp_from(controls: np.ndarray, current: np.ndarray, ramped: np.ndarray, step: float,
              trend: np.ndarray | None = None, jerk_step: float | None = None) -> np.ndarray:
    """``controls [n, 2, T]`` with the ``ramped [2]`` (bool) channels of control t moved radially
    into the ball of radius ``step·(t + 1)`` around ``current [2]`` where they lie outside it:
    ``‖u_t − c‖ ≤ step·(t + 1)`` over those channels (``step`` = a_max·dt, in the controls'
    units a step), so the first control is within ``step`` of the current one and the plan is
    free again once the bound passes its own controls. Other channels are unchanged.

    With ``trend [2]`` (how much the control changes a step now: the acceleration·dt) and
    ``jerk_step`` (j_max·dt², the most that change may change a step), each ramped channel is
    first clipped into what a control can reach from ``c`` whose change a step starts at the
    trend (within ±``step``), moves by at most ``jerk_step`` a step and stays within ±``step``:
    ``c + Σ_{k ≤ t} clip(trend ± jerk_step·(k + 1), ±step)``, so that a replan does not jump
    the acceleration either and cannot brake or speed up faster than ``step`` a step. The
    ball is applied last and always holds."""
    u = np.array(controls, dtype=np.float64, copy=True)
    if step <= 0 or not np.isfinite(step):
        raise ValueError(f"ramp step must be a positive number, got {step!r}")
    if trend is not None and (jerk_step is None or jerk_step <= 0 or not np.isfinite(jerk_step)):
        raise ValueError(f"ramp jerk step must be a positive number with a trend, got {jerk_step!r}")
    channels = np.flatnonzero(ramped)
    if channels.size == 0 or u.size == 0:
        return u
    t = np.arange(1, u.shape[-1] + 1)  # [T]
    c = np.asarray(current, dtype=np.float64)[channels][None, :, None]  # [1, k, 1]
    if trend is not None:
        now = np.clip(np.asarray(trend, dtype=np.float64)[channels], -step, step)[None, :, None]  # [1, k, 1]
        fastest = np.cumsum(np.minimum(now + jerk_step * t, step), axis=-1)  # [1, k, T]
        slowest = np.cumsum(np.maximum(now - jerk_step * t, -step), axis=-1)
        u[:, channels] = np.clip(u[:, channels], c + slowest, c + fastest)
    d = u[:, channels] - c  # [n, k, T]
    bound = step * t
    norm = np.linalg.norm(d, axis=1, keepdims=True)  # [n, 1, T]
    outside = norm > bound
    u[:, channels] = np.where(outside, c + d * (bound / np.where(outside, norm, 1.0)), u[:, channels])
    return u


def start_from(controls: np.ndarray, robot, dt: float) -> np.ndarray:
    """``controls [n, 2, T]`` of ``robot`` (a :class:`cobl.types.Robot`) leaving its known motion
    (:meth:`~cobl.types.Robot.start_ramp`, :func:`ramp_from` at ``a_max·dt`` and
    ``j_max·dt²`` a step) and then put back within its limits, which an envelope carried on at
    the current acceleration may cross (the unicycle's v ∈ [0, max_speed], the single
    integrator's ‖u‖ ≤ max_speed); a unicycle's ω then held by :meth:`~cobl.types.Robot.turn_ramp`
    where its turn rate is known; unchanged where the motion is unknown."""
    ramp = robot.start_ramp(dt)
    if ramp is None:
        return np.asarray(controls, dtype=np.float64)
    current, ramped, trend = ramp
    u = ramp_from(controls, current, ramped, robot.a_max * dt, trend, robot.j_max * dt * dt)
    if robot.dynamics == "unicycle":
        u[:, 0] = np.clip(u[:, 0], 0.0, robot.max_speed)
        turn = robot.turn_ramp(dt)
        if turn is not None:
            u = ramp_from(u, np.array([0.0, turn[0]]), np.array([False, True]), turn[1])
    else:
        speed = np.linalg.norm(u, axis=1, keepdims=True)
        u = u * np.minimum(1.0, robot.max_speed / np.maximum(speed, 1e-12))
    return u
