"""Per-episode metrics and their aggregation (paper §V-A and plan quality). Pure NumPy functions.

An *episode* is one sample of a :class:`~cobl.types.Plan` scored against its
:class:`~cobl.types.Scenario`. Metrics are always scored against the TRUE obstacles
``scenario.obstacles`` ``[Q, 2, T+1]`` m (never ``known_obstacles``); an obstacle is present at
step t when both its coordinates are finite there, and absent (ignored) otherwise.

Per-episode metrics (each an array ``[n]`` over the plan's samples):

=====================  ======  ==============================================================
key                    unit    definition
=====================  ======  ==============================================================
``invalid``            bool    some control or state of the sample is NaN or ±inf
``collision``          bool    ``invalid``, or some t ∈ 0..T and present q with
                               ‖x_t − x_{q,t}‖ < collision_radius
``goal_error``         m       ‖x_T − goal‖ (paper: "root squared error between goal and final
                               point")
``smoothness``         m/s     max_t ‖u_{t+1} − u_t‖, t = 0..T−2 (paper: "worst-case root squared
                               difference in control inputs"); 0 when T = 1; for a unicycle or
                               a double integrator u_t is the velocity (x_{t+1} − x_t)/dt
``out_of_limits``      bool    some control outside the robot's bounds (``Robot``: the single
                               integrator's speed limit, the unicycle's v and ω ranges, the double
                               integrator's acceleration and speed), checked, not assumed
``min_clearance``      m       min over t, present q of ‖x_t − x_{q,t}‖; ``inf`` if none is present
``wall_collision``     bool    some t ∈ 0..T with d(x_t) < robot radius: the robot's disc touches
                               a wall, a polygon or an occupied map cell (``scenario.static``,
                               signed distance d); counted apart from ``collision``
``wall_clearance``     m       min over t of d(x_t) − robot radius (< 0: in contact); ``inf``
                               without static geometry
``path_length``        m       Σ_t ‖x_{t+1} − x_t‖
``path_length_ratio``  1       path_length / ‖goal − start‖ (1 for the straight line); NaN when
                               the goal is the start
``turning``            rad     Σ |Δheading| between consecutive segments on which the robot moves
                               faster than :data:`MOVING_SPEED` (Δ wrapped to (−π, π]; segments
                               slower than that are skipped, so a stop does not add a turn)
``loops``              1       ⌊turning / 2π⌋, the number of full circles the path turns through
``plan_time_s``        s       ``plan.plan_time_s``
=====================  ======  ==============================================================

An invalid episode (e.g. a diffusion planner whose samples overflowed to NaN) is a failure: it
counts as a collision and its other metrics are NaN, so :func:`aggregate` leaves it out of every
mean but counts it in ``invalid`` / ``invalid_rate`` and in ``collision_rate``.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from cobl.types import Plan, Scenario

MOVING_SPEED = 0.05  # m/s, segments slower than this have no heading for ``turning``

METRIC_KEYS: tuple[str, ...] = (
    "invalid", "collision", "wall_collision", "goal_error", "smoothness", "min_clearance", "wall_clearance",
    "path_length", "path_length_ratio", "turning", "loops", "plan_time_s", "out_of_limits",
)
# Summarised as {"mean", "std"} over the valid episodes (path_length_ratio also "median").
_SUMMARISED: tuple[str, ...] = (
    "goal_error", "smoothness", "min_clearance", "wall_clearance", "path_length", "path_length_ratio", "turning",
    "loops", "plan_time_s",
)


LIMIT_TOLERANCE = 1e-6  # m/s, rad/s or m/s² a control may exceed a bound by (float rounding)


def out_of_limits(controls: np.ndarray, scenario: Scenario) -> np.ndarray:
    """``[n]`` bool: some control of ``controls [n, 2, T]`` outside the bounds of the scenario's
    robot (non-finite controls count as outside)."""
    import torch

    robot = scenario.robot
    u = np.asarray(controls, dtype=np.float64)
    finite = np.isfinite(u).all(axis=(1, 2))
    u = np.where(np.isfinite(u), u, 0.0)
    if robot.dynamics == "single-integrator":
        inside = np.linalg.norm(u, axis=1).max(axis=1, initial=0.0) <= robot.max_speed + LIMIT_TOLERANCE
    else:
        model = robot.model(scenario.dt)
        x0 = np.broadcast_to(robot.initial_state(scenario.start, scenario.goal), (len(u), model.state_dim))
        inside = model.within_limits(torch.as_tensor(u), torch.as_tensor(x0.copy()), tolerance=LIMIT_TOLERANCE).numpy()
    return ~(finite & inside)


def centre_distances(states: np.ndarray, obstacles: np.ndarray) -> np.ndarray:
    """``states [n, 2, T+1]`` m, ``obstacles [Q, 2, T+1]`` m -> ``[n, Q, T+1]`` m robot–obstacle
    centre distances, ``inf`` where the obstacle is absent (any NaN coordinate)."""
    states = np.asarray(states, dtype=np.float64)
    obstacles = np.asarray(obstacles, dtype=np.float64)
    if states.ndim != 3 or states.shape[1] != 2:
        raise ValueError(f"states must have shape [n, 2, T+1], got {states.shape}")
    if obstacles.ndim != 3 or obstacles.shape[1:] != states.shape[1:]:
        raise ValueError(f"obstacles must have shape [Q, 2, {states.shape[-1]}], got {obstacles.shape}")
    diff = states[:, None, :, :] - obstacles[None, :, :, :]  # [n, Q, 2, T+1]
    dist = np.sqrt(np.sum(diff * diff, axis=2))  # [n, Q, T+1]
    present = np.all(np.isfinite(obstacles), axis=1)  # [Q, T+1]
    return np.where(present[None], dist, np.inf)


def turning_angle(states: np.ndarray, dt: float, moving_speed: float = MOVING_SPEED) -> np.ndarray:
    """``states [n, 2, T+1]`` m -> ``[n]`` rad: the total absolute heading change of each path
    over its segments faster than ``moving_speed`` m/s (see the module table)."""
    steps = np.diff(np.asarray(states, dtype=np.float64), axis=-1)  # [n, 2, T] m
    moving = np.hypot(steps[:, 0], steps[:, 1]) > moving_speed * dt  # [n, T]
    heading = np.arctan2(steps[:, 1], steps[:, 0])  # [n, T] rad
    # index of the latest moving segment before each segment (-1: none yet)
    latest = np.maximum.accumulate(np.where(moving, np.arange(moving.shape[1]), -1), axis=1)  # [n, T]
    previous = np.concatenate([np.full((moving.shape[0], 1), -1), latest[:, :-1]], axis=1)  # [n, T]
    turn = heading - np.take_along_axis(heading, np.maximum(previous, 0), axis=1)
    turn = np.abs((turn + np.pi) % (2.0 * np.pi) - np.pi)  # wrapped to [0, π]
    return np.where(moving & (previous >= 0), turn, 0.0).sum(axis=1)


def static_clearance(states: np.ndarray, scenario: Scenario) -> np.ndarray:
    """``[n]`` m: min over t of the signed distance from ``states [n, 2, T+1]`` to the
    scenario's static geometry less the robot's radius (``inf`` without one, NaN for a path
    with a non-finite point)."""
    n = states.shape[0]
    if scenario.static is None:
        return np.full(n, np.inf)
    finite = np.isfinite(states).all(axis=(1, 2))
    d = scenario.static.distance_np(np.where(finite[:, None, None], states, 0.0).transpose(0, 2, 1))  # [n, T+1]
    return np.where(finite, d.min(axis=1) - scenario.robot.radius, np.nan)


def episode_metrics(plan: Plan, scenario: Scenario) -> dict[str, np.ndarray]:
    """Score every sample of ``plan`` on ``scenario``; returns ``{key: [n]}`` (see module table).

    Raises:
        ValueError: if the plan's horizon differs from the scenario's.
    """
    states, controls = plan.states, plan.controls  # [n, 2, T+1] m, [n, 2, T] m/s
    if states.shape[-1] != scenario.horizon + 1:
        raise ValueError(
            f"plan has {states.shape[-1] - 1} steps but scenario {scenario.name!r} has horizon {scenario.horizon}"
        )
    n = states.shape[0]
    invalid = ~(np.isfinite(states).all(axis=(1, 2)) & np.isfinite(controls).all(axis=(1, 2)))
    with np.errstate(invalid="ignore", over="ignore"):
        dist = centre_distances(states, scenario.obstacles).reshape(n, -1)  # [n, Q·(T+1)]
        min_clearance = dist.min(axis=1) if dist.shape[1] else np.full(n, np.inf)
        single = scenario.robot.dynamics == "single-integrator"
        velocity = controls if single else np.diff(states, axis=-1) / scenario.dt
        du = np.linalg.norm(np.diff(velocity, axis=-1), axis=1)  # [n, T-1] m/s
        path_length = np.linalg.norm(np.diff(states, axis=-1), axis=1).sum(axis=1)
        direct = float(np.linalg.norm(scenario.goal - scenario.start))
        turning = turning_angle(states, scenario.dt)
        wall_clearance = static_clearance(states, scenario)
        out = {
            "invalid": invalid,
            "collision": invalid | (min_clearance < scenario.collision_radius),
            "wall_collision": wall_clearance < 0,
            "wall_clearance": wall_clearance,
            "goal_error": np.linalg.norm(states[:, :, -1] - scenario.goal[None, :], axis=1),
            "smoothness": du.max(axis=1) if du.shape[1] else np.zeros(n),
            "min_clearance": min_clearance,
            "path_length": path_length,
            "path_length_ratio": path_length / direct if direct > 0 else np.full(n, np.nan),
            "turning": turning,
            "loops": np.floor(turning / (2.0 * np.pi)),
            "out_of_limits": out_of_limits(controls, scenario),
        }
    for key in _SUMMARISED[:-1]:
        out[key] = np.where(invalid, np.nan, out[key]).astype(np.float64)
    out["plan_time_s"] = plan.plan_time_s.copy()
    return out


def _summary(values: np.ndarray, median: bool = False) -> dict[str, float | None]:
    out: dict[str, float | None] = {"mean": None, "std": None}
    if values.size:
        out = {"mean": float(np.mean(values)), "std": float(np.std(values))}
    if median:
        out["median"] = float(np.median(values)) if values.size else None
    return out


def aggregate(per_episode: dict[str, np.ndarray]) -> dict:
    """Summarise per-episode metrics (``{key: [n]}``, e.g. from :func:`concat_metrics`).

    Returns a JSON-serialisable dict::

        {"episodes": n, "invalid": count, "invalid_rate": percent,
         "collision_rate": percent of collided episodes (invalid ones included),
         "wall_collision_rate": percent of episodes touching static geometry,
         "goal_error": {"mean": m, "std": m}, "smoothness": {...}, "min_clearance": {...},
         "path_length": {...}, "path_length_ratio": {"mean", "std", "median"},
         "turning": {...}, "loops": {...}, "plan_time_s": {...}}

    ``std`` is the population standard deviation (ddof = 0). Means, stds and medians are over
    the valid episodes only (``None`` when there is none); non-finite values are left out too:
    infinite clearances (episodes that never saw an obstacle) and undefined path ratios (goal
    at the start). Keys other than :data:`METRIC_KEYS` are ignored.

    Raises:
        ValueError: on a missing key, arrays of different lengths, or zero episodes.
    """
    missing = [k for k in METRIC_KEYS if k not in per_episode]
    if missing:
        raise ValueError(f"per-episode metrics lack {missing}")
    arrays = {k: np.asarray(per_episode[k]).reshape(-1) for k in METRIC_KEYS}
    sizes = {k: a.size for k, a in arrays.items()}
    n = sizes["collision"]
    if len(set(sizes.values())) != 1:
        raise ValueError(f"per-episode metrics have different lengths: {sizes}")
    if n == 0:
        raise ValueError("cannot aggregate zero episodes")
    invalid = arrays["invalid"].astype(bool)
    out: dict = {
        "episodes": int(n),
        "invalid": int(invalid.sum()),
        "invalid_rate": float(100.0 * np.mean(invalid)),
        "collision_rate": float(100.0 * np.mean(arrays["collision"].astype(bool))),
        "wall_collision_rate": float(100.0 * np.mean(arrays["wall_collision"].astype(bool))),
        "out_of_limits_rate": float(100.0 * np.mean(arrays["out_of_limits"].astype(bool))),
    }
    for key in _SUMMARISED:
        values = arrays[key].astype(np.float64)[~invalid]
        out[key] = _summary(values[np.isfinite(values)], median=key == "path_length_ratio")
    return out


def concat_metrics(per_episode: Sequence[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Concatenate a list of ``{key: [n_i]}`` dicts into one ``{key: [Σ n_i]}``, in order.

    Raises:
        ValueError: on an empty list or dicts with different keys.
    """
    if len(per_episode) == 0:
        raise ValueError("concat_metrics needs at least one dict")
    keys = list(per_episode[0])
    for i, d in enumerate(per_episode[1:], start=1):
        if set(d) != set(keys):
            raise ValueError(f"dict {i} has keys {sorted(d)}, expected {sorted(keys)}")
    return {k: np.concatenate([np.asarray(d[k]).reshape(-1) for d in per_episode]) for k in keys}


