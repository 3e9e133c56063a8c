"""Scenes for the closed loop: where the robot starts and must go, and who walks around it.

A :class:`Scene` holds the robot's start and goal and the people, both ways they can be
driven: recorded ``tracks`` (for ``replay`` people) and start points, goals and preferred
speeds (for reactive ``orca`` / ``sf`` people). Generators (one :class:`Scene` per episode):

* :func:`circle_crossing` (CrowdNav): the robot goes from (0, −4) to (0, 4); each person starts
  on the circle of radius 4 m at a uniform random angle, jittered by U(−0.5, 0.5) m in x and
  y, and walks to the antipode of its jittered start; starts (and goals) are redrawn until
  every pair is ≥ 0.8 m apart (2 × 0.3 m radius + 0.2 m) and ≥ 0.8 m from the robot's start
  and goal.
* :func:`square_crossing` (CrowdNav): same robot; each person starts at a uniform random point
  of one half (x sign drawn at random) of a 10 m square and walks to a uniform random point of
  the other half; same spacing rule.
* :func:`ucy_scenes`: the committed UCY scene of :mod:`cobl.scenarios.ucy` (its start, its
  eight goals, its start time) with every recorded pedestrian of ``students003.txt`` during the
  episode (the eight of the open-loop scene among them); scene k has goal k.
* :func:`replay_scenes`: long episodes of the held-out ``students003.txt``: the robot takes the
  first and last point of one recorded track (≥ :data:`REPLAY_MIN_DISTANCE` m apart, nobody
  within :data:`REPLAY_START_CLEARANCE` m of the start in the first second) and every other
  pedestrian is replayed; that pedestrian is removed.
* :func:`indoor_scene`: ``corridor``, ``doorway`` and ``room`` (the walls, furniture and robot
  of :mod:`cobl.scenarios.indoor`, its walkers reactive) and ``office`` (the shipped office map,
  people walking about its hall); ``--people N`` people.
* :func:`file_scene`: a scenario JSON file (:mod:`cobl.scenarios.io`, dt must be 0.1 s); its
  obstacle trajectories are the tracks; for reactive people each person starts at the first
  point of its trajectory and walks to the last one.

Frames: recorded scenes are translated so that the robot's start is the origin
(``metadata["origin_world"]``). Reactive people built from recordings start at t = 0 where
they are at the episode's start (those absent then are not spawned), walk at their mean
recorded speed (clipped to [0.3, 1.5] m/s) and head to their track's last point.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cobl.errors import ConfigError

CIRCLE_RADIUS = 4.0  # m (CrowdNav circle_radius)
SQUARE_WIDTH = 10.0  # m (CrowdNav square_width)
JITTER = 0.5  # m, half-width of the uniform jitter of circle starts (CrowdNav: (rand − 0.5)·v_pref)
DISCOMFORT = 0.2  # m, extra spacing of starts and goals (CrowdNav discomfort_dist)
PERSON_SPEED = 1.0  # m/s, preferred speed of generated people (CrowdNav v_pref)
MAX_DRAWS = 1000  # rejection-sampling draws per person before giving up
REPLAY_MIN_DISTANCE = 4.0  # m, the recorded track's start-to-end distance for a replay episode
REPLAY_START_CLEARANCE = 1.0  # m, nobody this close to the robot's start during its first second
REPLAY_CLEAR_TICKS = 10  # ticks (1 s) over which the start must be clear
RECORDED_SPEED_RANGE = (0.3, 1.5)  # m/s, clip of a recorded person's speed when it turns reactive
DATA_FILE = "students003.txt"
INDOOR_SCENES: tuple[str, ...] = ("corridor", "doorway", "room", "office")  # generated, with walls
SCENE_KINDS: tuple[str, ...] = ("circle", "square", "flow", "crossing-flow", "ucy", "replay", *INDOOR_SCENES, "crowdnav")


@dataclass(frozen=True)
class Scene:
    """One episode's world.

    Attributes:
        name: ``circle/5#3`` style identifier.
        start, goal: ``[2]`` m robot start and goal.
        people_start: ``[P, 2]`` m where each person is at t = 0 (NaN: absent at t = 0).
        people_goal: ``[P, 2]`` m each person's destination (None / NaN rows: none known;
            reactive people need one).
        people_speed: ``[P]`` m/s preferred speeds of reactive people.
        tracks: ``[P, 2, N]`` m recorded positions at ``dt`` from t = 0 (NaN where absent), or
            None for generated scenes (no ``replay`` people possible).
        dt: s period of ``tracks``.
        timeout_s: s a scene-specific timeout (None: the config's rule).
        static: the walls, polygons and maps (:class:`~cobl.geometry.StaticGeometry`; the
            robot knows them, the people avoid them), or None in open space.
        metadata: provenance.
        people_radius: ``[P]`` m each person's radius, or None: the simulator's ``human_radius``.
        crowd: the people's ORCA settings and rules beyond starts and goals (a protocol's
            :class:`~cobl.sim.protocols.PeopleRules`: goal changes, replacements), or None.
        robot_track: ``[2, N]`` m the recorded robot's positions at ``dt`` (a bag's ``/odom``:
            what the ``human`` controller replays), or None.
    """

    name: str
    start: np.ndarray
    goal: np.ndarray
    people_start: np.ndarray
    people_goal: np.ndarray | None
    people_speed: np.ndarray
    tracks: np.ndarray | None = None
    dt: float = 0.1
    timeout_s: float | None = None
    static: object = None
    metadata: dict = field(default_factory=dict)
    people_radius: np.ndarray | None = None
    crowd: object = None
    robot_track: np.ndarray | None = None

    @property
    def num_people(self) -> int:
        return int(self.people_start.shape[0])


def _far_enough(point: np.ndarray, others: list[np.ndarray], distance: float) -> bool:
    return all(np.linalg.norm(point - o) >= distance for o in others)


def _robot_endpoints(radius: float) -> tuple[np.ndarray, np.ndarray]:
    return np.array([0.0, -radius]), np.array([0.0, radius])


def _place_people(n_people: int, draw, start: np.ndarray, goal: np.ndarray, human_radius: float,
                  robot_radius: float, where: str) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Rejection-sample ``n_people`` (start, goal) pairs from ``draw() -> (p [2], g [2])`` m so that
    people's starts and goals are pairwise ``2·human_radius + DISCOMFORT`` apart and clear of the
    robot's start and goal by ``human_radius + robot_radius + DISCOMFORT``."""
    if n_people < 0:
        raise ConfigError(f"--people must be >= 0, got {n_people}")
    spacing = 2 * human_radius + DISCOMFORT
    robot_spacing = human_radius + robot_radius + DISCOMFORT
    starts: list[np.ndarray] = []
    goals: list[np.ndarray] = []
    for _ in range(n_people):
        for _draw in range(MAX_DRAWS):
            p, g = draw()
            if (_far_enough(p, starts, spacing) and _far_enough(g, goals, spacing)
                    and _far_enough(p, [start, goal], robot_spacing) and _far_enough(g, [start, goal], robot_spacing)):
                break
        else:
            raise ConfigError(f"cannot place {n_people} people {where} {spacing:g} m apart")
        starts.append(p)
        goals.append(g)
    return starts, goals


