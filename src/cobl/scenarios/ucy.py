"""The multi-agent environment of paper §V-C (Table I, right; Table II; Fig. 4).

One 8 s window of UCY ``students003.txt`` with eight pedestrians as obstacles, one robot
start and eight goals 3–8 m away from it; the benchmark runs 25 episodes per goal (200).

The paper does not say which window, pedestrians, start or goals it used, so they are chosen
here by a fixed rule (:func:`select_ucy_scene`), run once, and the choice is committed as
``ucy_scene.json`` beside this module (file name and sha256, start column and frame,
pedestrian ids, start and goals; never the data itself). Building the scenarios
(:func:`ucy_scenarios`) reads the data file, checks its sha256 against the recorded one and
extracts the recorded trajectories. ``python -m cobl.scenarios.ucy --write`` re-runs the rule
and rewrites the JSON.

The selection rule (all distances in metres, on the 10 Hz grid of :func:`load_scene`):

1. *Scene centre* ``C``: the midpoint of the bounding box of every observed position in the
   file. The bounding box is also the *scene area* that goals must lie in.
2. *Candidate windows*: 81 consecutive columns (8 s) starting at every column that is a
   multiple of :data:`WINDOW_STRIDE`; a window is a candidate when at least eight pedestrian
   tracks are present in all 81 of its columns.
3. *Obstacles*: of those fully present tracks, the eight with the smallest mean distance to
   ``C`` over the window (stable order, so ties go to the lower row); they are stored in
   that order.
4. *Start*: the point of a square grid around ``C`` (half-width :data:`START_GRID_HALF_WIDTH`,
   step :data:`GRID_STEP`) with the largest clearance (minimum centre distance to the eight
   obstacles) over the first second (columns 0–10); ties go to the first grid point in
   x-major order.
5. *Goals*: for k = 0…7 the direction ``k·45°`` (counter-clockwise from +x) and the distance
   ``d ∈ {3, 3.25, …, 8}`` whose point lies in the scene area and maximises
   ``min(end clearance, GOAL_CLEARANCE_CAP)``, where the end clearance is the minimum
   distance to the obstacles over the last second (columns 70–80); ties go to the ``d``
   nearest 5.5 m (the middle of the range). The cap makes every goal at least 2 m from every
   pedestrian equally good, so goals do not all drift to 8 m.
6. *Feasible windows*: start clearance ≥ :data:`MIN_START_CLEARANCE` and every goal's end
   clearance ≥ :data:`MIN_GOAL_CLEARANCE`.
7. *Chosen window*: among feasible windows, the most *challenging*: the largest number of goals
   whose straight line (constant velocity start → goal in 8 s) passes within the collision
   radius (0.7 m) of an obstacle; ties go to the larger start clearance, then the earlier window.

Frame: every scenario is expressed in the scene's world axes translated so that the robot
start is the origin (``metadata["origin_world"]`` holds the world-frame start), like the
training windows, which also start at the origin. Metrics are translation invariant.
"""

from __future__ import annotations

from cobl.errors import CoblError

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cobl.data.cache import file_sha256
from cobl.data.eth_ucy import FRAME_STEP, NATIVE_DT, SceneTracks, load_scene
from cobl.data.paths import require_file, resolve_data_dir
from cobl.types import DT, HORIZON, Scenario

DATA_FILE = "students003.txt"
SCENE_JSON = Path(__file__).with_name("ucy_scene.json")
SUITE = "ucy"

NUM_OBSTACLES = 8  # pedestrians in the scene (paper §V-C)
NUM_GOALS = 8  # goal locations (paper §V-C)
EPISODES_PER_GOAL = 25  # 8 × 25 = 200 simulations (paper §V-C)
COLLISION_RADIUS = 0.7  # m, paper §V-C
BARRIER_RADIUS = 1.0  # m, paper §V-C

WINDOW_STRIDE = 5  # columns (0.5 s) between candidate window starts
START_GRID_HALF_WIDTH = 2.0  # m, start candidates lie in C ± 2 m
GRID_STEP = 0.25  # m, step of the start grid and of the goal distances
START_CLEARANCE_STEPS = 10  # the start must be clear over columns 0..10 (first second)
GOAL_CLEARANCE_STEPS = 10  # goals must be clear over the last 10 steps (last second)
GOAL_MIN_DISTANCE = 3.0  # m, goals are 3–8 m from the start (paper §V-C)
GOAL_MAX_DISTANCE = 8.0  # m
GOAL_CLEARANCE_CAP = 2.0  # m, clearance beyond this does not make a goal better
GOAL_PREFERRED_DISTANCE = 5.5  # m, tie-break: the middle of [3, 8]
MIN_START_CLEARANCE = 1.5  # m
MIN_GOAL_CLEARANCE = 1.0  # m


