"""Generated indoor scenes: people among walls and furniture (no data needed; seeded).

* ``corridor``: a corridor 4 m wide (walls at y = ±2, 14 m long); the robot walks from one end
  (x = 0) toward a goal 7–9 m along it; 4–6 people walk along the corridor both ways at
  0.6–1.4 m/s, in lanes at least 0.5 m off the walls, some toward the robot.
* ``doorway``: two rooms joined by a door 1.2 m wide: together 10 m × 10 m (outer walls at
  x = −1 and 9, y = ±5), parted by a wall at x = 4 with the door's centre at a random y in
  [−2, 2]; the robot starts in the left room and its goal is in
  the right room; 4–6 people: some walk through the door (toward it, then on, at constant
  speed), the others cross one room.
* ``room``: a 10 m × 10 m room (four walls) with 3–5 pieces of furniture (rectangles 0.6–1.8 m
  a side, rotated at random, 0.3 m apart, none within 1 m of the robot's start or goal); the robot
  crosses the room; 4–6 people walk straight between random points of the room along paths
  that keep 0.3 m clear of the furniture.

People are the TRUE trajectories (constant speed along their paths); collision radius 0.7 m and
barrier radius 1 m as in ``ucy``; the robot's radius is 0.3 m. The ``-dev`` suites draw their
scenes from other seeds; defaults are chosen there and reported on the others.
"""

from __future__ import annotations

import numpy as np

from cobl.geometry import StaticGeometry
from cobl.types import DT, HORIZON, Scenario

PEOPLE = (4, 6)  # inclusive range of people per scene
WALK_SPEED = (0.6, 1.4)  # m/s
BARRIER_RADIUS = 1.0  # m
COLLISION_RADIUS = 0.7  # m
CORRIDOR_HALF_WIDTH = 2.0  # m
CORRIDOR_LENGTH = (-3.0, 11.0)  # m, x range of the walls
DOOR_WIDTH = 1.2  # m
DOOR_X = 4.0  # m
ROOM_HALF = 5.0  # m, the doorway's rooms span y in [-5, 5]; the room [-5, 5]²
DOORWAY_X = (-1.0, 9.0)  # m, x range of the doorway's two rooms
FURNITURE = (3, 5)
FURNITURE_SIDE = (0.6, 1.8)  # m
FURNITURE_CLEARANCE = 0.3  # m people's paths keep from furniture
KEEP_FREE = 1.0  # m around the robot's start and goal


def _times(horizon: int, dt: float) -> np.ndarray:
    return np.arange(horizon + 1) * dt


def _along(points: np.ndarray, speed: float, t: np.ndarray, offset: float) -> np.ndarray:
    """``[2, T+1]``: a walk along the polyline ``points [K, 2]`` at ``speed`` m/s, ``offset`` m
    along it at t = 0 (negative: it starts walking later; after its end it stands)."""
    legs = np.diff(points, axis=0)
    lengths = np.linalg.norm(legs, axis=1)
    cumulative = np.concatenate([[0.0], np.cumsum(lengths)])
    s = np.clip(offset + speed * t, 0.0, cumulative[-1])
    x = np.interp(s, cumulative, points[:, 0])
    y = np.interp(s, cumulative, points[:, 1])
    return np.stack([x, y])


def _scenario(name: str, start, goal, people, static: StaticGeometry, dt: float, horizon: int, suite: str) -> Scenario:
    return Scenario(name=name, start=np.asarray(start, float), goal=np.asarray(goal, float),
                    obstacles=np.stack(people), dt=dt, horizon=horizon, barrier_radius=BARRIER_RADIUS,
                    collision_radius=COLLISION_RADIUS, static=static, metadata={"suite": suite})


def _count(rng: np.random.Generator, people: int | None) -> int:
    return int(rng.integers(PEOPLE[0], PEOPLE[1] + 1)) if people is None else int(people)


def corridor_scenario(rng: np.random.Generator, name: str, dt: float = DT, horizon: int = HORIZON,
                      people: int | None = None) -> Scenario:
    x0, x1 = CORRIDOR_LENGTH
    h = CORRIDOR_HALF_WIDTH
    static = StaticGeometry.build(walls=[[[x0, h], [x1, h]], [[x0, -h], [x1, -h]]])
    start = np.array([0.0, rng.uniform(-1.0, 1.0)])
    goal = np.array([rng.uniform(7.0, 9.0), rng.uniform(-1.0, 1.0)])
    t = _times(horizon, dt)
    walkers = []
    for k in range(_count(rng, people)):
        toward = k % 2 == 0 or rng.random() < 0.3  # at least every second one walks at the robot
        lane = rng.uniform(-h + 0.5, h - 0.5)
        ends = np.array([[x1 - 0.5, lane], [x0 + 0.5, lane]]) if toward else np.array([[x0 + 0.5, lane], [x1 - 0.5, lane]])
        length = float(np.linalg.norm(ends[1] - ends[0]))
        walkers.append(_along(ends, rng.uniform(*WALK_SPEED), t, rng.uniform(0.0, 0.7 * length)))
    return _scenario(name, start, goal, walkers, static, dt, horizon, "corridor")


