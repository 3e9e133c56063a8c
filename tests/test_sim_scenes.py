"""Scene generators: CrowdNav circle and square crossing, scenario files, recorded scenes."""

import json

import numpy as np
import pytest

from cobl.errors import ConfigError
from cobl.sim.scenes import CIRCLE_RADIUS, JITTER, circle_crossing, file_scene, make_scenes, square_crossing


@pytest.mark.parametrize("n", [5, 10, 20])
def test_circle_crossing(n):
    scene = circle_crossing(n, np.random.default_rng(3))
    np.testing.assert_allclose(scene.start, [0, -4])
    np.testing.assert_allclose(scene.goal, [0, 4])
    assert scene.num_people == n
    r = np.linalg.norm(scene.people_start, axis=1)
    assert np.all(np.abs(r - CIRCLE_RADIUS) <= JITTER * np.sqrt(2) + 1e-9)
    np.testing.assert_allclose(scene.people_goal, -scene.people_start)  # the antipode
    d = np.linalg.norm(scene.people_start[:, None] - scene.people_start[None], axis=-1) + np.eye(n) * 10
    assert d.min() >= 0.8
    assert np.min(np.linalg.norm(scene.people_start - scene.start, axis=1)) >= 0.8


def test_square_crossing_sides():
    scene = square_crossing(10, np.random.default_rng(1))
    assert np.all(np.abs(scene.people_start) <= 5.0) and np.all(np.abs(scene.people_goal) <= 5.0)
    assert np.all(np.sign(scene.people_start[:, 0]) != np.sign(scene.people_goal[:, 0]))


def test_generated_scenes_depend_only_on_seed_and_index():
    a = make_scenes("circle", 3, seed=7, people=5)
    b = make_scenes("circle", 3, seed=7, people=5)
    c = make_scenes("circle", 3, seed=8, people=5)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.people_start, y.people_start)
    assert not np.allclose(a[0].people_start, c[0].people_start)
    assert not np.allclose(a[0].people_start, a[1].people_start)


def test_file_scene_tracks_and_reactive_goals(tmp_path):
    path = tmp_path / "two.json"
    path.write_text(json.dumps({
        "horizon": 4, "start": [0, 0], "goal": [2, 0],
        "obstacles": [{"position": [1, 1], "velocity": [0, -1]},
                      {"trajectory": [None, [3, 3], [3, 2.9], [3, 2.8], None]}],
    }))
    scene = file_scene(path)
    assert scene.tracks.shape == (2, 2, 5)
    np.testing.assert_allclose(scene.people_start, [[1, 1], [3, 3]])
    np.testing.assert_allclose(scene.people_goal, [[1, 0.6], [3, 2.8]])  # last points
    np.testing.assert_allclose(scene.people_speed, [1.0, 1.0])


def test_file_scene_errors(tmp_path):
    path = tmp_path / "slow.json"
    path.write_text(json.dumps({"dt": 0.4, "horizon": 2, "start": [0, 0], "goal": [1, 0], "obstacles": []}))
    with pytest.raises(ConfigError, match="dt"):
        file_scene(path)
    empty = tmp_path / "empty.json"
    empty.write_text(json.dumps({"horizon": 1, "start": [0, 0], "goal": [1, 0], "obstacles": [{"trajectory": [None, None]}]}))
    with pytest.raises(ConfigError, match="no point"):
        file_scene(empty)
    with pytest.raises(ConfigError, match="--scene"):
        make_scenes("triangle", 1)


@pytest.mark.data
def test_ucy_and_replay_scenes(data_dir):
    ucy = make_scenes("ucy", 9, data_dir=data_dir)
    assert [s.name for s in ucy[:8]] == [f"ucy/goal{k}" for k in range(8)] and ucy[8].name == "ucy/goal0"
    assert ucy[0].tracks.shape[0] >= 8 and ucy[0].tracks.shape[-1] == 202  # 20 s timeout + 2 columns
    np.testing.assert_allclose(ucy[0].start, 0.0)
    replay = make_scenes("replay", 3, seed=0, data_dir=data_dir)
    assert len({s.name for s in replay}) == 3
    for s in replay:
        assert np.linalg.norm(s.goal - s.start) >= 4.0
        near = np.linalg.norm(s.tracks[:, :, :11] - s.start[None, :, None], axis=1)
        assert np.nanmin(near) >= 1.0  # nobody at the start during the first second
        assert s.tracks.shape[0] == s.people_start.shape[0]
    again = make_scenes("replay", 3, seed=0, data_dir=data_dir)
    assert [s.name for s in again] == [s.name for s in replay]
