"""The held-out crowd test suites (cobl.scenarios.crowd_test): students003 only, apart from the
UCY scene, built by the crowd-dev rules."""

from __future__ import annotations

import numpy as np
import pytest

from cobl.scenarios.crowd_dev import DENSE_FRACTION, MIN_STRAIGHT_COLLISIONS, blocked_fraction
from cobl.scenarios.ucy import COLLISION_RADIUS, load_scene_choice

pytestmark = pytest.mark.data


def test_the_test_scenes_are_held_out_windows_apart_from_the_ucy_scene(data_dir):
    from cobl.scenarios.crowd_test import crowd_test_scenarios

    scenes = crowd_test_scenarios(data_dir)
    assert len(scenes) == 104 and len({s.name for s in scenes}) == 104
    assert {s.metadata["file"] for s in scenes} == {"students003.txt"}
    columns = sorted({s.metadata["column"] for s in scenes})
    assert len(columns) == 13 and min(np.diff(columns)) >= 80
    assert all(abs(c - load_scene_choice().start_column) >= 80 for c in columns)
    for c in columns:
        members = [s for s in scenes if s.metadata["column"] == c]
        assert len(members) == 8 and all(s.name.startswith(f"crowd-test/students003@{c}/goal") for s in members)
        lines = [s.goal[:, None] * np.linspace(0, 1, 81)[None] for s in members]
        hits = sum(np.linalg.norm(members[0].obstacles - line[None], axis=1).min() < COLLISION_RADIUS for line in lines)
        assert hits >= MIN_STRAIGHT_COLLISIONS


def test_the_dense_test_scenes_are_blocked_held_out_scenes(data_dir):
    from cobl.scenarios import get_suite

    scenes = get_suite("crowd-dense-test-knowledge", data_dir, knowledge="init")
    assert len(scenes) == 30 and {s.metadata["file"] for s in scenes} == {"students003.txt"}
    assert all(s.name.startswith("crowd-dense-test/") and blocked_fraction(s) >= DENSE_FRACTION for s in scenes)
    assert all(s.metadata["known_index"] == 0 for s in scenes)
    assert all(abs(s.metadata["column"] - load_scene_choice().start_column) >= 80 for s in scenes)


def test_a_dense_scene_is_found_by_its_name(data_dir):
    from cobl.scenarios import get_suite, resolve_scenarios

    name = get_suite("crowd-dense-test-knowledge", data_dir)[3].name  # crowd-dense-test/students003@C/goalK
    assert [s.name for s in resolve_scenarios(name, data_dir)] == [name]