class DataChecksumError(CoblError, ValueError):
    """The data file is not the one the committed scene was chosen on."""


@dataclass(frozen=True)
class UCYSceneChoice:
    """The committed choice (see the module docstring); positions are world-frame metres.

    Attributes:
        file: data file name.
        sha256: hex sha256 of the file the choice was made on.
        dt: s grid period; horizon: T steps.
        start_column: column of the window's first step on :func:`load_scene`'s grid.
        start_frame: the dataset frame id of that column (absolute column·dt / 0.4 s · 10; it is
            fractional when the column falls between two annotations, which are 10 frames apart).
        pedestrian_ids: ``[8]`` ids of the obstacle pedestrians, in obstacle order.
        start: ``[2]`` m robot start (world frame).
        goals: ``[8, 2]`` m goals (world frame), goal k at ``k·45°``.
        details: extra diagnostics (scene centre, clearances, straight-line collisions …);
            not compared by :meth:`same_choice`.
    """

    file: str
    sha256: str
    dt: float
    horizon: int
    start_column: int
    start_frame: float
    pedestrian_ids: tuple[int, ...]
    start: tuple[float, float]
    goals: tuple[tuple[float, float], ...]
    details: dict

    def to_json(self) -> dict:
        return {
            "file": self.file,
            "sha256": self.sha256,
            "dt": self.dt,
            "horizon": self.horizon,
            "start_column": self.start_column,
            "start_frame": self.start_frame,
            "pedestrian_ids": list(self.pedestrian_ids),
            "start": list(self.start),
            "goals": [list(g) for g in self.goals],
            "frame": "scenarios are translated so that 'start' is the origin; world axes kept",
            "rule": "see the docstring of cobl.scenarios.ucy (select_ucy_scene)",
            "details": self.details,
        }

    @classmethod
    def from_json(cls, data: dict) -> "UCYSceneChoice":
        return cls(
            file=str(data["file"]),
            sha256=str(data["sha256"]),
            dt=float(data["dt"]),
            horizon=int(data["horizon"]),
            start_column=int(data["start_column"]),
            start_frame=float(data["start_frame"]),
            pedestrian_ids=tuple(int(i) for i in data["pedestrian_ids"]),
            start=tuple(float(v) for v in data["start"]),
            goals=tuple(tuple(float(v) for v in g) for g in data["goals"]),
            details=dict(data.get("details", {})),
        )

    def same_choice(self, other: "UCYSceneChoice", atol: float = 1e-9) -> bool:
        """True when both record the same file, window, pedestrians, start and goals."""
        return (
            self.file == other.file
            and self.sha256 == other.sha256
            and self.start_column == other.start_column
            and self.pedestrian_ids == other.pedestrian_ids
            and np.allclose(self.start, other.start, atol=atol, rtol=0)
            and np.allclose(self.goals, other.goals, atol=atol, rtol=0)
        )


def _goal_directions() -> np.ndarray:
    """``[8, 2]`` unit vectors at k·45°."""
    angles = np.deg2rad(np.arange(NUM_GOALS) * 360.0 / NUM_GOALS)
    return np.stack([np.cos(angles), np.sin(angles)], axis=1)


def _clearance(points: np.ndarray, obstacles: np.ndarray) -> np.ndarray:
    """``points [M, 2]``, ``obstacles [Q, 2, K]`` -> ``[M]`` min centre distance over q and k."""
    diff = points[:, None, :, None] - obstacles[None]  # [M, Q, 2, K]
    return np.sqrt(np.sum(diff * diff, axis=2)).min(axis=(1, 2))


