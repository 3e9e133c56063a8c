"""The simulator's settings: one frozen dataclass, one comment per field.

Units: metres, seconds, m/s. The radii follow CrowdNav (robot 0.3 m, people 0.3 m): a
collision is a centre distance below ``robot_radius + human_radius`` = 0.6 m.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from cobl.errors import ConfigError, quoted
from cobl.types import JERK_MAX, ROBOT_DYNAMICS, Robot

PREDICTORS: tuple[str, ...] = ("cv", "linear", "orca", "full")
GOAL_MODES: tuple[str, ...] = ("carrot", "goal")
MIN_TIMEOUT_S = 20.0  # s, the shortest default timeout
TIMEOUT_REFERENCE_SPEED = 1.0  # m/s, default timeout = max(20 s, 2 × straight-line time at this speed)


@dataclass(frozen=True)
class SimConfig:
    """Closed-loop settings (see :mod:`cobl.sim` for the tick)."""

    dt: float = 0.1  # s, one tick (= the planners' control period)
    horizon: int = 80  # steps of each open-loop plan (8 s)
    replan_every: int = 4  # ticks between two replans (0.4 s, the data's native period)
    predictor: str = "cv"  # people's futures: "cv" constant velocity, "linear" the fitted linear model, "orca" the
    #                        constant-velocity wishes resolved by ORCA among the people, "full" the
    #                        true future (replay only)
    goal_tolerance: float = 0.3  # m, success when the robot centre is this close to the goal
    timeout_s: float | None = None  # s; None: max(20 s, 2 × ‖goal − start‖ / 1 m/s)
    robot_radius: float = 0.3  # m (CrowdNav)
    human_radius: float = 0.3  # m (CrowdNav); collision below robot_radius + human_radius
    barrier_radius: float = 1.0  # m, the r the planners keep from people's centres (Scenario.barrier_radius)
    preferred_speed: float = 1.0  # m/s, the robot's cruise speed: sets the carrot distance (below)
    max_speed: float = 2.0  # m/s, the executed control's speed is clipped to this
    robot_dynamics: str = "single-integrator"  # the robot: "single-integrator" | "unicycle" | "double-integrator"
    omega_max: float = 2.0  # rad/s, the unicycle's turn-rate bound
    a_max: float = 3.0  # m/s², the double integrator's acceleration bound (and the start ramp's, below)
    j_max: float = JERK_MAX  # m/s³, how fast a plan told the robot's velocity may leave its acceleration (below)
    tell_extrapolated: bool = False  # tell the planners that the people's futures are predictions (the scenario's
    #                                  metadata known_index = 0): cobl-select then scores its candidates by the chance of
    #                                  intrusion under the deviation model and hedges with widening barriers
    start_from_velocity: bool | None = None  # plans are told the robot's velocity and acceleration and leave them at
    #                                          most a_max·dt and j_max·dt a step (Robot.start_ramp); False: a plan may
    #                                          start at any velocity; None: told for a unicycle (a differential drive
    #                                          cannot start at any speed), not for a single integrator
    goal_mode: str = "carrot"  # "carrot": plan to a point preferred_speed·horizon·dt ahead toward the goal
    #                            (an 8 s plan then cruises instead of decelerating); "goal": the goal itself
    sensing_radius: float | None = None  # m, people farther than this from the robot are unseen (None: all seen)
    sensing_surfaces: bool = False  # sensing_radius measured between the robot's and each person's surfaces
    #                                (CrowdNav++'s sensor range), not between centres
    position_noise: float = 0.0  # m, σ of the Gaussian noise on each observed position coordinate
    stop_on_collision: bool = True  # end the episode at the first collision (CrowdNav); else keep going
    invisible: bool = False  # reactive people ignore the robot (it is not inserted into ORCA / social force)
    samples: int = 1  # plans drawn per replan; with > 1 the safest (then least deviating) is executed
    approach_distance: float = 2.0  # m: within this distance of the goal (the final approach) a planner that refines
    #                                 some of its plans (cobl-select) aims at the goal itself, not the carrot past it,
    #                                 and refines every plan (0: never)
    record_predictions: bool = False  # keep every replan's prediction in the Episode (for animations)

    def __post_init__(self) -> None:
        positive = ("dt", "goal_tolerance", "robot_radius", "human_radius", "barrier_radius",
                    "preferred_speed", "max_speed", "omega_max", "a_max", "j_max")
        for name in positive:
            value = getattr(self, name)
            if not (_number(value) and value > 0):
                raise ConfigError(f"sim config {name}: expected a positive number, got {quoted(value)}")
        for name in ("horizon", "replan_every", "samples"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ConfigError(f"sim config {name}: expected a positive integer, got {quoted(value)}")
        if self.replan_every > self.horizon:
            raise ConfigError(f"sim config replan_every ({self.replan_every}) exceeds the plan horizon ({self.horizon})")
        if self.robot_dynamics not in ROBOT_DYNAMICS:
            raise ConfigError(f"sim config robot_dynamics: expected one of {', '.join(ROBOT_DYNAMICS)}, "
                              f"got {quoted(self.robot_dynamics)}")
        if self.predictor not in PREDICTORS:
            raise ConfigError(f"sim config predictor: expected one of {', '.join(PREDICTORS)}, got {quoted(self.predictor)}")
        if self.goal_mode not in GOAL_MODES:
            raise ConfigError(f"sim config goal_mode: expected one of {', '.join(GOAL_MODES)}, got {quoted(self.goal_mode)}")
        for name in ("timeout_s", "sensing_radius"):
            value = getattr(self, name)
            if value is not None and not (_number(value) and value > 0):
                raise ConfigError(f"sim config {name}: expected a positive number or None, got {quoted(value)}")
        if not (_number(self.approach_distance) and self.approach_distance >= 0):
            raise ConfigError(f"sim config approach_distance: expected a number >= 0, got {quoted(self.approach_distance)}")
        if not (_number(self.position_noise) and self.position_noise >= 0):
            raise ConfigError(f"sim config position_noise: expected a number >= 0, got {quoted(self.position_noise)}")
        if self.start_from_velocity is not None and not isinstance(self.start_from_velocity, (bool, np.bool_)):
            raise ConfigError(f"sim config start_from_velocity: expected true, false or null, got {quoted(self.start_from_velocity)}")
        for name in ("stop_on_collision", "invisible", "record_predictions", "tell_extrapolated", "sensing_surfaces"):
            value = getattr(self, name)
            if not isinstance(value, (bool, np.bool_)):
                raise ConfigError(f"sim config {name}: expected true or false, got {quoted(value)}")

    def robot(self, state=None, velocity=None, acceleration=None, turn_rate=None) -> Robot:
        """The robot as a planner sees it (:class:`~cobl.types.Robot`), in ``state [n]`` (the
        world's robot state: its heading or velocity; ``None``: at rest, facing the goal),
        moving at ``velocity [2]`` m/s, accelerating at ``acceleration [2]`` m/s² and (a
        unicycle) turning at ``turn_rate`` rad/s where :attr:`tells_velocity`."""
        heading = None
        told = None if velocity is None or not self.tells_velocity else _speed_limited(velocity, self.max_speed)
        accelerating = None if told is None or acceleration is None else tuple(map(float, acceleration))
        turning = None if told is None or turn_rate is None or self.robot_dynamics != "unicycle" else float(turn_rate)
        if state is not None and self.robot_dynamics == "unicycle":
            heading = float(state[2])
        if state is not None and self.robot_dynamics == "double-integrator":
            told, accelerating = (float(state[2]), float(state[3])), None
        return Robot(radius=self.robot_radius, max_speed=self.max_speed, dynamics=self.robot_dynamics, heading=heading,
                     velocity=told, omega_max=self.omega_max, a_max=self.a_max, acceleration=accelerating,
                     j_max=self.j_max, turn_rate=turning)

    @property
    def tells_velocity(self) -> bool:
        """Whether plans are told the robot's velocity (:attr:`start_from_velocity`; by default
        for a unicycle only)."""
        if self.start_from_velocity is None:
            return self.robot_dynamics == "unicycle"
        return bool(self.start_from_velocity)

    @property
    def collision_distance(self) -> float:
        """m, centre distance below which the robot and a person collide."""
        return self.robot_radius + self.human_radius

    @property
    def carrot_distance(self) -> float:
        """m, how far ahead the planners' goal is placed in ``goal_mode="carrot"``."""
        return self.preferred_speed * self.horizon * self.dt

    def timeout_for(self, start, goal, scene_timeout: float | None = None) -> float:
        """s, the episode's timeout: this config's ``timeout_s``, else the scene's, else
        ``max(20 s, 2 × ‖goal − start‖ / 1 m/s)``."""
        if self.timeout_s is not None:
            return float(self.timeout_s)
        if scene_timeout is not None:
            return float(scene_timeout)
        distance = float(np.linalg.norm(np.asarray(goal, float) - np.asarray(start, float)))
        return max(MIN_TIMEOUT_S, 2.0 * distance / TIMEOUT_REFERENCE_SPEED)

    def replace(self, **changes) -> "SimConfig":
        """This config with ``changes``; :class:`ConfigError` for an unknown field (listing the
        known ones) or a bad value."""
        known = [f.name for f in dataclasses.fields(self)]
        unknown = sorted(set(changes) - set(known))
        if unknown:
            raise ConfigError(f"unknown sim config field(s) {quoted(unknown)}; known: {', '.join(known)}")
        return dataclasses.replace(self, **changes)


def _number(value) -> bool:
    """``value`` is a finite real number (not a bool; an int too large for a float is not)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def _speed_limited(velocity, limit: float) -> tuple[float, float]:
    """``velocity [2]`` m/s scaled down to ``limit`` m/s where it is faster (rounding)."""
    v = np.asarray(velocity, dtype=np.float64).reshape(2)
    speed = float(np.hypot(*v))
    return tuple(float(x) for x in (v * limit / speed if speed > limit else v))