def circle_crossing(n_people: int, rng: np.random.Generator, radius: float = CIRCLE_RADIUS,
                    human_radius: float = 0.3, robot_radius: float = 0.3, name: str | None = None) -> Scene:
    """CrowdNav's circle crossing (module docstring); ``rng`` draws everything."""
    start, goal = _robot_endpoints(radius)

    def draw():
        angle = rng.uniform(0.0, 2.0 * np.pi)
        jitter = rng.uniform(-JITTER, JITTER, size=2)
        p = radius * np.array([np.cos(angle), np.sin(angle)]) + jitter
        return p, -p

    starts, goals = _place_people(n_people, draw, start, goal, human_radius, robot_radius, f"on a {radius:g} m circle")
    return _generated(name or f"circle/{n_people}", start, goal, starts, goals, {"kind": "circle", "radius": radius})


def square_crossing(n_people: int, rng: np.random.Generator, width: float = SQUARE_WIDTH,
                    human_radius: float = 0.3, robot_radius: float = 0.3, name: str | None = None) -> Scene:
    """CrowdNav's square crossing (module docstring); ``rng`` draws everything."""
    start, goal = _robot_endpoints(CIRCLE_RADIUS)

    def draw():
        sign = 1.0 if rng.random() < 0.5 else -1.0
        p = np.array([rng.random() * width * 0.5 * sign, (rng.random() - 0.5) * width])
        g = np.array([rng.random() * width * 0.5 * -sign, (rng.random() - 0.5) * width])
        return p, g

    starts, goals = _place_people(n_people, draw, start, goal, human_radius, robot_radius, f"in a {width:g} m square")
    return _generated(name or f"square/{n_people}", start, goal, starts, goals, {"kind": "square", "width": width})


