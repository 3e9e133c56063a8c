"""One tick of the closed loop: observe, (the controller predicts and replans), act, people move.

:class:`World` holds the robot, the people and the clock; it knows nothing about planners.
A robot that starts inside a person (centre distance below ``robot_radius + human_radius`` at
t = 0) is an invalid scene, not a collision of whoever drives it: the world refuses it with a
:class:`~cobl.errors.ConfigError` naming the scene and the person.

A tick k (time k·dt → (k+1)·dt):

1. :meth:`World.observe` — the robot's own state, and each person's position (plus Gaussian
   noise of σ = ``position_noise``) and velocity, NaN for people absent or farther than
   ``sensing_radius`` (between centres, or between surfaces with ``sensing_surfaces``); with the ``full`` predictor also the people's true future.
2. the controller turns the observation into a control ``u_k`` (a planner replans every
   ``replan_every`` ticks and executes its plan's next control in between);
3. :meth:`World.step` — ``u_k``'s speed is clipped to ``max_speed`` (:func:`clip_speed`: a
   huge finite control keeps its direction; a unicycle's or double integrator's control is kept
   within that robot's bounds, ``Dynamics.limit``); if the robot's motion in this tick passes within
   ``goal_tolerance`` of the goal it is shortened to end at the point of closest approach (no
   overshoot, no oscillation about the goal); the robot moves through the ``Dynamics`` object
   while the people take their own step seeing the robot's state at the tick's start (position
   and the velocity of the previous tick), simultaneously; a reactive person whose new position
   or velocity is not finite raises :class:`~cobl.sim.people.PeopleModelError` (reactive people
   never vanish);
4. collisions: the smallest centre distance during the tick (both moving linearly, closed
   form) below ``robot_radius`` + the person's radius (the people model's ``radii``); the first
   one's time is the tick's end time.
   A person who *appears* (absent at the tick's start, or new in its row: a respawn, the
   people model's ``ids``) already inside that distance cannot have been seen or avoided: it is counted in ``appearance_overlaps`` instead, and
   collisions with that person count again once the two have been apart (at a tick's end).
   Static geometry (``scene.static``): the robot's disc (``robot_radius``) touching a wall, a
   polygon or an occupied map cell anywhere on its way through the tick (:func:`wall_contact`)
   is a *wall collision*, counted apart from collisions with people;
5. the episode ends with ``collision`` or ``wall_collision`` (if ``stop_on_collision``), else
   ``success`` when the robot is within ``goal_tolerance`` of the goal, else ``timeout`` once
   the time reaches the timeout (an episode that collided along the way ends as that collision).
"""

from __future__ import annotations

import numpy as np
import torch

from cobl.dynamics import Dynamics, SingleIntegrator, Unicycle
from cobl.errors import ConfigError
from cobl.sim.config import SimConfig
from cobl.sim.people import PeopleModelError
from cobl.sim.records import Observation, RobotState


def clip_speed(u: np.ndarray, max_speed: float) -> np.ndarray:
    """``u [2]`` m/s (finite) scaled down to norm ``max_speed`` if it is faster. The norm is
    taken of ``u`` divided by its largest magnitude, so that a huge control (1e200, whose
    squares overflow) keeps its direction instead of collapsing to zero."""
    peak = float(np.max(np.abs(u)))
    if peak == 0.0:
        return u
    direction = u / peak
    norm = float(np.linalg.norm(direction))  # in [1, √2]
    return direction * (max_speed / norm) if peak * norm > max_speed else u


