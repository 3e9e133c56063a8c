"""Hostile or corrupt input: data files, scenario files and the data checksum of the
human suite fail with one clear user error (a CoblError naming file and line or field), never
with a traceback or by exhausting memory."""

from __future__ import annotations

import json
import os
import shutil
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from cobl.cli import main
from cobl.data.eth_ucy import MAX_LINE_BYTES, DataFormatError, read_tracks
from cobl.data.paths import DataUnreadableError, require_file
from cobl.errors import CoblError, ConfigError
from cobl.planners.base import MAX_SAMPLES
from cobl.planners.registry import make_planner
from cobl.scenarios import single_agent_scenario
from cobl.scenarios.human import human_scenarios
from cobl.scenarios.io import ScenarioFormatError, load_scenario
from cobl.scenarios.ucy import DataChecksumError

GOOD_ROWS = b"".join(b"%d\t1\t%.2f\t1.0\n" % (frame, 0.02 * frame) for frame in range(0, 400, 10))


# ---------------------------------------------------------------- data files
# (content, line of the error, message fragment)
BAD_DATA = [
    pytest.param(b"0 1 0 0\n1e20 1 0 0\n", 2, "frame id 1e20 is out of range (|id| <= 10000000)", id="frame-1e20"),
    pytest.param(b"0 123456789012 0 0\n", 1, "ped id 123456789012 is out of range", id="ped-huge"),
    pytest.param(b"0 1 1e308 0\n", 1, "x = 1e308 is out of range (|x| <= 10000 m)", id="x-1e308"),
    pytest.param(b"0 1 0 -20000\n", 1, "y = -20000 is out of range (|y| <= 10000 m)", id="y-far"),
    pytest.param(b"0 1 0 0\n10 1 1e400 0\n", 2, "x is not finite: '1e400'", id="x-overflows-to-inf"),
    pytest.param(b"0 1 0 nan\n", 1, "y is not finite", id="y-nan"),
    pytest.param(b"", 1, "no observations (the file is empty or blank)", id="empty"),
    pytest.param(b"\n  \n\t\n", 1, "no observations", id="blank"),
    pytest.param(b"\0" * 4_000_000, 1, "binary data (a NUL byte)", id="nul-bytes"),
    pytest.param(b"0 1 0 0\n" + b"7" * 3 * MAX_LINE_BYTES + b"\n", 2, f"line longer than {MAX_LINE_BYTES} bytes", id="long-line"),
    pytest.param(
        b"0 1 0 0\n0 2 0 0\n0 3 0 0\n0 4 0 0\n10000000 5 0 0\n", 5, "grid cells, more than 4000000", id="frames-far-apart"
    ),
    # the behaviour that was already right
    pytest.param(b"0 1 0 0\n10 1 1\n", 2, "expected 4 columns", id="columns"),
    pytest.param(b"0 1 0 0\n10 1 x 0\n", 2, "x is not a number", id="not-a-number"),
    pytest.param(b"0 1 0 0\n10 1 \xe9 0\n", 2, "x is not a number", id="latin-1"),
    pytest.param(b"0 1 0 0\n10 1 1 0\n10 1 2 0\n", 3, "duplicate frame 10 for pedestrian 1", id="duplicate"),
    pytest.param(b"0 1 0 0\n15 1 1 0\n", 2, "multiples of 10", id="frame-step"),
]


@pytest.mark.parametrize("content, line, fragment", BAD_DATA)
def test_reader_rejects_bad_data_at_its_line(tmp_path, content, line, fragment):
    path = tmp_path / "students001.txt"
    path.write_bytes(content)
    started = time.perf_counter()
    with pytest.raises(DataFormatError) as info:
        read_tracks(path)
    assert time.perf_counter() - started < 2.0  # fails fast, never reads a huge line whole
    assert str(info.value).startswith(f"{path}:{line}: ") and fragment in str(info.value)
    assert isinstance(info.value, CoblError)


@pytest.mark.parametrize("content, line, fragment", BAD_DATA)
def test_data_check_reports_bad_data_and_exits_1(tmp_path, capsys, content, line, fragment):
    (tmp_path / "students001.txt").write_bytes(GOOD_ROWS)
    (tmp_path / "biwi_eth.txt").write_bytes(content)
    assert main(["data", "check", "--data-dir", str(tmp_path)]) == 1
    out, err = capsys.readouterr()
    assert f"{tmp_path / 'biwi_eth.txt'}:{line}: " in err and fragment in err
    assert "Traceback" not in err
    assert any(row.startswith("biwi_eth.txt") and "MALFORMED" in row for row in out.splitlines())
    assert any(row.startswith("students001.txt") and row.split()[1:3] == ["1", "1"] for row in out.splitlines())


