"""People around the robot, behind one protocol: ``step(dt, robot) -> (positions, velocities)``.

* :class:`ReplayPeople` — recorded tracks, non-reactive (they walk through the robot).
* :class:`ORCAPeople` — RVO2's ORCA (``pyrvo``) with CrowdNav's parameters (neighbour distance
  10 m, 10 neighbours, time horizons 5 s, radius 0.3 m + 0.01 m, preferred velocity toward the
  goal, slowing within 1 s of it; other values through :class:`ORCAParameters`). A protocol's
  ``rules`` may change their goals and replace people as they walk (CrowdNav++'s, in
  :mod:`cobl.sim.protocols`). A visible robot is an ORCA agent whose position and velocity
  are overwritten every tick with the robot's (its preferred velocity is its current one, as in
  CrowdNav, so people expect it to keep going); an ``invisible`` robot is not inserted.
* :class:`SocialForcePeople` — ``pysocialforce``'s extended social force model (desired force,
  pedestrian repulsion, no groups, no walls) at the simulator's tick; a visible robot is one
  more pedestrian whose state is overwritten every tick.

Positions and velocities are ``[P, 2]`` m and m/s, NaN for a person absent at that tick. Row p
holds person ``ids[p]``; a row whose person is replaced (a respawn) gets a new id, so the world
and the predictors do not take the jump for motion.
Reactive people never vanish; people standing at their goal stay there. Reactive people whose
starts lie within half of :data:`SEPARATION` of an earlier person's are moved apart first
(:func:`separate`): pysocialforce divides by the distance between two people (coincident
people become NaN after one tick) and ORCA, in float32, moves coincident agents as one. Should
a model still return a non-finite position or velocity, the world raises
:class:`PeopleModelError` instead of letting the person vanish.
"""

from __future__ import annotations

import logging
import os
import tempfile
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from cobl.errors import CoblError, ConfigError
from cobl.extras import check_installed
from cobl.sim.records import RobotState

HUMAN_KINDS: tuple[str, ...] = ("replay", "orca", "sf")
# m, the step by which a reactive person's start is moved off an earlier one (module docstring):
# 1 cm, far below a person's 0.3 m radius, yet 10 float32 steps at the ±10 km coordinate bound
SEPARATION = 0.01

# CrowdNav's ORCA parameters (crowd_sim/envs/policy/orca.py defaults).
ORCA_NEIGHBOR_DIST = 10.0  # m
ORCA_MAX_NEIGHBORS = 10
ORCA_TIME_HORIZON = 5.0  # s
ORCA_TIME_HORIZON_OBST = 5.0  # s
ORCA_RADIUS_MARGIN = 0.01  # m added to every agent's radius (CrowdNav's "radius + 0.01 + safety_space")


@dataclass(frozen=True)
class ORCAParameters:
    """The people's ORCA settings (defaults: CrowdNav's, above)."""

    neighbor_dist: float = ORCA_NEIGHBOR_DIST  # m
    max_neighbors: int = ORCA_MAX_NEIGHBORS
    time_horizon: float = ORCA_TIME_HORIZON  # s
    time_horizon_obst: float = ORCA_TIME_HORIZON_OBST  # s
    safety_space: float = 0.0  # m added to every person's radius beyond ORCA_RADIUS_MARGIN

    def agent(self, radius: float, max_speed: float) -> tuple:
        """``add_agent``'s arguments after the position, for a person of ``radius`` m."""
        return (self.neighbor_dist, self.max_neighbors, self.time_horizon, self.time_horizon_obst,
                float(radius) + ORCA_RADIUS_MARGIN + self.safety_space, float(max_speed))


class PeopleModelError(CoblError, RuntimeError):
    """A reactive people model returned a non-finite position or velocity (module docstring);
    the message names the model, the scene, the people and the tick."""


