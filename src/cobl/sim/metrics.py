"""Closed-loop metrics: pure functions over :class:`~cobl.sim.records.Episode` records.

The field's consensus (CrowdNav, SocNavBench). Per episode:

======================  =====  =============================================================
metric                  unit   definition
======================  =====  =============================================================
outcome                 –      success | collision | timeout | planner_failure
time_to_goal            s      N·dt of a successful episode (None otherwise)
path_length             m      Σ_k ‖x_{k+1} − x_k‖
min_distance            m      smallest robot–person CENTRE distance over the episode, both
                               moving linearly within each tick (``inf``: nobody was there)
intrusion               %      share of the N+1 time points at which some person's centre is
                               closer than 1.2 m (personal space) to the robot's
acceleration            m/s²   ‖v_{k+1} − v_k‖ / dt of the executed velocities
                               v_k = (x_{k+1} − x_k)/dt, k = 0..N−1 (the start from rest is
                               not counted); mean and max over the episode
jerk                    m/s³   ‖a_{k+1} − a_k‖ / dt of those accelerations; mean and max
turning                 rad    Σ |Δheading| of the executed path between consecutive ticks on
                               which the robot moves (:func:`cobl.eval.metrics.turning_angle`)
approach_backtrack      m      after the robot first comes within 1 m of the goal, the largest
                               increase of its distance to the goal over its running minimum
                               (0: it closed in monotonically; > 0: it oscillated or backed off)
approach_time           s      from first coming within 1 m of the goal to the end (successes)
replan time             s      wall time of each replan (every tick for per-tick policies)
appearance_overlaps     –      recorded people who appeared already inside the collision
                               distance (not collisions, see :mod:`cobl.sim.world`; they do
                               count in min_distance and intrusion)
======================  =====  =============================================================

:func:`summarize` aggregates a planner's episodes (the ``results.json`` entry): rates in % of
episodes; ``time_to_goal``, ``path_length`` and ``approach_time`` over successful episodes;
the others over all; mean ± population std (jerk also the median of the episodes' means);
replan time percentiles over every replan pooled;
real-time factor = Σ simulated time / Σ wall time. Every value is a finite float or None.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from cobl.eval.metrics import turning_angle
from cobl.sim.records import OUTCOMES, Episode

INTRUSION_RADIUS = 1.2  # m, personal space (centre distance)
APPROACH_RADIUS = 1.0  # m, where the goal approach starts


def velocities(ep: Episode) -> np.ndarray:
    """``[2, N]`` m/s executed velocities."""
    return np.diff(ep.robot, axis=-1) / ep.dt


def accelerations(ep: Episode) -> np.ndarray:
    """``[N−1]`` m/s² magnitudes."""
    return np.linalg.norm(np.diff(velocities(ep), axis=-1), axis=0) / ep.dt


def jerks(ep: Episode) -> np.ndarray:
    """``[N−2]`` m/s³ magnitudes."""
    a = np.diff(velocities(ep), axis=-1) / ep.dt
    return np.linalg.norm(np.diff(a, axis=-1), axis=0) / ep.dt


def path_length(ep: Episode) -> float:
    return float(np.linalg.norm(np.diff(ep.robot, axis=-1), axis=0).sum())


def point_distances(ep: Episode) -> np.ndarray:
    """``[P, N+1]`` m robot–person centre distances at the time points (``inf``: absent)."""
    d = np.linalg.norm(ep.people - ep.robot[None], axis=1)
    return np.where(np.isfinite(d), d, np.inf)


def min_distance(ep: Episode) -> float:
    """m, the smallest centre distance during the episode (linear motion within ticks)."""
    d = point_distances(ep)
    if d.size == 0:
        return math.inf
    best = float(d.min())
    if ep.ticks == 0:
        return best
    d0 = ep.robot[None, :, :-1] - ep.people[:, :, :-1]  # [P, 2, N]
    d1 = ep.robot[None, :, 1:] - ep.people[:, :, 1:]
    w = d1 - d0
    ww = np.sum(w * w, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.clip(np.where(ww > 0, -np.sum(d0 * w, axis=1) / np.where(ww > 0, ww, 1.0), 0.0), 0.0, 1.0)
    inner = np.linalg.norm(d0 + s[:, None, :] * w, axis=1)  # [P, N], NaN where absent at an end
    inner = inner[np.isfinite(inner)]
    return min(best, float(inner.min())) if inner.size else best


def intrusion(ep: Episode, radius: float = INTRUSION_RADIUS) -> float:
    """% of the N+1 time points with someone's centre closer than ``radius`` m."""
    d = point_distances(ep)
    if d.shape[0] == 0:
        return 0.0
    return float(100.0 * np.mean(d.min(axis=0) < radius))


def time_to_goal(ep: Episode) -> float | None:
    return ep.duration_s if ep.outcome == "success" else None


def _goal_distances(ep: Episode) -> np.ndarray:
    return np.linalg.norm(ep.robot - ep.goal[:, None], axis=0)


def approach_backtrack(ep: Episode, radius: float = APPROACH_RADIUS) -> float | None:
    """m (module docstring); None if the robot never came within ``radius`` of the goal."""
    d = _goal_distances(ep)
    inside = np.flatnonzero(d <= radius)
    if inside.size == 0:
        return None
    tail = d[inside[0]:]
    return float(np.max(tail - np.minimum.accumulate(tail)))


