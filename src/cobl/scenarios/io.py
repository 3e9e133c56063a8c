"""User scenarios as JSON files (``cobl plan --scenario FILE``).

Schema (metres, seconds, m/s)::

    {
      "name": "my-scene",                    optional, default: the file's stem
      "dt": 0.1,                             optional, in [MIN_DT, MAX_DT], default 0.1
      "horizon": 80,                         optional, integer in [1, MAX_HORIZON], default 80
      "start": [x, y],                       required
      "goal": [x, y],                        required
      "barrier_radius": 1.0,                 optional, in (0, MAX_RADIUS], default 1.0
      "collision_radius": 0.7,               optional, in (0, MAX_RADIUS], default 1.0
      "walls": [[[x1, y1], [x2, y2]], ...],  optional, wall segments (at most MAX_WALLS)
      "polygons": [[[x, y], ...], ...],       optional, solid polygons of >= 3 vertices
      "map": "floor.yaml",                   optional, a ROS map_server map, relative to this file
      "robot": {                             optional, default: a single integrator at rest
        "dynamics": "unicycle",              single-integrator | unicycle | double-integrator
        "radius": 0.3, "max_speed": 2.0,     m, m/s
        "heading": 0.0,                      rad, the unicycle's heading (default: facing the goal)
        "velocity": [vx, vy],                m/s, its velocity (default unknown: a plan may start at
                                             any velocity; a double integrator at rest)
        "turn_rate": 0.0,                    rad/s, the unicycle's turn rate, with its velocity
                                             (default unknown: a plan may start at any)
        "omega_max": 2.0, "a_max": 3.0       rad/s (unicycle), m/s² (double integrator)
      },
      "obstacles": [                         required (may be empty, at most MAX_OBSTACLES)
        {"trajectory": [[x, y], ...]},       horizon + 1 points; a point may be null
                                             (the obstacle is absent at that step)
        {"position": [x, y], "velocity": [vx, vy]}   constant velocity, expanded to
                                             position + velocity·t·dt, t = 0..horizon
      ]
    }

Limits (a hostile or corrupt file fails fast instead of exhausting memory or breaking a plot
later): the file is a regular file (not a FIFO or a device) of UTF-8 (a BOM is accepted) of at
most :data:`MAX_FILE_BYTES`, with no key twice in one object; numbers are finite
(``NaN``/``Infinity`` literals are rejected); every coordinate (start, goal, obstacle points,
given or extrapolated) lies within ±:data:`~cobl.types.MAX_COORDINATE` m; a constant-velocity
obstacle moves at most :data:`MAX_OBSTACLE_SPEED`; unknown keys are errors. The name (given, or
the file's stem) keeps printable characters only; others (undecodable bytes of a file name,
control characters) become ``?`` so that it prints and plots.

Every problem raises :class:`ScenarioFormatError` whose message names the file and the field,
e.g. ``obstacles[2].trajectory: expected 81 points, got 80``. The file holds the TRUE obstacle
trajectories; partial knowledge is applied afterwards (:mod:`cobl.scenarios.knowledge`).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from cobl.errors import CoblError, ConfigError
from cobl.geometry import Polygons, Segments, StaticGeometry
from cobl.geometry.occupancy import OccupancyGrid
from cobl.files import FileLimitError, read_bounded
from cobl.types import DT, HORIZON, MAX_COORDINATE, ROBOT_DYNAMICS, Robot, Scenario

TOP_LEVEL_KEYS = ("name", "dt", "horizon", "start", "goal", "barrier_radius", "collision_radius", "obstacles",
                  "walls", "polygons", "map", "robot")
ROBOT_KEYS = ("dynamics", "radius", "max_speed", "heading", "velocity", "turn_rate", "omega_max", "a_max")
MAX_ROBOT_SPEED = 20.0  # m/s, robot max_speed
MAX_TURN_RATE = 100.0  # rad/s, robot omega_max
MAX_ACCELERATION = 100.0  # m/s², robot a_max
REQUIRED_KEYS = ("start", "goal", "obstacles")
DEFAULTS = {"dt": DT, "horizon": HORIZON, "barrier_radius": 1.0, "collision_radius": 1.0}

MAX_FILE_BYTES = 64 * 2**20  # 64 MiB; 1000 obstacle trajectories of 81 points take about 3 MB
# steps; the diffusion planners need exactly HORIZON (80), straight / cbf-qp / vo take any
MAX_HORIZON = 10_000
MIN_DT, MAX_DT = 1e-3, 10.0  # s, the control period
MAX_RADIUS = 100.0  # m, barrier and collision radii
MAX_OBSTACLE_SPEED = 10.0  # m/s, ‖velocity‖ of a constant-velocity obstacle
# obstacles per scenario; 1000 × (MAX_HORIZON + 1) points × 2 float64 = 160 MB at most
MAX_OBSTACLES = 1000
MAX_NAME_LENGTH = 200  # characters
# wall segments, and polygon vertices over all polygons, per scenario (a floor of an office
# building drawn by hand has a few hundred)
MAX_WALLS = 10_000
MAX_POLYGON_VERTICES = 10_000

SCHEMA_FILE = Path(__file__).with_name("scenario.schema.json")

_SHOW_LENGTH = 60  # characters of a value quoted in a message


class ScenarioFormatError(CoblError, ValueError):
    """An invalid scenario file; ``field`` names the offending entry."""

    def __init__(self, field: str, message: str, path: str | Path | None = None) -> None:
        self.field = field
        self.message = message
        self.path = None if path is None else str(path)
        prefix = f"{self.path}: " if self.path else ""
        super().__init__(f"{prefix}{field}: {message}")


def _show(value) -> str:
    """``value`` as (at most _SHOW_LENGTH characters of) JSON, for messages."""
    try:
        text = json.dumps(value)
    except (ValueError, TypeError, RecursionError):  # ints beyond str()'s digit limit, deep nesting
        text = f"<{type(value).__name__}>"
    return text if len(text) <= _SHOW_LENGTH else text[: _SHOW_LENGTH - 3] + "..."


def _number(value, field: str) -> float | int:
    """A finite JSON number (bools are not numbers); ints stay ints (they may be huge)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioFormatError(field, f"expected a number, got {_show(value)}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ScenarioFormatError(field, f"must be finite, got {value}")
    return value


def _bounded(value, field: str, low: float, high: float, unit: str) -> float:
    """A positive number in ``[low, high]`` (``low = 0``: in ``(0, high]``), as a float."""
    number = _number(value, field)
    if number <= 0:
        raise ScenarioFormatError(field, f"must be positive, got {_show(value)}")
    if number < low:
        raise ScenarioFormatError(field, f"must be at least {low:g} {unit}, got {_show(value)}")
    if number > high:
        raise ScenarioFormatError(field, f"must be at most {high:g} {unit}, got {_show(value)}")
    return float(number)


def _coordinate(value, field: str, bound: float = MAX_COORDINATE, unit: str = "m") -> float:
    number = _number(value, field)
    if not -bound <= number <= bound:
        raise ScenarioFormatError(field, f"must be within ±{bound:g} {unit}, got {_show(value)}")
    return float(number)


def _point(value, field: str, bound: float = MAX_COORDINATE, unit: str = "m") -> np.ndarray:
    """``[x, y]`` -> ``[2]``, each component within ±bound."""
    if not isinstance(value, list) or len(value) != 2:
        raise ScenarioFormatError(field, f"expected [x, y], got {_show(value)}")
    return np.array([_coordinate(v, f"{field}[{i}]", bound, unit) for i, v in enumerate(value)])


def _check_keys(data: dict, allowed, field: str) -> None:
    unknown = sorted((str(key) for key in data if key not in allowed))
    if unknown:
        shown = [key if len(key) <= _SHOW_LENGTH else key[: _SHOW_LENGTH - 3] + "..." for key in unknown[:5]]
        more = f" and {len(unknown) - 5} more" if len(unknown) > 5 else ""
        raise ScenarioFormatError(field, f"unknown keys {shown}{more}; allowed: {list(allowed)}")


def _obstacle(entry, index: int, dt: float, horizon: int) -> np.ndarray:
    """One obstacle entry -> ``[2, horizon+1]`` m (NaN where absent)."""
    field = f"obstacles[{index}]"
    if not isinstance(entry, dict):
        raise ScenarioFormatError(field, f"expected an object, got {_show(entry)}")
    if "trajectory" in entry:
        _check_keys(entry, ("trajectory",), field)
        points = entry["trajectory"]
        if not isinstance(points, list):
            raise ScenarioFormatError(f"{field}.trajectory", "expected a list of [x, y] points")
        if len(points) != horizon + 1:
            raise ScenarioFormatError(f"{field}.trajectory", f"expected {horizon + 1} points, got {len(points)}")
        out = np.full((2, horizon + 1), np.nan)
        for t, p in enumerate(points):
            if p is not None:
                out[:, t] = _point(p, f"{field}.trajectory[{t}]")
        return out
    if "position" in entry or "velocity" in entry:
        _check_keys(entry, ("position", "velocity"), field)
        for key in ("position", "velocity"):
            if key not in entry:
                raise ScenarioFormatError(f"{field}.{key}", "missing (a constant-velocity obstacle needs position and velocity)")
        position = _point(entry["position"], f"{field}.position")
        velocity = _point(entry["velocity"], f"{field}.velocity", MAX_OBSTACLE_SPEED, "m/s")
        speed = float(np.linalg.norm(velocity))
        if speed > MAX_OBSTACLE_SPEED:
            raise ScenarioFormatError(
                f"{field}.velocity", f"speed {speed:g} m/s is above the limit of {MAX_OBSTACLE_SPEED:g} m/s"
            )
        trajectory = position[:, None] + velocity[:, None] * (np.arange(horizon + 1) * dt)[None, :]
        outside = np.flatnonzero(np.any(np.abs(trajectory) > MAX_COORDINATE, axis=0))
        if outside.size:
            raise ScenarioFormatError(
                field, f"leaves the ±{MAX_COORDINATE:g} m area at step {outside[0]} (position + velocity·t·dt)"
            )
        return trajectory
    raise ScenarioFormatError(field, "expected a 'trajectory' or a 'position' and 'velocity'")


def _walls(value) -> np.ndarray:
    """``[[[x1, y1], [x2, y2]], ...]`` -> ``[K, 2, 2]`` m."""
    if not isinstance(value, list):
        raise ScenarioFormatError("walls", "expected a list of segments [[x1, y1], [x2, y2]]")
    if len(value) > MAX_WALLS:
        raise ScenarioFormatError("walls", f"{len(value)} segments; at most {MAX_WALLS} are allowed")
    ends = []
    for k, segment in enumerate(value):
        if not isinstance(segment, list) or len(segment) != 2:
            raise ScenarioFormatError(f"walls[{k}]", f"expected [[x1, y1], [x2, y2]], got {_show(segment)}")
        ends.append(np.stack([_point(p, f"walls[{k}][{i}]") for i, p in enumerate(segment)]))
        if np.allclose(ends[-1][0], ends[-1][1]):
            raise ScenarioFormatError(f"walls[{k}]", "the two ends are the same point")
    return np.stack(ends) if ends else np.zeros((0, 2, 2))


def _polygons(value) -> list[np.ndarray]:
    """``[[[x, y], ...], ...]`` -> one ``[V, 2]`` m array per polygon."""
    if not isinstance(value, list):
        raise ScenarioFormatError("polygons", "expected a list of polygons, each a list of [x, y] vertices")
    polygons, total = [], 0
    for k, vertices in enumerate(value):
        if not isinstance(vertices, list) or len(vertices) < 3:
            raise ScenarioFormatError(f"polygons[{k}]", f"expected at least 3 [x, y] vertices, got {_show(vertices)}")
        total += len(vertices)
        if total > MAX_POLYGON_VERTICES:
            raise ScenarioFormatError("polygons", f"more than {MAX_POLYGON_VERTICES} vertices in all")
        polygon = np.stack([_point(p, f"polygons[{k}][{i}]") for i, p in enumerate(vertices)])
        x, y = polygon[:, 0], polygon[:, 1]
        if abs(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)) < 1e-12:
            raise ScenarioFormatError(f"polygons[{k}]", "has zero area")
        polygons.append(polygon)
    return polygons


