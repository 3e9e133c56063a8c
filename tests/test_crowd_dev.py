"""The crowd-dev suite: dense windows of the training files, built by the UCY selection rules."""

from __future__ import annotations

import numpy as np
import pytest

from cobl.scenarios.crowd_dev import FILES, MIN_STRAIGHT_COLLISIONS, WINDOWS_PER_FILE, crowd_dev_scenarios
from cobl.scenarios.ucy import COLLISION_RADIUS, MIN_GOAL_CLEARANCE, MIN_START_CLEARANCE

pytestmark = pytest.mark.data


@pytest.fixture(scope="module")
def scenarios():
    import os

    if not os.environ.get("COBL_DATA_DIR"):
        pytest.skip("COBL_DATA_DIR is not set")
    return crowd_dev_scenarios()


def test_never_uses_the_held_out_file(scenarios):
    assert "students003.txt" not in FILES
    assert {s.metadata["file"] for s in scenarios} <= set(FILES)


def test_windows_are_crowded_feasible_and_hard(scenarios):
    windows: dict[tuple, list] = {}
    for s in scenarios:
        windows.setdefault((s.metadata["file"], s.metadata["column"]), []).append(s)
    assert len({s.name for s in scenarios}) == len(scenarios)
    per_file: dict[str, list[int]] = {}
    for (file, column), members in windows.items():
        per_file.setdefault(file, []).append(column)
        assert len(members) == 8
        obstacles = members[0].obstacles
        assert obstacles.shape == (8, 2, 81) and np.isfinite(obstacles).all()
        start_clear = np.linalg.norm(obstacles[:, :, :11], axis=1).min()  # start at the origin
        assert start_clear >= MIN_START_CLEARANCE
        hits = 0
        for s in members:
            assert 3.0 - 1e-9 <= np.linalg.norm(s.goal) <= 8.0 + 1e-9
            assert np.linalg.norm(obstacles[:, :, -11:] - s.goal[None, :, None], axis=1).min() >= MIN_GOAL_CLEARANCE
            line = s.goal[:, None] * np.linspace(0, 1, 81)[None]
            hits += np.linalg.norm(obstacles - line[None], axis=1).min() < COLLISION_RADIUS
        assert hits >= MIN_STRAIGHT_COLLISIONS
    for columns in per_file.values():
        assert len(columns) <= WINDOWS_PER_FILE
        assert min(np.diff(sorted(columns)), default=81) >= 80  # no two windows of a file overlap
