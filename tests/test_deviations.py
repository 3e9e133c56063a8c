"""The learned deviations from constant velocity (cobl.data.deviations): known answers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cobl.data.deviations import (
    HYPOTHESES, HYPOTHESIS_SEED, DeviationModel, collision_probability, fit_deviations, fit_gaussians,
    held_out_fits, shipped_deviations, walking_frame_deviations,
)
from cobl.errors import ConfigError

DT = 0.1


def _track(points: np.ndarray) -> np.ndarray:
    """``[2, K]`` -> ``[1, 2, K]`` scene positions."""
    return points[None]


def test_a_straight_walker_does_not_deviate_and_a_braking_one_falls_behind_in_its_own_frame():
    T, K = 10, 11
    t = np.arange(K) * DT
    heading = np.array([np.cos(0.7), np.sin(0.7)])
    straight = _track(np.array([1.0, 2.0])[:, None] + 1.3 * heading[:, None] * t)
    speeds, deviations = walking_frame_deviations(straight, DT, T, stride=1)
    np.testing.assert_allclose(speeds, [1.3])
    np.testing.assert_allclose(deviations, 0.0, atol=1e-12)
    # braking at a = 0.5 m/s²: s(t) = 1.3 t - a t²/2; the first difference gives v0 = 1.3 - a·dt/2, so
    # r(j) = s(j·dt) - j·dt·v0 = -a (j·dt)²/2 + a·dt/2·j·dt along the walking direction, 0 across it
    a = 0.5
    braking = _track(heading[:, None] * (1.3 * t - a * t**2 / 2))
    speeds, deviations = walking_frame_deviations(braking, DT, T, stride=1)
    j = np.arange(1, T + 1) * DT
    np.testing.assert_allclose(speeds, [1.3 - a * DT / 2])
    np.testing.assert_allclose(deviations[0, 0], -a * j**2 / 2 + a * DT / 2 * j, atol=1e-12)
    np.testing.assert_allclose(deviations[0, 1], 0.0, atol=1e-12)


def test_windows_are_cut_every_stride_and_skip_absent_tracks():
    positions = np.zeros((2, 2, 25))
    positions[0, 0] = np.arange(25) * 0.1  # walks +x at 1 m/s for 2.5 s
    positions[1, :, 12] = np.nan  # absent at column 12: no window may cover it
    speeds, deviations = walking_frame_deviations(positions, DT, 10, stride=5)
    # windows start at columns 0, 5, 10 (each 11 columns); track 1 is absent in the ones at 5 and 10
    assert deviations.shape == (4, 2, 10)
    np.testing.assert_allclose(np.sort(speeds), [0.0, 1.0, 1.0, 1.0])


def test_fitted_bands_hold_the_mean_and_reproduce_the_covariance():
    rng = np.random.default_rng(0)
    T = 3
    deviations = rng.normal(size=(400, 2, T)) * np.array([1.0, 2.0])[None, :, None] + 0.5
    speeds = np.where(np.arange(400) < 200, 0.1, 1.0)  # 200 standing, 200 walking
    mean, components, counts = fit_gaussians(speeds, deviations, speed_edges=(0.3,), components=2 * T)
    np.testing.assert_array_equal(counts, [200, 200])
    for b, rows in enumerate((slice(0, 200), slice(200, 400))):
        X = deviations[rows].reshape(200, -1)
        np.testing.assert_allclose(mean[b].ravel(), X.mean(axis=0))
        A = components[b].reshape(2 * T, -1)
        np.testing.assert_allclose(A.T @ A, np.cov(X, rowvar=False), atol=1e-10)  # all components kept
    with pytest.raises(ValueError, match="band 1 holds 0"):
        fit_gaussians(np.zeros(5), deviations[:5], speed_edges=(0.3,))


def _model(T: int) -> DeviationModel:
    """Mean: 0.1 m/step behind; one component: 0.05 m/step to the left."""
    j = np.arange(1, T + 1)
    mean = np.stack([-0.1 * j, 0.0 * j])[None].repeat(2, axis=0)  # [2 bands, 2, T]
    components = np.stack([0.0 * j, 0.05 * j])[None, None].repeat(2, axis=0)  # [2, 1, 2, T]
    return DeviationModel(np.array([0.3]), mean, components, np.array([1, 1]), DT, {})


def test_hypotheses_turn_the_deviations_into_the_walking_direction():
    T = 6
    model = _model(T)
    t = np.arange(T + 1) * DT
    walker = np.stack([np.full(T + 1, 2.0), 1.0 * t])  # walks +y at 1 m/s: "behind" is -y, "left" is -x
    known = np.stack([walker, np.full((2, T + 1), np.nan)])  # the second person is unknown
    futures = model.hypotheses(known, 0, DT, count=5)
    assert futures.shape == (2, 5, 2, T + 1)
    z = np.random.default_rng(HYPOTHESIS_SEED).standard_normal((5, 1))[:, 0]
    j = np.arange(T + 1)
    np.testing.assert_allclose(futures[0, :, 0], 2.0 - 0.05 * z[:, None] * j[None])  # left of +y is -x
    np.testing.assert_allclose(futures[0, :, 1], np.broadcast_to(t - 0.1 * j, (5, T + 1)))
    assert np.isnan(futures[1]).all()
    # known up to index 3: unchanged there, deviations counted from it
    futures = model.hypotheses(known, 3, DT, count=5)
    np.testing.assert_allclose(futures[0, :, :, :4], np.repeat(walker[None, :, :4], 5, axis=0))
    np.testing.assert_allclose(futures[0, :, 1, 4:], np.broadcast_to(t[4:] - 0.1 * (j[4:] - 3), (5, 3)))
    with pytest.raises(ValueError, match="covers 6 steps at dt=0.1"):
        model.hypotheses(np.zeros((1, 2, T + 2)), 0, DT)
    with pytest.raises(ValueError, match="dt=0.2"):
        model.hypotheses(known, 0, 0.2)


def test_collision_probability_combines_people_as_independent():
    # person A: 1 of 4 futures at the plan's point; person B: 2 of 4 -> 1 - (3/4)(2/4) = 0.625
    plan = np.zeros((1, 2, 2))
    far, at = np.full((2, 2), 5.0), np.zeros((2, 2))
    futures = np.stack([np.stack([at, far, far, far]), np.stack([at, at, far, far])])  # [2, 4, 2, 2]
    np.testing.assert_allclose(collision_probability(plan, futures, 0.5), [0.625])
    futures[1, 2] = np.nan  # a NaN future never collides
    np.testing.assert_allclose(collision_probability(plan, futures, 0.5), [0.625])
    np.testing.assert_allclose(collision_probability(plan, futures[:0], 0.5), [0.0])


def test_the_shipped_fit_is_the_training_files_at_10_hz():
    model = shipped_deviations()
    assert model.dt == DT and model.horizon == 80
    assert "students003.txt" not in model.metadata["files"]
    assert len(model.metadata["files"]) == 7 and all(len(h) == 64 for h in model.metadata["files"].values())
    assert model.components.shape[:2] == (4, 16)
    assert int(model.counts.sum()) == model.metadata["samples"]
    assert model.hypotheses(np.zeros((2, 2, 81)), 0, DT).shape == (2, HYPOTHESES, 2, 81)


def _assert_same_directions(fitted: np.ndarray, shipped: np.ndarray) -> None:
    """Principal directions ``[bands, K, 2, T+1]`` equal up to the sign of each direction,
    which the eigendecomposition leaves open (it differs between machines' LAPACK builds for a
    few directions; the model draws N(0, 1) coefficients, so either sign is the same model)."""
    assert fitted.shape == shipped.shape
    for band in range(fitted.shape[0]):
        for k in range(fitted.shape[1]):
            a, b = fitted[band, k], shipped[band, k]
            assert np.allclose(a, b, atol=1e-6) or np.allclose(a, -b, atol=1e-6), (band, k)


@pytest.mark.data
def test_the_shipped_fit_is_what_the_fit_command_writes(data_dir, tmp_path, capsys):
    from cobl.cli import main

    assert main(["data", "fit-deviations", "--data-dir", str(data_dir), "--out", str(tmp_path)]) == 0
    assert "10286 track windows" in capsys.readouterr().out
    fitted, shipped = DeviationModel.load(tmp_path), shipped_deviations()
    np.testing.assert_array_equal(fitted.counts, shipped.counts)
    np.testing.assert_allclose(fitted.mean, shipped.mean, atol=1e-6)
    _assert_same_directions(fitted.components, shipped.components)
    assert fitted.metadata == shipped.metadata
    for name in shipped.metadata["files"]:  # and the fits that leave one file out
        fitted, shipped_without = DeviationModel.load(tmp_path / "held-out" / Path(name).stem), shipped_deviations(name)
        _assert_same_directions(fitted.components, shipped_without.components)
        assert fitted.metadata == shipped_without.metadata


def test_a_scene_from_a_training_file_is_scored_by_the_fit_without_that_file():
    full = shipped_deviations()
    for name in full.metadata["files"]:
        without = shipped_deviations(name)
        assert set(without.metadata["files"]) == set(full.metadata["files"]) - {name}
        assert without.metadata["samples"] < full.metadata["samples"]
        assert not np.allclose(without.components, full.components)
        assert shipped_deviations(name) is without  # loaded once
    for other in (None, "students003.txt", "my_robot_log.txt", ["not", "a", "name"]):
        assert shipped_deviations(other) is full


def test_leaving_one_file_out_fits_each_file_on_the_others(tmp_path):
    rng = np.random.default_rng(0)
    for name, drift in (("crowds_zara01.txt", 0.0), ("crowds_zara02.txt", 0.3), ("biwi_hotel.txt", -0.3)):
        rows = []
        for ped in range(40):  # walkers at 0.2 ... 2 m/s, 12 s each, annotated every 0.4 s
            speed, turn = 0.2 + 1.8 * ped / 39, drift + 0.05 * rng.standard_normal()
            for i in range(31):
                t = 0.4 * i
                rows.append(f"{10 * i + 1000 * ped} {ped} {speed * t:.4f} {turn * t * t:.4f}")
        (tmp_path / name).write_text("\n".join(rows) + "\n")
    fits = held_out_fits(tmp_path, stride=5)
    assert set(fits) == {"crowds_zara01.txt", "crowds_zara02.txt", "biwi_hotel.txt"}
    for name, model in fits.items():
        others = tuple(f for f in fits if f != name)
        direct = fit_deviations(tmp_path, others, stride=5)
        np.testing.assert_allclose(model.components, direct.components)
        assert model.metadata == direct.metadata
    with pytest.raises(ConfigError, match="at least two"):
        held_out_fits(tmp_path, ("biwi_hotel.txt",))


def test_fitting_without_training_files_is_a_clear_error(tmp_path, capsys):
    from cobl.cli import main

    (tmp_path / "students003.txt").write_text("0 1 0.0 0.0\n")  # only the held-out file
    assert main(["data", "fit-deviations", "--data-dir", str(tmp_path), "--out", str(tmp_path / "out")]) == 2
    assert "none of the training files" in capsys.readouterr().err


def test_calibration_table_rows():
    from cobl.eval.calibration import calibration_table

    row = {"brier": 0.05, "mean_probability": 0.5, "collision_rate": 0.45, "safe_paths": 10, "safe_but_collide": 0.1}
    lines = calibration_table({"init": {"deviations": row, "cv": {**row, "safe_paths": 0, "safe_but_collide": None}}})
    assert lines[2] == "| init | deviations | 0.0500 | 0.500 | 0.450 | 10 | 10.0 |"
    assert lines[3].endswith("| 0 | – |")


@pytest.mark.data
def test_held_out_deviations_predict_collisions_better_than_the_told_line(data_dir):
    from cobl.eval.calibration import PREDICTORS, deviation_calibration

    result = deviation_calibration(data_dir, levels=("init",))["init"]
    assert set(result) == set(PREDICTORS)
    assert result["deviations"]["brier"] < result["cv"]["brier"] < result["cv + margin"]["brier"]
    assert result["deviations"]["safe_but_collide"] < 0.01 < result["cv"]["safe_but_collide"]
    assert abs(result["deviations"]["mean_probability"] - result["deviations"]["collision_rate"]) < 0.05
