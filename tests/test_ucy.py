"""The UCY scene and the human suite (need COBL_DATA_DIR with students003.txt)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from cobl.eval.metrics import episode_metrics
from cobl.planners.registry import make_planner
from cobl.scenarios import get_suite, knowledge_suite
from cobl.scenarios.human import MAX_DISPLACEMENT, MIN_DISPLACEMENT, human_scenarios
from cobl.scenarios.ucy import (
    DataChecksumError,
    UCYSceneChoice,
    load_scene_choice,
    select_ucy_scene,
    ucy_obstacle_trajectories,
    ucy_scenarios,
)

pytestmark = pytest.mark.data


@pytest.fixture
def ucy(data_dir):
    return ucy_scenarios(data_dir)


def test_eight_goal_scenarios_with_eight_pedestrians(ucy):
    assert [s.name for s in ucy] == [f"ucy/goal{k}" for k in range(8)]
    for k, s in enumerate(ucy):
        assert s.obstacles.shape == (8, 2, 81)
        assert np.all(np.isfinite(s.obstacles))  # the eight are present throughout
        np.testing.assert_array_equal(s.obstacles, ucy[0].obstacles)
        np.testing.assert_array_equal(s.start, [0.0, 0.0])
        assert (s.collision_radius, s.barrier_radius, s.dt, s.horizon) == (0.7, 1.0, 0.1, 80)
        assert s.metadata["suite"] == "ucy" and s.metadata["goal_index"] == k and s.metadata["episodes"] == 25
        distance = np.linalg.norm(s.goal)
        assert 3.0 <= distance <= 8.0
        angle = np.degrees(np.arctan2(s.goal[1], s.goal[0])) % 360.0
        assert angle == pytest.approx(45.0 * k, abs=1e-9)


def test_start_and_goals_are_free(ucy):
    obstacles = ucy[0].obstacles
    start_clearance = np.linalg.norm(obstacles[:, :, :11], axis=1).min()
    assert start_clearance >= 1.5
    for s in ucy:
        end = np.linalg.norm(obstacles[:, :, 70:] - s.goal[None, :, None], axis=1).min()
        assert end >= 1.0


def test_world_frame_is_recorded(data_dir, ucy):
    choice = load_scene_choice()
    world = ucy_obstacle_trajectories(data_dir, choice)
    np.testing.assert_allclose(world - np.asarray(choice.start)[None, :, None], ucy[0].obstacles)
    assert ucy[0].metadata["origin_world"] == list(choice.start)


def test_selection_rule_reproduces_committed_json(data_dir):
    recomputed = select_ucy_scene(data_dir)
    committed = load_scene_choice()
    assert recomputed.same_choice(committed), (recomputed.to_json(), committed.to_json())
    assert committed.file == "students003.txt" and len(committed.pedestrian_ids) == 8
    assert UCYSceneChoice.from_json(committed.to_json()).same_choice(committed)


def test_checksum_mismatch_is_a_clear_error(data_dir, tmp_path):
    copy = tmp_path / "students003.txt"
    shutil.copyfile(data_dir / "students003.txt", copy)
    with open(copy, "a", encoding="utf-8") as handle:
        handle.write("99990.0\t9999.0\t1.0\t1.0\n")  # still a valid file, but other bytes
    with pytest.raises(DataChecksumError, match="sha256") as info:
        ucy_scenarios(tmp_path)
    assert isinstance(info.value, ValueError) and str(copy) in str(info.value)


def test_knowledge_suite_levels(data_dir, ucy):
    suite = knowledge_suite(data_dir)
    assert list(suite) == ["full", "4s", "2s", "init"]
    np.testing.assert_array_equal(suite["full"][0].known_obstacles, ucy[0].obstacles)
    two = suite["2s"][0]
    np.testing.assert_array_equal(two.known_obstacles[:, :, :21], ucy[0].obstacles[:, :, :21])
    assert not np.allclose(two.known_obstacles[:, :, 21:], ucy[0].obstacles[:, :, 21:])
    np.testing.assert_array_equal(two.obstacles, ucy[0].obstacles)
    assert [s.name for s in get_suite("knowledge", data_dir, knowledge="init")] == [s.name for s in ucy]


def test_human_suite(data_dir):
    scenarios = human_scenarios(data_dir)
    assert len(scenarios) == 200
    ids = [s.metadata["pedestrian_id"] for s in scenarios]
    assert len(set(ids)) == 200 and ids == sorted(ids)
    for s in scenarios:
        ref = s.reference_states
        assert ref.shape == (2, 81) and np.all(np.isfinite(ref))
        np.testing.assert_array_equal(ref[:, 0], s.start)
        np.testing.assert_array_equal(ref[:, -1], s.goal)
        assert MIN_DISPLACEMENT <= np.linalg.norm(s.goal - s.start) <= MAX_DISPLACEMENT
        assert (s.collision_radius, s.barrier_radius) == (0.7, 1.0)
        assert s.num_obstacles > 0
        present = np.all(np.isfinite(s.obstacles), axis=1)
        assert present.any(axis=1).all()  # every obstacle is present at some step
        assert s.metadata["start_column"] % 5 == 0
    again = human_scenarios(data_dir)
    assert [s.name for s in again] == [s.name for s in scenarios]
    np.testing.assert_array_equal(again[7].reference_states, scenarios[7].reference_states)
    other = human_scenarios(data_dir, n=200, seed=1)
    assert [s.name for s in other] != [s.name for s in scenarios]
    with pytest.raises(ValueError, match="pedestrians"):
        human_scenarios(data_dir, n=10_000)


def test_human_planner_replays_exactly(data_dir):
    scenarios = human_scenarios(data_dir, n=5)
    planner = make_planner("human")
    for scenario, plan in zip(scenarios, planner.plan_many(scenarios, 1, 0)):
        m = episode_metrics(plan, scenario)
        assert m["goal_error"][0] == 0.0
        np.testing.assert_array_equal(plan.states[0], scenario.reference_states)