def segment_min_distance(r0: np.ndarray, r1: np.ndarray, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    """Smallest centre distance ``[P]`` m during one tick when the robot moves linearly from
    ``r0 [2]`` to ``r1 [2]`` and each person from ``p0 [P, 2]`` to ``p1 [P, 2]``.

    A person present (finite) at one end only is measured at that end; absent at both: ``inf``.
    """
    p0 = np.asarray(p0, dtype=np.float64)
    p1 = np.asarray(p1, dtype=np.float64)
    d0 = np.asarray(r0, dtype=np.float64)[None, :] - p0  # [P, 2]
    d1 = np.asarray(r1, dtype=np.float64)[None, :] - p1
    w = d1 - d0
    ww = np.sum(w * w, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.clip(np.where(ww > 0, -np.sum(d0 * w, axis=1) / np.where(ww > 0, ww, 1.0), 0.0), 0.0, 1.0)
    both = np.linalg.norm(d0 + s[:, None] * w, axis=1)
    start, end = np.linalg.norm(d0, axis=1), np.linalg.norm(d1, axis=1)
    out = np.where(np.isfinite(both), both, np.inf)
    out = np.where(np.isfinite(start) & ~np.isfinite(end), start, out)
    out = np.where(~np.isfinite(start) & np.isfinite(end), end, out)
    return out


WALL_CHECKS = 4  # points of each tick's robot segment (its end included) checked against static geometry


def wall_contact(static, p0: np.ndarray, p1: np.ndarray, radius: float) -> bool:
    """Whether the robot's disc of ``radius`` m touches ``static`` geometry on its way from
    ``p0`` to ``p1`` ``[2]`` m (checked at :data:`WALL_CHECKS` points of the segment; a tick
    moves at most 0.2 m at 2 m/s, so the points are at most 5 cm apart)."""
    s = np.arange(1, WALL_CHECKS + 1) / WALL_CHECKS
    points = p0[None] + s[:, None] * (p1 - p0)[None]
    return bool(np.any(static.distance_np(points) < radius))


def goal_fraction(p0: np.ndarray, p1: np.ndarray, goal: np.ndarray, tolerance: float) -> float:
    """The fraction s ∈ (0, 1] of the move ``p0 → p1`` to execute so that the robot does not
    overshoot the goal: the closest approach to ``goal`` if it lies within ``tolerance`` of it
    before the end of the move, else 1."""
    step = p1 - p0
    length2 = float(step @ step)
    if length2 == 0.0:
        return 1.0
    s = float(np.clip((goal - p0) @ step / length2, 0.0, 1.0))
    if s < 1.0 and np.linalg.norm(p0 + s * step - goal) <= tolerance:
        return s
    return 1.0


def _ids(people) -> np.ndarray:
    """``[P]`` the person in each row of ``people`` (its ``ids``; rows in order without them)."""
    ids = getattr(people, "ids", None)
    return np.arange(len(people.positions)) if ids is None else np.asarray(ids).copy()


class World:
    """The robot and the people of one episode (module docstring).

    Args:
        scene: a :class:`~cobl.sim.scenes.Scene` (start, goal, timeout).
        people: a :class:`~cobl.sim.people.People`.
        config: :class:`SimConfig`.
        dynamics: the robot's :class:`~cobl.dynamics.Dynamics` (default the single integrator);
            controls are ``[control_dim]``, positions come from ``dynamics.position``.
        initial_state: ``[state_dim]`` robot state at t = 0 (default: the start position
            followed by zeros).
        rng: generator of the observation noise.
    """

    def __init__(self, scene, people, config: SimConfig, dynamics: Dynamics | None = None,
                 initial_state: np.ndarray | None = None, rng: np.random.Generator | None = None) -> None:
        self.scene = scene
        self.people = people
        self.config = config
        self.dynamics = dynamics or SingleIntegrator(dt=config.dt)
        if abs(self.dynamics.dt - config.dt) > 1e-12:
            raise ValueError(f"dynamics dt {self.dynamics.dt} differs from the tick {config.dt}")
        if initial_state is None:
            initial_state = np.zeros(self.dynamics.state_dim)
            initial_state[:2] = scene.start
        self.state = np.asarray(initial_state, dtype=np.float64).copy()
        self.goal = np.asarray(scene.goal, dtype=np.float64)
        self.rng = rng or np.random.default_rng(0)
        self.timeout_s = config.timeout_for(scene.start, scene.goal, scene.timeout_s)
        self.max_ticks = int(round(self.timeout_s / config.dt))
        self.tick = 0
        self.velocity = np.zeros(2)
        self.acceleration = np.zeros(2)  # m/s², of the executed velocity over the last tick
        position = self._position(self.state)
        self.robot_positions = [position]
        self.robot_states = [self.state.copy()]
        self.controls: list[np.ndarray] = []
        self.people_positions = [people.positions]
        self.people_velocities = [people.velocities]
        self.people_ids = [_ids(people)]  # the person in each row at each recorded time
        self._radius_of: dict[int, float] = {}  # m, each person's radius by id
        self._note_radii()
        self.collision_time_s: float | None = None
        self.wall_contact_time_s: float | None = None  # end time of the first tick touching static geometry
        self.collision_ticks = 0
        self.appearance_overlaps = 0  # people who appeared inside the collision distance (docstring, 4.)
        self._overlapping = np.zeros(len(people.positions), dtype=bool)  # such people not yet apart
        self.outcome: str | None = None
        self._observation: Observation | None = None
        self._check_start()

    def _check_start(self) -> None:
        """:class:`ConfigError` if the robot starts inside a person (module docstring)."""
        people = self.people_positions[0]
        present = np.flatnonzero(np.all(np.isfinite(people), axis=1))
        distance = np.linalg.norm(people[present] - self.position[None], axis=1)
        inside = distance - self.collision_distances[present]
        if distance.size and inside.min() < 0:
            k = int(np.argmin(inside))
            where = self.scene.metadata.get("file") or f"scene {self.scene.name!r}"
            raise ConfigError(
                f"{where}: invalid start: the robot starts {distance[k]:.2f} m from person {int(present[k])}, "
                f"closer than the collision distance {self.collision_distances[present[k]]:g} m "
                "(robot_radius + the person's radius); move the start or the person")

    # ------------------------------------------------------------------ state
    def _position(self, state: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(state, dtype=torch.float64)[None, :, None]
        return self.dynamics.position(x)[0, :, 0].numpy().copy()

    def _next_state(self, state: np.ndarray, control: np.ndarray) -> np.ndarray:
        x0 = torch.as_tensor(state, dtype=torch.float64)[None]
        u = torch.as_tensor(control, dtype=torch.float64)[None, :, None]
        return self.dynamics.rollout(x0, u)[0, :, -1].numpy().copy()

    @property
    def position(self) -> np.ndarray:
        return self.robot_positions[-1]

    @property
    def people_radii(self) -> np.ndarray:
        """``[P]`` m each row's person's radius now (the people model's ``radii``; a model
        without them: the config's ``human_radius``)."""
        radii = getattr(self.people, "radii", None)
        if radii is None:
            return np.full(len(self.people.positions), self.config.human_radius)
        return np.asarray(radii, dtype=np.float64)

    @property
    def collision_distances(self) -> np.ndarray:
        """``[P]`` m: ``robot_radius`` + each row's person's radius now."""
        return self.config.robot_radius + self.people_radii

    @property
    def done(self) -> bool:
        return self.outcome is not None

    def robot_state(self) -> RobotState:
        return RobotState(self.position.copy(), self.velocity.copy(), self.config.robot_radius, self.goal.copy())

    # ------------------------------------------------------------------ tick
    def observe(self) -> Observation:
        """What the robot knows now (module docstring, stage 1); one sensor reading per tick,
        so calling it again in the same tick returns the same observation."""
        if self._observation is not None and self._observation.tick == self.tick:
            return self._observation
        c = self.config
        positions = self.people.positions
        velocities = self.people.velocities
        present = np.all(np.isfinite(positions), axis=1)
        if c.position_noise > 0:
            positions = positions + self.rng.normal(0.0, c.position_noise, size=positions.shape)
        if c.sensing_radius is not None:
            distance = np.linalg.norm(self.people.positions - self.position[None], axis=1)
            if c.sensing_surfaces:
                distance = distance - self.collision_distances  # robot_radius + each person's radius
            far = distance > c.sensing_radius
            present &= ~far
        positions = np.where(present[:, None], positions, np.nan)
        velocities = np.where(present[:, None], velocities, np.nan)
        future = self.people.future(c.horizon) if c.predictor == "full" else None
        self._observation = Observation(
            tick=self.tick, time=self.tick * c.dt, robot_position=self.position.copy(),
            robot_velocity=self.velocity.copy(), robot_state=self.state.copy(), goal=self.goal.copy(),
            people_positions=positions, people_velocities=velocities, future=future,
            people_radii=self.people_radii, people_ids=_ids(self.people),
            robot_acceleration=self.acceleration.copy(), robot_turn_rate=self._turn_rate(),
        )
        return self._observation

    def _turn_rate(self) -> float | None:
        """rad/s, a unicycle's executed ω over the last tick (0 at the start); ``None`` for others."""
        if not isinstance(self.dynamics, Unicycle):
            return None
        return float(self.controls[-1][1]) if self.controls else 0.0

    def step(self, control) -> dict:
        """Advance one tick with ``control [control_dim]`` (stages 3–5 of the module docstring).

        Returns ``{"outcome": None | str, "min_distance": m this tick, "collided": bool,
        "control": the executed control}``. Non-finite controls are executed as zero.
        """
        if self.done:
            raise RuntimeError("the episode has ended; make a new World")
        c = self.config
        u = np.asarray(control, dtype=np.float64).reshape(-1).copy()
        if u.shape != (self.dynamics.control_dim,):
            raise ValueError(f"control must have shape [{self.dynamics.control_dim}], got {u.shape}")
        if not np.all(np.isfinite(u)):
            u = np.zeros_like(u)
        if isinstance(self.dynamics, SingleIntegrator) or not hasattr(self.dynamics, "limit"):
            u[:2] = clip_speed(u[:2], c.max_speed)
        else:  # the robot's own bounds (turn rate, acceleration, speed)
            u = self.dynamics.limit(torch.as_tensor(u)[None, :, None], torch.as_tensor(self.state)[None])[0, :, 0].numpy().copy()
        p0 = self.position
        next_state = self._next_state(self.state, u)
        p1 = self._position(next_state)
        s = goal_fraction(p0, p1, self.goal, c.goal_tolerance)
        if s < 1.0:
            u = u * s
            next_state = self._next_state(self.state, u)
            p1 = self._position(next_state)
        robot = self.robot_state()
        before = self.people.positions
        after, velocities = self.people.step(c.dt, robot)
        ids = _ids(self.people)
        before[ids != self.people_ids[-1]] = np.nan  # a new person in its row did not walk here from the old one's place
        self._check_people(after, velocities)
        distance = segment_min_distance(p0, p1, before, after)
        min_distance = float(distance.min()) if distance.size else float("inf")
        counted = ~self._appearance_overlaps(before, after, p1)
        collided = bool(np.any(distance[counted] < self.collision_distances[counted]))
        wall = self.scene.static is not None and wall_contact(self.scene.static, p0, p1, c.robot_radius)
        self.state = next_state
        velocity = (p1 - p0) / c.dt
        self.acceleration = (velocity - self.velocity) / c.dt
        self.velocity = velocity
        self.tick += 1
        self.robot_positions.append(p1)
        self.robot_states.append(next_state.copy())
        self.controls.append(u)
        self.people_positions.append(np.asarray(after, dtype=np.float64).copy())
        self.people_velocities.append(np.asarray(velocities, dtype=np.float64).copy())
        self.people_ids.append(ids)
        self._note_radii()
        if collided:
            self.collision_ticks += 1
            if self.collision_time_s is None:
                self.collision_time_s = self.tick * c.dt
        if wall and self.wall_contact_time_s is None:
            self.wall_contact_time_s = self.tick * c.dt
        if collided and c.stop_on_collision:
            self.outcome = "collision"
        elif wall and c.stop_on_collision:
            self.outcome = "wall_collision"
        elif np.linalg.norm(p1 - self.goal) <= c.goal_tolerance or self.tick >= self.max_ticks:
            reached = np.linalg.norm(p1 - self.goal) <= c.goal_tolerance
            self.outcome = ("collision" if self.collision_ticks else "wall_collision" if self.wall_contact_time_s is not None
                            else "success" if reached else "timeout")
        return {"outcome": self.outcome, "min_distance": min_distance, "collided": collided, "wall": wall, "control": u}

    def _check_people(self, positions: np.ndarray, velocities: np.ndarray) -> None:
        """:class:`PeopleModelError` if a reactive person's new position or velocity (``[P, 2]``)
        is not finite (module docstring, 3.)."""
        if not self.people.reactive:
            return
        lost = np.flatnonzero(~np.all(np.isfinite(positions) & np.isfinite(velocities), axis=1))
        if lost.size:
            raise PeopleModelError(
                f"--humans {self.people.kind}: people {lost.tolist()} of scene {self.scene.name!r} got a non-finite "
                f"position or velocity at t = {(self.tick + 1) * self.config.dt:g} s; "
                "the people model cannot go on")

    def _appearance_overlaps(self, before: np.ndarray, after: np.ndarray, robot_end: np.ndarray) -> np.ndarray:
        """``[P]`` people whose distance this tick does not count as a collision: they appeared
        in it (or earlier) inside the collision distance and have not been apart since
        (module docstring, 4.); updates the counters for the next tick."""
        present_before = np.all(np.isfinite(before), axis=1)
        present_after = np.all(np.isfinite(after), axis=1)
        end = np.full(len(after), np.inf)
        end[present_after] = np.linalg.norm(after[present_after] - robot_end[None], axis=1)
        inside = end < self.collision_distances
        appeared = ~present_before & present_after & inside
        self.appearance_overlaps += int(appeared.sum())
        exempt = self._overlapping | appeared
        self._overlapping = exempt & present_after & inside
        return exempt

    # ------------------------------------------------------------------ records
    def headings(self) -> np.ndarray | None:
        """``[N+1]`` rad, a unicycle robot's heading at every tick so far; None for others."""
        if not isinstance(self.dynamics, Unicycle):
            return None
        return np.array([state[2] for state in self.robot_states])

    def _note_radii(self) -> None:
        for person, radius in zip(self.people_ids[-1], self.people_radii):
            self._radius_of.setdefault(int(person), float(radius))

    def person_radii(self) -> np.ndarray:
        """``[P]`` m each person's radius, in the rows of :meth:`trajectories`."""
        return np.array([self._radius_of[int(p)] for p in np.unique(np.stack(self.people_ids))]) if self.people_ids[0].size \
            else np.zeros(0)

    def trajectories(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """robot ``[2, N+1]`` m, controls ``[m, N]``, people ``[P, 2, N+1]`` m so far: one row
        per person, so where people were replaced in their rows (:mod:`cobl.sim.people`) each
        has its own row (by id), absent (NaN) before it came and after it left."""
        robot = np.stack(self.robot_positions, axis=-1)
        m = self.dynamics.control_dim
        controls = np.stack(self.controls, axis=-1) if self.controls else np.zeros((m, 0))
        people = np.stack(self.people_positions, axis=-1) if self.people_positions[0].size else np.zeros((0, 2, len(self.people_positions)))
        ids = np.stack(self.people_ids, axis=-1) if self.people_ids[0].size else np.zeros((0, people.shape[-1]), dtype=int)
        if np.all(ids == ids[:, :1]):
            return robot, controls, people
        persons, row_of = np.unique(ids, return_inverse=True)  # the original people first (ids 0..P−1)
        row_of = row_of.reshape(ids.shape)
        by_person = np.full((len(persons), 2, people.shape[-1]), np.nan)
        rows, ticks = np.indices(ids.shape)
        by_person[row_of, :, ticks] = people[rows, :, ticks]
        return robot, controls, by_person