def _map(value, path: str | Path | None):
    """A map_server YAML path (relative to the scenario file's folder) -> its
    :class:`~cobl.geometry.OccupancyGrid`."""
    from cobl.geometry import OccupancyGrid

    if not isinstance(value, str) or not value:
        raise ScenarioFormatError("map", f"expected the path of a map YAML file, got {_show(value)}")
    where = Path(value) if path is None else Path(path).parent / value
    try:
        return OccupancyGrid.load(where)
    except ConfigError as error:
        raise ScenarioFormatError("map", str(error)) from None


def _robot(value) -> Robot:
    """The ``robot`` object (module docstring) as a :class:`~cobl.types.Robot`."""
    if not isinstance(value, dict):
        raise ScenarioFormatError("robot", f"expected an object, got {type(value).__name__}")
    _check_keys(value, ROBOT_KEYS, "robot")
    fields: dict = {}
    if "dynamics" in value:
        if value["dynamics"] not in ROBOT_DYNAMICS:
            raise ScenarioFormatError("robot.dynamics", f"expected one of {', '.join(ROBOT_DYNAMICS)}, got {_show(value['dynamics'])}")
        fields["dynamics"] = value["dynamics"]
    for key, high, unit in (("radius", MAX_RADIUS, "m"), ("max_speed", MAX_ROBOT_SPEED, "m/s"),
                            ("omega_max", MAX_TURN_RATE, "rad/s"), ("a_max", MAX_ACCELERATION, "m/s²")):
        if key in value:
            fields[key] = _bounded(value[key], f"robot.{key}", 0.0, high, unit)
    if "heading" in value:
        heading = _number(value["heading"], "robot.heading")
        if abs(heading) > 2 * math.pi:
            raise ScenarioFormatError("robot.heading", f"must be within ±2π rad, got {_show(value['heading'])}")
        fields["heading"] = float(heading)
    if "velocity" in value:
        velocity = _point(value["velocity"], "robot.velocity", MAX_ROBOT_SPEED, "m/s")
        speed, limit = float(np.hypot(*velocity)), fields.get("max_speed", Robot.max_speed)
        if speed > limit:
            raise ScenarioFormatError("robot.velocity", f"speed {speed:g} m/s is above the robot's max_speed {limit:g} m/s")
        fields["velocity"] = tuple(float(v) for v in velocity)
    if "turn_rate" in value:
        if fields.get("dynamics") != "unicycle" or "velocity" not in fields:
            raise ScenarioFormatError("robot.turn_rate", "is a unicycle's, known only with its velocity: "
                                                         "give dynamics \"unicycle\" and a velocity")
        rate, limit = _number(value["turn_rate"], "robot.turn_rate"), fields.get("omega_max", Robot.omega_max)
        if abs(rate) > limit:
            raise ScenarioFormatError("robot.turn_rate", f"{_show(value['turn_rate'])} rad/s is above the robot's "
                                                         f"omega_max {limit:g} rad/s")
        fields["turn_rate"] = float(rate)
    return Robot(**fields)