FLOW_WALK = 12.0  # m, how far the flows' people walk
FLOW_WIDTH = 3.0  # m, the band of the bidirectional flow


def bidirectional_flow(n_people: int, rng: np.random.Generator, human_radius: float = 0.3, robot_radius: float = 0.3,
                       name: str | None = None) -> Scene:
    """Two opposing streams in a 3 m band along x: each person starts at a uniform random point
    of the band on one side, x in [−8, −1] (walking +x) or [1, 8] (walking −x), and walks 12 m
    across, keeping its y; the robot goes along the band from (−5, 0) to (5, 0), with one stream
    and against the other. Same spacing rule as the circle."""
    start, goal = np.array([-5.0, 0.0]), np.array([5.0, 0.0])

    def draw():
        sign = 1.0 if rng.random() < 0.5 else -1.0
        p = np.array([-sign * rng.uniform(1.0, 8.0), rng.uniform(-FLOW_WIDTH / 2, FLOW_WIDTH / 2)])
        return p, p + np.array([sign * FLOW_WALK, 0.0])

    starts, goals = _place_people(n_people, draw, start, goal, human_radius, robot_radius, "in a 3 m band")
    return _generated(name or f"flow/{n_people}", start, goal, starts, goals, {"kind": "flow", "width": FLOW_WIDTH})


def crossing_flow(n_people: int, rng: np.random.Generator, human_radius: float = 0.3, robot_radius: float = 0.3,
                  name: str | None = None) -> Scene:
    """A stream crossing the robot's way: each person starts at a uniform random point of x in
    [−3, 3], y in [−8, −1] and walks 12 m straight along +y; the robot goes from (−5, 0) to
    (5, 0) through it. Same spacing rule as the circle."""
    start, goal = np.array([-5.0, 0.0]), np.array([5.0, 0.0])

    def draw():
        p = np.array([rng.uniform(-3.0, 3.0), -rng.uniform(1.0, 8.0)])
        return p, p + np.array([0.0, FLOW_WALK])

    starts, goals = _place_people(n_people, draw, start, goal, human_radius, robot_radius, "in the crossing stream")
    return _generated(name or f"crossing-flow/{n_people}", start, goal, starts, goals, {"kind": "crossing-flow"})


# the generated open-space scenes (no walls), by --scene name
OPEN_SCENES = {"circle": circle_crossing, "square": square_crossing, "flow": bidirectional_flow,
               "crossing-flow": crossing_flow}


def _generated(name, start, goal, starts, goals, metadata) -> Scene:
    P = len(starts)
    return Scene(
        name=name,
        start=start,
        goal=goal,
        people_start=np.asarray(starts, dtype=np.float64).reshape(P, 2),
        people_goal=np.asarray(goals, dtype=np.float64).reshape(P, 2),
        people_speed=np.full(P, PERSON_SPEED),
        metadata=metadata,
    )


