"""People models: replay, ORCA (pyrvo) and social force (pysocialforce)."""

import logging
import os

import numpy as np
import pytest

from cobl.errors import ConfigError
from cobl.sim.people import ORCAPeople, ReplayPeople, SocialForcePeople, make_people, preferred_velocity
from cobl.sim.records import RobotState
from cobl.sim.scenes import circle_crossing


def _robot(position=(0.0, 0.0), velocity=(0.0, 0.0)):
    return RobotState(np.asarray(position, float), np.asarray(velocity, float), 0.3, np.zeros(2))


def test_replay_positions_velocities_and_future():
    tracks = np.full((1, 2, 4), np.nan)
    tracks[0, :, 1:] = [[0.0, 0.1, 0.3], [0.0, 0.0, 0.0]]  # appears at tick 1
    people = ReplayPeople(tracks, 0.1)
    assert np.all(np.isnan(people.positions))
    positions, velocities = people.step(0.1, _robot())
    np.testing.assert_allclose(positions, [[0.0, 0.0]])
    np.testing.assert_allclose(velocities, [[1.0, 0.0]])  # forward difference at its first point
    _, velocities = people.step(0.1, _robot())
    np.testing.assert_allclose(velocities, [[1.0, 0.0]])  # backward difference (0.1 − 0) / 0.1
    future = people.future(3)
    np.testing.assert_allclose(future[0, 0, :2], [0.1, 0.3])
    assert np.all(np.isnan(future[0, :, 2:]))  # the recording ends
    people.step(0.1, _robot())
    people.step(0.1, _robot())
    assert np.all(np.isnan(people.positions))  # gone after its last point


def test_preferred_velocity_slows_within_one_second_of_the_goal():
    v = preferred_velocity(np.zeros((2, 2)), np.array([[3.0, 4.0], [0.3, 0.4]]), np.ones(2))
    np.testing.assert_allclose(v, [[0.6, 0.8], [0.3, 0.4]])


ROBOT = (0.0, 0.1)  # standing just off the person's line (an exact head-on pair is symmetric)


def _walk(model_cls, visible, steps=80):
    # one person walks +x from (-3, 0) to (3, 0); the robot stands in its way
    people = model_cls(np.array([[-3.0, 0.0]]), np.array([[3.0, 0.0]]), np.ones(1), 0.1, visible=visible)
    path = [people.positions[0]]
    for _ in range(steps):
        positions, _ = people.step(0.1, _robot(ROBOT))
        path.append(positions[0])
    return np.asarray(path)


@pytest.mark.parametrize("model_cls, margin", [(ORCAPeople, 0.6), (SocialForcePeople, 0.35)])
def test_reactive_people_avoid_a_visible_robot_and_walk_through_an_invisible_one(model_cls, margin):
    visible, invisible = _walk(model_cls, True), _walk(model_cls, False)
    closest_visible = np.min(np.linalg.norm(visible - ROBOT, axis=1))
    closest_invisible = np.min(np.linalg.norm(invisible - ROBOT, axis=1))
    assert closest_invisible == pytest.approx(0.1, abs=1e-3)  # straight along its line, 0.1 m from the robot
    # ORCA keeps the 0.62 m of both radii; social force's soft repulsion lets it closer
    assert closest_visible > margin
    assert np.max(np.abs(visible[:, 1])) > 0.2  # the same person's path bends around the robot


def test_orca_people_reach_their_goals_and_stop():
    scene = circle_crossing(5, np.random.default_rng(0))
    people = make_people("orca", scene, 0.1, invisible=True)
    for _ in range(200):
        positions, velocities = people.step(0.1, _robot((10.0, 10.0)))
    np.testing.assert_allclose(positions, scene.people_goal, atol=0.05)
    assert np.max(np.linalg.norm(velocities, axis=1)) < 0.05


def test_pysocialforce_import_leaves_logging_and_cwd_alone(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    level = logging.getLogger().level
    SocialForcePeople(np.zeros((1, 2)), np.ones((1, 2)), np.ones(1), 0.1, visible=False)
    assert logging.getLogger().level == level
    assert not os.path.exists(tmp_path / "file.log")


def test_make_people_errors():
    scene = circle_crossing(2, np.random.default_rng(0))
    with pytest.raises(ConfigError, match="replay needs recorded people"):
        make_people("replay", scene, 0.1)
    without_goals = type(scene)(**{**scene.__dict__, "people_goal": None})
    with pytest.raises(ConfigError, match="no goals"):
        make_people("orca", without_goals, 0.1)
    nan_goal = type(scene)(**{**scene.__dict__, "people_goal": np.array([[1.0, 1.0], [np.nan, np.nan]])})
    with pytest.raises(ConfigError, match=r"people \[1\]"):
        make_people("sf", nan_goal, 0.1)
    with pytest.raises(ConfigError, match="--humans"):
        make_people("boids", scene, 0.1)


def test_separate_moves_people_within_half_a_centimetre_by_one_centimetre_steps():
    from cobl.sim.people import SEPARATION, separate

    # the 2nd and 3rd sit on the 1st, the 4th 4 mm from it: each steps +1 cm until 5 mm clear
    starts = np.array([[2.0, 0.0], [2.0, 0.0], [2.0, 0.0], [2.004, 0.0], [2.006, 1.0], [5.0, 5.0]])
    expected = [[2.0, 0.0], [2.01, 0.0], [2.02, 0.0], [2.034, 0.0], [2.006, 1.0], [5.0, 5.0]]
    np.testing.assert_allclose(separate(starts), expected)
    assert SEPARATION == 0.01
    assert separate(np.zeros((0, 2))).shape == (0, 2)


@pytest.mark.parametrize("model_cls", [SocialForcePeople, ORCAPeople])
@pytest.mark.parametrize("visible", [True, False])
def test_people_starting_at_the_same_point_stay_finite_and_part(model_cls, visible):
    """Two people at (2, 0), both walking to (−2, 0): pysocialforce used to return NaN for both
    after one tick (so they vanished) and ORCA moved them as one; now both stay finite and
    push apart to more than 0.1 m within 3 s."""
    people = model_cls([[2.0, 0.0], [2.0, 0.0]], [[-2.0, 0.0], [-2.0, 0.0]], [1.0, 1.0], 0.1, visible=visible)
    robot = RobotState(np.array([0.0, -4.0]), np.zeros(2), 0.3, np.array([0.0, 4.0]))
    for _ in range(30):
        positions, velocities = people.step(0.1, robot)
        assert np.all(np.isfinite(positions)) and np.all(np.isfinite(velocities))
    assert np.linalg.norm(positions[0] - positions[1]) > 0.1
