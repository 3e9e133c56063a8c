"""Choosing among a stochastic planner's samples by what the planner knows.

*Everything known* (no ``metadata["known_index"]``, or it is the last step): a sample's safety
is its smallest centre distance to the scenario's ``known_obstacles`` over the horizon, capped
at the barrier radius (so every sample that keeps the barrier ties).

*Extrapolated futures* (``known_index`` k before the last step: the obstacles are true up to k,
constant velocity after it): the people will not walk straight, so a sample is scored by its
*intrusion probability* under :class:`~cobl.data.deviations.DeviationModel` (how pedestrians
of the training files departed from their constant-velocity lines): the chance, over
:data:`~cobl.data.deviations.HYPOTHESES` futures per person, that it enters someone's barrier
radius. Its safety is ``-max(probability, ACCEPTABLE_RISK)``, so every sample at or below
:data:`ACCEPTABLE_RISK` ties, as the cap does when everything is known. Why the barrier radius
and not the collision radius: the same 64 draws per crowd-dense-dev scene, re-chosen in groups
of 4 by each rule, seeds 0 · 1, gave at init knowledge 2.3 · 2.0 % collisions against
2.3 · 2.7 % with the collision radius and 5.8 · 6.0 % with the margin rule below; at 2 s
knowledge 2.2 · 2.3 % against 2.4 · 2.3 % and 1.8 · 1.8 %. Those numbers scored each scene with
the fit that had seen its file; with the fit that left it out (as now: a scene naming its file in
``metadata["file"]`` is scored by :func:`~cobl.data.deviations.shipped_deviations` of that file),
64 draws per scene chosen in groups of 8, seeds 0 · 1: init 2.4 · 2.2 % (barrier radius) against
3.0 · 1.9 % (collision radius); 2 s 2.4 · 2.7 % against 2.4 · 3.0 %. Where the model does not cover the
scenario (another dt, a longer horizon), the safety is the first case's clearance less a margin
growing at :data:`UNCERTAINTY_GROWTH` after k.

Before both, where the scenario has static geometry (walls, polygons, maps, known exactly): a
sample's wall clearance (:func:`~cobl.eval.metrics.static_clearance`: the gap between the
robot's disc and the geometry) capped at :data:`WALL_CLEARANCE_CAP`, so a sample that touches a
wall never wins over one that does not, and every sample that keeps the cap ties.

Among the safest, the one with the smallest *deviation* is chosen: its goal error plus its extra
path length (path length − start–goal distance), both in metres, so neither a plan that stops
short nor one that detours wins. Used by :class:`~cobl.planners.cobl.CoBLPlanner`
(``candidates``, ``extrapolated_candidates``, ``candidate_radius_growths``) and by the closed loop's ``samples``.
"""

from __future__ import annotations

import numpy as np

from cobl.data.deviations import collision_probability, shipped_deviations
from cobl.eval.metrics import static_clearance
from cobl.types import Plan, Scenario

# m/s: how fast the margin for extrapolated people grows where the deviation model does not
# apply (chosen on crowd-dev at init knowledge, 4 draws, seeds 0 and 1: 0 / 0.1 / 0.2 / 0.4 m/s
# gave 4.2·3.3 / 3.5·2.0 / 1.4·1.0 / 1.8·1.4 % collisions at goal error 0.15 / 0.19 / 0.23 / 0.26 m).
UNCERTAINTY_GROWTH = 0.2
# Intrusion probabilities up to this count as equally safe (64 futures resolve about 0.016 per
# person). Chosen on crowd-dense-dev (the same draws as in the module docstring): 0 / 0.02 / 0.05
# / 0.1 gave init 2.3·2.0 / 2.3·2.0 / 2.3·2.0 / 2.4·2.4 % collisions at goal error 0.55·0.52 /
# 0.55·0.52 / 0.54·0.51 / 0.53·0.49 m, at 2 s knowledge 2.2·2.3 / 2.3·2.3 / 2.3·2.3 / 2.3·2.3 %
# at 0.47·0.46 / 0.46·0.45 / 0.42·0.41 / 0.39·0.37 m. With the held-out fits (groups of 8, see the
# module docstring): init 2.4·2.2 % for every floor, 2 s 2.2·1.9 / 2.2·1.9 / 2.4·2.7 / 2.4·2.7 % at
# 0.53·0.51 / 0.51·0.48 / 0.46·0.43 / 0.38·0.36 m: within two of 368 choices, kept.
ACCEPTABLE_RISK = 0.05
# m: wall clearances up to this count as equally safe (the guidance's default static_margin, the
# gap the wall barrier aims to keep)
WALL_CLEARANCE_CAP = 0.1


