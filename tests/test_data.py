"""ETH/UCY parsing, resampling, windowing and the window cache, on tiny hand-made files."""

import numpy as np
import pytest

from cobl.data import cache
from cobl.data.eth_ucy import DataFormatError, load_scene, read_tracks, resample_track, scene_velocities
from cobl.data.paths import DataNotFoundError, resolve_data_dir
from cobl.data.synthetic import synthetic_states
from cobl.data.windows import make_windows, rotate


def write(tmp_path, name, rows):
    path = tmp_path / name
    path.write_text("".join(f"{r}\n" for r in rows))
    return path


def test_read_tracks_sorts_and_splits_on_gaps(tmp_path):
    # ped 1 at frames 0, 10, 20 then a gap to 50, 60; ped 2 at 10, 20 (rows out of order)
    path = write(tmp_path, "a.txt", ["10 2 5 5", "0 1 0 0", "20 1 2 0", "10 1 1 0", "50 1 5 0", "60 1 6 0", "20 2 6 5"])
    tracks = read_tracks(path)
    assert [(t.ped_id, t.frames.tolist()) for t in tracks] == [(1, [0, 10, 20]), (1, [50, 60]), (2, [10, 20])]
    np.testing.assert_allclose(tracks[0].times, [0.0, 0.4, 0.8])


@pytest.mark.parametrize(
    "rows, line, fragment",
    [
        (["0 1 0 0", "10 1 1"], 2, "expected 4 columns"),
        (["0 1 0 0", "10 1 x 0"], 2, "x is not a number"),
        (["0 1 0 0", "10 1 1 0", "10 1 2 0"], 3, "duplicate frame 10 for pedestrian 1"),
        (["0 1 0 0", "15 1 1 0"], 2, "multiples of 10"),
        (["0 1.5 0 0"], 1, "ped id is not an integer"),
    ],
)
def test_parser_errors_name_file_and_line(tmp_path, rows, line, fragment):
    path = write(tmp_path, "bad.txt", rows)
    with pytest.raises(DataFormatError) as info:
        read_tracks(path)
    assert str(info.value).startswith(f"{path}:{line}:")
    assert fragment in str(info.value)
    assert info.value.line == line


def test_resample_interpolates_inside_the_track_only(tmp_path):
    path = write(tmp_path, "a.txt", ["0 1 0 0", "10 1 0.4 0.8", "20 1 1.2 0.8"])
    times, xy = resample_track(read_tracks(path)[0], dt=0.1, method="linear")
    np.testing.assert_allclose(times, np.arange(9) * 0.1)
    # 0 -> 0.4 over 0.4 s is 1 m/s in x; then 0.4 -> 1.2 is 2 m/s
    np.testing.assert_allclose(xy[:, 0], [0, 0.1, 0.2, 0.3, 0.4, 0.6, 0.8, 1.0, 1.2], atol=1e-12)
    np.testing.assert_allclose(xy[:, 1], [0, 0.2, 0.4, 0.6, 0.8, 0.8, 0.8, 0.8, 0.8], atol=1e-12)


def test_cubic_resampling_reproduces_a_cubic_and_stays_inside(tmp_path):
    t = np.arange(6) * 0.4
    rows = [f"{10 * k} 1 {t[k] ** 3} {2 * t[k]}" for k in range(6)]
    times, xy = resample_track(read_tracks(write(tmp_path, "a.txt", rows))[0], dt=0.1)
    np.testing.assert_allclose(times, np.arange(21) * 0.1)  # 0 .. 2.0 s, no extrapolation
    np.testing.assert_allclose(xy[:, 0], times**3, atol=1e-12)  # not-a-knot splines are exact on cubics
    np.testing.assert_allclose(xy[:, 1], 2 * times, atol=1e-12)
    with pytest.raises(ValueError, match="interpolation"):
        resample_track(read_tracks(write(tmp_path, "a.txt", rows))[0], method="quadratic")


def test_scene_grid_gaps_and_velocities(tmp_path):
    path = write(tmp_path, "a.txt", ["0 1 0 0", "10 1 0.4 0", "30 1 1.2 0", "40 1 1.6 0", "10 2 0 1", "20 2 0 2"])
    scene = load_scene(path, dt=0.1)
    assert scene.positions.shape == (3, 2, 17)  # 0 .. 1.6 s
    assert scene.t0 == 0.0
    present = scene.present
    assert present[0, :5].all() and not present[0, 5:].any()  # first track of ped 1: 0-0.4 s
    assert not present[1, :12].any() and present[1, 12:].all()  # second track: 1.2-1.6 s
    assert present[2, 4:9].all() and not present[2, :4].any()
    vel = scene_velocities(scene)
    np.testing.assert_allclose(vel[0, 0, :4], 1.0)
    np.testing.assert_allclose(vel[2, 1, 4:8], 2.5)
    assert np.isnan(vel[0, 0, 4])


