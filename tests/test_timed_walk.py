"""The walk through space and time (:mod:`cobl.geometry.timed_walk`): straight and at full speed
with nobody about, clear of a person standing in the way and of one crossing a door, never
through a wall, no faster than its near speed beside someone, the second clearance where the
first is impossible, and none where none is."""

from __future__ import annotations

import numpy as np
import pytest

from cobl.geometry import StaticGeometry
from cobl.geometry.timed_walk import timed_walk

T = 80
DT = 0.1
# a wall at x = 0 with a door 1.2 m wide at y in [-0.6, 0.6], 10 m up and down
DOOR = StaticGeometry.build(walls=[[[0.0, -10.0], [0.0, -0.6]], [[0.0, 0.6], [0.0, 10.0]]])


def _standing(*where, steps: int = T) -> np.ndarray:
    return np.repeat(np.asarray(where, float)[:, :, None], steps + 1, axis=2)  # [Q, 2, T+1]


def _gaps(points: np.ndarray, people: np.ndarray) -> np.ndarray:
    return np.linalg.norm(points[None] - people, axis=1)  # [Q, T+1]


def test_with_nobody_about_the_walk_goes_straight_at_full_speed_and_stands_at_the_goal():
    # 3 m at 1 m/s: 30 steps of 0.1 m (three cells of 1/30 m each), then standing
    people = np.full((1, 2, T + 1), np.nan)
    points = timed_walk([0.0, 0.0], [3.0, 0.0], people, DT, 1.0, (1.0,))
    assert points.shape == (2, T + 1)
    np.testing.assert_array_equal(points[:, 0], [0.0, 0.0])
    steps = np.linalg.norm(np.diff(points, axis=1), axis=0)
    assert steps.max() <= 0.1 + 1e-9
    np.testing.assert_allclose(points[:, 30], [3.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(points[:, 30:], np.array([[3.0], [0.0]]).repeat(T - 29, axis=1), atol=1e-9)
    assert np.abs(points[1]).max() < 0.05 + 1e-9  # on the line, to a cell


def test_the_walk_keeps_its_clearance_from_a_person_standing_in_the_way():
    people = _standing([1.5, 0.0])
    points = timed_walk([0.0, 0.0], [3.0, 0.0], people, DT, 1.0, (1.0,))
    assert _gaps(points, people).min() >= 1.0 - 1e-9
    assert np.linalg.norm(points[:, -1] - [3.0, 0.0]) < 0.05
    # round them: the tangents (2 · 1.12 m) and the arc between them (1.46 m), 3.70 m: 37 steps,
    # on the grid at most a fifth more
    assert np.linalg.norm(points[:, 45] - [3.0, 0.0]) < 0.05


def test_the_walk_waits_for_a_person_crossing_the_door_and_never_passes_through_the_wall():
    # a person walks through the door from the far side, (3, 0) to (-3, 0) at 1 m/s, against a
    # robot at (-2, 0) bound for (2, 0): the robot steps aside and lets them through
    people = np.stack([np.array([3.0, 0.0])[:, None] - np.array([1.0, 0.0])[:, None] * DT * np.arange(T + 1)])
    points = timed_walk([-2.0, 0.0], [2.0, 0.0], people, DT, 1.0, (1.0,), DOOR, 0.4)
    assert _gaps(points, people).min() >= 1.0 - 1e-9
    assert DOOR.distance_np(points.T).min() > 0.4
    crossed = np.flatnonzero(points[0] > 0)[0]
    assert people[0, 0, crossed] < -1.0  # through the door after the person has come out of it
    assert np.linalg.norm(points[:, -1] - [2.0, 0.0]) < 0.05


def test_near_someone_the_walk_goes_no_faster_than_its_near_speed_and_elsewhere_at_full_speed():
    # someone stands at (0, 1.2), beside the start; the robot goes 2 m/s from (0, 0) to (6, 0)
    # keeping 1 m from them, but at most 0.5 m/s where a step sets off within 1 m + 0.5 m of them
    people = _standing([0.0, 1.2])
    points = timed_walk([0.0, 0.0], [6.0, 0.0], people, DT, 2.0, (1.0,), near_speed=0.5, near_band=0.5)
    steps = np.linalg.norm(np.diff(points, axis=1), axis=0)  # [T] m
    near = _gaps(points, people)[0, :-1] < 1.5 - 1e-9  # the steps that set off within the band
    assert near.any() and (~near & (steps > 0)).any()
    assert steps[near].max() <= 0.05 + 1e-9
    assert steps.max() > 0.15  # full speed (on the grid) away from them
    assert _gaps(points, people).min() >= 1.0 - 1e-9
    assert np.linalg.norm(points[:, -1] - [6.0, 0.0]) < 0.05
    # without the band it passes them faster: it arrives sooner
    fast = timed_walk([0.0, 0.0], [6.0, 0.0], people, DT, 2.0, (1.0,))
    arrived = lambda p: np.flatnonzero(np.linalg.norm(p - [[6.0], [0.0]], axis=0) < 0.05)[0]  # noqa: E731
    assert arrived(fast) < arrived(points)
    # slow for the first 0.3 s only: three slow steps, then full speed beside them too
    early = timed_walk([0.0, 0.0], [6.0, 0.0], people, DT, 2.0, (1.0,), near_speed=0.5, near_band=0.5, near_time=0.3)
    steps = np.linalg.norm(np.diff(early, axis=1), axis=0)
    near = _gaps(early, people)[0, :-1] < 1.5 - 1e-9
    assert steps[:3].max() <= 0.05 + 1e-9 and steps[3:][near[3:]].max() > 0.15
    assert _gaps(early, people).min() >= 1.0 - 1e-9 and arrived(early) < arrived(points)


def test_the_walk_keeps_the_second_clearance_where_the_first_cannot_be_kept():
    # someone stands 0.7 m from the start for the whole horizon: the first step (0.2 m) ends at
    # most 0.9 m from them, so 1 m cannot be kept; 0.75 m is kept from the first step on
    people = _standing([0.7, 0.0])
    assert timed_walk([0.0, 0.0], [-3.0, 0.0], people, DT, 2.0, (1.0,)) is None
    points = timed_walk([0.0, 0.0], [-3.0, 0.0], people, DT, 2.0, (1.0, 0.75))
    assert _gaps(points, people)[:, 1:].min() >= 0.75 - 1e-9
    assert np.linalg.norm(points[:, -1] - [-3.0, 0.0]) < 0.05


def test_the_walk_ends_where_the_route_length_is_least_when_the_goal_cannot_be_reached():
    # the goal is 5 m away and the robot walks 0.5 m/s for 8 s: it ends 1 m short, on the line
    points = timed_walk([0.0, 0.0], [5.0, 0.0], np.full((0, 2, T + 1), 0.0), DT, 0.5, (1.0,))
    np.testing.assert_allclose(points[:, -1], [4.0, 0.0], atol=0.03)


def test_a_walk_needs_a_speed_and_a_step():
    with pytest.raises(ValueError, match="speed > 0"):
        timed_walk([0.0, 0.0], [1.0, 0.0], np.zeros((0, 2, T + 1)), DT, 0.0, (1.0,))
    with pytest.raises(ValueError, match="one step"):
        timed_walk([0.0, 0.0], [1.0, 0.0], np.zeros((0, 2, 1)), DT, 1.0, (1.0,))