def _horizon(value) -> int:
    if isinstance(value, float) and value.is_integer():  # 80.0 is an integer to JSON Schema too
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ScenarioFormatError("horizon", f"expected a positive integer, got {_show(value)}")
    if value > MAX_HORIZON:
        raise ScenarioFormatError("horizon", f"must be at most {MAX_HORIZON} steps, got {_show(value)}")
    return value


def _name(value) -> str:
    """A non-empty name of at most MAX_NAME_LENGTH characters; unprintable ones become '?'."""
    if not isinstance(value, str) or not value:
        raise ScenarioFormatError("name", f"expected a non-empty string, got {_show(value)}")
    if len(value) > MAX_NAME_LENGTH:
        raise ScenarioFormatError("name", f"longer than {MAX_NAME_LENGTH} characters: {_show(value)}")
    return "".join(c if c.isprintable() else "?" for c in value)


def scenario_from_dict(data, name: str = "scenario", path: str | Path | None = None) -> Scenario:
    """Validate the schema and limits (module docstring) and build the :class:`Scenario`."""
    try:
        if not isinstance(data, dict):
            raise ScenarioFormatError("(top level)", f"expected a JSON object, got {type(data).__name__}")
        _check_keys(data, TOP_LEVEL_KEYS, "(top level)")
        for key in REQUIRED_KEYS:
            if key not in data:
                raise ScenarioFormatError(key, "missing required key")
        dt = _bounded(data.get("dt", DEFAULTS["dt"]), "dt", MIN_DT, MAX_DT, "s")
        horizon = _horizon(data.get("horizon", DEFAULTS["horizon"]))
        radii = {
            key: _bounded(data.get(key, DEFAULTS[key]), key, 0.0, MAX_RADIUS, "m")
            for key in ("barrier_radius", "collision_radius")
        }
        start = _point(data["start"], "start")
        goal = _point(data["goal"], "goal")
        if not isinstance(data["obstacles"], list):
            raise ScenarioFormatError("obstacles", "expected a list")
        if len(data["obstacles"]) > MAX_OBSTACLES:
            count = len(data["obstacles"])
            raise ScenarioFormatError("obstacles", f"{count} obstacles; at most {MAX_OBSTACLES} are allowed")
        obstacles = [_obstacle(entry, i, dt, horizon) for i, entry in enumerate(data["obstacles"])]
        label = _name(data.get("name", name))
        static = StaticGeometry.build(
            walls=_walls(data["walls"]) if "walls" in data else None,
            polygons=_polygons(data["polygons"]) if "polygons" in data else None,
            maps=[_map(data["map"], path)] if "map" in data else (),
        )
        return Scenario(
            name=label,
            start=start,
            goal=goal,
            obstacles=np.stack(obstacles) if obstacles else np.zeros((0, 2, horizon + 1)),
            dt=dt,
            horizon=horizon,
            metadata={"suite": "file", "source": None if path is None else str(path)},
            static=static,
            robot=_robot(data["robot"]) if "robot" in data else Robot(),
            **radii,
        )
    except ScenarioFormatError as err:
        if path is not None and err.path is None:
            raise ScenarioFormatError(err.field, err.message, path) from None
        raise