def test_windows_translate_and_need_full_presence(tmp_path):
    # one pedestrian walking 1 m/s along x for 1.2 s (frames 0..30), another from 0.4 s on
    path = write(tmp_path, "a.txt", ["0 1 3 4", "10 1 3.4 4", "20 1 3.8 4", "30 1 4.2 4", "10 2 0 0", "20 2 0 0.4", "30 2 0 0.8"])
    windows = make_windows(load_scene(path, dt=0.1), horizon=4, stride=2)
    # ped 1 present in columns 0..12: starts 0,2,4,6,8; ped 2 in columns 4..12: starts 4,6,8
    assert len(windows) == 8
    assert windows.row.tolist() == [0, 0, 0, 0, 0, 1, 1, 1]
    assert windows.start_col.tolist() == [0, 2, 4, 6, 8, 4, 6, 8]
    np.testing.assert_allclose(windows.states[:, :, 0], 0.0)
    np.testing.assert_allclose(windows.states[0, 0], [0, 0.1, 0.2, 0.3, 0.4], atol=1e-12)
    np.testing.assert_allclose(windows.origin[0], [3, 4])
    np.testing.assert_allclose(windows.controls[5, 1], 1.0)
    positions, velocities = windows.neighbours(2)  # ped 1 from column 4: ped 2 present throughout
    assert positions.shape == (1, 2, 5) and velocities.shape == (1, 2, 4)
    np.testing.assert_allclose(positions[0, :, 0], [0 - 3.4, 0 - 4])
    np.testing.assert_allclose(velocities[0, 1], 1.0)


def test_rotation_keeps_the_origin_and_speeds():
    states = synthetic_states(5, horizon=10, seed=1)
    rotated = rotate(states, np.full(5, np.pi / 2))
    np.testing.assert_allclose(rotated[:, 0], -states[:, 1], atol=1e-12)
    np.testing.assert_allclose(rotated[:, 1], states[:, 0], atol=1e-12)


def test_synthetic_trajectories_walk_like_people():
    states = synthetic_states(2000, seed=0)
    assert states.shape == (2000, 2, 81)
    speed = np.linalg.norm(np.diff(states, axis=-1) / 0.1, axis=1)
    assert 0.9 < speed.mean() < 1.4
    assert speed.max() < 3.5


def test_cache_hits_and_invalidates_on_change(tmp_path, monkeypatch):
    monkeypatch.setenv("COBL_CACHE_DIR", str(tmp_path / "cache"))
    data = tmp_path / "data"
    data.mkdir()
    rows = [f"{10 * k} 1 {0.4 * k} 0" for k in range(10)]
    write(data, "students001.txt", rows)
    first = cache.cached_windows(data, ("students001.txt",), horizon=8, stride=4)
    assert len(first[0]) == 8 and len(list((tmp_path / "cache" / "windows").iterdir())) == 1
    again = cache.cached_windows(data, ("students001.txt",), horizon=8, stride=4)
    np.testing.assert_array_equal(first[0], again[0])
    write(data, "students001.txt", rows + ["100 1 4.0 0"])
    changed = cache.cached_windows(data, ("students001.txt",), horizon=8, stride=4)
    assert len(changed[0]) == 9  # 41 columns: starts 0, 4, …, 32
    assert changed[3] != first[3]
    assert len(list((tmp_path / "cache" / "windows").iterdir())) == 2


def test_data_dir_resolution(tmp_path, monkeypatch):
    monkeypatch.delenv("COBL_DATA_DIR", raising=False)
    monkeypatch.setenv("COBL_CACHE_DIR", str(tmp_path / "empty-cache"))
    with pytest.raises(DataNotFoundError, match="students003.txt"):
        resolve_data_dir()
    folder = tmp_path / "d"
    folder.mkdir()
    with pytest.raises(DataNotFoundError, match="holds none of the expected files"):
        resolve_data_dir(folder)
    write(folder, "biwi_eth.txt", ["0 1 0 0"])
    monkeypatch.setenv("COBL_DATA_DIR", str(folder))
    assert resolve_data_dir() == folder.resolve()
    with pytest.raises(DataNotFoundError, match="the --data-dir option"):
        resolve_data_dir(tmp_path / "missing")
