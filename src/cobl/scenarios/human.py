"""Real pedestrians as robots: the ``Human`` row of Table I (paper §V-C).

"For reference, the actual 200 pedestrian data with 3–8 m movements are shown as Human."
Each scenario is one 8 s window of one real pedestrian of UCY ``students003.txt``; the
``human`` planner (:class:`~cobl.planners.human.HumanReplayPlanner`) replays it and the metrics
score it like a robot plan.

The data file must be the standard ``students003.txt``: its sha256 is checked against the one
recorded in ``ucy_scene.json`` (as the ``ucy`` suite does), since another file would give other
pedestrians.

Selection (deterministic for a given ``seed``):

1. *Candidate windows* of a pedestrian: 81 consecutive columns (8 s at 10 Hz) starting at a
   column that is a multiple of ``stride`` (default 5, as the training windows), in which one
   of its tracks is present in every column and whose displacement ``‖x_80 − x_0‖`` lies in
   ``[3, 8]`` m. As in the authors' notebook, only pedestrians whose recorded track covers the
   whole 8 s window qualify: a track is a run of annotations exactly 0.4 s apart (a missing
   annotation starts a new track) and resampling never extrapolates, so all 81 states lie
   between the first and the last annotation of one track, with no annotation missing. On the standard file 290
   of the 434 pedestrians have candidates (4 360 windows).
2. ``rng = numpy.random.default_rng(seed)``; ``n`` distinct pedestrians are drawn without
   replacement from those with at least one candidate (sorted by id) with ``rng.choice``;
   then, for each drawn pedestrian in ascending id order, one of its candidate windows with
   ``rng.integers``. Scenarios are returned in ascending pedestrian id order.

Each scenario: start/goal = the pedestrian's own first/last position, ``reference_states``
its own trajectory ``[2, 81]``, obstacles = every other track present in at least one of those
columns ``[Q, 2, 81]`` (NaN where absent), collision radius 0.7 m, barrier radius 1.0 m.
Coordinates are translated so the start is the origin (``metadata["origin_world"]``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cobl.data.eth_ucy import SceneTracks, load_scene
from cobl.data.windows import make_windows
from cobl.scenarios.ucy import SCENE_JSON, load_scene_choice, verified_file
from cobl.types import DT, HORIZON, Scenario

DATA_FILE = "students003.txt"
SUITE = "human"
NUM_PEDESTRIANS = 200  # paper §V-C
MIN_DISPLACEMENT = 3.0  # m
MAX_DISPLACEMENT = 8.0  # m
COLLISION_RADIUS = 0.7  # m, as the UCY scene
BARRIER_RADIUS = 1.0  # m
STRIDE = 5  # columns between candidate window starts


def data_file(data_dir: str | Path | None = None) -> Path:
    """The path of ``students003.txt``, checked against the sha256 recorded in ``ucy_scene.json``.

    Raises:
        DataNotFoundError: the data is missing.
        DataChecksumError: the file's sha256 differs from the recorded one.
    """
    return verified_file(data_dir, load_scene_choice(),
                         f"the human suite is defined on the {DATA_FILE} (recorded in {SCENE_JSON.name})")


def candidate_windows(scene: SceneTracks, horizon: int = HORIZON, stride: int = STRIDE) -> dict[int, list[tuple[int, int]]]:
    """``{ped_id: [(row, column), ...]}`` of the windows of rule 1 (module docstring)."""
    windows = make_windows(scene, horizon=horizon, stride=stride)
    displacement = np.linalg.norm(windows.states[:, :, -1], axis=1)  # windows start at the origin
    keep = (MIN_DISPLACEMENT <= displacement) & (displacement <= MAX_DISPLACEMENT)
    out: dict[int, list[tuple[int, int]]] = {}
    for row, column in zip(windows.row[keep], windows.start_col[keep]):
        out.setdefault(int(scene.ped_ids[row]), []).append((int(row), int(column)))
    return dict(sorted(out.items()))


def human_scenario(scene: SceneTracks, row: int, column: int, horizon: int = HORIZON) -> Scenario:
    """The scenario of track ``row`` over columns ``column … column+horizon``."""
    window = scene.positions[:, :, column : column + horizon + 1]  # [P, 2, T+1]
    own = window[row]
    if not np.all(np.isfinite(own)):
        raise ValueError(f"row {row} is not fully present in columns {column}..{column + horizon}")
    ped = int(scene.ped_ids[row])
    others = (scene.ped_ids != ped) & np.any(np.all(np.isfinite(window), axis=1), axis=1)
    origin = own[:, 0].copy()
    shift = origin[None, :, None]
    return Scenario(
        name=f"{SUITE}/ped{ped}",
        start=np.zeros(2),
        goal=own[:, -1] - origin,
        obstacles=window[others] - shift,
        dt=scene.dt,
        horizon=horizon,
        barrier_radius=BARRIER_RADIUS,
        collision_radius=COLLISION_RADIUS,
        reference_states=own - origin[:, None],
        metadata={
            "suite": SUITE,
            "file": scene.name,
            "pedestrian_id": ped,
            "start_column": int(column),
            "start_time_s": float(scene.t0 + column * scene.dt),
            "origin_world": origin.tolist(),
        },
    )


def human_scenarios(
    data_dir: str | Path | None = None,
    n: int = NUM_PEDESTRIANS,
    seed: int = 0,
    horizon: int = HORIZON,
    stride: int = STRIDE,
) -> list[Scenario]:
    """``n`` real-pedestrian scenarios of ``students003.txt`` (see the module docstring).

    Raises:
        DataNotFoundError: the data is missing.
        DataChecksumError: the file is not the standard ``students003.txt``.
        ValueError: fewer than ``n`` pedestrians qualify, or ``n < 1``.
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    scene = load_scene(data_file(data_dir), dt=DT)
    candidates = candidate_windows(scene, horizon, stride)
    if len(candidates) < n:
        raise ValueError(
            f"only {len(candidates)} pedestrians of {DATA_FILE} move {MIN_DISPLACEMENT:g}-{MAX_DISPLACEMENT:g} m "
            f"in {horizon * DT:g} s; asked for {n}"
        )
    rng = np.random.default_rng(seed)
    ids = np.asarray(list(candidates))
    chosen = np.sort(ids[rng.choice(ids.size, size=n, replace=False)])
    scenarios = []
    for ped in chosen:
        windows = candidates[int(ped)]
        row, column = windows[int(rng.integers(len(windows)))]
        scenarios.append(human_scenario(scene, row, column, horizon))
    return scenarios
