"""Per-episode metrics and their aggregation (paper §V-A). Pure NumPy functions.

An *episode* is one sample of a :class:`~cobl.types.Plan` scored against its
:class:`~cobl.types.Scenario`. Metrics are always scored against the TRUE obstacles
``scenario.obstacles`` ``[Q, 2, T+1]`` m (never ``known_obstacles``); an obstacle is present at
step t when both its coordinates are finite there, and absent (ignored) otherwise.

Per-episode metrics (each an array ``[n]`` over the plan's samples):

=================  ======  ==================================================================
key                unit    definition
=================  ======  ==================================================================
``collision``      bool    some t ∈ 0..T and present q with ‖x_t − x_{q,t}‖ < collision_radius
``goal_error``     m       ‖x_T − goal‖ (paper: "root squared error between goal and final point")
``smoothness``     m/s     max_t ‖u_{t+1} − u_t‖, t = 0..T−2 (paper: "worst-case root squared
                           difference in control inputs"); 0 when T = 1
``min_clearance``  m       min over t, present q of ‖x_t − x_{q,t}‖; ``inf`` if none is present
``path_length``    m       Σ_t ‖x_{t+1} − x_t‖
``plan_time_s``    s       ``plan.plan_time_s``
=================  ======  ==================================================================
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from cobl.types import Plan, Scenario

METRIC_KEYS: tuple[str, ...] = (
    "collision", "goal_error", "smoothness", "min_clearance", "path_length", "plan_time_s",
)
_SUMMARISED: tuple[str, ...] = METRIC_KEYS[1:]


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
    dist = centre_distances(states, scenario.obstacles).reshape(n, -1)  # [n, Q·(T+1)]
    min_clearance = dist.min(axis=1) if dist.shape[1] else np.full(n, np.inf)
    du = np.linalg.norm(np.diff(controls, axis=-1), axis=1)  # [n, T-1] m/s
    return {
        "collision": min_clearance < scenario.collision_radius,
        "goal_error": np.linalg.norm(states[:, :, -1] - scenario.goal[None, :], axis=1),
        "smoothness": du.max(axis=1) if du.shape[1] else np.zeros(n),
        "min_clearance": min_clearance,
        "path_length": np.linalg.norm(np.diff(states, axis=-1), axis=1).sum(axis=1),
        "plan_time_s": plan.plan_time_s.copy(),
    }


def _mean_std(values: np.ndarray) -> dict[str, float | None]:
    if values.size == 0:
        return {"mean": None, "std": None}
    return {"mean": float(np.mean(values)), "std": float(np.std(values))}


def aggregate(per_episode: dict[str, np.ndarray]) -> dict:
    """Summarise per-episode metrics (``{key: [n]}``, e.g. from :func:`concat_metrics`).

    Returns a JSON-serialisable dict::

        {"episodes": n, "collision_rate": percent of collided episodes,
         "goal_error": {"mean": m, "std": m}, "smoothness": {...}, "min_clearance": {...},
         "path_length": {...}, "plan_time_s": {...}}

    ``std`` is the population standard deviation (ddof = 0). Infinite clearances (episodes that
    never saw an obstacle) are left out of ``min_clearance``'s mean and std; both are ``None``
    when no episode has a finite clearance. Keys other than :data:`METRIC_KEYS` are ignored.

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
    out: dict = {"episodes": int(n), "collision_rate": float(100.0 * np.mean(arrays["collision"].astype(bool)))}
    for key in _SUMMARISED:
        values = arrays[key].astype(np.float64)
        if key == "min_clearance":
            values = values[np.isfinite(values)]
        out[key] = _mean_std(values)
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
