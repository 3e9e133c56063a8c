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

``crowd-dense-dev`` (:func:`dense_crowd_dev_scenarios`) is the harder set where the remedies for
partial knowledge are chosen: every non-overlapping feasible window of the same files (any
number of colliding straight lines), keeping each (window, goal) where at least
:data:`DENSE_FRACTION` of a fixed family of simple paths from the start to the goal
(:func:`detour_paths`) comes within the collision radius of a true pedestrian — scenes where
almost every way through is blocked, like the ucy scene (84 % of the family collide there,
52 % on crowd-dev). The rule looks at the people and the goals only, never at a planner.
Names are ``crowd-dense-dev/FILE@COLUMN/goalK``.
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

DENSE_SUITE = "crowd-dense-dev"
DENSE_FRACTION = 0.8  # of the detour paths must collide for a (window, goal) to be kept
DETOUR_OFFSETS = np.linspace(-4.0, 4.0, 17)  # m, lateral offset of the Bézier control point
DETOUR_TIMINGS = (0.67, 1.0, 1.5, 2.0)  # progress s(t) = (t / 8 s)^p: late, even, early, earlier


def _scene_area(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``positions [P, 2, K]`` (NaN where absent) -> bounding box ``(lo [2], hi [2])``."""
    points = np.transpose(positions, (0, 2, 1)).reshape(-1, 2)
    points = points[np.all(np.isfinite(points), axis=1)]
    return points.min(axis=0), points.max(axis=0)


def file_windows(path: Path, windows: int = WINDOWS_PER_FILE, min_straight_collisions: int = MIN_STRAIGHT_COLLISIONS
                 ) -> list[dict]:
    """The kept windows of one file (see the module docstring), best first; each is the dict of
    :func:`cobl.scenarios.ucy.choose_in_window` plus ``obstacles [8, 2, T+1]`` world-frame m."""
    scene = load_scene(path, dt=DT)
    lo, hi = _scene_area(scene.positions)
    centre = (lo + hi) / 2.0
    feasible = []
    for column in range(0, scene.num_columns - HORIZON, WINDOW_STRIDE):
        choice = choose_in_window(scene, column, centre, lo, hi, HORIZON)
        if choice is None or choice["straight_line_collisions"] < min_straight_collisions:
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


def detour_paths(start: np.ndarray, goal: np.ndarray, horizon: int = HORIZON) -> np.ndarray:
    """``[68, 2, T+1]`` m: quadratic Bézier curves from ``start`` to ``goal`` whose control point
    is the midpoint moved by each of :data:`DETOUR_OFFSETS` to the left of the start→goal line,
    each run on each timing of :data:`DETOUR_TIMINGS`."""
    start, goal = np.asarray(start, dtype=np.float64), np.asarray(goal, dtype=np.float64)
    d = goal - start
    normal = np.array([-d[1], d[0]]) / np.linalg.norm(d)
    t = np.linspace(0.0, 1.0, horizon + 1)
    paths = []
    for offset in DETOUR_OFFSETS:
        control = start + d / 2 + normal * offset
        for p in DETOUR_TIMINGS:
            s = t**p
            paths.append((1 - s) ** 2 * start[:, None] + 2 * (1 - s) * s * control[:, None] + s**2 * goal[:, None])
    return np.stack(paths)


def blocked_fraction(scenario: Scenario) -> float:
    """The fraction of :func:`detour_paths` that come within the collision radius of a true obstacle."""
    paths = detour_paths(scenario.start, scenario.goal, scenario.horizon)
    diff = paths[:, None] - scenario.obstacles[None]  # [M, Q, 2, T+1]
    dist = np.sqrt(np.sum(diff * diff, axis=2))
    return float(np.mean(np.where(np.isfinite(dist), dist, np.inf).min(axis=(1, 2)) < scenario.collision_radius))


def crowd_dev_scenarios(data_dir: str | Path | None = None, windows: int = WINDOWS_PER_FILE,
                        min_straight_collisions: int = MIN_STRAIGHT_COLLISIONS, suite: str = SUITE,
                        files: tuple[str, ...] = FILES) -> list[Scenario]:
    """Eight scenarios per kept window of each of ``files``, start at the origin (obstacles
    ``[8, 2, 81]``).

    Raises:
        DataNotFoundError: the data folder or one of ``files`` is missing.
    """
    folder = resolve_data_dir(data_dir)
    scenarios = []
    for name in files:
        for window in file_windows(require_file(folder, name), windows, min_straight_collisions):
            origin = window["start"]
            obstacles = window["obstacles"] - origin[None, :, None]
            for k, goal in enumerate(window["goals"]):
                scenarios.append(Scenario(
                    name=f"{suite}/{Path(name).stem}@{window['column']}/goal{k}",
                    start=np.zeros(2),
                    goal=goal - origin,
                    obstacles=obstacles.copy(),
                    dt=DT,
                    horizon=HORIZON,
                    barrier_radius=BARRIER_RADIUS,
                    collision_radius=COLLISION_RADIUS,
                    metadata={"suite": suite, "file": name, "column": int(window["column"]), "goal_index": k,
                              "origin_world": origin.tolist()},
                ))
    return scenarios


def dense_crowd_dev_scenarios(data_dir: str | Path | None = None, suite: str = DENSE_SUITE,
                              files: tuple[str, ...] = FILES) -> list[Scenario]:
    """The ``crowd-dense-dev`` scenes (module docstring): every scene of every non-overlapping
    feasible window of ``files`` whose :func:`blocked_fraction` is at least :data:`DENSE_FRACTION`.

    Raises:
        DataNotFoundError: the data folder or one of ``files`` is missing.
    """
    every = crowd_dev_scenarios(data_dir, windows=10**6, min_straight_collisions=0, suite=suite, files=files)
    return [s for s in every if blocked_fraction(s) >= DENSE_FRACTION]
