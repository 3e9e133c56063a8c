"""Generated indoor scenes (corridor, doorway, room): seeded, at least 4 people, start and goal
free, and people who walk around the walls and furniture, not through them."""

from __future__ import annotations

import numpy as np
import pytest

from cobl.scenarios import SUITE_REGISTRY, get_suite
from cobl.scenarios.indoor import DOOR_WIDTH, DOOR_X, FURNITURE_CLEARANCE, indoor_scenarios

KINDS = ("corridor", "doorway", "room")


@pytest.mark.parametrize("kind", KINDS)
def test_suites_have_40_seeded_scenes_and_20_dev_scenes_of_other_seeds(kind):
    scenes = get_suite(kind)
    assert len(scenes) == 40 and len(get_suite(f"{kind}-dev")) == 20
    again = indoor_scenarios(kind, 40, seed=0)
    assert [s.name for s in scenes] == [s.name for s in again]
    np.testing.assert_array_equal(scenes[7].obstacles, again[7].obstacles)
    assert not set(s.name for s in scenes) & set(s.name for s in get_suite(f"{kind}-dev"))
    assert SUITE_REGISTRY[kind].default_episodes == 4


@pytest.mark.parametrize("kind", KINDS)
def test_scenes_have_people_and_free_starts_and_goals(kind):
    for scenario in indoor_scenarios(kind, 40, seed=0):
        assert 4 <= scenario.num_obstacles <= 6
        ends = np.stack([scenario.start, scenario.goal])
        assert scenario.static.distance_np(ends).min() > scenario.robot.radius + 0.1, scenario.name
        gap = np.linalg.norm(scenario.obstacles[:, :, 0] - scenario.start[None], axis=1).min()
        assert gap >= scenario.collision_radius


@pytest.mark.parametrize("kind", KINDS)
def test_people_never_walk_through_static_geometry(kind):
    for scenario in indoor_scenarios(kind, 40, seed=0):
        points = scenario.obstacles.transpose(0, 2, 1).reshape(-1, 2)  # [Q·(T+1), 2]
        clearance = scenario.static.distance_np(points).min()
        wanted = FURNITURE_CLEARANCE if kind == "room" else 0.0
        assert clearance > wanted - 1e-9 or kind == "doorway", (scenario.name, clearance)
        if kind == "doorway":  # walkers cross x = 4 only through the door
            door = scenario.static.part(type(scenario.static.parts[0])).ends[0, 1, 1] + DOOR_WIDTH / 2
            for person in scenario.obstacles:
                side = np.sign(person[0] - DOOR_X)
                crossing = np.flatnonzero(np.diff(side) != 0)
                for k in crossing:
                    assert abs(person[1, k] - door) < DOOR_WIDTH / 2, scenario.name
