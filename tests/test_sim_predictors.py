"""Predictors against hand-computed futures."""

import numpy as np
import pytest

from cobl.errors import ConfigError
from cobl.sim.predictors import ConstantVelocityPredictor, OraclePredictor, make_predictor
from cobl.sim.records import Observation

NAN = np.nan


def _obs(tick, positions, velocities=None, future=None):
    positions = np.asarray(positions, dtype=float)
    velocities = np.zeros_like(positions) if velocities is None else np.asarray(velocities, dtype=float)
    return Observation(tick=tick, time=tick * 0.1, robot_position=np.zeros(2), robot_velocity=np.zeros(2),
                       robot_state=np.zeros(2), goal=np.ones(2), people_positions=positions,
                       people_velocities=velocities, future=future)


def test_constant_velocity_from_the_last_two_positions():
    p = ConstantVelocityPredictor()
    p.observe(_obs(0, [[0.0, 0.0]]))
    out = p.predict(_obs(1, [[0.1, 0.2]]), horizon=3, dt=0.1)
    # v = (0.1, 0.2) / 0.1 s = (1, 2) m/s; x_s = (0.1, 0.2) + s·0.1·(1, 2)
    expected = np.array([[[0.1, 0.2, 0.3, 0.4], [0.2, 0.4, 0.6, 0.8]]])
    np.testing.assert_allclose(out, expected, atol=1e-12)


def test_gap_in_observations_divides_by_the_elapsed_time():
    p = ConstantVelocityPredictor()
    p.observe(_obs(0, [[1.0, 0.0]]))
    p.observe(_obs(1, [[NAN, NAN]]))  # unseen for two ticks
    p.observe(_obs(2, [[NAN, NAN]]))
    out = p.predict(_obs(3, [[1.3, 0.0]]), horizon=1, dt=0.1)
    np.testing.assert_allclose(out[0, :, 1], [1.4, 0.0], atol=1e-12)  # v = 0.3 m / 0.3 s = 1 m/s


def test_first_sighting_uses_the_observed_velocity_and_unseen_rows_are_nan():
    p = ConstantVelocityPredictor()
    out = p.predict(_obs(5, [[2.0, 0.0], [NAN, NAN]], velocities=[[0.0, -1.0], [NAN, NAN]]), horizon=2, dt=0.1)
    np.testing.assert_allclose(out[0], [[2.0, 2.0, 2.0], [0.0, -0.1, -0.2]], atol=1e-12)
    assert np.all(np.isnan(out[1]))


def test_repeated_predict_on_one_tick_does_not_shift_the_history():
    p = ConstantVelocityPredictor()
    p.observe(_obs(0, [[0.0, 0.0]]))
    obs = _obs(1, [[0.1, 0.0]])
    a = p.predict(obs, 2, 0.1)
    b = p.predict(obs, 2, 0.1)
    np.testing.assert_array_equal(a, b)


def test_oracle_returns_the_true_future_of_seen_people():
    future = np.arange(2 * 2 * 4, dtype=float).reshape(2, 2, 4)
    out = OraclePredictor().predict(_obs(0, [[0.0, 0.0], [NAN, NAN]], future=future), horizon=3, dt=0.1)
    np.testing.assert_array_equal(out[0], future[0])
    assert np.all(np.isnan(out[1]))


def test_oracle_without_a_future_is_a_config_error():
    with pytest.raises(ConfigError, match="true future"):
        OraclePredictor().predict(_obs(0, [[0.0, 0.0]]), 3, 0.1)
    with pytest.raises(ConfigError):
        make_predictor("kalman")


def test_rows_that_are_not_the_same_person_use_the_observed_velocities():
    import dataclasses

    p = ConstantVelocityPredictor()
    p.observe(dataclasses.replace(_obs(0, [[0.0, 0.0]]), identified=False))
    now = dataclasses.replace(_obs(1, [[3.0, 0.0]], velocities=[[0.0, 1.0]]), identified=False)  # the nearest now: someone else
    out = p.predict(now, horizon=2, dt=0.1)
    np.testing.assert_allclose(out[0], [[3.0, 3.0, 3.0], [0.0, 0.1, 0.2]], atol=1e-12)


class _StandStill:
    """A user's predictor: everyone stays where they are."""

    name = "stand-still"

    def __init__(self):
        self.resets = self.observed = 0

    def reset(self):
        self.resets += 1

    def observe(self, obs):
        self.observed += 1

    def predict(self, obs, horizon, dt):
        return np.repeat(np.where(obs.seen[:, None], obs.people_positions, np.nan)[:, :, None], horizon + 1, axis=2)


def test_a_users_predictor_drives_the_closed_loop():
    from cobl.planners.registry import make_planner
    from cobl.sim import SimConfig, make_scenes, run_episode
    from cobl.sim.controllers import PlannerController

    mine = _StandStill()
    controller = PlannerController(make_planner("straight"), predictor=mine)
    scene = make_scenes("circle", 1, seed=0, people=2)[0]
    episode = run_episode(scene, controller, "orca", SimConfig(timeout_s=2.0, record_predictions=True), seed=0, index=0)
    assert controller.predictor is mine and mine.resets == 1 and mine.observed > 0
    assert episode.metadata["predictor"] == "stand-still"
    first = episode.predictions[0]
    np.testing.assert_allclose(first[..., -1], first[..., 0])  # nobody moves in its forecast
    with pytest.raises(ConfigError, match="lacks the Predictor method"):
        PlannerController(make_planner("straight"), predictor=object())


