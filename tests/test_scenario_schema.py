"""The shipped JSON Schema of scenario files is the validator's: built from the same limits,
written to the package by ``python -m cobl.scenarios.io``, and agreeing with
:func:`cobl.scenarios.io.scenario_from_dict` on valid and mutated files."""

from __future__ import annotations

import json

import jsonschema
from hypothesis import given, settings
from hypothesis import strategies as st

from cobl.scenarios import ScenarioFormatError
from cobl.scenarios.io import SCHEMA_FILE, scenario_from_dict, scenario_schema, schema_text
from test_scenario_fuzz import VALUES, _valid, mutated_scenarios

VALIDATOR = jsonschema.Draft202012Validator(scenario_schema())
# What a JSON Schema cannot say, and the validator checks (scenario_schema's docstring).
BEYOND_THE_SCHEMA = ("points, got", "speed", "leaves the", "the two ends are the same point", "has zero area", "map: ")


def test_the_shipped_schema_file_is_the_generated_one():
    assert SCHEMA_FILE.read_text(encoding="utf-8") == schema_text(), "rewrite it: python -m cobl.scenarios.io"
    jsonschema.Draft202012Validator.check_schema(scenario_schema())


def test_the_documented_example_and_the_minimal_file_are_valid_to_both():
    for data in (_valid(), {"start": [0, 0], "goal": [1, 0], "obstacles": []}):
        VALIDATOR.validate(data)
        scenario_from_dict(data)


def _agree(data) -> None:
    try:
        json.dumps(data, allow_nan=False)
    except ValueError:  # NaN / inf: not JSON, refused by the reader before either check
        return
    schema_ok = VALIDATOR.is_valid(data)
    try:
        scenario_from_dict(data)
        loader_ok, message = True, ""
    except ScenarioFormatError as error:
        loader_ok, message = False, str(error)
    if loader_ok:
        assert schema_ok, f"the validator accepts what the schema refuses: {data}"
    elif schema_ok:
        assert any(m in message for m in BEYOND_THE_SCHEMA), f"the schema accepts {data}, the validator: {message}"


@settings(max_examples=300, deadline=None, derandomize=True, database=None)
@given(data=mutated_scenarios())
def test_schema_and_validator_agree_on_mutated_scenarios(data):
    _agree(data)


@settings(max_examples=200, deadline=None, derandomize=True, database=None)
@given(data=st.dictionaries(st.sampled_from(("name", "dt", "horizon", "start", "goal", "barrier_radius",
                                              "collision_radius", "obstacles")), VALUES))
def test_schema_and_validator_agree_on_random_objects(data):
    _agree(data)