def approach_time(ep: Episode, radius: float = APPROACH_RADIUS) -> float | None:
    """s from first coming within ``radius`` of the goal to the end, for a success."""
    if ep.outcome != "success":
        return None
    inside = np.flatnonzero(_goal_distances(ep) <= radius)
    return float((ep.ticks - inside[0]) * ep.dt) if inside.size else None


def _finite(value) -> float | None:
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def episode_metrics(ep: Episode) -> dict:
    """Scalar metrics of one episode (module table); JSON-ready (None for undefined)."""
    acc, jerk = accelerations(ep), jerks(ep)
    return {
        "scene": ep.scene,
        "index": ep.index,
        "outcome": ep.outcome,
        "time_s": _finite(ep.duration_s),
        "time_to_goal": _finite(time_to_goal(ep)),
        "collision_time_s": _finite(ep.collision_time_s),
        "path_length": _finite(path_length(ep)),
        "min_distance": _finite(min_distance(ep)),
        "intrusion": _finite(intrusion(ep)),
        "acceleration_mean": _finite(acc.mean()) if acc.size else None,
        "acceleration_max": _finite(acc.max()) if acc.size else None,
        "jerk_mean": _finite(jerk.mean()) if jerk.size else None,
        "jerk_max": _finite(jerk.max()) if jerk.size else None,
        "turning": _finite(turning_angle(ep.robot[None], ep.dt)[0]),
        "approach_backtrack": _finite(approach_backtrack(ep)),
        "approach_time": _finite(approach_time(ep)),
        "replans": int(ep.replan_times_s.size),
        "planner_failures": int(ep.planner_failures),
        "appearance_overlaps": int(ep.appearance_overlaps),
        "wall_time_s": _finite(ep.wall_time_s),
    }


def _mean_std(values) -> dict:
    v = np.asarray([x for x in values if x is not None], dtype=np.float64)
    if v.size == 0:
        return {"mean": None, "std": None}
    return {"mean": _finite(v.mean()), "std": _finite(v.std())}


def _mean_std_max(means, maxima) -> dict:
    out = _mean_std(means)
    m = [x for x in maxima if x is not None]
    out["max"] = _finite(max(m)) if m else None
    return out


def rates(episodes: Sequence[Episode]) -> dict[str, float]:
    """``{outcome}_rate`` in % of episodes for every outcome."""
    n = len(episodes)
    return {f"{o}_rate": 100.0 * sum(ep.outcome == o for ep in episodes) / n for o in OUTCOMES}


def summarize(episodes: Sequence[Episode]) -> dict:
    """One planner's entry of ``results.json`` (module docstring).

    Raises:
        ValueError: on zero episodes.
    """
    if len(episodes) == 0:
        raise ValueError("cannot summarize zero episodes")
    per = [episode_metrics(ep) for ep in episodes]
    out: dict = {"episodes": len(episodes), **rates(episodes)}
    success = [p for p in per if p["outcome"] == "success"]
    out["time_to_goal"] = _mean_std(p["time_to_goal"] for p in success)
    out["path_length"] = _mean_std(p["path_length"] for p in success)
    distances = [p["min_distance"] for p in per]
    out["min_distance"] = _mean_std(distances)
    finite = [d for d in distances if d is not None]
    out["min_distance"]["min"] = _finite(min(finite)) if finite else None
    out["intrusion"] = _mean_std(p["intrusion"] for p in per)
    out["acceleration"] = _mean_std_max([p["acceleration_mean"] for p in per], [p["acceleration_max"] for p in per])
    out["jerk"] = _mean_std_max([p["jerk_mean"] for p in per], [p["jerk_max"] for p in per])
    means = [p["jerk_mean"] for p in per if p["jerk_mean"] is not None]
    out["jerk"]["median"] = _finite(np.median(means)) if means else None
    out["turning"] = _mean_std(p["turning"] for p in per)
    out["approach_backtrack"] = _mean_std_max([p["approach_backtrack"] for p in per], [p["approach_backtrack"] for p in per])
    out["approach_time"] = _mean_std(p["approach_time"] for p in success)
    times = np.concatenate([ep.replan_times_s for ep in episodes]) if episodes else np.zeros(0)
    out["replan_time_s"] = {
        "p50": _finite(np.percentile(times, 50)) if times.size else None,
        "p95": _finite(np.percentile(times, 95)) if times.size else None,
        "mean": _finite(times.mean()) if times.size else None,
        "count": int(times.size),
    }
    wall = sum(ep.wall_time_s for ep in episodes)
    out["realtime_factor"] = _finite(sum(ep.duration_s for ep in episodes) / wall) if wall > 0 else None
    out["planner_failures"] = int(sum(ep.planner_failures for ep in episodes))
    out["appearance_overlaps"] = int(sum(ep.appearance_overlaps for ep in episodes))
    messages = [ep.failure_message for ep in episodes if ep.failure_message]
    out["failure_message"] = messages[0] if messages else None
    out["per_episode"] = per
    return out
