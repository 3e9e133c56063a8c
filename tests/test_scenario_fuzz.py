"""Property: any scenario file either loads into a valid Scenario or raises ScenarioFormatError.

Random JSON (nested values of every type, huge ints and floats, NaN literals and NaN-like
strings, missing and extra keys), mutations of a valid scenario, and raw bytes are written to a
file and read with the public loader, :func:`cobl.scenarios.load_scenario`.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cobl.scenarios import ScenarioFormatError, load_scenario
from cobl.scenarios.io import TOP_LEVEL_KEYS
from cobl.types import Scenario

SETTINGS = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

NUMBERS = st.one_of(
    st.floats(-20, 20),  # often still valid
    st.integers(),
    st.integers(min_value=-(10**400), max_value=10**400),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, -0.0, 1e-320, 1e308, -1e308, 10_001, 10**9, 0.001, 80, 0.1, 1.0, 10.0, 100.0]),
)
SCALARS = st.one_of(
    st.none(),
    st.booleans(),
    NUMBERS,
    st.text(max_size=8),
    st.sampled_from(["NaN", "Infinity", "-Infinity", "1e400", "nan", "", "\udcff"]),
)
VALUES = st.recursive(
    SCALARS,
    lambda children: st.one_of(
        st.lists(children, max_size=4),
        st.dictionaries(st.sampled_from(TOP_LEVEL_KEYS + ("trajectory", "position", "velocity", "x")), children, max_size=4),
    ),
    max_leaves=12,
)
POINTS = st.one_of(st.lists(NUMBERS, min_size=2, max_size=2), VALUES)


def _valid() -> dict:
    return {
        "name": "fuzz",
        "dt": 0.1,
        "horizon": 4,
        "start": [0.0, 0.0],
        "goal": [4.0, 0.0],
        "barrier_radius": 1.0,
        "collision_radius": 0.7,
        "obstacles": [
            {"trajectory": [[2.0, float(y)] for y in range(-2, 3)]},
            {"trajectory": [None, [1.0, 1.0], [1.0, 1.1], None, None]},
            {"position": [3.0, 3.0], "velocity": [0.0, -1.0]},
        ],
    }


def _containers(data, out):
    """Every (container, key) of a nested structure, depth first."""
    items = data.items() if isinstance(data, dict) else enumerate(data) if isinstance(data, list) else ()
    for key, value in list(items):
        out.append((data, key))
        _containers(value, out)
    return out


@st.composite
def mutated_scenarios(draw):
    """A valid scenario with 1-3 random edits: replace (often by a number, which may keep it
    valid), delete or add a value anywhere."""
    data = _valid()
    for _ in range(draw(st.integers(1, 3))):
        slots = _containers(data, [])
        container, key = draw(st.sampled_from(slots))
        action = draw(st.sampled_from(["number", "number", "number", "replace", "point", "delete", "add"]))
        if action == "number" and isinstance(container[key], (int, float)) and not isinstance(container[key], bool):
            container[key] = draw(NUMBERS)
        elif action == "delete":
            del container[key]
        elif action == "add" and isinstance(container, dict):
            container[draw(st.text(max_size=6))] = draw(VALUES)
        elif action == "add":
            container.append(draw(VALUES))
        elif action == "point":
            container[key] = draw(POINTS)
        else:
            container[key] = draw(VALUES)
    return data


def _dump(data) -> bytes:
    """JSON text, NaN/Infinity literals included (the loader rejects them)."""
    return json.dumps(data, allow_nan=True).encode("utf-8", "surrogatepass")


def _check(path, content: bytes) -> None:
    path.write_bytes(content)
    try:
        scenario = load_scenario(path)
    except ScenarioFormatError as err:
        assert str(path) in str(err)
        return
    assert isinstance(scenario, Scenario)
    assert np.all(np.isfinite(scenario.start)) and np.all(np.isfinite(scenario.goal))
    assert 1 <= scenario.horizon and math.isfinite(scenario.dt) and scenario.dt > 0
    assert scenario.obstacles.shape == (scenario.num_obstacles, 2, scenario.horizon + 1)
    present = scenario.obstacles[np.isfinite(scenario.obstacles)]
    assert np.all(np.abs(present) <= 1e4)
    assert scenario.name.isprintable()


@pytest.fixture(scope="module")
def fuzz_file(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz") / "scenario.json"


@SETTINGS
@given(data=st.one_of(VALUES, st.dictionaries(st.sampled_from(TOP_LEVEL_KEYS + ("speed",)), VALUES)))
def test_random_json_loads_or_raises_scenario_format_error(fuzz_file, data):
    _check(fuzz_file, _dump(data))


@SETTINGS
@given(data=mutated_scenarios())
def test_mutated_scenarios_load_or_raise_scenario_format_error(fuzz_file, data):
    _check(fuzz_file, _dump(data))


@SETTINGS
@given(content=st.one_of(st.binary(max_size=64), mutated_scenarios().map(_dump).flatmap(
    lambda text: st.integers(0, len(text)).map(lambda cut: text[:cut]))))
def test_random_bytes_and_truncated_files_load_or_raise_scenario_format_error(fuzz_file, content):
    _check(fuzz_file, content)
