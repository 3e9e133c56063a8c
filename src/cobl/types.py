"""Core value types shared by every layer.

Shape conventions (used throughout the package):
  controls  ``[n, 2, T]``          the robot's controls u_0 … u_{T-1}: single-integrator
                                   velocities m/s (the paper's, and the default), unicycle
                                   (v m/s, ω rad/s) or double-integrator accelerations m/s²
  states    ``[n, 2, T+1]``  m     positions x_0 … x_T the controls drive (:meth:`Robot.positions`;
                                   x_{t+1} = x_t + dt·u_t for the single integrator)
  obstacles ``[Q, 2, T+1]``  m     obstacle centre positions over the horizon; NaN where an
                                   obstacle is absent (it entered late or left early)
Arrays are NumPy ``float64`` at this level; the diffusion code works on torch tensors and
converts at the planner boundary.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from cobl.geometry import StaticGeometry

DT = 0.1  # s, control period used throughout the paper
HORIZON = 80  # steps, 8 s plans
# m, the largest |x| or |y| accepted from a user's file (ETH/UCY data or scenario JSON):
# 10 km, far beyond any scene, and small enough that distances and plots stay finite
MAX_COORDINATE = 1e4


def _as_points(value, name: str, length: int | None = None) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (2,):
        raise ValueError(f"{name} must be a 2-vector [x, y], got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


ROBOT_DYNAMICS: tuple[str, ...] = ("single-integrator", "unicycle", "double-integrator")
JERK_MAX = 10.0  # m/s³, Robot.j_max


@dataclass(frozen=True)
class Robot:
    """The robot a scenario plans for: what it is, and how it is moving at the start.

    Attributes:
        radius: m, the disc around the robot's centre that must not touch a wall, a polygon or
            an occupied map cell (people keep the scenario's barrier and collision radii, which
            are centre distances).
        max_speed: m/s, the speed limit (‖u‖ of the single integrator; v of the unicycle, ‖v‖
            of the double integrator).
        dynamics: ``single-integrator`` (the paper's: controls are velocities),
            ``unicycle`` (differential drive: forward speed v ≥ 0 and turn rate ω) or
            ``double-integrator`` (controls are accelerations); :mod:`cobl.dynamics`.
        heading: rad, the unicycle's heading at the start; ``None``: facing the goal.
        velocity: ``(vx, vy)`` m/s, the robot's velocity at the start; ``None`` (default):
            unknown (a double integrator then starts at rest). Where it is known, a plan starts
            from it (:meth:`start_ramp`): the double integrator's is its state, the single
            integrator's first control and the unicycle's first speed are within ``a_max·dt`` of it.
        acceleration: ``(ax, ay)`` m/s², the robot's acceleration at the start, known only with
            its ``velocity``; ``None`` (default): unknown. Where it is known, the single
            integrator's and the unicycle's plans also leave it at most ``j_max`` (:meth:`start_ramp`).
        omega_max: rad/s, the unicycle's turn-rate bound.
        a_max: m/s², the acceleration bound (the double integrator's control bound; how fast the
            other robots' plans may leave their known velocity).
        j_max: m/s³, how fast a plan may leave the robot's known acceleration.
        turn_rate: rad/s, the unicycle's turn rate ω at the start, known only with its
            ``velocity``; ``None`` (default): unknown. Where it is known, a plan's ω leaves it by
            at most ``j_max / max_speed`` rad/s² (:meth:`turn_ramp`).
    """

    radius: float = 0.3
    max_speed: float = 2.0
    dynamics: str = "single-integrator"
    heading: float | None = None
    velocity: tuple[float, float] | None = None
    omega_max: float = 2.0
    a_max: float = 3.0
    acceleration: tuple[float, float] | None = None
    j_max: float = JERK_MAX
    turn_rate: float | None = None

    def __post_init__(self) -> None:
        for name in ("radius", "max_speed", "omega_max", "a_max", "j_max"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (np.isfinite(value) and value > 0):
                raise ValueError(f"robot {name} must be a positive number, got {value!r}")
        if self.dynamics not in ROBOT_DYNAMICS:
            raise ValueError(f"robot dynamics must be one of {', '.join(ROBOT_DYNAMICS)}, got {self.dynamics!r}")
        if self.heading is not None and not (isinstance(self.heading, (int, float)) and not isinstance(self.heading, bool)
                                             and np.isfinite(self.heading)):
            raise ValueError(f"robot heading must be a finite number of radians or None, got {self.heading!r}")
        if self.velocity is None:
            if self.acceleration is not None or self.turn_rate is not None:
                name = "acceleration" if self.acceleration is not None else "turn_rate"
                raise ValueError(f"robot {name} is known only with its velocity; velocity is None")
            return
        if self.turn_rate is not None:
            if self.dynamics != "unicycle":
                raise ValueError(f"robot turn_rate is a unicycle's; this robot is a {self.dynamics}")
            if isinstance(self.turn_rate, bool) or not isinstance(self.turn_rate, (int, float)) \
                    or not np.isfinite(self.turn_rate):
                raise ValueError(f"robot turn_rate must be a finite number of rad/s or None, got {self.turn_rate!r}")
            object.__setattr__(self, "turn_rate", float(np.clip(self.turn_rate, -self.omega_max, self.omega_max)))
        velocity = tuple(float(v) for v in np.asarray(self.velocity, dtype=np.float64).reshape(-1))
        if len(velocity) != 2 or not all(np.isfinite(velocity)):
            raise ValueError(f"robot velocity must be two finite numbers (m/s) or None, got {self.velocity!r}")
        if np.hypot(*velocity) > self.max_speed + 1e-9:
            raise ValueError(f"robot velocity {list(velocity)} is faster than its max_speed {self.max_speed} m/s")
        object.__setattr__(self, "velocity", velocity)
        if self.acceleration is not None:
            acceleration = tuple(float(a) for a in np.asarray(self.acceleration, dtype=np.float64).reshape(-1))
            if len(acceleration) != 2 or not all(np.isfinite(acceleration)):
                raise ValueError(f"robot acceleration must be two finite numbers (m/s²) or None, got {self.acceleration!r}")
            object.__setattr__(self, "acceleration", acceleration)

    def model(self, dt: float):
        """Its :mod:`cobl.dynamics` model at step ``dt`` s, with its limits."""
        from cobl.dynamics import make_dynamics

        return make_dynamics(self.dynamics, dt, self.max_speed, self.omega_max, self.a_max)  # v ≥ 0: forward only

    def initial_state(self, start, goal) -> np.ndarray:
        """``[n]``: its state at ``start [2]`` m (position; then the unicycle's heading, facing
        ``goal [2]`` m unless :attr:`heading` says; the double integrator's velocity)."""
        start = np.asarray(start, dtype=np.float64)
        if self.dynamics == "unicycle":
            heading = self.heading
            if heading is None:
                delta = np.asarray(goal, dtype=np.float64) - start
                heading = float(np.arctan2(delta[1], delta[0])) if np.any(delta) else 0.0
            return np.array([start[0], start[1], heading])
        if self.dynamics == "double-integrator":
            return np.array([start[0], start[1], *(self.velocity or (0.0, 0.0))])
        return start.copy()

    def start_ramp(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray | None] | None:
        """How a plan must leave the robot's known :attr:`velocity`: ``(current [2], ramped [2]
        bool, trend [2] or None)``, the control it has now, which of its channels must change by
        at most ``a_max·dt`` a step from it (the single integrator's velocity, both channels; the
        unicycle's speed, the first) and, where :attr:`acceleration` is known, how much those
        change a step now (acceleration·dt; the unicycle's along its heading), which a plan leaves
        by at most ``j_max·dt²`` a step (:func:`cobl.dynamics.ramp_from` applies both); ``None``
        where nothing constrains the first control (velocity unknown, or a double integrator,
        whose state already holds its velocity)."""
        if self.velocity is None or self.dynamics == "double-integrator":
            return None
        a = None if self.acceleration is None else np.asarray(self.acceleration, dtype=np.float64)
        if self.dynamics == "unicycle":
            if self.heading is None:
                speed = float(np.hypot(*self.velocity))
                along = np.asarray(self.velocity) / speed if speed > 0 else np.zeros(2)
            else:
                along = np.array([np.cos(self.heading), np.sin(self.heading)])
                speed = max(0.0, float(np.dot(self.velocity, along)))  # along the heading
            trend = None if a is None else np.array([float(np.dot(a, along)) * dt, 0.0])
            return np.array([speed, 0.0]), np.array([True, False]), trend
        return np.asarray(self.velocity, dtype=np.float64), np.array([True, True]), None if a is None else a * dt

    def turn_ramp(self, dt: float) -> tuple[float, float] | None:
        """How a unicycle's plan must leave its known :attr:`turn_rate`: ``(ω now rad/s, step
        rad/s)``, its ω at step t within ``step·(t + 1)`` of ω now, ``step = j_max·dt /
        max_speed``. A jump Δω of the turn rate at speed v jumps the acceleration by v·Δω (its
        part across the heading), so at top speed the first step's jerk stays within ``j_max``;
        5 rad/s² at the defaults, a differential drive's usual angular acceleration bound.
        ``None`` where the turn rate is unknown."""
        if self.turn_rate is None:
            return None
        return float(self.turn_rate), self.j_max * dt / self.max_speed

    def positions(self, start, goal, controls, dt: float) -> np.ndarray:
        """``controls [n, 2, T]`` driven from :meth:`initial_state` -> positions ``[n, 2, T+1]`` m."""
        import torch

        u = torch.as_tensor(np.asarray(controls, dtype=np.float64))
        state = self.initial_state(start, goal)
        x0 = torch.as_tensor(np.broadcast_to(state, (u.shape[0], len(state))).copy())
        dynamics = self.model(dt)
        return dynamics.position(dynamics.rollout(x0, u)).numpy()


@dataclass(frozen=True)
class Scenario:
    """One planning problem.

    Attributes:
        name: human-readable identifier (``single-agent``, ``ucy/goal3`` …).
        start: ``[2]`` m robot start position.
        goal: ``[2]`` m robot goal position.
        obstacles: ``[Q, 2, T+1]`` m true obstacle trajectories (used by the metrics).
        known_obstacles: ``[Q, 2, T+1]`` m the trajectories the planner may use; equal to
            ``obstacles`` under full knowledge, extrapolated under partial knowledge.
        dt: s control period.
        horizon: T, number of control steps.
        barrier_radius: m radius r in the barrier h = ‖x − x_q‖² − r² used by planners.
        collision_radius: m centre distance below which an episode counts as a collision.
        reference_states: optional ``[2, T+1]`` m a recorded trajectory (the ``human`` rows).
        robot: the :class:`Robot` (radius, speed limit).
        static: the walls, polygons and maps of the place
            (:class:`~cobl.geometry.StaticGeometry`); ``None`` in open space.
    """

    name: str
    start: np.ndarray
    goal: np.ndarray
    obstacles: np.ndarray
    known_obstacles: np.ndarray | None = None
    dt: float = DT
    horizon: int = HORIZON
    barrier_radius: float = 1.0
    collision_radius: float = 1.0
    reference_states: np.ndarray | None = None
    robot: Robot = field(default_factory=Robot)
    static: "StaticGeometry | None" = field(default=None, compare=False)
    metadata: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", _as_points(self.start, "start"))
        object.__setattr__(self, "goal", _as_points(self.goal, "goal"))
        if not (isinstance(self.dt, (int, float)) and np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt must be a positive number of seconds, got {self.dt!r}")
        if not (isinstance(self.horizon, (int, np.integer)) and self.horizon > 0):
            raise ValueError(f"horizon must be a positive integer, got {self.horizon!r}")
        for radius in ("barrier_radius", "collision_radius"):
            value = getattr(self, radius)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{radius} must be positive, got {value!r}")
        obstacles = np.asarray(self.obstacles, dtype=np.float64)
        if obstacles.size == 0:
            obstacles = np.zeros((0, 2, self.horizon + 1))
        expected = (2, self.horizon + 1)
        if obstacles.ndim != 3 or obstacles.shape[1:] != expected:
            raise ValueError(
                f"obstacles must have shape [Q, 2, {self.horizon + 1}], got {obstacles.shape}"
            )
        object.__setattr__(self, "obstacles", obstacles)
        known = obstacles if self.known_obstacles is None else np.asarray(self.known_obstacles, dtype=np.float64)
        if known.shape != obstacles.shape:
            raise ValueError(
                f"known_obstacles must match obstacles' shape {obstacles.shape}, got {known.shape}"
            )
        object.__setattr__(self, "known_obstacles", known)
        if self.reference_states is not None:
            ref = np.asarray(self.reference_states, dtype=np.float64)
            if ref.shape != expected:
                raise ValueError(f"reference_states must have shape {list(expected)}, got {ref.shape}")
            object.__setattr__(self, "reference_states", ref)

    @property
    def num_obstacles(self) -> int:
        return int(self.obstacles.shape[0])

    @property
    def known_obstacle_velocities(self) -> np.ndarray:
        """``[Q, 2, T]`` m/s finite-difference velocities of the known obstacle trajectories."""
        return np.diff(self.known_obstacles, axis=-1) / self.dt


@dataclass(frozen=True)
class Plan:
    """The output of a planner for one scenario.

    Attributes:
        planner: registry name of the planner that made it.
        controls: ``[n, 2, T]`` m/s.
        states: ``[n, 2, T+1]`` m, the integration of ``controls`` from the scenario's start.
        plan_time_s: ``[n]`` s wall time attributed to each sample (batch time / n for
            batched planners).
        info: planner diagnostics as counts over the plan's samples, e.g.
            ``{"qp_infeasible_steps": 3, "speed_limited_steps": 0}`` for the CBF-QP; the
            benchmark sums them per planner into ``results.json``.
    """

    planner: str
    controls: np.ndarray
    states: np.ndarray
    plan_time_s: np.ndarray
    info: dict[str, int] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        controls = np.asarray(self.controls, dtype=np.float64)
        states = np.asarray(self.states, dtype=np.float64)
        if controls.ndim != 3 or controls.shape[1] != 2:
            raise ValueError(f"controls must have shape [n, 2, T], got {controls.shape}")
        n, _, T = controls.shape
        if states.shape != (n, 2, T + 1):
            raise ValueError(f"states must have shape [{n}, 2, {T + 1}], got {states.shape}")
        times = np.broadcast_to(np.asarray(self.plan_time_s, dtype=np.float64), (n,)).copy()
        object.__setattr__(self, "controls", controls)
        object.__setattr__(self, "states", states)
        object.__setattr__(self, "plan_time_s", times)

    @property
    def n_samples(self) -> int:
        return int(self.controls.shape[0])