def scenario_schema() -> dict:
    """The scenario format as a JSON Schema (draft 2020-12), built from the limits the
    validator (:func:`scenario_from_dict`) enforces; shipped as :data:`SCHEMA_FILE` (rewrite it
    with ``python -m cobl.scenarios.io``) and shown in the documentation. What a schema cannot say is in the
    descriptions: a trajectory has ``horizon + 1`` points, a constant-velocity obstacle's speed
    and extrapolated path are bounded too, a wall's ends differ, a polygon has an area, a map
    file exists and is valid."""
    point = {"type": "array", "items": {"type": "number", "minimum": -MAX_COORDINATE, "maximum": MAX_COORDINATE},
             "minItems": 2, "maxItems": 2, "description": "[x, y] m"}
    velocity = {"type": "array", "items": {"type": "number", "minimum": -MAX_OBSTACLE_SPEED, "maximum": MAX_OBSTACLE_SPEED},
                "minItems": 2, "maxItems": 2,
                "description": f"[vx, vy] m/s, speed at most {MAX_OBSTACLE_SPEED:g} m/s"}
    radius = {"type": "number", "exclusiveMinimum": 0, "maximum": MAX_RADIUS}
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "cobl scenario",
        "description": "A robot start and goal among moving obstacles (people); metres, seconds, m/s. "
                       "The obstacles are the TRUE trajectories; partial knowledge is applied afterwards.",
        "type": "object",
        "additionalProperties": False,
        "required": list(REQUIRED_KEYS),
        "properties": {
            "name": {"type": "string", "minLength": 1, "maxLength": MAX_NAME_LENGTH,
                     "description": "default: the file's stem"},
            "dt": {"type": "number", "minimum": MIN_DT, "maximum": MAX_DT, "default": DEFAULTS["dt"],
                   "description": "s, the control period"},
            "horizon": {"type": "integer", "minimum": 1, "maximum": MAX_HORIZON, "default": DEFAULTS["horizon"],
                        "description": "steps; the diffusion planners need 80"},
            "start": point,
            "goal": point,
            "barrier_radius": {**radius, "default": DEFAULTS["barrier_radius"],
                               "description": "m, the distance the planners keep"},
            "collision_radius": {**radius, "default": DEFAULTS["collision_radius"],
                                 "description": "m, a centre distance below it is a collision"},
            "walls": {"type": "array", "maxItems": MAX_WALLS, "items": {"type": "array", "items": point,
                                                                         "minItems": 2, "maxItems": 2},
                      "description": "wall segments [[x1, y1], [x2, y2]] m (zero thickness; two different ends)"},
            "polygons": {"type": "array", "items": {"type": "array", "items": point, "minItems": 3},
                         "description": f"solid polygons (furniture, pillars), each its [x, y] m vertices; "
                                        f"non-zero area, at most {MAX_POLYGON_VERTICES} vertices in all"},
            "map": {"type": "string", "minLength": 1,
                    "description": "a ROS map_server YAML file (image, resolution, origin, negate, occupied_thresh, "
                                   "free_thresh), relative to the scenario file"},
            "robot": {
                "type": "object", "additionalProperties": False,
                "description": "the robot; default: a single integrator at rest, radius 0.3 m, max_speed 2 m/s",
                "properties": {
                    "dynamics": {"enum": list(ROBOT_DYNAMICS), "default": Robot.dynamics},
                    "radius": {**radius, "default": Robot.radius, "description": "m"},
                    "max_speed": {"type": "number", "exclusiveMinimum": 0, "maximum": MAX_ROBOT_SPEED,
                                  "default": Robot.max_speed, "description": "m/s"},
                    "heading": {"type": "number", "minimum": -2 * math.pi, "maximum": 2 * math.pi,
                                "description": "rad, the unicycle's heading at the start (default: facing the goal)"},
                    "velocity": {"type": "array", "items": {"type": "number", "minimum": -MAX_ROBOT_SPEED, "maximum": MAX_ROBOT_SPEED},
                                 "minItems": 2, "maxItems": 2,
                                 "description": "[vx, vy] m/s, the robot's velocity at the start (speed at most max_speed): the double integrator's state, what the others' plans start from"},
                    "turn_rate": {"type": "number", "minimum": -MAX_TURN_RATE, "maximum": MAX_TURN_RATE,
                                  "description": "rad/s, the unicycle's turn rate at the start (with its velocity; "
                                                 "at most omega_max)"},
                    "omega_max": {"type": "number", "exclusiveMinimum": 0, "maximum": MAX_TURN_RATE,
                                  "default": Robot.omega_max, "description": "rad/s, the unicycle's turn-rate bound"},
                    "a_max": {"type": "number", "exclusiveMinimum": 0, "maximum": MAX_ACCELERATION,
                              "default": Robot.a_max, "description": "m/s², the double integrator's acceleration bound"},
                },
            },
            "obstacles": {
                "type": "array", "maxItems": MAX_OBSTACLES,
                "items": {"oneOf": [
                    {"type": "object", "additionalProperties": False, "required": ["trajectory"],
                     "properties": {"trajectory": {
                         "type": "array", "items": {"oneOf": [point, {"type": "null"}]},
                         "description": "horizon + 1 points; null where the obstacle is absent"}}},
                    {"type": "object", "additionalProperties": False, "required": ["position", "velocity"],
                     "properties": {"position": point, "velocity": velocity},
                     "description": f"constant velocity: position + velocity·t·dt, t = 0..horizon, "
                                    f"within ±{MAX_COORDINATE:g} m"},
                ]},
            },
        },
    }