def _walk(n, v=(1.0, 0.5), start=(0.0, 0.0), steps=89, dt=0.1, curve=0.0):
    t = np.arange(steps) * dt
    x = start[0] + v[0] * t
    y = start[1] + v[1] * t + curve * t**2
    return np.stack([x, y])[None].repeat(n, axis=0)


def test_the_linear_model_fitted_on_straight_walks_extrapolates_them():
    from cobl.data.prediction import LinearMotionModel, samples

    rng = np.random.default_rng(0)
    walks = np.concatenate([_walk(1, v=tuple(rng.uniform(-1.5, 1.5, 2)), start=tuple(rng.uniform(-5, 5, 2)))
                            for _ in range(60)])
    history, future, _ = samples(walks, history=8, horizon=80, stride=1)
    model = LinearMotionModel.fit(history, future, 0.1, ridge=1e-6)
    probe = _walk(1, v=(0.3, -1.1), start=(2.0, 1.0))[:, :, :9]
    expected = probe[:, :, -1:] + np.array([0.3, -1.1])[None, :, None] * 0.1 * np.arange(1, 81)
    np.testing.assert_allclose(model.predict(probe), expected, atol=1e-6)


def test_the_linear_predictor_uses_the_model_once_it_has_the_history():
    from cobl.data.prediction import LinearMotionModel
    from cobl.sim.predictors import LinearPredictor

    H, T = 8, 5
    weights = np.zeros((2 * H + 1, 2 * T))  # the walking-frame x of step k = k × (the last step's x displacement)
    for k in range(T):
        weights[H - 1, k] = -(k + 1)  # feature H-1: x of p_{-1} − p_0 in the walking frame
    model = LinearMotionModel(weights, 0.1, H, T)
    predictor = LinearPredictor(model)
    for tick in range(H + 1):
        obs = _obs(tick, [[0.2 * tick, 0.0]])
        if tick < H:  # too short a history: constant velocity (the fallback)
            predictor.observe(obs)
    out = predictor.predict(obs, horizon=T, dt=0.1)
    np.testing.assert_allclose(out[0, 0], 0.2 * H + 0.2 * np.arange(T + 1), atol=1e-12)  # 0.2 m a step ahead
    np.testing.assert_allclose(out[0, 1], 0.0, atol=1e-12)
    fresh = LinearPredictor(model)
    fresh.observe(_obs(0, [[0.0, 0.0]]))
    np.testing.assert_allclose(fresh.predict(_obs(1, [[0.1, 0.0]]), 3, 0.1)[0, 0], [0.1, 0.2, 0.3, 0.4], atol=1e-12)


def test_the_shipped_linear_model_records_its_held_out_scores():
    from cobl.sim.predictors import make_predictor

    predictor = make_predictor("linear")
    held = predictor.model.metadata["held_out"]["students003.txt"]
    assert held["linear"]["ade_8s"] < held["cv"]["ade_8s"]  # as scored when it was fitted
    assert "students003.txt" not in predictor.model.metadata["files"]


def test_planners_are_told_the_futures_are_predictions_on_request():
    from cobl.sim import SimConfig, make_scenes, run_episode
    from cobl.sim.controllers import PlannerController

    class Recording:
        name = "recording"

        def __init__(self):
            self.metadata = []

        def plan(self, scenario, n_samples=1, seed=0):
            from cobl.planners.registry import make_planner

            self.metadata.append(dict(scenario.metadata))
            return make_planner("straight").plan(scenario, n_samples, seed)

    scene = make_scenes("circle", 1, seed=0, people=2)[0]
    for told in (False, True):
        planner = Recording()
        run_episode(scene, PlannerController(planner), "orca", SimConfig(timeout_s=1.0, tell_extrapolated=told), seed=0, index=0)
        assert all(("known_index" in m) == told for m in planner.metadata) and planner.metadata
        assert not told or all(m["known_index"] == 0 for m in planner.metadata)


def test_the_interacting_predictor_swerves_where_constant_velocity_walks_through():
    pytest.importorskip("pyrvo")
    orca = make_predictor("orca")
    cv = make_predictor("cv")
    # two people 6 m apart walking at each other at 1 m/s along y = 0 (nearly: 1 cm off, so ORCA picks a side)
    first, second = [[[-3.0, 0.0], [3.0, 0.01]], [[-2.9, 0.0], [2.9, 0.01]]]
    for p in (orca, cv):
        p.observe(_obs(0, first))
    a = orca.predict(_obs(1, second), horizon=80, dt=0.1)
    b = cv.predict(_obs(1, second), horizon=80, dt=0.1)
    gap_cv = np.linalg.norm(b[0] - b[1], axis=0).min()
    gap = np.linalg.norm(a[0] - a[1], axis=0).min()
    assert gap_cv < 0.05 and gap >= 0.6 - 0.02  # the two radii (0.3 m each), up to ORCA's float32 steps
    np.testing.assert_allclose(a[:, :, 0], b[:, :, 0])
    alone = make_predictor("orca")  # nobody to avoid: the constant-velocity line
    alone.observe(_obs(0, [[0.0, 0.0]]))
    np.testing.assert_allclose(alone.predict(_obs(1, [[0.1, 0.0]]), horizon=20, dt=0.1)[0],
                               np.stack([0.1 + 0.1 * np.arange(21), np.zeros(21)]), atol=1e-4)