# Keys of an aggregate that are one number per run (the others are {"mean", "std", ...}).
_RATES: tuple[str, ...] = ("collision_rate", "invalid_rate", "wall_collision_rate", "out_of_limits_rate")


def across_seeds(aggregates: Sequence[dict]) -> dict:
    """Summarise one planner's aggregates of several seeds (one :func:`aggregate` per seed).

    Returns ``{"episodes": total, "invalid": total, KEY: {"mean", "std", "per_seed": [...]}}``
    for every rate (``collision_rate``, ``invalid_rate``, ``wall_collision_rate``,
    ``out_of_limits_rate``) and every summarised metric, where ``per_seed`` holds
    each seed's rate (percent) or mean, and ``mean`` / ``std`` are over seeds: ``std`` is the
    sample standard deviation (ddof = 1), ``None`` with a single seed; seeds with no value
    (``None`` means) are left out. The path ratio's ``per_seed`` values are its medians.
    """
    if not aggregates:
        raise ValueError("across_seeds needs at least one aggregate")
    out: dict = {
        "episodes": int(sum(a["episodes"] for a in aggregates)),
        "invalid": int(sum(a["invalid"] for a in aggregates)),
    }
    for key in _RATES + _SUMMARISED:
        field = "median" if key == "path_length_ratio" else "mean"
        per_seed = [a[key] if key in _RATES else a[key][field] for a in aggregates]
        values = np.asarray([v for v in per_seed if v is not None], dtype=np.float64)
        out[key] = {
            "mean": float(values.mean()) if values.size else None,
            "std": float(values.std(ddof=1)) if values.size > 1 else None,
            "per_seed": per_seed,
        }
    return out