def choose_in_window(
    scene: SceneTracks, column: int, centre: np.ndarray, lo: np.ndarray, hi: np.ndarray, horizon: int
) -> dict | None:
    """Apply rules 3–5 to the window starting at ``column``; None if it is not a candidate."""
    window = scene.positions[:, :, column : column + horizon + 1]  # [P, 2, T+1]
    full = np.flatnonzero(np.all(np.isfinite(window), axis=(1, 2)))
    if full.size < NUM_OBSTACLES:
        return None
    mean_distance = np.linalg.norm(window[full] - centre[None, :, None], axis=1).mean(axis=1)
    rows = full[np.argsort(mean_distance, kind="stable")[:NUM_OBSTACLES]]
    obstacles = window[rows]  # [8, 2, T+1]

    axis = np.arange(-START_GRID_HALF_WIDTH, START_GRID_HALF_WIDTH + GRID_STEP / 2, GRID_STEP)
    grid = np.stack(np.meshgrid(axis, axis, indexing="ij"), axis=-1).reshape(-1, 2) + centre
    start_clear = _clearance(grid, obstacles[:, :, : START_CLEARANCE_STEPS + 1])
    best = int(np.argmax(start_clear))
    start = grid[best]

    distances = np.arange(GOAL_MIN_DISTANCE, GOAL_MAX_DISTANCE + GRID_STEP / 2, GRID_STEP)
    end = obstacles[:, :, horizon - GOAL_CLEARANCE_STEPS :]
    goals, goal_clear = [], []
    for direction in _goal_directions():
        candidates = start[None, :] + distances[:, None] * direction[None, :]
        inside = np.all((candidates >= lo) & (candidates <= hi), axis=1)
        clear = _clearance(candidates, end)
        score = np.where(inside, np.minimum(clear, GOAL_CLEARANCE_CAP), -np.inf)
        j = int(np.lexsort((np.abs(distances - GOAL_PREFERRED_DISTANCE), -score))[0])
        goals.append(candidates[j])
        goal_clear.append(float(clear[j]) if inside[j] else -np.inf)
    goals = np.asarray(goals)

    fraction = np.linspace(0.0, 1.0, horizon + 1)
    straight_hits = 0
    for goal in goals:
        line = start[:, None] + (goal - start)[:, None] * fraction[None, :]  # [2, T+1]
        straight_hits += int(np.linalg.norm(line[None] - obstacles, axis=1).min() < COLLISION_RADIUS)
    return {
        "column": column,
        "rows": rows,
        "start": start,
        "goals": goals,
        "start_clearance": float(start_clear[best]),
        "goal_clearances": goal_clear,
        "straight_line_collisions": straight_hits,
    }


def select_ucy_scene(data_dir: str | Path | None = None) -> UCYSceneChoice:
    """Re-run the selection rule of the module docstring on ``students003.txt``.

    Raises:
        DataNotFoundError: the data folder or file is missing.
        ValueError: no window satisfies the rule.
    """
    path = require_file(resolve_data_dir(data_dir), DATA_FILE)
    scene = load_scene(path, dt=DT)
    horizon = HORIZON
    points = np.transpose(scene.positions, (0, 2, 1)).reshape(-1, 2)
    points = points[np.all(np.isfinite(points), axis=1)]
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre = (lo + hi) / 2.0

    best = None
    for column in range(0, scene.num_columns - horizon, WINDOW_STRIDE):
        choice = choose_in_window(scene, column, centre, lo, hi, horizon)
        if choice is None:
            continue
        if choice["start_clearance"] < MIN_START_CLEARANCE or min(choice["goal_clearances"]) < MIN_GOAL_CLEARANCE:
            continue
        key = (choice["straight_line_collisions"], choice["start_clearance"])
        if best is None or key > (best["straight_line_collisions"], best["start_clearance"]):
            best = choice  # strict '>' keeps the earlier window on ties
    if best is None:
        raise ValueError(f"no window of {DATA_FILE} satisfies the UCY scene selection rule")

    column = int(best["column"])
    absolute_column = int(round(scene.t0 / scene.dt)) + column
    start_frame = absolute_column * scene.dt / NATIVE_DT * FRAME_STEP
    goals_from_start = best["goals"] - best["start"][None, :]
    return UCYSceneChoice(
        file=DATA_FILE,
        sha256=file_sha256(path),
        dt=float(scene.dt),
        horizon=horizon,
        start_column=column,
        start_frame=float(round(start_frame, 6)),
        pedestrian_ids=tuple(int(scene.ped_ids[r]) for r in best["rows"]),
        start=tuple(float(v) for v in best["start"]),
        goals=tuple(tuple(float(v) for v in g) for g in best["goals"]),
        details={
            "scene_centre": [float(v) for v in centre],
            "scene_area": {"min": [float(v) for v in lo], "max": [float(v) for v in hi]},
            "start_time_s": float(scene.t0 + column * scene.dt),
            "start_clearance_m": best["start_clearance"],
            "goal_clearances_m": [float(v) for v in best["goal_clearances"]],
            "goal_distances_m": [float(v) for v in np.linalg.norm(goals_from_start, axis=1)],
            "straight_line_collisions": int(best["straight_line_collisions"]),
        },
    )


def load_scene_choice(path: str | Path = SCENE_JSON) -> UCYSceneChoice:
    """Read the committed choice (default: ``ucy_scene.json`` beside this module)."""
    return UCYSceneChoice.from_json(json.loads(Path(path).read_text()))