def select_sample(controls: np.ndarray, states: np.ndarray, scenario: Scenario) -> int:
    """Index of the chosen sample among ``controls [n, 2, T]`` m/s with ``states [n, 2, T+1]``
    m: the largest safety score, then the smallest goal error + extra path length (module
    docstring)."""
    if controls.shape[0] == 1:
        return 0
    return int(np.lexsort(_choice_keys(states, scenario))[0])


def _choice_keys(states: np.ndarray, scenario: Scenario) -> tuple[np.ndarray, ...]:
    """``(deviation [n], -safety [n], -wall safety [n])``, the :func:`numpy.lexsort` keys of
    ``states [n, 2, T+1]`` (the last is the first criterion; invalid samples last)."""
    walls = np.minimum(static_clearance(states, scenario), WALL_CLEARANCE_CAP)
    walls = np.where(np.isfinite(walls), walls, -np.inf)
    safety = safety_score(states, scenario)
    safety = np.where(np.all(np.isfinite(states), axis=(1, 2)), safety, -np.inf)  # invalid samples last
    goal_error = np.linalg.norm(states[:, :, -1] - scenario.goal[None], axis=1)
    length = np.sum(np.linalg.norm(np.diff(states, axis=-1), axis=1), axis=-1)
    deviation = goal_error + length - float(np.linalg.norm(scenario.goal - scenario.start))
    deviation = np.where(np.isfinite(deviation), deviation, np.inf)
    return deviation, -safety, -walls


def safety_score(states: np.ndarray, scenario: Scenario) -> np.ndarray:
    """``states [n, 2, T+1]`` m -> ``[n]``, larger is safer: the capped clearance in metres when
    everything is known, else minus the intrusion probability floored at :data:`ACCEPTABLE_RISK`
    (module docstring)."""
    n, T1 = states.shape[0], states.shape[-1]
    obstacles = scenario.known_obstacles  # [Q, 2, T+1]
    if not obstacles.shape[0]:
        return np.full(n, float(scenario.barrier_radius))
    known = int(scenario.metadata.get("known_index", T1 - 1))
    if known < T1 - 1:  # extrapolated people
        model = shipped_deviations(held_out=scenario.metadata.get("file"))  # never a fit that saw these people
        if model.covers(scenario.dt, T1 - 1 - known):
            futures = model.hypotheses(obstacles, known, scenario.dt)  # [Q, H, 2, T+1]
            return -np.maximum(collision_probability(states, futures, scenario.barrier_radius), ACCEPTABLE_RISK)
    diff = states[:, None] - obstacles[None]  # [n, Q, 2, T+1]
    margin = UNCERTAINTY_GROWTH * scenario.dt * np.maximum(np.arange(T1) - known, 0)  # [T+1] m
    dist = np.sqrt(np.sum(diff * diff, axis=2)) - margin
    dist = np.where(np.isfinite(dist), dist, np.inf).reshape(n, -1).min(axis=1)
    return np.minimum(dist, scenario.barrier_radius)


def best_of(plan: Plan, scenario: Scenario, candidates: int) -> Plan:
    """``plan`` holds ``n·candidates`` samples, candidate c of sample j at row ``j·candidates + c``;
    returns the ``n``-sample plan of the chosen candidate of each (:func:`select_sample`), each
    sample's time the sum of its candidates' times."""
    total = plan.n_samples
    if candidates < 1 or total % candidates:
        raise ValueError(f"{total} samples are not a whole number of groups of {candidates} candidates")
    n = total // candidates
    keys = _choice_keys(np.asarray(plan.states), scenario)  # all candidates at once
    groups = np.arange(total).reshape(n, candidates)
    rows = np.array([g[np.lexsort(tuple(k[g] for k in keys))[0]] for g in groups], dtype=np.int64)
    times = np.asarray(plan.plan_time_s).reshape(n, candidates).sum(axis=1)
    return Plan(plan.planner, plan.controls[rows], plan.states[rows], times, dict(plan.info))