def doorway_scenario(rng: np.random.Generator, name: str, dt: float = DT, horizon: int = HORIZON,
                     people: int | None = None, through_door: int = 2) -> Scenario:
    """``through_door``: how many of the people walk through the door (the others cross a
    room); reactive people of the closed loop cannot find a door, so it asks for none."""
    door = rng.uniform(-2.0, 2.0)
    w = DOOR_WIDTH / 2
    r = ROOM_HALF
    x0, x1 = DOORWAY_X
    outer = [[[x0, -r], [x1, -r]], [[x1, -r], [x1, r]], [[x1, r], [x0, r]], [[x0, r], [x0, -r]]]
    static = StaticGeometry.build(walls=[[[DOOR_X, -r], [DOOR_X, door - w]], [[DOOR_X, door + w], [DOOR_X, r]], *outer])
    start = np.array([rng.uniform(0.0, 2.0), rng.uniform(-3.0, 3.0)])
    goal = np.array([rng.uniform(6.0, 8.0), rng.uniform(-3.0, 3.0)])
    t = _times(horizon, dt)
    walkers = []
    for k in range(_count(rng, people)):
        if k < through_door:  # through the door, either way
            left = np.array([rng.uniform(0.0, 3.0), rng.uniform(-4.0, 4.0)])
            right = np.array([rng.uniform(5.0, 8.0), rng.uniform(-4.0, 4.0)])
            path = np.stack([right, [DOOR_X, door], left]) if k == 0 else np.stack([left, [DOOR_X, door], right])
            offset = rng.uniform(0.0, 2.0)
        else:  # across one room
            x = (0.0, 3.2) if rng.random() < 0.5 else (4.8, 8.0)
            path = np.array([[rng.uniform(*x), -r + 0.5], [rng.uniform(*x), r - 0.5]])[:: rng.choice([-1, 1])]
            offset = rng.uniform(0.0, 5.0)
        walkers.append(_along(path, rng.uniform(*WALK_SPEED), t, offset))
    return _scenario(name, start, goal, walkers, static, dt, horizon, "doorway")


def _rectangle(rng: np.random.Generator) -> np.ndarray:
    centre = rng.uniform(-ROOM_HALF + 1.0, ROOM_HALF - 1.0, size=2)
    half = rng.uniform(*FURNITURE_SIDE, size=2) / 2
    angle = rng.uniform(0.0, np.pi)
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half
    rotation = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    return centre + corners @ rotation.T


def room_scenario(rng: np.random.Generator, name: str, dt: float = DT, horizon: int = HORIZON,
                  people: int | None = None) -> Scenario:
    r = ROOM_HALF
    walls = [[[-r, -r], [r, -r]], [[r, -r], [r, r]], [[r, r], [-r, r]], [[-r, r], [-r, -r]]]
    angle = rng.uniform(0, 2 * np.pi)
    direction = np.array([np.cos(angle), np.sin(angle)])
    start = -3.5 * direction + rng.uniform(-0.5, 0.5, size=2)
    goal = 3.5 * direction + rng.uniform(-0.5, 0.5, size=2)
    furniture: list[np.ndarray] = []
    pieces_wanted = rng.integers(FURNITURE[0], FURNITURE[1] + 1)
    while len(furniture) < pieces_wanted:
        piece = _rectangle(rng)
        trial = StaticGeometry.build(polygons=[piece])
        apart = all(trial.distance_np(other).min() > FURNITURE_CLEARANCE
                    and StaticGeometry.build(polygons=[other]).distance_np(piece).min() > FURNITURE_CLEARANCE
                    for other in furniture)  # pieces do not overlap or touch
        if apart and trial.distance_np(np.stack([start, goal])).min() > KEEP_FREE:
            furniture.append(piece)
    static = StaticGeometry.build(walls=walls, polygons=furniture)
    pieces = StaticGeometry.build(polygons=furniture)
    t = _times(horizon, dt)
    walkers = []
    wanted = _count(rng, people)
    while len(walkers) < wanted:
        a, b = rng.uniform(-r + 0.5, r - 0.5, size=(2, 2))
        if np.linalg.norm(b - a) < 3.0:
            continue
        line = a[None] + np.linspace(0.0, 1.0, 50)[:, None] * (b - a)[None]
        if pieces.distance_np(line).min() < FURNITURE_CLEARANCE:
            continue
        walkers.append(_along(np.stack([a, b]), rng.uniform(*WALK_SPEED), t, rng.uniform(0.0, 2.0)))
    return _scenario(name, start, goal, walkers, static, dt, horizon, "room")


GENERATORS = {"corridor": corridor_scenario, "doorway": doorway_scenario, "room": room_scenario}


def indoor_scenarios(kind: str, n: int = 40, seed: int = 0) -> list[Scenario]:
    """``n`` scenes of ``kind`` (``corridor`` | ``doorway`` | ``room``) named ``{kind}/{seed}-{k}``;
    a scene whose robot starts within the collision radius of a person is drawn again."""
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        scenario = GENERATORS[kind](rng, f"{kind}/{seed}-{len(out)}")
        gap = np.linalg.norm(scenario.obstacles[:, :, 0] - scenario.start[None], axis=1).min()
        if gap >= scenario.collision_radius:
            out.append(scenario)
    return out