def write_scene_choice(choice: UCYSceneChoice, path: str | Path = SCENE_JSON) -> None:
    Path(path).write_text(json.dumps(choice.to_json(), indent=2) + "\n")


def verified_file(data_dir: str | Path | None, choice: UCYSceneChoice, defined_on: str) -> Path:
    """The path of ``choice.file`` in the data folder, checked against ``choice.sha256``;
    ``defined_on`` says what was defined on that file (for the message).

    Raises:
        DataNotFoundError: the data is missing.
        DataChecksumError: the file's sha256 differs from the recorded one.
    """
    path = require_file(resolve_data_dir(data_dir), choice.file)
    digest = file_sha256(path)
    if digest != choice.sha256:
        raise DataChecksumError(
            f"{path} has sha256 {digest}, but {defined_on} with sha256 {choice.sha256}. Point "
            f"--data-dir / COBL_DATA_DIR at the standard distribution of the ETH/UCY files (the "
            f"SHA256SUMS beside the data lists the checksums)."
        )
    return path


def ucy_obstacle_trajectories(data_dir: str | Path | None = None, choice: UCYSceneChoice | None = None) -> np.ndarray:
    """``[8, 2, T+1]`` m the recorded pedestrians' trajectories in the WORLD frame.

    Raises:
        DataNotFoundError: the data is missing.
        DataChecksumError: the file's sha256 differs from the recorded one.
        ValueError: a recorded pedestrian is not fully present in the recorded window.
    """
    choice = load_scene_choice() if choice is None else choice
    path = verified_file(data_dir, choice, f"the UCY scene in {SCENE_JSON.name} was chosen on the file")
    scene = load_scene(path, dt=choice.dt)
    a, b = choice.start_column, choice.start_column + choice.horizon + 1
    window = scene.positions[:, :, a:b]
    full = np.all(np.isfinite(window), axis=(1, 2))
    if window.shape[-1] != choice.horizon + 1:
        raise ValueError(f"{path} has no columns {a}..{b - 1}")
    trajectories = []
    for ped in choice.pedestrian_ids:
        rows = np.flatnonzero((scene.ped_ids == ped) & full)
        if rows.size != 1:
            raise ValueError(f"pedestrian {ped} of {choice.file} is not fully present in columns {a}..{b - 1}")
        trajectories.append(window[rows[0]])
    return np.stack(trajectories)


def ucy_scenarios(data_dir: str | Path | None = None, choice: UCYSceneChoice | None = None) -> list[Scenario]:
    """The eight ``ucy/goal{k}`` scenarios (start at the origin; see the module docstring).

    Every scenario has the same eight obstacles ``[8, 2, 81]``; scenario k has goal k.
    """
    choice = load_scene_choice() if choice is None else choice
    world = ucy_obstacle_trajectories(data_dir, choice)
    origin = np.asarray(choice.start, dtype=np.float64)
    obstacles = world - origin[None, :, None]
    scenarios = []
    for k, goal in enumerate(choice.goals):
        scenarios.append(
            Scenario(
                name=f"{SUITE}/goal{k}",
                start=np.zeros(2),
                goal=np.asarray(goal) - origin,
                obstacles=obstacles.copy(),
                dt=choice.dt,
                horizon=choice.horizon,
                barrier_radius=BARRIER_RADIUS,
                collision_radius=COLLISION_RADIUS,
                metadata={
                    "suite": SUITE,
                    "goal_index": k,
                    "episodes": EPISODES_PER_GOAL,
                    "file": choice.file,
                    "start_frame": choice.start_frame,
                    "pedestrian_ids": list(choice.pedestrian_ids),
                    "origin_world": origin.tolist(),
                },
            )
        )
    return scenarios


def main(argv: list[str] | None = None) -> int:
    """``python -m cobl.scenarios.ucy [--data-dir D] [--write]``: re-run the rule."""
    parser = argparse.ArgumentParser(prog="python -m cobl.scenarios.ucy", description=main.__doc__)
    parser.add_argument("--data-dir", default=None)
    parser.add_argument("--write", action="store_true", help=f"rewrite {SCENE_JSON.name}")
    args = parser.parse_args(argv)
    choice = select_ucy_scene(args.data_dir)
    print(json.dumps(choice.to_json(), indent=2))
    if args.write:
        write_scene_choice(choice)
    elif SCENE_JSON.exists():
        same = choice.same_choice(load_scene_choice())
        print(f"matches {SCENE_JSON.name}: {same}")
        return 0 if same else 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
