"""Predictions of people's futures from what the robot has observed.

* :class:`ConstantVelocityPredictor` (``cv``, the default): each seen person keeps the velocity
  of its last two observed positions, ``v = (p_k − p_j) / ((k − j)·dt)`` where ``j`` is the last
  earlier tick it was seen; a person seen for the first time uses its observed velocity (0 if
  that is unknown). The future is ``p_k + v·s·dt`` for ``s = 0..T``. Rows that are not the
  same person from tick to tick (``Observation.identified`` false) use the observed velocities;
  a row that holds someone new (its ``Observation.people_ids`` entry changed) starts afresh.
* :class:`LinearPredictor` (``linear``): the shipped :class:`~cobl.data.prediction.LinearMotionModel`
  (fitted on the ETH/UCY training files by ``cobl data fit-predictor``) on each person's last
  0.8 s of observed positions; a person seen for less than that, or not in consecutive ticks,
  is extrapolated at constant velocity as ``cv`` does.
* :class:`InteractingPredictor` (``orca``): the people keep the velocities ``cv`` gives them as
  their wish, and avoid *each other* as ORCA agents (RVO2, CrowdNav's parameters, each at its
  own radius, at most its current speed and ``ORCA_MIN_SPEED``): where constant velocity walks
  two people through each other, they swerve. It knows nothing of the robot (people who see it
  react to plans it does not know) and nothing of goals.
* :class:`OraclePredictor` (``full``): the true future the simulator passes in
  ``Observation.future`` (only non-reactive replay people have one).

Both return ``[P, 2, T+1]`` m for every person index, NaN rows for people not seen now; the
controller keeps only the seen rows.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from cobl.errors import ConfigError
from cobl.sim.records import Observation


class Predictor(Protocol):
    """What the closed loop asks of a predictor; any object with these methods can be handed to
    :class:`~cobl.sim.controllers.PlannerController` (``predictor=``)."""

    name: str

    def reset(self) -> None: ...

    def observe(self, obs: Observation) -> None:
        """Called on every tick's observation (also between replans)."""
        ...

    def predict(self, obs: Observation, horizon: int, dt: float) -> np.ndarray:
        """``[P, 2, horizon+1]`` m, NaN rows for people not seen in ``obs``."""
        ...


class ConstantVelocityPredictor:
    name = "cv"

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._previous: np.ndarray | None = None  # [P, 2] m last observed position before the current tick
        self._previous_tick: np.ndarray | None = None  # [P] tick of it (-1: never)
        self._last: np.ndarray | None = None
        self._last_tick: np.ndarray | None = None
        self._ids: np.ndarray | None = None  # [P] the person each row held at the last observation
        self._tick = -1

    def observe(self, obs: Observation) -> None:
        if obs.tick == self._tick:
            return
        P = obs.people_positions.shape[0]
        if self._last is None:
            self._last = np.full((P, 2), np.nan)
            self._last_tick = np.full(P, -1)
            self._previous = np.full((P, 2), np.nan)
            self._previous_tick = np.full(P, -1)
        new = _new_people(self._ids, obs)
        self._last[new], self._previous[new] = np.nan, np.nan
        self._last_tick[new], self._previous_tick[new] = -1, -1
        self._ids = None if obs.people_ids is None else np.asarray(obs.people_ids).copy()
        seen = obs.seen
        self._previous[seen] = self._last[seen]
        self._previous_tick[seen] = self._last_tick[seen]
        self._last[seen] = obs.people_positions[seen]
        self._last_tick[seen] = obs.tick
        self._tick = obs.tick

    def velocities(self, obs: Observation, dt: float) -> np.ndarray:
        """``[P, 2]`` m/s the constant velocities used (NaN rows for people not seen now)."""
        self.observe(obs)
        P = obs.people_positions.shape[0]
        out = np.full((P, 2), np.nan)
        seen = obs.seen
        known = seen & (self._previous_tick >= 0) & (self._previous_tick < obs.tick) & obs.identified
        gap = (obs.tick - self._previous_tick[known]) * dt
        out[known] = (self._last[known] - self._previous[known]) / gap[:, None]
        first = seen & ~known
        reported = obs.people_velocities[first]
        out[first] = np.where(np.isfinite(reported), reported, 0.0)
        return out

    def predict(self, obs: Observation, horizon: int, dt: float) -> np.ndarray:
        v = self.velocities(obs, dt)
        s = np.arange(horizon + 1) * dt
        positions = np.where(obs.seen[:, None], obs.people_positions, np.nan)
        return positions[:, :, None] + v[:, :, None] * s[None, None, :]