def _reject_constant(token: str):
    raise ValueError(f"{token} is not allowed (numbers must be finite)")


def _unique_keys(pairs: list[tuple[str, object]]) -> dict:
    """``object_pairs_hook`` that rejects a key given twice in one object."""
    data = {}
    for key, value in pairs:
        if key in data:
            raise ScenarioFormatError("(file)", f"duplicate key {_show(key)} (each key may appear once per object)")
        data[key] = value
    return data


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate one scenario file.

    Raises:
        ScenarioFormatError: the file is missing, unreadable, not a regular file (a FIFO or a
            device), larger than MAX_FILE_BYTES, not UTF-8, not JSON (nested too deeply
            included), has a duplicate key, or breaks the schema or its limits. The message starts with the path.
    """
    path = Path(path)
    try:
        raw = read_bounded(path, MAX_FILE_BYTES)
    except FileLimitError as err:
        raise ScenarioFormatError("(file)", str(err), path) from None
    except OSError as err:
        raise ScenarioFormatError("(file)", f"cannot read: {err.strerror or err}", path) from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        line = raw.count(b"\n", 0, err.start) + 1
        column = err.start - raw.rfind(b"\n", 0, err.start)
        problem = f"not UTF-8 text (byte 0x{raw[err.start]:02x} at line {line} column {column}); save it as UTF-8"
        raise ScenarioFormatError("(file)", problem, path) from None
    try:
        data = json.loads(text, parse_constant=_reject_constant, object_pairs_hook=_unique_keys)
    except ScenarioFormatError as err:
        raise ScenarioFormatError(err.field, err.message, path) from None
    except RecursionError:
        raise ScenarioFormatError("(file)", "not valid JSON: nested too deeply", path) from None
    except ValueError as err:
        raise ScenarioFormatError("(file)", f"not valid JSON: {err}", path) from None
    return scenario_from_dict(data, name=path.stem, path=path)


def scenario_to_dict(scenario: Scenario) -> dict:
    """The JSON data of ``scenario`` (true obstacles as trajectories, absent points as null)."""
    obstacles = []
    for trajectory in scenario.obstacles:
        points = [
            [float(x), float(y)] if math.isfinite(x) and math.isfinite(y) else None
            for x, y in trajectory.T
        ]
        obstacles.append({"trajectory": points})
    static = {}
    if scenario.static is not None:
        walls, polygons, grid = (scenario.static.part(kind) for kind in (Segments, Polygons, OccupancyGrid))
        if walls is not None:
            static["walls"] = walls.ends.tolist()
        if polygons is not None:
            static["polygons"] = [v.tolist() for v in polygons.vertices]
        if grid is not None and grid.source is not None:
            static["map"] = str(Path(grid.source).absolute())
    return {
        "name": scenario.name,
        "dt": float(scenario.dt),
        "horizon": int(scenario.horizon),
        "start": [float(v) for v in scenario.start],
        "goal": [float(v) for v in scenario.goal],
        "barrier_radius": float(scenario.barrier_radius),
        "collision_radius": float(scenario.collision_radius),
        "obstacles": obstacles,
        **static,
        **({} if scenario.robot == Robot() else {"robot": _robot_dict(scenario.robot)}),
    }


def _robot_dict(robot: Robot) -> dict:
    data = {"dynamics": robot.dynamics, "radius": float(robot.radius), "max_speed": float(robot.max_speed),
            "omega_max": float(robot.omega_max), "a_max": float(robot.a_max)}
    if robot.velocity is not None:
        data["velocity"] = [float(v) for v in robot.velocity]
    if robot.turn_rate is not None:
        data["turn_rate"] = float(robot.turn_rate)
    return data if robot.heading is None else {**data, "heading": float(robot.heading)}


def save_scenario(scenario: Scenario, path: str | Path) -> None:
    """Write ``scenario`` so that :func:`load_scenario` reads it back exactly (known
    obstacles, reference states and metadata are not stored)."""
    Path(path).write_text(json.dumps(scenario_to_dict(scenario), indent=1) + "\n", encoding="utf-8")


def schema_text() -> str:
    """:func:`scenario_schema` as the text of :data:`SCHEMA_FILE`."""
    return json.dumps(scenario_schema(), indent=2, ensure_ascii=False) + "\n"


if __name__ == "__main__":
    SCHEMA_FILE.write_text(schema_text(), encoding="utf-8")
    print(f"wrote {SCHEMA_FILE}")