def _deny_reading(monkeypatch, name: str) -> None:
    """Make ``Path.open`` and ``os.open`` (:mod:`cobl.files`) fail for files called ``name``
    (chmod 000 does not stop root)."""
    original, original_os = Path.open, os.open

    def fake_open(self, *args, **kwargs):
        if self.name == name:
            raise PermissionError(13, "Permission denied", str(self))
        return original(self, *args, **kwargs)

    def fake_os_open(path, *args, **kwargs):
        if Path(path).name == name:
            raise PermissionError(13, "Permission denied", str(path))
        return original_os(path, *args, **kwargs)

    monkeypatch.setattr(Path, "open", fake_open)
    monkeypatch.setattr(os, "open", fake_os_open)


@pytest.mark.parametrize("how", ["chmod", "monkeypatch"])
def test_unreadable_file_is_reported_per_file(tmp_path, capsys, monkeypatch, how):
    (tmp_path / "students001.txt").write_bytes(GOOD_ROWS)
    locked = tmp_path / "biwi_eth.txt"
    locked.write_bytes(GOOD_ROWS)
    if how == "chmod":
        locked.chmod(0)
        if os.access(locked, os.R_OK):  # root reads anyway
            locked.chmod(0o644)
            pytest.skip("chmod 000 does not prevent reading here (running as root)")
    else:
        _deny_reading(monkeypatch, "biwi_eth.txt")
    try:
        assert main(["data", "check", "--data-dir", str(tmp_path)]) == 1
        out, err = capsys.readouterr()
        assert any(row.startswith("biwi_eth.txt") and "UNREADABLE" in row for row in out.splitlines())
        assert f"{locked}: cannot read: Permission denied" in err and "Traceback" not in err
        assert "1 malformed or unreadable file(s)" in err
        with pytest.raises(DataUnreadableError, match="cannot read: Permission denied") as info:
            require_file(tmp_path, "biwi_eth.txt")
        assert isinstance(info.value, CoblError) and isinstance(info.value, OSError)
    finally:
        locked.chmod(0o644)