class LinearPredictor:
    """``linear`` (module docstring); ``model``: a :class:`~cobl.data.prediction.LinearMotionModel`
    (default the shipped one)."""

    name = "linear"

    def __init__(self, model=None) -> None:
        if model is None:
            from cobl.checkpoints import CHECKPOINT_DIR
            from cobl.data.prediction import LinearMotionModel

            model = LinearMotionModel.load(CHECKPOINT_DIR / "predictor")
        self.model = model
        self.fallback = ConstantVelocityPredictor()
        self.reset()

    def reset(self) -> None:
        self.fallback.reset()
        self._history: np.ndarray | None = None  # [P, 2, H+1] m the last H+1 ticks' positions
        self._ids: np.ndarray | None = None
        self._tick = -1

    def observe(self, obs: Observation) -> None:
        self.fallback.observe(obs)
        if obs.tick == self._tick:
            return
        P, H = obs.people_positions.shape[0], self.model.history
        if self._history is None or self._history.shape[0] != P:
            self._history = np.full((P, 2, H + 1), np.nan)
        self._history[_new_people(self._ids, obs)] = np.nan
        self._ids = None if obs.people_ids is None else np.asarray(obs.people_ids).copy()
        gap = max(1, obs.tick - self._tick) if self._tick >= 0 else H + 1
        shift = min(gap, H + 1)  # ticks missed leave NaN columns: only consecutive ticks count
        self._history = np.concatenate([self._history[:, :, shift:], np.full((P, 2, shift), np.nan)], axis=2)
        rows = obs.seen if obs.identified else np.zeros(P, dtype=bool)
        self._history[rows, :, -1] = obs.people_positions[rows]
        self._tick = obs.tick

    def predict(self, obs: Observation, horizon: int, dt: float) -> np.ndarray:
        out = self.fallback.predict(obs, horizon, dt)
        self.observe(obs)
        if abs(dt - self.model.dt) > 1e-9:
            return out
        full = obs.seen & np.all(np.isfinite(self._history), axis=(1, 2))
        if np.any(full):
            future = self.model.predict(self._history[full])  # [n, 2, T_model]
            k = min(horizon, future.shape[-1])
            out[full, :, 1:k + 1] = future[:, :, :k]
            if horizon > k:  # past the model's horizon: on at its last step's velocity
                step = future[:, :, -1:] - future[:, :, -2:-1]
                out[full, :, k + 1:] = future[:, :, -1:] + step * np.arange(1, horizon - k + 1)
        return out


ORCA_MIN_SPEED = 0.5  # m/s, the top speed a predicted person may swerve at even when seen standing


class InteractingPredictor:
    """``orca`` (module docstring)."""

    name = "orca"

    def __init__(self) -> None:
        self.intent = ConstantVelocityPredictor()

    def reset(self) -> None:
        self.intent.reset()

    def observe(self, obs: Observation) -> None:
        self.intent.observe(obs)

    def predict(self, obs: Observation, horizon: int, dt: float) -> np.ndarray:
        from cobl.extras import check_installed
        from cobl.sim.people import ORCAParameters

        check_installed("pyrvo")
        import pyrvo

        v = self.intent.velocities(obs, dt)
        P = obs.people_positions.shape[0]
        out = np.full((P, 2, horizon + 1), np.nan)
        seen = np.flatnonzero(obs.seen)
        if not len(seen):
            return out
        radii = np.full(P, 0.3) if obs.people_radii is None else np.asarray(obs.people_radii, dtype=np.float64)
        orca = ORCAParameters()
        sim = pyrvo.RVOSimulator(float(dt), *orca.agent(0.3, 1.0))
        for p in seen:
            speed = max(float(np.linalg.norm(v[p])), ORCA_MIN_SPEED)
            sim.add_agent(tuple(map(float, obs.people_positions[p])), *orca.agent(radii[p], speed), tuple(map(float, v[p])))
        out[seen, :, 0] = obs.people_positions[seen]
        for k in range(1, horizon + 1):
            for a, p in enumerate(seen):
                sim.set_agent_pref_velocity(a, (float(v[p, 0]), float(v[p, 1])))
            sim.do_step()
            for a, p in enumerate(seen):
                position = sim.get_agent_position(a)
                out[p, :, k] = (position.x, position.y)
        return out


def _new_people(ids: np.ndarray | None, obs: Observation) -> np.ndarray:
    """``[P]`` bool: rows whose person changed since the observation that gave ``ids``."""
    P = obs.people_positions.shape[0]
    if ids is None or obs.people_ids is None or len(ids) != P:
        return np.zeros(P, dtype=bool)
    return np.asarray(obs.people_ids) != ids


class OraclePredictor:
    name = "full"

    def reset(self) -> None:
        pass

    def observe(self, obs: Observation) -> None:
        pass

    def predict(self, obs: Observation, horizon: int, dt: float) -> np.ndarray:
        if obs.future is None:
            raise ConfigError("--predictor full needs the people's true future, which only replay people have")
        future = np.array(obs.future[:, :, : horizon + 1], dtype=np.float64)
        future[~obs.seen] = np.nan
        return future


def make_predictor(name: str) -> Predictor:
    if name == "cv":
        return ConstantVelocityPredictor()
    if name == "linear":
        return LinearPredictor()
    if name == "full":
        return OraclePredictor()
    if name == "orca":
        return InteractingPredictor()
    raise ConfigError(f"--predictor: expected cv, linear, orca or full, got {name!r}")