class People(Protocol):
    """The people of one episode."""

    kind: str  # the --humans name
    reactive: bool
    radii: np.ndarray  # [P] m, each row's person's radius
    ids: np.ndarray  # [P] int, the person each row holds now (a new id when a person is replaced)

    @property
    def positions(self) -> np.ndarray:
        """``[P, 2]`` m now (NaN: absent)."""
        ...

    @property
    def velocities(self) -> np.ndarray:
        """``[P, 2]`` m/s now (NaN: absent)."""
        ...

    def step(self, dt: float, robot: RobotState) -> tuple[np.ndarray, np.ndarray]:
        """Advance one tick of ``dt`` s seeing ``robot`` at the tick's start; returns the new
        positions and velocities."""
        ...

    def future(self, horizon: int) -> np.ndarray | None:
        """``[P, 2, horizon+1]`` m the true positions from now on (NaN where absent), or None
        when the future depends on the robot (reactive people)."""
        ...


def preferred_velocity(position: np.ndarray, goal: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """``[P, 2]`` m/s toward ``goal`` at ``speed``, and ``goal − position`` (m/s, i.e. reaching it
    in one second) once the goal is closer than ``speed`` × 1 s (CrowdNav's rule)."""
    delta = goal - position
    distance = np.linalg.norm(delta, axis=1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(distance > speed[:, None], speed[:, None] / distance, 1.0)
    return delta * scale


class ReplayPeople:
    """Recorded tracks ``[P, 2, N]`` m at the simulator's tick; velocity = backward difference
    (forward at a track's first point); absent before and after the recording."""

    kind = "replay"
    reactive = False

    def __init__(self, tracks: np.ndarray, dt: float, radius: float = 0.3) -> None:
        tracks = np.asarray(tracks, dtype=np.float64)
        if tracks.ndim != 3 or tracks.shape[1] != 2:
            raise ValueError(f"tracks must have shape [P, 2, N], got {tracks.shape}")
        self.tracks = tracks
        self.dt = float(dt)
        self.radii = np.full(tracks.shape[0], float(radius))
        self.ids = np.arange(tracks.shape[0])
        self.tick = 0
        P, _, N = tracks.shape
        padded = np.concatenate([tracks, np.full((P, 2, 1), np.nan)], axis=-1)
        backward = np.full((P, 2, N), np.nan)
        backward[:, :, 1:] = np.diff(tracks, axis=-1) / self.dt
        forward = np.diff(padded, axis=-1) / self.dt  # [P, 2, N]
        self._velocities = np.where(np.isfinite(backward), backward, forward)
        self._velocities[~np.isfinite(tracks)] = np.nan

    def _column(self, array: np.ndarray, k: int) -> np.ndarray:
        if k < array.shape[-1]:
            return array[:, :, k].copy()
        return np.full(array.shape[:2], np.nan)

    @property
    def positions(self) -> np.ndarray:
        return self._column(self.tracks, self.tick)

    @property
    def velocities(self) -> np.ndarray:
        return self._column(self._velocities, self.tick)

    def step(self, dt: float, robot: RobotState) -> tuple[np.ndarray, np.ndarray]:
        if abs(dt - self.dt) > 1e-9:
            raise ValueError(f"replay tracks are sampled every {self.dt} s, cannot step {dt} s")
        self.tick += 1
        return self.positions, self.velocities

    def future(self, horizon: int) -> np.ndarray:
        P, _, N = self.tracks.shape
        out = np.full((P, 2, horizon + 1), np.nan)
        available = max(0, min(horizon + 1, N - self.tick))
        out[:, :, :available] = self.tracks[:, :, self.tick : self.tick + available]
        return out


def separate(starts: np.ndarray) -> np.ndarray:
    """``starts [P, 2]`` m with each start closer than ``SEPARATION / 2`` to an earlier one
    moved by :data:`SEPARATION` along +x until it is not (deterministic; others unchanged)."""
    out = np.array(starts, dtype=np.float64).reshape(-1, 2)
    for p in range(1, len(out)):
        while np.any(np.linalg.norm(out[:p] - out[p], axis=1) < SEPARATION / 2):
            out[p, 0] += SEPARATION
    return out


def _set_walkers(people, starts, goals, speeds, radius, visible: bool) -> None:
    """The inputs every reactive crowd keeps: ``starts`` (:func:`separate`), ``goals``
    ``[P, 2]`` m, ``speeds`` ``[P]`` m/s (float64), ``radius`` (m, one for all or ``[P]``, kept
    as ``radii [P]``) and ``visible``."""
    people.starts = separate(starts)
    people.goals = np.asarray(goals, dtype=np.float64).reshape(-1, 2)
    people.speeds = np.asarray(speeds, dtype=np.float64).reshape(-1)
    people.radii = np.broadcast_to(np.asarray(radius, dtype=np.float64), people.speeds.shape).copy()
    people.ids = np.arange(len(people.speeds))
    people.visible = bool(visible)


def add_orca_walls(sim, walls: np.ndarray | None) -> None:
    """Give an RVO2 simulator the segments ``walls [K, 2, 2]`` m as obstacles (two-vertex
    obstacles are lines to RVO2) and build its obstacle tree."""
    if walls is None or not len(walls):
        return
    for a, b in np.asarray(walls, dtype=np.float64):
        sim.add_obstacle([tuple(map(float, a)), tuple(map(float, b))])
    sim.process_obstacles()


class ORCAPeople:
    """People driven by ORCA (module docstring).

    Args:
        starts, goals: ``[P, 2]`` m (every row finite).
        speeds: ``[P]`` m/s preferred (and maximum) speeds.
        dt: s tick.
        radius: m person radius, one for all or ``[P]``.
        visible: insert the robot as an ORCA agent.
        orca: :class:`ORCAParameters` (default CrowdNav's).
        rules: an object whose ``after_step(people, time_s, robot)`` may change goals
            (:meth:`set_goal`) and replace people (:meth:`replace`) after each tick, or None.
    """

    kind = "orca"
    reactive = True

    def __init__(self, starts, goals, speeds, dt: float, radius: float = 0.3, visible: bool = True,
                 walls: np.ndarray | None = None, orca: ORCAParameters | None = None, rules=None) -> None:
        check_installed("pyrvo")
        import pyrvo

        _set_walkers(self, starts, goals, speeds, radius, visible)
        self.orca = orca or ORCAParameters()
        self.rules = rules
        self.time_s = 0.0
        P = self.starts.shape[0]
        self.sim = pyrvo.RVOSimulator(float(dt), *self.orca.agent(float(self.radii.max(initial=0.3)), 1.0))
        add_orca_walls(self.sim, walls)
        for p in range(P):
            self.sim.add_agent(tuple(self.starts[p]), *self.orca.agent(self.radii[p], self.speeds[p]), (0.0, 0.0))
        self.robot_agent: int | None = None
        self._positions = self.starts.copy()
        self._velocities = np.zeros_like(self.starts)
        self._next_id = P

    def set_goal(self, p: int, goal) -> None:
        """Person ``p`` walks to ``goal [2]`` m from now on."""
        self.goals[p] = np.asarray(goal, dtype=np.float64)

    def replace(self, p: int, start, goal, speed: float, radius: float) -> None:
        """Row ``p`` holds a new person from now on: at ``start [2]`` m, at rest, walking to
        ``goal [2]`` m at ``speed`` m/s, of ``radius`` m, under a new id."""
        self._positions[p] = np.asarray(start, dtype=np.float64)
        self._velocities[p] = 0.0
        self.goals[p] = np.asarray(goal, dtype=np.float64)
        self.speeds[p], self.radii[p] = float(speed), float(radius)
        self.ids[p] = self._next_id
        self._next_id += 1
        args = self.orca.agent(radius, speed)
        self.sim.set_agent_position(p, tuple(map(float, self._positions[p])))
        self.sim.set_agent_velocity(p, (0.0, 0.0))
        self.sim.set_agent_radius(p, args[4])
        self.sim.set_agent_max_speed(p, args[5])

    @property
    def positions(self) -> np.ndarray:
        return self._positions.copy()

    @property
    def velocities(self) -> np.ndarray:
        return self._velocities.copy()

    def step(self, dt: float, robot: RobotState) -> tuple[np.ndarray, np.ndarray]:
        P = self._positions.shape[0]
        if self.visible:
            speed = max(float(np.linalg.norm(robot.velocity)), 1e-3)
            position, velocity = tuple(map(float, robot.position)), tuple(map(float, robot.velocity))
            if self.robot_agent is None:
                self.robot_agent = self.sim.add_agent(position, *self.orca.agent(robot.radius, speed), velocity)
            self.sim.set_agent_position(self.robot_agent, position)
            self.sim.set_agent_velocity(self.robot_agent, velocity)
            self.sim.set_agent_max_speed(self.robot_agent, speed)
            self.sim.set_agent_pref_velocity(self.robot_agent, velocity)
        pref = preferred_velocity(self._positions, self.goals, self.speeds)
        for p in range(P):
            self.sim.set_agent_pref_velocity(p, (float(pref[p, 0]), float(pref[p, 1])))
        self.sim.do_step()
        for p in range(P):
            pos, vel = self.sim.get_agent_position(p), self.sim.get_agent_velocity(p)
            self._positions[p] = (pos.x, pos.y)
            self._velocities[p] = (vel.x, vel.y)
        self.time_s += dt
        if self.rules is not None:
            self.rules.after_step(self, self.time_s, robot)
        return self.positions, self.velocities

    def future(self, horizon: int) -> None:
        return None


_PYSOCIALFORCE = None


def import_pysocialforce():
    """``pysocialforce``, imported without its import-time side effects: it sets the ROOT
    logger to DEBUG with a console handler and opens ``file.log`` in the current folder. The
    import runs in a temporary folder and the root logger is restored afterwards.

    Its helpers are numba ``@njit`` functions without a compile cache: compiling them costs
    5–10 s in every process, more than the plain-Python helpers cost over hundreds of
    episodes of 21 agents (2.4 ms per step against 0.5 ms, measured on the reference
    machine). They are therefore decorated with numba's JIT disabled (``numba.config``,
    restored right after), unless ``COBL_SF_JIT=1``.
    """
    global _PYSOCIALFORCE
    if _PYSOCIALFORCE is None:
        check_installed("pysocialforce", "numba")
        root = logging.getLogger()
        level, handlers = root.level, list(root.handlers)
        disabled = logging.root.manager.disable
        cwd = os.getcwd()
        with tempfile.TemporaryDirectory() as folder:
            os.chdir(folder)
            logging.disable(logging.CRITICAL)  # what other modules log while the root is at DEBUG
            import numba

            jit_disabled = numba.config.DISABLE_JIT
            numba.config.DISABLE_JIT = jit_disabled or os.environ.get("COBL_SF_JIT") != "1"
            try:
                import pysocialforce
            finally:
                numba.config.DISABLE_JIT = jit_disabled
                os.chdir(cwd)
                logging.disable(disabled)
                for handler in list(root.handlers):
                    if handler not in handlers:
                        root.removeHandler(handler)
                        handler.close()
                root.setLevel(level)
        _PYSOCIALFORCE = pysocialforce
    return _PYSOCIALFORCE


class SocialForcePeople:
    """People driven by ``pysocialforce`` (module docstring); same arguments as :class:`ORCAPeople`.

    pysocialforce caps each person's speed at 1.3 × its initial speed, so people start moving
    toward their goal at their preferred speed; they stop within 0.5 m of it (its rule).
    """

    kind = "sf"
    reactive = True

    def __init__(self, starts, goals, speeds, dt: float, radius: float = 0.3, visible: bool = True,
                 robot_start=None, robot_goal=None, walls: np.ndarray | None = None) -> None:
        psf = import_pysocialforce()
        _set_walkers(self, starts, goals, speeds, radius, visible)
        if len(self.radii) and np.ptp(self.radii) > 0:
            raise ConfigError("--humans sf: pysocialforce gives every person one radius; this scene's people differ "
                              f"({self.radii.min():g}–{self.radii.max():g} m); use --humans orca")
        P = self.starts.shape[0]
        delta = self.goals - self.starts
        distance = np.linalg.norm(delta, axis=1, keepdims=True)
        with np.errstate(divide="ignore", invalid="ignore"):
            v0 = np.where(distance > 0, delta / np.where(distance > 0, distance, 1.0), 0.0) * self.speeds[:, None]
        state = np.concatenate([self.starts, v0, self.goals], axis=1)  # [P, 6]
        if self.visible:
            rs = np.zeros(2) if robot_start is None else np.asarray(robot_start, float)
            rg = rs if robot_goal is None else np.asarray(robot_goal, float)
            state = np.concatenate([state, np.concatenate([rs, [1.0, 0.0], rg])[None]], axis=0)
        self.P = P
        obstacles = None if walls is None or not len(walls) else [
            (float(a[0]), float(b[0]), float(a[1]), float(b[1])) for a, b in np.asarray(walls, dtype=np.float64)]
        with np.errstate(divide="ignore", invalid="ignore"):
            self.sim = psf.Simulator(state, obstacles=obstacles)
            self.sim.config.config.setdefault("scene", {})["enable_group"] = False
            self.sim.scene_config = self.sim.config.sub_config("scene")
            self.sim.forces = self.sim.make_forces(self.sim.config)
        self.sim.peds.step_width = float(dt)
        self.sim.peds.agent_radius = float(self.radii[0]) if len(self.radii) else 0.3

    @property
    def positions(self) -> np.ndarray:
        return self.sim.peds.state[: self.P, 0:2].copy()

    @property
    def velocities(self) -> np.ndarray:
        return self.sim.peds.state[: self.P, 2:4].copy()

    def step(self, dt: float, robot: RobotState) -> tuple[np.ndarray, np.ndarray]:
        self.sim.peds.step_width = float(dt)
        if self.visible:
            self.sim.peds.state[self.P, 0:2] = robot.position
            self.sim.peds.state[self.P, 2:4] = robot.velocity
            self.sim.peds.state[self.P, 4:6] = robot.goal
        with np.errstate(divide="ignore", invalid="ignore"):
            self.sim.step()
        self.sim.peds.ped_states.clear()  # pysocialforce keeps every past state; we record our own
        self.sim.peds.group_states.clear()
        return self.positions, self.velocities

    def future(self, horizon: int) -> None:
        return None


def make_people(kind: str, scene, dt: float, radius: float = 0.3, invisible: bool = False) -> People:
    """The people of ``scene`` driven by ``kind`` (``replay`` | ``orca`` | ``sf``), each of the
    scene's ``people_radius`` where it has them, else of ``radius`` m.

    Raises:
        ConfigError: ``replay`` on a scene without recorded tracks, or a reactive kind on a
            scene whose present people lack goals.
    """
    if kind not in HUMAN_KINDS:
        raise ConfigError(f"--humans: expected one of {', '.join(HUMAN_KINDS)}, got {kind!r}")
    if kind == "replay":
        if scene.tracks is None:
            raise ConfigError(f"--humans replay needs recorded people, but scene {scene.name!r} is generated; use --humans orca or sf")
        if abs(scene.dt - dt) > 1e-9:
            raise ConfigError(f"scene {scene.name!r} is sampled every {scene.dt:g} s but the simulator ticks every {dt:g} s")
        return ReplayPeople(scene.tracks, dt, radius)
    present = np.all(np.isfinite(scene.people_start), axis=1)
    if scene.people_goal is None:
        raise ConfigError(f"--humans {kind}: the people of scene {scene.name!r} have no goals")
    goals = np.asarray(scene.people_goal, dtype=np.float64)
    lacking = np.flatnonzero(present & ~np.all(np.isfinite(goals), axis=1))
    if lacking.size:
        raise ConfigError(f"--humans {kind}: people {lacking.tolist()} of scene {scene.name!r} have no goal")
    starts, goals, speeds = scene.people_start[present], goals[present], scene.people_speed[present]
    if getattr(scene, "people_radius", None) is not None:
        radius = np.asarray(scene.people_radius, dtype=np.float64)[present]
    static = getattr(scene, "static", None)
    walls = None if static is None else static.boundary_segments()
    crowd = getattr(scene, "crowd", None)
    if kind == "orca":
        return ORCAPeople(starts, goals, speeds, dt, radius, visible=not invisible, walls=walls,
                          orca=None if crowd is None else crowd.orca, rules=None if crowd is None else crowd.rules(dt))
    if crowd is not None:
        raise ConfigError(f"scene {scene.name!r}: its people's rules (goal changes, replacements) are ORCA's; use --humans orca")
    return SocialForcePeople(starts, goals, speeds, dt, radius, visible=not invisible,
                             robot_start=scene.start, robot_goal=scene.goal, walls=walls)
