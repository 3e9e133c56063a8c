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


def test_detours_run_from_start_to_goal_through_both_sides():
    from cobl.scenarios.crowd_dev import DETOUR_OFFSETS, DETOUR_TIMINGS, detour_paths

    paths = detour_paths(np.array([1.0, 1.0]), np.array([5.0, 1.0]))
    assert paths.shape == (len(DETOUR_OFFSETS) * len(DETOUR_TIMINGS), 2, 81)
    np.testing.assert_allclose(paths[:, :, 0], np.broadcast_to([1.0, 1.0], (68, 2)))
    np.testing.assert_allclose(paths[:, :, -1], np.broadcast_to([5.0, 1.0], (68, 2)))
    # a quadratic Bézier's apex lies halfway to its control point: offsets ±4 m reach y = 1 ± 2 m
    np.testing.assert_allclose([paths[:, 1].min(), paths[:, 1].max()], [-1.0, 3.0])


def test_blocked_fraction_counts_the_detours_that_meet_someone():
    from cobl.scenarios.crowd_dev import blocked_fraction
    from cobl.types import Scenario

    def scene(obstacle_xy):
        obstacles = np.repeat(np.asarray(obstacle_xy, dtype=float)[:, None], 81, axis=1)[None]
        return Scenario("b", np.zeros(2), np.array([6.0, 0.0]), obstacles, collision_radius=0.7)

    assert blocked_fraction(scene([50.0, 50.0])) == 0.0  # nobody near
    assert blocked_fraction(scene([0.0, 0.0])) == 1.0  # standing on the start
    # standing on the straight line: only the detours that bend more than 0.7 m at x = 3 miss it
    from cobl.scenarios.crowd_dev import DETOUR_OFFSETS

    expected = np.mean(np.abs(DETOUR_OFFSETS) / 2 < 0.7)  # apex offset is half the control offset
    assert blocked_fraction(scene([3.0, 0.0])) == pytest.approx(expected)


def test_the_dense_suite_keeps_only_blocked_scenes_of_the_training_files(data_dir):
    from cobl.scenarios.crowd_dev import DENSE_FRACTION, DENSE_SUITE, blocked_fraction, dense_crowd_dev_scenarios

    scenes = dense_crowd_dev_scenarios(data_dir)
    assert len(scenes) >= 40
    assert {s.metadata["file"] for s in scenes} <= set(FILES)
    assert all(s.name.startswith(DENSE_SUITE + "/") and blocked_fraction(s) >= DENSE_FRACTION for s in scenes)
    assert len({s.name for s in scenes}) == len(scenes)