# ---------------------------------------------------------------------------- recorded scenes
def _recorded_people(positions: np.ndarray, full_tracks: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``positions [P, 2, N]`` (the episode's window), ``full_tracks [P, 2, F]`` (each row's whole
    recording) -> people_start ``[P, 2]``, people_goal ``[P, 2]`` (last recorded point),
    people_speed ``[P]`` (mean recorded speed, clipped)."""
    P = positions.shape[0]
    start = positions[:, :, 0].copy() if positions.shape[-1] else np.full((P, 2), np.nan)
    goal = np.full((P, 2), np.nan)
    speed = np.full(P, PERSON_SPEED)
    for p in range(P):
        present = np.flatnonzero(np.all(np.isfinite(full_tracks[p]), axis=0))
        if present.size:
            goal[p] = full_tracks[p, :, present[-1]]
        steps = np.linalg.norm(np.diff(full_tracks[p], axis=-1), axis=0) / dt
        steps = steps[np.isfinite(steps)]
        if steps.size:
            speed[p] = float(np.clip(steps.mean(), *RECORDED_SPEED_RANGE))
    return start, goal, speed


def _load_students003(data_dir):
    from cobl.data.eth_ucy import load_scene
    from cobl.data.paths import require_file, resolve_data_dir

    path = require_file(resolve_data_dir(data_dir), DATA_FILE)
    return path, load_scene(path, dt=0.1)


def _window(scene_tracks, rows: np.ndarray, column: int, length: int) -> np.ndarray:
    """``[len(rows), 2, length]`` positions from ``column`` on, NaN-padded past the file's end."""
    out = np.full((rows.size, 2, length), np.nan)
    available = max(0, min(length, scene_tracks.num_columns - column))
    out[:, :, :available] = scene_tracks.positions[rows, :, column : column + available]
    return out


def ucy_scenes(data_dir=None, timeout_s: float | None = None, config=None) -> list[Scene]:
    """The eight goals of the committed UCY scene with the whole recorded crowd (module docstring).

    Raises:
        DataNotFoundError, DataChecksumError: the data is missing or is another file.
    """
    from cobl.data.cache import file_sha256
    from cobl.scenarios.ucy import DataChecksumError, load_scene_choice

    from cobl.sim.config import SimConfig

    config = config or SimConfig()
    choice = load_scene_choice()
    path, tracks = _load_students003(data_dir)
    digest = file_sha256(path)
    if digest != choice.sha256:
        raise DataChecksumError(f"{path} has sha256 {digest}, but the UCY scene was chosen on the file with sha256 {choice.sha256}")
    origin = np.asarray(choice.start, dtype=np.float64)
    scenes = []
    for k, goal_world in enumerate(choice.goals):
        goal = np.asarray(goal_world) - origin
        timeout = config.timeout_for(np.zeros(2), goal, timeout_s)
        length = int(round(timeout / config.dt)) + 2
        window = tracks.positions[:, :, choice.start_column : choice.start_column + length]
        rows = np.flatnonzero(np.any(np.all(np.isfinite(window), axis=1), axis=1))
        positions = _window(tracks, rows, choice.start_column, length) - origin[None, :, None]
        start_p, goal_p, speed = _recorded_people(positions, tracks.positions[rows] - origin[None, :, None], tracks.dt)
        scenes.append(Scene(
            name=f"ucy/goal{k}", start=np.zeros(2), goal=goal, people_start=start_p, people_goal=goal_p,
            people_speed=speed, tracks=positions, dt=tracks.dt, timeout_s=timeout_s,
            metadata={"kind": "ucy", "goal_index": k, "file": DATA_FILE, "start_column": choice.start_column,
                      "pedestrian_ids": [int(i) for i in tracks.ped_ids[rows]], "origin_world": origin.tolist()},
        ))
    return scenes


def replay_candidates(scene_tracks, min_distance: float = REPLAY_MIN_DISTANCE,
                      start_clearance: float = REPLAY_START_CLEARANCE) -> np.ndarray:
    """Rows of ``scene_tracks`` whose first and last points are ≥ ``min_distance`` m apart and
    whose first point stays ≥ ``start_clearance`` m from every other pedestrian during the
    first :data:`REPLAY_CLEAR_TICKS` ticks (a robot put in the place of one member of a walking
    group would start in a collision with the others)."""
    rows = []
    positions = scene_tracks.positions
    for row in range(scene_tracks.num_rows):
        present = np.flatnonzero(scene_tracks.present[row])
        if present.size < 2:
            continue
        c0 = int(present[0])
        a, b = positions[row, :, c0], positions[row, :, present[-1]]
        if np.linalg.norm(b - a) < min_distance:
            continue
        others = scene_tracks.ped_ids != scene_tracks.ped_ids[row]
        near = np.linalg.norm(positions[others, :, c0 : c0 + REPLAY_CLEAR_TICKS + 1] - a[None, :, None], axis=1)
        near = near[np.isfinite(near)]
        if near.size and near.min() < start_clearance:
            continue
        rows.append(row)
    return np.asarray(rows, dtype=np.int64)


def replay_scenes(n: int, seed: int = 0, data_dir=None, config=None, min_distance: float = REPLAY_MIN_DISTANCE) -> list[Scene]:
    """``n`` replay episodes of ``students003.txt``: ``rng = default_rng(seed)`` draws ``n``
    distinct candidate tracks (:func:`replay_candidates`) without replacement, in draw order.

    Raises:
        ConfigError: fewer than ``n`` tracks qualify.
        DataNotFoundError: the data is missing.
    """
    from cobl.sim.config import SimConfig

    config = config or SimConfig()
    _, tracks = _load_students003(data_dir)
    candidates = replay_candidates(tracks, min_distance)
    if n > candidates.size:
        raise ConfigError(f"--episodes {n}: only {candidates.size} tracks of {DATA_FILE} move >= {min_distance:g} m")
    rng = np.random.default_rng(seed)
    chosen = candidates[rng.choice(candidates.size, size=n, replace=False)]
    scenes = []
    for row in chosen:
        present = np.flatnonzero(tracks.present[row])
        c0, c1 = int(present[0]), int(present[-1])
        origin = tracks.positions[row, :, c0].copy()
        goal = tracks.positions[row, :, c1] - origin
        timeout = config.timeout_for(np.zeros(2), goal)
        length = int(round(timeout / config.dt)) + 2
        ped = int(tracks.ped_ids[row])
        window = tracks.positions[:, :, c0 : c0 + length]
        others = (tracks.ped_ids != ped) & np.any(np.all(np.isfinite(window), axis=1), axis=1)
        rows = np.flatnonzero(others)
        positions = _window(tracks, rows, c0, length) - origin[None, :, None]
        start_p, goal_p, speed = _recorded_people(positions, tracks.positions[rows] - origin[None, :, None], tracks.dt)
        own = tracks.positions[row, :, c0 : c1 + 1]
        scenes.append(Scene(
            name=f"replay/ped{ped}", start=np.zeros(2), goal=goal, people_start=start_p, people_goal=goal_p,
            people_speed=speed, tracks=positions, dt=tracks.dt,
            metadata={"kind": "replay", "file": DATA_FILE, "pedestrian_id": ped, "start_column": c0,
                      "origin_world": origin.tolist(), "human_time_s": (c1 - c0) * tracks.dt,
                      "human_path_length_m": float(np.linalg.norm(np.diff(own, axis=-1), axis=0).sum())},
        ))
    return scenes


def file_scene(path: str | Path, dt: float = 0.1) -> Scene:
    """A scenario JSON file as a scene (module docstring).

    Raises:
        ScenarioFormatError: the file is invalid.
        ConfigError: its dt differs from the simulator's, or a person has no point at all.
    """
    from cobl.scenarios.io import load_scenario

    scenario = load_scenario(path)
    if abs(scenario.dt - dt) > 1e-9:
        raise ConfigError(f"{path}: dt is {scenario.dt:g} s but the simulator ticks every {dt:g} s")
    return tracks_scene(scenario.name, scenario.start, scenario.goal, scenario.obstacles, dt, scenario.static,
                        {"kind": "file", "file": str(path)}, f"{path}: obstacles")


def tracks_scene(name: str, start, goal, tracks: np.ndarray, dt: float, static=None, metadata: dict | None = None,
                 what: str = "tracks") -> Scene:
    """A scene of recorded people ``tracks [P, 2, N]`` m at ``dt`` (a scenario file's obstacles,
    a bag's people): each person starts at its first point and heads to its last one, at its mean
    recorded speed (clipped to ``RECORDED_SPEED_RANGE``) where it is reactive.

    Raises:
        ConfigError: a person without a single point (``what[p]`` names it).
    """
    P = tracks.shape[0]
    start_p = np.full((P, 2), np.nan)
    goal_p = np.full((P, 2), np.nan)
    speed = np.full(P, PERSON_SPEED)
    for p in range(P):
        present = np.flatnonzero(np.all(np.isfinite(tracks[p]), axis=0))
        if present.size == 0:
            raise ConfigError(f"{what}[{p}] has no point, so it has neither a start nor a goal")
        start_p[p], goal_p[p] = tracks[p, :, present[0]], tracks[p, :, present[-1]]
        if present.size > 1:
            steps = np.linalg.norm(np.diff(tracks[p][:, present], axis=-1), axis=0) / (np.diff(present) * dt)
            speed[p] = float(np.clip(steps.mean(), *RECORDED_SPEED_RANGE)) if steps.mean() > 0 else PERSON_SPEED
    return Scene(name=name, start=np.asarray(start, dtype=np.float64), goal=np.asarray(goal, dtype=np.float64),
                 people_start=start_p, people_goal=goal_p, people_speed=speed, tracks=np.array(tracks, dtype=np.float64),
                 dt=dt, static=static, metadata=dict(metadata or {}))


def _walker_speeds(tracks: np.ndarray, dt: float) -> np.ndarray:
    """``[P]`` m/s: each generated walker's mean speed over the first second of its track."""
    step = np.linalg.norm(tracks[:, :, 10] - tracks[:, :, 0], axis=1) / (10 * dt)
    return np.where(step > 0.1, step, PERSON_SPEED)


def office_scene(n_people: int, rng: np.random.Generator, name: str, spacing: float) -> Scene:
    """The shipped office map (:mod:`cobl.scenarios.maps`): the robot crosses the hall (from
    one end to a goal 10–20 m along it), ``n_people`` walk between random points of the hall."""
    from cobl.geometry import StaticGeometry
    from cobl.scenarios.maps import HALL, SIZE, office_map

    static = StaticGeometry.build(maps=[office_map()])
    low, high = HALL[0] + 0.6, HALL[1] - 0.6

    def hall_point(x_range) -> np.ndarray:
        for _ in range(MAX_DRAWS):
            point = np.array([rng.uniform(*x_range), rng.uniform(low, high)])
            if static.distance_np(point[None])[0] > 0.6:
                return point
        raise ConfigError("could not place a point in the office hall")

    start = hall_point((1.0, 4.0))
    goal = hall_point((start[0] + 10.0, min(start[0] + 20.0, SIZE[0] - 1.0)))
    starts, goals = [], []
    for _ in range(n_people):
        for _ in range(MAX_DRAWS):
            a, b = hall_point((1.0, SIZE[0] - 1.0)), hall_point((1.0, SIZE[0] - 1.0))
            if np.linalg.norm(b - a) > 4.0 and _far_enough(a, [start, goal, *starts], spacing) \
                    and _far_enough(b, [start, goal, *goals], spacing):
                starts.append(a)
                goals.append(b)
                break
        else:
            raise ConfigError(f"could not place {n_people} people in the office hall")
    return Scene(name=name, start=start, goal=goal, people_start=np.asarray(starts).reshape(-1, 2),
                 people_goal=np.asarray(goals).reshape(-1, 2), people_speed=np.full(n_people, PERSON_SPEED),
                 static=static, metadata={"kind": "office"})


def indoor_scene(kind: str, n_people: int, rng: np.random.Generator, name: str, spacing: float) -> Scene:
    """A closed-loop scene of :mod:`cobl.scenarios.indoor` (``corridor``, ``doorway``, ``room``)
    or the office map: the open-loop scene's walls, furniture and robot, its people turned
    reactive (they start where its walkers start and head for where they walk to: a corridor's
    far end, else where the walk ends after 8 s; in the doorway nobody is sent through the door,
    which reactive people cannot find). Drawn again until everyone is ``spacing`` m from the
    robot's start and goal."""
    from cobl.scenarios.indoor import CORRIDOR_LENGTH, GENERATORS

    if kind == "office":
        return office_scene(n_people, rng, name, spacing)
    for _ in range(MAX_DRAWS):
        options = {"through_door": 0} if kind == "doorway" else {}
        scenario = GENERATORS[kind](rng, name, people=n_people, **options)
        tracks = scenario.obstacles  # [P, 2, T+1]
        starts, goals = tracks[:, :, 0].copy(), tracks[:, :, -1].copy()
        if kind == "corridor":  # walk to the corridor's far end in their lane
            heading = np.sign(tracks[:, 0, -1] - tracks[:, 0, 0])
            goals[:, 0] = np.where(heading < 0, CORRIDOR_LENGTH[0] + 0.5, CORRIDOR_LENGTH[1] - 0.5)
        ends = [scenario.start, scenario.goal]
        if all(_far_enough(p, ends, spacing) for p in starts) and all(_far_enough(g, ends, spacing) for g in goals):
            return Scene(name=name, start=scenario.start, goal=scenario.goal, people_start=starts, people_goal=goals,
                         people_speed=_walker_speeds(tracks, scenario.dt), static=scenario.static,
                         metadata={"kind": kind})
    raise ConfigError(f"could not draw a {kind} scene with {n_people} people clear of the robot")


def make_scenes(kind: str, episodes: int, seed: int = 0, people: int = 5, data_dir=None, config=None) -> list[Scene]:
    """One scene per episode. ``kind``: ``circle`` | ``square`` | ``ucy`` | ``replay`` | a protocol of
    :mod:`cobl.sim.protocols` (``crowdnav``: test cases ``seed …``) | a JSON path.

    Circle and square scene ``i`` is drawn with ``default_rng([seed, i])`` (the same for every
    planner); ``ucy`` episode ``i`` is goal ``i mod 8``; a file is the same scene every episode.
    """
    from cobl.sim.config import SimConfig

    config = config or SimConfig()
    if episodes < 1:
        raise ConfigError(f"--episodes must be >= 1, got {episodes}")
    if kind in OPEN_SCENES:
        make = OPEN_SCENES[kind]
        return [make(people, np.random.default_rng([seed, i]), human_radius=config.human_radius,
                     robot_radius=config.robot_radius, name=f"{kind}/{people}#{i}") for i in range(episodes)]
    if kind in INDOOR_SCENES:
        spacing = config.robot_radius + config.human_radius + DISCOMFORT
        return [indoor_scene(kind, people, np.random.default_rng([seed, i]), f"{kind}/{people}#{i}", spacing)
                for i in range(episodes)]
    if kind == "ucy":
        goals = ucy_scenes(data_dir, config=config)
        return [goals[i % len(goals)] for i in range(episodes)]
    if kind == "replay":
        return replay_scenes(episodes, seed, data_dir, config=config)
    from cobl.sim.protocols import PROTOCOLS

    if kind in PROTOCOLS:
        return PROTOCOLS[kind].scenes(episodes, seed)
    path = Path(kind)
    if (path / "metadata.yaml").is_file():  # a ROS 2 bag
        from cobl.ros2.bag import bag_scene

        return [bag_scene(path, config.dt)] * episodes
    if path.suffix.lower() != ".json" and not path.exists():
        raise ConfigError(f"--scene {kind!r}: expected one of {', '.join(SCENE_KINDS)} or a scenario JSON file")
    scene = file_scene(path, config.dt)
    return [scene] * episodes
