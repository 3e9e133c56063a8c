"""Crowd development scenes: dense windows of the TRAINING files, where defaults are chosen.

The UCY scene of paper §V-C (``ucy``) and the held-out ``students003.txt`` are never used to
choose a coefficient. Defaults are chosen on this suite (dense crowds) together with
``crossing-dev`` (sparse random crossings). Each scene applies the selection rules 1–6 of
:mod:`cobl.scenarios.ucy` (eight fully present pedestrians nearest the scene centre, the
clearest start, eight goals 3–8 m away at k·45°, start and goal clearance) to one window of a
training file, so the scenes are built like the UCY scene but on other data.

Per file (:data:`FILES`, every ETH/UCY file except the held-out ``students003.txt``), the
feasible windows are ranked by the number of goals whose straight line collides (rule 7), then
by start clearance, then by time; the :data:`WINDOWS_PER_FILE` best that do not overlap in time
(starts at least :data:`MIN_WINDOW_GAP` columns apart) and have at least
:data:`MIN_STRAIGHT_COLLISIONS` colliding straight lines are kept. Files with too few
pedestrians contribute nothing. Scenario names are ``crowd-dev/FILE@COLUMN/goalK``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cobl.data.eth_ucy import load_scene
from cobl.data.paths import require_file, resolve_data_dir
from cobl.scenarios.ucy import (
    BARRIER_RADIUS, COLLISION_RADIUS, MIN_GOAL_CLEARANCE, MIN_START_CLEARANCE, WINDOW_STRIDE, choose_in_window,
)
from cobl.types import DT, HORIZON, Scenario

SUITE = "crowd-dev"
FILES = (
    "students001.txt", "crowds_zara01.txt", "crowds_zara02.txt", "crowds_zara03.txt",
    "uni_examples.txt", "biwi_hotel.txt", "biwi_eth.txt",
)
WINDOWS_PER_FILE = 4
MIN_WINDOW_GAP = HORIZON  # columns: kept windows of one file do not overlap in time
MIN_STRAIGHT_COLLISIONS = 4  # of 8 goals: every kept window is a real crowd problem


def _scene_area(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``positions [P, 2, K]`` (NaN where absent) -> bounding box ``(lo [2], hi [2])``."""
    points = np.transpose(positions, (0, 2, 1)).reshape(-1, 2)
    points = points[np.all(np.isfinite(points), axis=1)]
    return points.min(axis=0), points.max(axis=0)


def file_windows(path: Path, windows: int = WINDOWS_PER_FILE) -> list[dict]:
    """The kept windows of one file (see the module docstring), best first; each is the dict of
    :func:`cobl.scenarios.ucy.choose_in_window` plus ``obstacles [8, 2, T+1]`` world-frame m."""
    scene = load_scene(path, dt=DT)
    lo, hi = _scene_area(scene.positions)
    centre = (lo + hi) / 2.0
    feasible = []
    for column in range(0, scene.num_columns - HORIZON, WINDOW_STRIDE):
        choice = choose_in_window(scene, column, centre, lo, hi, HORIZON)
        if choice is None or choice["straight_line_collisions"] < MIN_STRAIGHT_COLLISIONS:
            continue
        if choice["start_clearance"] < MIN_START_CLEARANCE or min(choice["goal_clearances"]) < MIN_GOAL_CLEARANCE:
            continue
        feasible.append(choice)
    feasible.sort(key=lambda c: (-c["straight_line_collisions"], -c["start_clearance"], c["column"]))
    kept: list[dict] = []
    for choice in feasible:
        if all(abs(choice["column"] - k["column"]) >= MIN_WINDOW_GAP for k in kept):
            c = choice["column"]
            kept.append({**choice, "obstacles": scene.positions[choice["rows"], :, c : c + HORIZON + 1]})
        if len(kept) == windows:
            break
    return kept


def crowd_dev_scenarios(data_dir: str | Path | None = None, windows: int = WINDOWS_PER_FILE) -> list[Scenario]:
    """Eight scenarios per kept window, start at the origin (obstacles ``[8, 2, 81]``).

    Raises:
        DataNotFoundError: the data folder or one of :data:`FILES` is missing.
    """
    folder = resolve_data_dir(data_dir)
    scenarios = []
    for name in FILES:
        for window in file_windows(require_file(folder, name), windows):
            origin = window["start"]
            obstacles = window["obstacles"] - origin[None, :, None]
            for k, goal in enumerate(window["goals"]):
                scenarios.append(Scenario(
                    name=f"{SUITE}/{Path(name).stem}@{window['column']}/goal{k}",
                    start=np.zeros(2),
                    goal=goal - origin,
                    obstacles=obstacles.copy(),
                    dt=DT,
                    horizon=HORIZON,
                    barrier_radius=BARRIER_RADIUS,
                    collision_radius=COLLISION_RADIUS,
                    metadata={"suite": SUITE, "file": name, "column": int(window["column"]), "goal_index": k,
                              "origin_world": origin.tolist()},
                ))
    return scenarios
