"""Value types of the closed loop: what the robot is, what it sees, and what an episode was.

Shapes (P people, N ticks, T plan steps, R replans):
  robot positions   ``[2, N+1]``   m     x_0 … x_N, one per tick boundary
  executed controls ``[2, N]``     m/s   u_0 … u_{N-1}, x_{k+1} = x_k + dt·u_k (single integrator)
  people positions  ``[P, 2, N+1]`` m    NaN where a person is absent (not yet in, or gone)
  plans             ``[R, 2, T+1]`` m    each replan's planned states (NaN for a failed replan)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

OUTCOMES: tuple[str, ...] = ("success", "collision", "wall_collision", "timeout", "planner_failure")


@dataclass(frozen=True)
class RobotState:
    """What reactive people see of the robot at the start of a tick.

    Attributes:
        position: ``[2]`` m.
        velocity: ``[2]`` m/s, the velocity executed in the previous tick (0 at the start).
        radius: m.
        goal: ``[2]`` m.
    """

    position: np.ndarray
    velocity: np.ndarray
    radius: float
    goal: np.ndarray


@dataclass(frozen=True)
class Observation:
    """What the robot knows at tick ``tick`` (time ``tick·dt``).

    Attributes:
        tick: index k of the tick about to be taken.
        time: s, ``k·dt``.
        robot_position, robot_velocity: ``[2]`` m, m/s (exact: the robot knows its own state).
        robot_state: ``[n]`` the dynamics state.
        goal: ``[2]`` m the true goal.
        people_positions: ``[P, 2]`` m observed (with noise); NaN for people absent or unseen.
        people_velocities: ``[P, 2]`` m/s their current velocities; NaN where unseen.
        future: ``[P, 2, T+1]`` m the true future of every person (NaN where absent), only
            when the simulator was configured with the ``full`` oracle predictor.
        identified: whether row p is the same person at every tick (the simulator's rows are);
            ``False`` for rows that are only the nearest people now (the Gymnasium env's
            observation), whose motion a predictor then takes from ``people_velocities``.
        people_radii: ``[P]`` m each person's radius, or None: all of the config's
            ``human_radius``.
        people_ids: ``[P]`` int the person in each row (a row whose id changes holds someone
            new: a predictor must not join the two), or None: the same person in a row throughout.
        robot_acceleration: ``[2]`` m/s², the change of ``robot_velocity`` over the last tick
            divided by dt (zero at the start, from rest), or None: unknown.
        robot_turn_rate: rad/s, a unicycle's turn rate ω over the last tick (zero at the start),
            or None: unknown or not a unicycle.
    """

    tick: int
    time: float
    robot_position: np.ndarray
    robot_velocity: np.ndarray
    robot_state: np.ndarray
    goal: np.ndarray
    people_positions: np.ndarray
    people_velocities: np.ndarray
    future: np.ndarray | None = None
    identified: bool = True
    people_radii: np.ndarray | None = None
    people_ids: np.ndarray | None = None
    robot_acceleration: np.ndarray | None = None
    robot_turn_rate: float | None = None

    @property
    def seen(self) -> np.ndarray:
        """``[P]`` bool, people whose position is observed this tick."""
        return np.all(np.isfinite(self.people_positions), axis=1)


@dataclass
class Episode:
    """One closed-loop episode (everything the metrics need, nothing planner-specific).

    Attributes:
        scene: scene name (``circle/5``, ``ucy/goal3``, ``replay/ped12`` …).
        planner: controller name.
        index: episode index within its run; seed: the run's seed.
        outcome: ``success`` | ``collision`` (with a person) | ``wall_collision`` (the robot's
            disc touched a wall, a polygon or an occupied map cell) | ``timeout`` |
            ``planner_failure`` (a replan raised or returned NaN and the episode did not
            collide; never a success).
        dt: s tick; robot, controls, people: see the module docstring.
        start, goal: ``[2]`` m.
        robot_radius, human_radius, goal_tolerance, timeout_s: the settings it ran with.
        collision_time_s: s, end time of the first tick with a collision (None if none).
        collision_ticks: ticks with a collision (> 1 only with ``stop_on_collision=False``).
        appearance_overlaps: recorded people who appeared already inside the collision
            distance (not collisions; :mod:`cobl.sim.world`, stage 4).
        replan_ticks: ``[R]`` ticks at which the controller replanned; replan_times_s ``[R]``
            s wall time of each (for the per-tick ``orca`` policy: every tick).
        plans: ``[R, 2, T+1]`` m planned states of each replan (``[R, 2, 0]`` for policies
            without plans).
        planner_failures: replans that raised or returned non-finite controls (the robot
            stood still until the next replan); failure_message: the first one's message.
        wall_time_s: s wall time of the whole loop (people, planner, bookkeeping).
        predictions: per replan, the ``[Q, 2, T+1]`` predicted people (only when recorded).
        metadata: scene details (seed of the scene, pedestrian id, …).
        static: the scene's walls, polygons and maps (for pictures), or None.
        headings: ``[N+1]`` rad, a unicycle's heading at every tick; None for robots without one.
        people_radii: ``[P]`` m each person's radius (rows of ``people``), or None: all
            ``human_radius``.
    """

    scene: str
    planner: str
    index: int
    seed: int
    outcome: str
    dt: float
    robot: np.ndarray
    controls: np.ndarray
    people: np.ndarray
    start: np.ndarray
    goal: np.ndarray
    robot_radius: float
    human_radius: float
    goal_tolerance: float
    timeout_s: float
    collision_time_s: float | None
    collision_ticks: int
    replan_ticks: np.ndarray
    replan_times_s: np.ndarray
    plans: np.ndarray
    planner_failures: int = 0
    failure_message: str | None = None
    appearance_overlaps: int = 0
    wall_time_s: float = 0.0
    predictions: list | None = None
    metadata: dict = field(default_factory=dict)
    static: object = None
    headings: np.ndarray | None = None
    people_radii: np.ndarray | None = None

    @property
    def ticks(self) -> int:
        """N, ticks simulated."""
        return int(self.controls.shape[-1])

    @property
    def duration_s(self) -> float:
        """s simulated time ``N·dt``."""
        return self.ticks * self.dt

    @property
    def collision_distance(self) -> float:
        return self.robot_radius + self.human_radius
