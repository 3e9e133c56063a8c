"""Velocity Obstacle baseline (Fiorini & Shiller 1998; paper §V-B, the ``VO`` rows of Table I).

At every step t, with robot position ``x_t``:

* preferred velocity ``u_pref = (goal − x_t) / ((T − t)·dt)`` m/s (the constant velocity that
  reaches the goal exactly at ``t = T`` from where the robot is now), scaled down to norm
  ``max_speed`` if it is faster;
* for each obstacle q present at t in ``scenario.known_obstacles`` (NaN = absent, ignored) with
  position ``x_q`` and velocity ``u_q`` (``scenario.known_obstacle_velocities[q, :, t]``; where
  that is NaN, i.e. the obstacle leaves at t+1, the last finite earlier velocity, else 0 — see
  :func:`cobl.planners.cbf_qp.obstacles_at`), the velocity obstacle is

      VO_q = { v : min_{s ∈ [0, τ]} ‖x_t + s·(v − u_q) − x_q‖ < R },

  the cone of velocities whose relative motion brings the centres closer than the combined
  radius ``R`` (``scenario.barrier_radius`` unless the ``radius`` option overrides it) within
  the look-ahead ``τ`` (``time_horizon`` option; by default the remaining horizon ``(T − t)·dt``);
* candidates: a polar grid of ``n_speeds`` speeds ``linspace(0, max_speed)`` × ``n_headings``
  headings ``2πk / n_headings`` (counter-clockwise from +x), plus ``u_pref`` itself;
* choice: the admissible candidate (outside every VO_q) closest to ``u_pref`` in Euclidean
  norm. If no candidate is admissible, the one with the largest time to collision (the first
  s ≥ 0 at which some centre distance drops below R, see :func:`time_to_collision`) is taken,
  ties broken by closeness to ``u_pref``. When the robot already overlaps an obstacle (it
  appeared inside R, or the known motion was wrong), every time to collision is 0; the tie is
  then broken first by the soonest exit from all overlapped discs, then by closeness to
  ``u_pref``.
  Exact ties keep the earliest candidate: ``u_pref`` first, then the grid speed-major, headings
  counter-clockwise from +x.

Static geometry (``scenario.static``: walls, polygons, maps) is a static obstacle too: a
candidate is inadmissible when the robot, moving at it, would bring its disc within
``wall_margin`` of the geometry within ``min(τ, WALL_LOOKAHEAD)`` (the ray sampled every step)
and closer than it is now (so a robot already that near may still move away).

Both the robot and the obstacle move at constant velocity during a step, so their relative
motion within the step is exactly the ray above: a chosen velocity outside every cone with
``τ ≥ dt`` keeps every centre distance ≥ R over the step (for the known obstacle motion).
Deterministic: every sample is the same.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from cobl.errors import ConfigError
from cobl.planners.base import MAX_SPEED, BasePlanner, check_speed_limit
from cobl.planners.cbf_qp import obstacles_at
from cobl.types import Plan, Scenario


def _closest_approach(v, rel_position, obstacle_velocity, time_horizon):
    """Squared centre distance at the closest approach over ``s ∈ [0, τ]`` (broadcast ``[...]``)."""
    w = np.asarray(v, dtype=np.float64) - np.asarray(obstacle_velocity, dtype=np.float64)
    p = np.asarray(rel_position, dtype=np.float64)
    w, p = np.broadcast_arrays(w, p)
    ww = np.sum(w * w, axis=-1)
    pw = np.sum(p * w, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(ww > 0.0, pw / np.where(ww > 0.0, ww, 1.0), 0.0)
    s = np.clip(s, 0.0, time_horizon)
    diff = s[..., None] * w - p
    return np.sum(diff * diff, axis=-1)


def in_velocity_obstacle(v, rel_position, obstacle_velocity, radius: float, time_horizon: float) -> np.ndarray:
    """Whether the robot velocity ``v`` lies inside the velocity obstacle of one obstacle.

    Args:
        v: ``[..., 2]`` m/s candidate robot velocities.
        rel_position: ``[..., 2]`` m obstacle centre minus robot centre, ``x_q − x``.
        obstacle_velocity: ``[..., 2]`` m/s obstacle velocity ``u_q``.
        radius: m combined radius R.
        time_horizon: s look-ahead τ ≥ 0.

    Returns:
        bool ``[...]`` (the broadcast of the leading dimensions): True iff the relative ray
        ``s·(v − u_q)``, ``s ∈ [0, τ]``, passes strictly within R of ``rel_position``, i.e. the
        robot would come closer than R to the obstacle within τ at these constant velocities.
        A robot already closer than R is inside for every ``v``.
    """
    if not radius > 0:
        raise ValueError(f"radius must be positive, got {radius!r}")
    if not time_horizon >= 0:
        raise ValueError(f"time_horizon must be >= 0, got {time_horizon!r}")
    return _closest_approach(v, rel_position, obstacle_velocity, time_horizon) < radius**2


def _relative_quadratic(v, rel_position, obstacle_velocity, radius: float):
    """Coefficients of ``‖p − s·w‖² − R² = ww·s² − 2·pw·s + c`` (w = v − u_q, p = rel_position):
    ``(ww, pw, c)``, each ``[...]``."""
    w = np.asarray(v, dtype=np.float64) - np.asarray(obstacle_velocity, dtype=np.float64)
    p = np.asarray(rel_position, dtype=np.float64)
    w, p = np.broadcast_arrays(w, p)
    return np.sum(w * w, axis=-1), np.sum(p * w, axis=-1), np.sum(p * p, axis=-1) - radius**2


def time_to_collision(v, rel_position, obstacle_velocity, radius: float) -> np.ndarray:
    """First time s ≥ 0 (s) at which ``‖s·(v − u_q) − rel_position‖`` drops below ``radius``.

    Same arguments and broadcasting as :func:`in_velocity_obstacle` (no look-ahead limit);
    returns float ``[...]``: 0 where the robot already overlaps (``‖rel_position‖ < R``), ``inf``
    where the relative motion never comes within R.
    """
    ww, pw, c = _relative_quadratic(v, rel_position, obstacle_velocity, radius)
    disc = pw * pw - ww * c  # of ww·s² − 2·pw·s + c = 0
    hits = (ww > 0.0) & (pw > 0.0) & (disc > 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        root = (pw - np.sqrt(np.where(hits, disc, 0.0))) / np.where(hits, ww, 1.0)
    ttc = np.where(hits, root, np.inf)
    return np.where(c < 0.0, 0.0, ttc)


def _exit_time(v, rel_position, obstacle_velocity, radius: float) -> np.ndarray:
    """For an overlapping pair (``‖rel_position‖ < R``), the time s > 0 at which the relative
    motion leaves the disc of radius R (``inf`` at zero relative velocity); 0 for other pairs."""
    ww, pw, c = _relative_quadratic(v, rel_position, obstacle_velocity, radius)
    moving = ww > 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        root = (pw + np.sqrt(np.maximum(pw * pw - ww * c, 0.0))) / np.where(moving, ww, 1.0)
    return np.where(c < 0.0, np.where(moving, root, np.inf), 0.0)


WALL_LOOKAHEAD = 2.0  # s, how far along each candidate's ray static geometry is looked for


def wall_blocked(x: np.ndarray, candidates: np.ndarray, scenario: Scenario, time_horizon: float,
                 margin: float) -> np.ndarray:
    """``[N]`` bool: candidates ``[N, 2]`` m/s that would bring the robot at ``x [2]`` m within
    ``margin`` of ``scenario.static`` (beyond its radius) within ``min(time_horizon,
    WALL_LOOKAHEAD)``, sampled every ``scenario.dt``, and closer than it is now."""
    horizon = min(time_horizon, WALL_LOOKAHEAD)
    s = np.arange(1, max(1, int(round(horizon / scenario.dt))) + 1) * scenario.dt  # [K] s
    ray = x[None, None, :] + s[None, :, None] * candidates[:, None, :]  # [N, K, 2]
    now = float(scenario.static.distance_np(x[None])[0])
    d = scenario.static.distance_np(ray)  # [N, K]
    return np.any((d < scenario.robot.radius + margin) & (d < now), axis=1)


class VelocityObstaclePlanner(BasePlanner):
    """Greedy per-step velocity-obstacle planner (see the module docstring).

    Args:
        max_speed: m/s, the robot's speed limit: the largest candidate speed (and the clip
            of ``u_pref``'s norm); default :data:`~cobl.planners.base.MAX_SPEED` (2).
        n_speeds: number of candidate speeds ``linspace(0, max_speed)`` (≥ 1); 20.
        n_headings: number of candidate headings (≥ 1); 72 (5° apart).
        radius: m combined radius R; ``None`` uses ``scenario.barrier_radius``.
        time_horizon: s look-ahead τ; ``None`` uses the remaining horizon ``(T − t)·dt``.
        wall_margin: m the robot's disc keeps from static geometry (default 0.1).

    After :meth:`plan`, ``last_fallback_steps`` lists the steps t where no candidate was
    admissible and the largest-time-to-collision fallback was used; ``Plan.info`` counts them
    over the plan's samples as ``vo_fallback_steps``.
    """

    name = "vo"
    deterministic = True

    def __init__(
        self,
        max_speed: float = MAX_SPEED,
        n_speeds: int = 20,
        n_headings: int = 72,
        radius: float | None = None,
        time_horizon: float | None = None,
        wall_margin: float = 0.1,
    ) -> None:
        if not (np.isfinite(wall_margin) and wall_margin >= 0):
            raise ConfigError(f"wall_margin must be >= 0 m, got {wall_margin!r}")
        self.wall_margin = float(wall_margin)
        for key, value in (("n_speeds", n_speeds), ("n_headings", n_headings)):
            if not (isinstance(value, (int, np.integer)) and value >= 1):
                raise ConfigError(f"{key} must be a positive integer, got {value!r}")
        if radius is not None and not (np.isfinite(radius) and radius > 0):
            raise ConfigError(f"radius must be positive or None, got {radius!r}")
        if time_horizon is not None and not (np.isfinite(time_horizon) and time_horizon > 0):
            raise ConfigError(f"time_horizon must be positive or None, got {time_horizon!r}")
        self.max_speed = check_speed_limit(max_speed)
        self.n_speeds = int(n_speeds)
        self.n_headings = int(n_headings)
        self.radius = None if radius is None else float(radius)
        self.time_horizon = None if time_horizon is None else float(time_horizon)
        speeds = np.linspace(0.0, self.max_speed, self.n_speeds)  # [S] m/s
        headings = 2.0 * np.pi * np.arange(self.n_headings) / self.n_headings  # [H] rad
        directions = np.stack([np.cos(headings), np.sin(headings)], axis=-1)  # [H, 2]
        self.grid = (speeds[:, None, None] * directions[None, :, :]).reshape(-1, 2)  # [S·H, 2] m/s
        self.last_fallback_steps: list[int] = []

    def preferred_velocity(self, x: np.ndarray, goal: np.ndarray, steps_left: int, dt: float) -> np.ndarray:
        """``(goal − x) / (steps_left·dt)`` m/s, scaled to norm ``max_speed`` if faster. ``[2]``."""
        u = (goal - x) / (steps_left * dt)
        speed = float(np.hypot(u[0], u[1]))
        return u * (self.max_speed / speed) if speed > self.max_speed else u

    def choose(self, u_pref: np.ndarray, rel_positions: np.ndarray, velocities: np.ndarray,
               radius: float, time_horizon: float, blocked=None) -> tuple[np.ndarray, bool]:
        """One step's choice: ``u_pref [2]`` m/s, obstacles ``rel_positions [P, 2]`` m
        (``x_q − x``) and ``velocities [P, 2]`` m/s -> ``(velocity [2] m/s, admissible)``;
        ``blocked(candidates [N, 2]) -> [N] bool``: candidates static geometry excludes
        (:func:`wall_blocked`), avoided by the fallback too."""
        candidates = np.concatenate([u_pref[None, :], self.grid], axis=0)  # [N, 2]
        cost = np.sum((candidates - u_pref[None, :]) ** 2, axis=1)  # [N]
        walls = np.zeros(len(candidates), bool) if blocked is None else blocked(candidates)
        if rel_positions.shape[0] == 0 and not walls.any():
            return u_pref.copy(), True
        v = candidates[:, None, :]  # [N, 1, 2]
        p, uq = rel_positions[None, :, :], velocities[None, :, :]  # [1, P, 2]
        inside = in_velocity_obstacle(v, p, uq, radius, time_horizon)  # [N, P]
        admissible = ~np.any(inside, axis=1) & ~walls  # [N]
        if np.any(admissible):
            k = int(np.argmin(np.where(admissible, cost, np.inf)))
            return candidates[k].copy(), True
        if rel_positions.shape[0] == 0:  # only walls: stand still rather than go into them
            return np.zeros(2), False
        ttc = np.min(time_to_collision(v, p, uq, radius), axis=1)  # [N] s
        ttc = np.where(walls, -1.0, ttc)  # into a wall is never the fallback
        best = ttc == np.max(ttc)
        if ttc.max() == 0.0:  # already overlapping: leave the overlapped discs soonest
            exit_time = np.max(_exit_time(v, p, uq, radius), axis=1)  # [N] s
            best &= exit_time == np.min(np.where(best, exit_time, np.inf))
        k = int(np.argmin(np.where(best, cost, np.inf)))
        return candidates[k].copy(), False

    def plan(self, scenario: Scenario, n_samples: int = 1, seed: int = 0) -> Plan:
        plan = super().plan(scenario, n_samples, seed)
        return dataclasses.replace(plan, info={"vo_fallback_steps": n_samples * len(self.last_fallback_steps)})

    def _plan(self, scenario: Scenario, n_samples: int, rng: np.random.Generator) -> np.ndarray:
        T, dt = scenario.horizon, scenario.dt
        radius = scenario.barrier_radius if self.radius is None else self.radius
        known = scenario.known_obstacles
        velocities = scenario.known_obstacle_velocities
        x = scenario.start.copy()
        controls = np.zeros((2, T))
        self.last_fallback_steps = []
        for t in range(T):
            u_pref = self.preferred_velocity(x, scenario.goal, T - t, dt)
            x_q, u_q = obstacles_at(known, velocities, t)
            tau = (T - t) * dt if self.time_horizon is None else self.time_horizon
            blocked = None if scenario.static is None else (
                lambda c, x=x, tau=tau: wall_blocked(x, c, scenario, tau, self.wall_margin))
            u, admissible = self.choose(u_pref, x_q - x[None, :], u_q, radius, tau, blocked)
            if not admissible:
                self.last_fallback_steps.append(t)
            controls[:, t] = u
            x = x + dt * u
        return np.broadcast_to(controls, (n_samples, 2, T)).copy()
