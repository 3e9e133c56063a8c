"""User scenarios as JSON files (``cobl plan --scenario FILE``).

Schema (metres, seconds, m/s)::

    {
      "name": "my-scene",                    optional, default: the file's stem
      "dt": 0.1,                             optional, > 0, default 0.1
      "horizon": 80,                         optional, integer > 0, default 80
      "start": [x, y],                       required
      "goal": [x, y],                        required
      "barrier_radius": 1.0,                 optional, > 0, default 1.0
      "collision_radius": 0.7,               optional, > 0, default 1.0
      "obstacles": [                         required (may be empty)
        {"trajectory": [[x, y], ...]},       horizon + 1 points; a point may be null
                                             (the obstacle is absent at that step)
        {"position": [x, y], "velocity": [vx, vy]}   constant velocity, expanded to
                                             position + velocity·t·dt, t = 0..horizon
      ]
    }

Numbers must be finite (``NaN``/``Infinity`` literals are rejected); unknown keys are errors.
Every problem raises :class:`ScenarioFormatError` whose message names the field, e.g.
``obstacles[2].trajectory: expected 81 points, got 80``. The file holds the TRUE obstacle
trajectories; partial knowledge is applied afterwards (:mod:`cobl.scenarios.knowledge`).
"""

from __future__ import annotations

from cobl.errors import CoblError

import json
import math
from pathlib import Path

import numpy as np

from cobl.types import DT, HORIZON, Scenario

TOP_LEVEL_KEYS = ("name", "dt", "horizon", "start", "goal", "barrier_radius", "collision_radius", "obstacles")
REQUIRED_KEYS = ("start", "goal", "obstacles")
DEFAULTS = {"dt": DT, "horizon": HORIZON, "barrier_radius": 1.0, "collision_radius": 1.0}


class ScenarioFormatError(CoblError, ValueError):
    """An invalid scenario file; ``field`` names the offending entry."""

    def __init__(self, field: str, message: str, path: str | Path | None = None) -> None:
        self.field = field
        self.message = message
        self.path = None if path is None else str(path)
        prefix = f"{self.path}: " if self.path else ""
        super().__init__(f"{prefix}{field}: {message}")


def _number(value, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioFormatError(field, f"expected a number, got {json.dumps(value)}")
    if not math.isfinite(value):
        raise ScenarioFormatError(field, f"must be finite, got {value}")
    return float(value)


def _positive(value, field: str) -> float:
    number = _number(value, field)
    if number <= 0:
        raise ScenarioFormatError(field, f"must be positive, got {value}")
    return number


def _point(value, field: str) -> np.ndarray:
    if not isinstance(value, list) or len(value) != 2:
        raise ScenarioFormatError(field, f"expected [x, y], got {json.dumps(value)}")
    return np.array([_number(v, f"{field}[{i}]") for i, v in enumerate(value)])


def _check_keys(data: dict, allowed, field: str) -> None:
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        raise ScenarioFormatError(field, f"unknown keys {unknown}; allowed: {list(allowed)}")


def _obstacle(entry, index: int, dt: float, horizon: int) -> np.ndarray:
    """One obstacle entry -> ``[2, horizon+1]`` m (NaN where absent)."""
    field = f"obstacles[{index}]"
    if not isinstance(entry, dict):
        raise ScenarioFormatError(field, f"expected an object, got {json.dumps(entry)}")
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
        velocity = _point(entry["velocity"], f"{field}.velocity")
        steps = np.arange(horizon + 1) * dt
        return position[:, None] + velocity[:, None] * steps[None, :]
    raise ScenarioFormatError(field, "expected a 'trajectory' or a 'position' and 'velocity'")


def scenario_from_dict(data, name: str = "scenario", path: str | Path | None = None) -> Scenario:
    """Validate the schema (module docstring) and build the :class:`Scenario`."""
    try:
        if not isinstance(data, dict):
            raise ScenarioFormatError("(top level)", f"expected a JSON object, got {type(data).__name__}")
        _check_keys(data, TOP_LEVEL_KEYS, "(top level)")
        for key in REQUIRED_KEYS:
            if key not in data:
                raise ScenarioFormatError(key, "missing required key")
        dt = _positive(data.get("dt", DEFAULTS["dt"]), "dt")
        horizon = data.get("horizon", DEFAULTS["horizon"])
        if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
            raise ScenarioFormatError("horizon", f"expected a positive integer, got {json.dumps(horizon)}")
        radii = {key: _positive(data.get(key, DEFAULTS[key]), key) for key in ("barrier_radius", "collision_radius")}
        start = _point(data["start"], "start")
        goal = _point(data["goal"], "goal")
        if not isinstance(data["obstacles"], list):
            raise ScenarioFormatError("obstacles", "expected a list")
        obstacles = [_obstacle(entry, i, dt, horizon) for i, entry in enumerate(data["obstacles"])]
        label = data.get("name", name)
        if not isinstance(label, str) or not label:
            raise ScenarioFormatError("name", f"expected a non-empty string, got {json.dumps(label)}")
        return Scenario(
            name=label,
            start=start,
            goal=goal,
            obstacles=np.stack(obstacles) if obstacles else np.zeros((0, 2, horizon + 1)),
            dt=dt,
            horizon=horizon,
            metadata={"suite": "file", "source": None if path is None else str(path)},
            **radii,
        )
    except ScenarioFormatError as err:
        if path is not None and err.path is None:
            raise ScenarioFormatError(err.field, err.message, path) from None
        raise


def _reject_constant(token: str):
    raise ValueError(f"{token} is not allowed (numbers must be finite)")


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate one scenario file.

    Raises:
        ScenarioFormatError: the file is missing, not JSON, or breaks the schema.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise ScenarioFormatError("(file)", f"cannot read: {err.strerror or err}", path) from None
    try:
        data = json.loads(text, parse_constant=_reject_constant)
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
    return {
        "name": scenario.name,
        "dt": float(scenario.dt),
        "horizon": int(scenario.horizon),
        "start": [float(v) for v in scenario.start],
        "goal": [float(v) for v in scenario.goal],
        "barrier_radius": float(scenario.barrier_radius),
        "collision_radius": float(scenario.collision_radius),
        "obstacles": obstacles,
    }


def save_scenario(scenario: Scenario, path: str | Path) -> None:
    """Write ``scenario`` so that :func:`load_scenario` reads it back exactly (known
    obstacles, reference states and metadata are not stored)."""
    Path(path).write_text(json.dumps(scenario_to_dict(scenario), indent=1) + "\n", encoding="utf-8")