def test_data_check_without_files_still_exits_2(tmp_path, capsys):
    assert main(["data", "check", "--data-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "cobl: error: ETH/UCY data not found" in err and "Traceback" not in err


# ---------------------------------------------------------------- scenario files
def _scenario(**changes) -> dict:
    data = {"start": [0.0, 0.0], "goal": [5.0, 0.0], "obstacles": [{"position": [2.0, 1.0], "velocity": [0.0, -0.5]}]}
    data.update(changes)
    return data


def _cv(position, velocity=(0.0, 0.0)) -> dict:
    return {"position": list(position), "velocity": list(velocity)}


def _text(data) -> bytes:
    return json.dumps(data).encode()


# (file content, field, message fragment)
BAD_SCENARIOS = [
    pytest.param(b'{"start": [0, 0], "goal": [5, 0], "obstacles": [], "dt": 1' + b"0" * 400 + b"}",
                 "dt", "must be at most 10 s, got 1000000", id="400-digit-int"),
    pytest.param(b'{"start": [1' + b"0" * 400 + b', 0], "goal": [5, 0], "obstacles": []}',
                 "start[0]", "must be within ±10000 m", id="400-digit-coordinate"),
    pytest.param(b'{"start": [0, 0], "goal": [5, 0], "obstacles": [], "dt": 1' + b"0" * 5000 + b"}",
                 "(file)", "not valid JSON", id="5000-digit-int"),
    pytest.param(b"[" * 100_000 + b"]" * 100_000, "(file)", "not valid JSON: nested too deeply", id="nested-100000"),
    pytest.param(b'{"start": ' + b"[" * 100_000 + b"]" * 100_000 + b"}", "(file)", "nested too deeply", id="nested-value"),
    pytest.param(_text(_scenario(horizon=10**9)), "horizon", "must be at most 10000 steps, got 1000000000", id="horizon-1e9"),
    pytest.param(_text(_scenario(horizon=0)), "horizon", "expected a positive integer", id="horizon-0"),
    pytest.param(_text(_scenario(dt=1e-9)), "dt", "must be at least 0.001 s", id="dt-tiny"),
    pytest.param(_text(_scenario(dt=3600)), "dt", "must be at most 10 s", id="dt-huge"),
    pytest.param(_text(_scenario(dt=-1)), "dt", "must be positive", id="dt-negative"),
    pytest.param('{"name": "café", "start": [0, 0], "goal": [1, 0], "obstacles": []}'.encode("latin-1"),
                 "(file)", "not UTF-8 text (byte 0xe9 at line 1 column 14)", id="latin-1"),
    pytest.param(b'{"start": [0, 0], "goal": [5, 0], "obstacles": [], "dt": 0.1, "dt": 0.2}',
                 "(file)", 'duplicate key "dt"', id="duplicate-top-level-key"),
    pytest.param(b'{"start": [0, 0], "goal": [5, 0], "obstacles": [{"position": [0, 0], "position": [1, 1], "velocity": [0, 0]}]}',
                 "(file)", 'duplicate key "position"', id="duplicate-nested-key"),
    pytest.param(_text(_scenario(obstacles=[_cv([0, 0]), _cv([0, 0]), _cv([1e308, 0])])),
                 "obstacles[2].position[0]", "must be within ±10000 m, got 1e+308", id="obstacle-at-1e308"),
    pytest.param(_text(_scenario(obstacles=[_cv([0, 0], [0, -1e308])])),
                 "obstacles[0].velocity[1]", "must be within ±10 m/s", id="velocity-1e308"),
    pytest.param(_text(_scenario(obstacles=[_cv([0, 0], [8, 8])])),
                 "obstacles[0].velocity", "speed 11.3137 m/s is above the limit of 10 m/s", id="speed"),
    pytest.param(_text(_scenario(horizon=10_000, dt=10, obstacles=[_cv([0, 0], [5, 0])])),
                 "obstacles[0]", "leaves the ±10000 m area at step 201", id="extrapolated-far"),
    pytest.param(_text(_scenario(horizon=2, obstacles=[{"trajectory": [[0, 0], None, [0, 2e4]]}])),
                 "obstacles[0].trajectory[2][1]", "must be within ±10000 m", id="trajectory-point"),
    pytest.param(_text(_scenario(goal=[1e5, 0])), "goal[0]", "must be within ±10000 m", id="goal-far"),
    pytest.param(b'{"start": [0, 0], "goal": [1e400, 0], "obstacles": []}', "goal[0]", "must be finite, got inf",
                 id="goal-overflows-to-inf"),
    pytest.param(b'{"start": [NaN, 0], "goal": [1, 0], "obstacles": []}', "(file)", "NaN is not allowed", id="nan"),
    pytest.param(_text(_scenario(barrier_radius=1e6)), "barrier_radius", "must be at most 100 m", id="radius-huge"),
    pytest.param(_text(_scenario(collision_radius=0)), "collision_radius", "must be positive", id="radius-0"),
    pytest.param(_text(_scenario(obstacles=[_cv([0, 0])] * 1001)), "obstacles", "at most 1000 are allowed", id="too-many"),
    pytest.param(_text(_scenario(name="x" * 201)), "name", "longer than 200 characters", id="long-name"),
]


@pytest.mark.parametrize("content, field, fragment", BAD_SCENARIOS)
def test_scenario_file_errors_name_file_and_field(tmp_path, content, field, fragment):
    path = tmp_path / "bad.json"
    path.write_bytes(content)
    with pytest.raises(ScenarioFormatError) as info:
        load_scenario(path)
    assert info.value.field == field
    assert str(info.value).startswith(f"{path}: {field}: ") and fragment in str(info.value)


@pytest.mark.parametrize(
    "content, fragment",
    [
        pytest.param(BAD_SCENARIOS[0].values[0], "dt: must be at most 10 s", id="400-digit-int"),
        pytest.param(BAD_SCENARIOS[3].values[0], "nested too deeply", id="nested-100000"),
        pytest.param(BAD_SCENARIOS[5].values[0], "horizon: must be at most 10000 steps", id="horizon-1e9"),
        pytest.param(BAD_SCENARIOS[10].values[0], "not UTF-8 text", id="latin-1"),
        pytest.param(BAD_SCENARIOS[13].values[0], "obstacles[2].position[0]", id="obstacle-at-1e308"),
    ],
)
def test_cli_plan_rejects_bad_scenario_files_with_exit_2(tmp_path, capsys, content, fragment):
    path = tmp_path / "bad.json"
    path.write_bytes(content)
    out = tmp_path / "out"
    assert main(["plan", "--scenario", str(path), "--planner", "straight", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"cobl: error: {path}: ") and fragment in err and "Traceback" not in err
    assert not (out / "trajectories.png").exists()


@pytest.mark.parametrize(
    "file_name, name_field, expected",
    [
        pytest.param(b"sc\xffene.json", None, "sc?ene", id="undecodable-file-name"),
        pytest.param(b"plain.json", "a\udcffb\tc", "a?b?c", id="surrogate-and-tab-in-name"),
    ],
)
def test_unprintable_names_become_question_marks_and_plot(tmp_path, capsys, file_name, name_field, expected):
    path = tmp_path / os.fsdecode(file_name)
    data = _scenario() if name_field is None else _scenario(name=name_field)
    try:
        path.write_text(json.dumps(data), encoding="utf-8")
    except (OSError, UnicodeError):
        pytest.skip("this file system does not take that file name")
    assert load_scenario(path).name == expected
    out = tmp_path / "out"
    assert main(["plan", "--scenario", str(path), "--planner", "straight", "--out", str(out)]) == 0
    printed, err = capsys.readouterr()
    assert f"{expected}: 1 sample(s)" in printed and "Traceback" not in err
    assert (out / "trajectories.png").stat().st_size > 0


def test_a_bom_is_accepted(tmp_path):
    path = tmp_path / "bom.json"
    path.write_bytes(b"\xef\xbb\xbf" + _text(_scenario()))
    assert load_scenario(path).num_obstacles == 1


# ---------------------------------------------------------------- human suite checksum
@pytest.mark.parametrize(
    "change",
    [
        pytest.param(lambda text: text + "99990.0\t9999.0\t1.0\t1.0\n", id="extra-row"),
        pytest.param(lambda text: text.replace("\t", " ", 1), id="same-numbers-other-bytes"),
    ],
)
def test_human_suite_checks_the_data_checksum(data_dir, tmp_path, capsys, change):
    copy = tmp_path / "students003.txt"
    copy.write_text(change((data_dir / "students003.txt").read_text(encoding="utf-8")), encoding="utf-8")
    with pytest.raises(DataChecksumError, match="sha256") as info:
        human_scenarios(tmp_path)
    assert str(copy) in str(info.value) and "ucy_scene.json" in str(info.value)
    args = ["benchmark", "--suite", "human", "--planners", "human", "--no-figures", "--no-progress",
            "--data-dir", str(tmp_path), "--out", str(tmp_path / "out")]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("cobl: error: ") and "sha256" in err and "Traceback" not in err


def test_human_suite_accepts_the_standard_file(data_dir, tmp_path):
    shutil.copyfile(data_dir / "students003.txt", tmp_path / "students003.txt")
    assert len(human_scenarios(tmp_path, n=3)) == 3


# ---------------------------------------------------------------- FIFOs and devices
def _returns_within(call, seconds: float = 30.0):
    """``call()``'s exception, failing the test if it blocks for ``seconds``."""
    result = {}

    def run():
        try:
            call()
        except Exception as error:  # noqa: BLE001 - handed to the test
            result["error"] = error

    worker = threading.Thread(target=run, daemon=True)
    worker.start()
    worker.join(seconds)
    assert not worker.is_alive(), "blocked on a FIFO or device"
    return result.get("error")


@pytest.mark.parametrize("kind", ["fifo", "device"])
def test_scenario_and_data_loaders_refuse_fifos_and_devices_at_once(tmp_path, kind):
    if kind == "fifo":
        path = tmp_path / "students001.txt"
        os.mkfifo(path)
        expected = "not a regular file (a FIFO)"
    else:
        path, expected = Path("/dev/zero"), "not a regular file (a character device)"
    error = _returns_within(lambda: load_scenario(path))
    assert isinstance(error, ScenarioFormatError) and str(error) == f"{path}: (file): {expected}"
    error = _returns_within(lambda: read_tracks(path))
    assert isinstance(error, DataUnreadableError) and str(error) == f"{path}: {expected}"


# ---------------------------------------------------------------- planner sample counts
@pytest.mark.parametrize("n_samples", [10**6, MAX_SAMPLES + 1, 0, -3, 1.5, 2.0, True, "3", None,
                                       pytest.param(10**5000, id="5001-digits")])
@pytest.mark.parametrize("call", ["plan", "plan_many"])
def test_planners_refuse_a_sample_count_outside_1_to_the_limit_at_once(n_samples, call):
    planner, scenario = make_planner("straight"), single_agent_scenario()
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match=rf"^n_samples must be an integer in \[1, 100000\], got "):
        if call == "plan":
            planner.plan(scenario, n_samples=n_samples)
        else:
            planner.plan_many([scenario, scenario], n_samples=n_samples)
    assert time.perf_counter() - t0 < 0.5  # refused before any work (10**6 samples took 5 GB)


@pytest.mark.parametrize("n_samples", [1, 3, np.int64(2), MAX_SAMPLES])
def test_planners_take_integer_sample_counts_up_to_the_limit(n_samples):
    plan = make_planner("straight").plan(single_agent_scenario(), n_samples=n_samples)
    assert plan.controls.shape == (int(n_samples), 2, 80)
