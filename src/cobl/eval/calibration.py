"""How well the planner's beliefs about people's futures predict collisions: a check of
:class:`~cobl.data.deviations.DeviationModel` that involves no planner.

For every ``crowd-dev`` scene at a partial knowledge level and every path of
:func:`~cobl.scenarios.crowd_dev.detour_paths` (68 simple ways from the start to the goal), each
*predictor* gives the probability that the path comes within the collision radius of a person,
and the truth says whether it does. Predictors:

* ``cv``: the constant-velocity line the planner is told (probability 0 or 1);
* ``cv + margin``: that line with the selection's old margin, growing at
  :data:`~cobl.planners.selection.UNCERTAINTY_GROWTH` after the known index (0 or 1);
* ``deviations``: the deviation model fitted on every training file but the scene's own
  (leave one file out), :data:`~cobl.data.deviations.HYPOTHESES` futures per person.

Reported per level: the Brier score (mean squared error of the probability; lower is better),
the mean predicted probability against the observed collision rate, and the share of the paths
a predictor calls safe (probability below :data:`SAFE_BELOW`) that collide.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cobl.data.deviations import DeviationModel, collision_probability, held_out_fits
from cobl.data.paths import resolve_data_dir
from cobl.eval.benchmark import progress_bar
from cobl.eval.metrics import centre_distances
from cobl.planners.selection import UNCERTAINTY_GROWTH
from cobl.scenarios.crowd_dev import FILES, crowd_dev_scenarios, detour_paths
from cobl.scenarios.knowledge import with_knowledge
from cobl.types import DT, HORIZON

LEVELS = ("init", "2s", "4s")
PREDICTORS = ("cv", "cv + margin", "deviations")
SAFE_BELOW = 0.05


def deviation_calibration(data_dir: str | Path | None = None, levels=LEVELS, progress: bool | None = False,
                          held_out: dict[str, DeviationModel] | None = None) -> dict:
    """``{level: {predictor: {"brier", "mean_probability", "collision_rate", "safe_paths",
    "safe_but_collide"}}}`` over the crowd-dev scenes (module docstring). ``progress``: a tqdm
    bar over scenes × levels (True / False; None: only on a terminal). ``held_out``: the
    leave-one-file-out fits of :data:`~cobl.scenarios.crowd_dev.FILES` if already made
    (:func:`~cobl.data.deviations.held_out_fits`), else they are fitted here.

    Raises:
        DataNotFoundError: the data folder or a training file is missing.
    """
    folder = resolve_data_dir(data_dir)
    if held_out is None:
        held_out = held_out_fits(folder, FILES, DT, HORIZON)
    scenes = crowd_dev_scenarios(folder)
    bar = progress_bar(total=len(levels) * len(scenes), progress=progress, desc="calibrate", unit="scene")
    out = {}
    for level in levels:
        scored: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {p: [] for p in PREDICTORS}
        for base in scenes:
            s = with_knowledge(base, level)
            k = s.metadata["known_index"]
            paths = detour_paths(s.start, s.goal, s.horizon)
            truth = (centre_distances(paths, s.obstacles).min(axis=(1, 2)) < s.collision_radius) * 1.0
            told = centre_distances(paths, s.known_obstacles)  # [M, Q, T+1]
            margin = UNCERTAINTY_GROWTH * s.dt * np.maximum(np.arange(s.horizon + 1) - k, 0)
            scored["cv"].append(((told.min(axis=(1, 2)) < s.collision_radius) * 1.0, truth))
            scored["cv + margin"].append((((told - margin).min(axis=(1, 2)) < s.collision_radius) * 1.0, truth))
            futures = held_out[s.metadata["file"]].hypotheses(s.known_obstacles, k, s.dt)
            scored["deviations"].append((collision_probability(paths, futures, s.collision_radius), truth))
            bar.update(1)
        out[level] = {}
        for name, pairs in scored.items():
            p = np.concatenate([a for a, _ in pairs])
            t = np.concatenate([b for _, b in pairs])
            safe = p < SAFE_BELOW
            out[level][name] = {
                "brier": float(np.mean((p - t) ** 2)),
                "mean_probability": float(p.mean()),
                "collision_rate": float(t.mean()),
                "safe_paths": int(safe.sum()),
                "safe_but_collide": float(t[safe].mean()) if safe.any() else None,
            }
    bar.close()
    return out


def calibration_table(results: dict) -> list[str]:
    """Markdown rows of :func:`deviation_calibration`'s result."""
    lines = ["| Knowledge | Predictor | Brier | Mean probability | Collision rate | Paths called safe | Of those, collide (%) |",
             "|---|---|---|---|---|---|---|"]
    for level, rows in results.items():
        for name, r in rows.items():
            share = "–" if r["safe_but_collide"] is None else f"{100 * r['safe_but_collide']:.1f}"
            lines.append(f"| {level} | {name} | {r['brier']:.4f} | {r['mean_probability']:.3f} | "
                         f"{r['collision_rate']:.3f} | {r['safe_paths']} | {share} |")
    return lines
