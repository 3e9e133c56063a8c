"""What drives the robot in the loop: ``act(observation) -> control``.

* :class:`PlannerController` — any open-loop :class:`~cobl.planners.base.Planner` in receding
  horizon: every ``replan_every`` ticks it predicts the seen people (:mod:`cobl.sim.predictors`),
  builds a :class:`~cobl.types.Scenario` from the robot's position (start), the planning goal
  (below) and the predictions (``obstacles`` = ``known_obstacles``), calls
  ``planner.plan(scenario, n_samples, seed)`` and executes the plan's controls until the next
  replan. The planner never knows it runs in a loop. Planning goal (``goal_mode``): ``carrot`` —
  the point ``preferred_speed · horizon · dt`` (8 m) from the robot along the way to the goal
  and on past it, so that a plan that must end at its goal after 8 s cruises at the preferred
  speed instead of slowing as the goal nears (the simulator clips the last step so the robot
  stops at the goal); the way is the straight line or, where walls hide the goal, the route
  round them, and past the goal the carrot stays where the robot may go (not behind a wall, not
  where people are predicted to stand, so nothing beyond the goal holds the robot back);
  ``goal`` — the goal itself. The barrier radius never shuts the goal in: where a person is
  predicted to stand (at the horizon's end) closer to the goal than ``barrier_radius`` +
  ``goal_tolerance``, every barrier of that replan shrinks to that distance less the tolerance
  (the disc of success then lies outside it), though never below the collision distance +
  :data:`GOAL_MARGIN` (a person standing next to the goal would otherwise hold the robot off it
  till the timeout: a barrier's edge is approached ever more slowly, never reached). A planner whose ``plan`` takes a ``previous_plan`` keyword gets the previous
  plan shifted by the ticks executed since (its first controls dropped, the last repeated; its
  states re-rolled from the robot's position) — for warm starts; others are called without it.
  A replan that raises or returns non-finite controls is a *planner failure*: the robot stands
  still until the next replan. The final approach of a planner that refines some of its plans
  (``cobl-select``, :mod:`cobl.planners.refine`): within ``approach_distance`` m of the goal its
  planning goal is the goal itself (no carrot past it) — or, where someone is predicted to stand
  within that replan's barrier of the goal, the point of the disc of success nearest the robot
  that keeps the barrier from everyone (:func:`reachable_goal`: a plan aimed at a goal inside a
  barrier stops at the barrier's edge, outside the disc, till the timeout) — and every plan is refined (its
  ``variant(refine="always")``): near the goal a unicycle's sampled plans pass it by or stop
  short, and the refinement, whose cost is then the distance left to the goal (a plan that gets
  there sooner costing less), takes it there. Other planners keep the carrot: an 8 s plan to the
  goal itself crawls.
* :class:`ORCAPolicy` (``orca``) — RVO2's ORCA driving the robot (the field's standard
  baseline, as CrowdNav's ``orca`` policy): every tick a fresh ORCA simulation holds the robot
  (preferred velocity toward the goal at ``preferred_speed``) and every seen person (their
  observed position and velocity, which they are assumed to keep); the robot takes ORCA's new
  velocity. A protocol may give it its anchor's robot settings (``ClosedLoopProtocol.orca_robot``:
  CrowdNav++'s robot pads everyone's radius by 0.15 m, counts every person a neighbour within the
  people's neighbour distance, and keeps walking people it no longer sees on at their last seen
  velocity). Among walls it is told them as RVO2 obstacles, and where they hide the goal its
  preferred velocity points at the next vertex of the route round them (what a global planner
  would hand it; ``route=False``: straight at the goal, as CrowdNav's).
* :class:`RecordedRobot` (``human``) — the robot a scene recorded (a ROS 2 bag's ``/odom``,
  ``Scene.robot_track``) driving again: each tick the velocity that takes it from its position
  to the recorded one of the next tick (tracked on a unicycle or double integrator), so it
  follows the recording and never reacts; the Human row of a recorded scene.
* :class:`ScriptedController` — fixed controls, for tests.
"""

from __future__ import annotations

import dataclasses
import inspect
import time
from dataclasses import dataclass

import numpy as np

from cobl.extras import check_installed
from cobl.planners.selection import select_sample
from cobl.sim.config import SimConfig
from cobl.sim.predictors import make_predictor
from cobl.sim.records import Observation
from cobl.sim.tracking import track_velocity
from cobl.types import Robot, Scenario

ORCA_NAME = "orca"
GOAL_MARGIN = 0.1  # m beyond the collision distance that a barrier shrunk to let the robot reach its goal keeps
APPROACH_DIRECTIONS = 16  # directions round the goal searched for a point of the disc of success clear of people
APPROACH_RINGS = (0.3, 0.6, 0.9)  # the rings searched, in goal tolerances (inside it: reaching one is arriving)


def _last_positions(people: np.ndarray) -> np.ndarray:
    """``[Q', 2]`` m: the last predicted positions of ``people [Q, 2, T+1]`` m that are present."""
    last = people[:, :, -1] if len(people) else np.zeros((0, 2))
    return last[np.all(np.isfinite(last), axis=1)]


def goal_clear_barrier(barrier: float, collision: float, goal: np.ndarray, people: np.ndarray,
                       tolerance: float = 0.0) -> float:
    """m, ``barrier`` shrunk so the disc of radius ``tolerance`` m round the ``goal [2]`` m lies
    outside it around every person's last predicted position (``people [Q, 2, T+1]`` m, NaN
    rows nobody), never below ``collision + GOAL_MARGIN`` (module docstring)."""
    last = _last_positions(people)
    if not len(last):
        return barrier
    nearest = float(np.linalg.norm(last - np.asarray(goal)[None], axis=1).min())
    return min(barrier, max(collision + GOAL_MARGIN, nearest - tolerance))


def reachable_goal(goal: np.ndarray, tolerance: float, barrier: float, people: np.ndarray,
                   position: np.ndarray) -> np.ndarray:
    """``[2]`` m, the point a plan in the final approach aims at (module docstring): the ``goal
    [2]`` m itself where it keeps ``barrier`` m from every person's last predicted position
    (``people [Q, 2, T+1]`` m, NaN rows nobody), else the point of the disc of success
    (``tolerance`` m round the goal, searched on rings at :data:`APPROACH_RINGS` of it) nearest
    the robot's ``position [2]`` m that keeps it, else the one farthest from them."""
    goal = np.asarray(goal, dtype=np.float64)
    last = _last_positions(people)
    if not len(last) or np.linalg.norm(last - goal[None], axis=1).min() >= barrier:
        return goal.copy()
    angles = np.linspace(0.0, 2 * np.pi, APPROACH_DIRECTIONS, endpoint=False)
    directions = np.stack([np.cos(angles), np.sin(angles)], axis=-1)  # [A, 2]
    points = goal[None] + (np.asarray(APPROACH_RINGS)[:, None, None] * tolerance * directions[None]).reshape(-1, 2)
    clearance = np.linalg.norm(points[:, None] - last[None], axis=2).min(axis=1)  # [R·A] m
    clear = np.flatnonzero(clearance >= barrier)
    if not clear.size:
        return points[int(np.argmax(clearance))].copy()
    return points[clear[np.argmin(np.linalg.norm(points[clear] - np.asarray(position)[None], axis=1))]].copy()


def planning_goal(position: np.ndarray, goal: np.ndarray, config: SimConfig, static=None,
                  people: np.ndarray | None = None) -> np.ndarray:
    """The goal handed to the planner (module docstring): ``[2]`` m, ``carrot_distance`` along
    the way to the goal and on past it. The way is the straight line, or among static geometry
    the route round it (:func:`~cobl.geometry.route.plan_route`); past the goal it goes on along
    the way's last leg only as far as the robot may go: its disc (with the guidance's wall
    margin) fits, and it keeps ``barrier_radius`` from where ``people [Q, 2, T+1]`` m are
    predicted to be when a robot at ``preferred_speed`` would get there."""
    goal = np.asarray(goal, dtype=np.float64)
    if config.goal_mode == "goal":
        return goal.copy()
    position = np.asarray(position, dtype=np.float64)
    route = np.stack([position, goal])
    if static is not None:
        from cobl.config import GuidanceConfig
        from cobl.geometry.route import plan_route

        clearance = config.robot_radius + GuidanceConfig().static_margin
        route = plan_route(static, position, goal, clearance).vertices
    legs = np.linalg.norm(np.diff(route, axis=0), axis=1)
    ends = np.concatenate([[0.0], np.cumsum(legs)])
    if ends[-1] >= config.carrot_distance:
        s = config.carrot_distance
        return np.array([np.interp(s, ends, route[:, 0]), np.interp(s, ends, route[:, 1])])
    if legs[-1] == 0.0:
        return goal.copy()
    direction = (route[-1] - route[-2]) / legs[-1]
    beyond = config.carrot_distance - ends[-1]
    if static is not None:
        from cobl.geometry.route import free_extent

        beyond = free_extent(static, goal, direction, beyond, clearance)
    if people is not None and len(people) and beyond > 0:
        beyond = _clear_of_people(goal, direction, beyond, ends[-1], people, config)
    return goal + direction * beyond


def _clear_of_people(goal, direction, length: float, before: float, people: np.ndarray, config: SimConfig) -> float:
    """m, how far past ``goal`` along ``direction`` (at most ``length``) every point keeps
    ``barrier_radius`` from ``people [Q, 2, T+1]`` m at the tick a robot at ``preferred_speed``
    gets there (``before`` m of way lie before the goal; NaN positions are nobody)."""
    s = np.append(np.arange(0.0, length, 0.05), length)
    points = goal + s[:, None] * direction  # [S, 2]
    ticks = np.clip(np.round((before + s) / config.preferred_speed / config.dt).astype(int), 0, people.shape[2] - 1)
    gap = np.linalg.norm(people[:, :, ticks] - points.T[None], axis=1)  # [Q, S]
    blocked = np.flatnonzero(np.any(np.nan_to_num(gap, nan=np.inf) < config.barrier_radius, axis=0))
    if blocked.size == 0:
        return float(length)
    return float(s[blocked[0] - 1]) if blocked[0] > 0 else 0.0


def accepts_previous_plan(planner) -> bool:
    """Whether ``planner.plan`` takes a ``previous_plan`` keyword."""
    try:
        parameters = inspect.signature(planner.plan).parameters
    except (TypeError, ValueError):
        return False
    return "previous_plan" in parameters  # a bare **kwargs does not count: the planner must name it


def replan_seed(seed: int, replan: int) -> int:
    """The planner seed of replan ``replan`` in an episode whose controller seed is ``seed``."""
    return int(np.random.SeedSequence([int(seed), int(replan)]).generate_state(1)[0] & 0x7FFFFFFF)


class _Stats:
    """Per-episode bookkeeping shared by controllers."""

    def _reset_stats(self) -> None:
        self.replan_ticks: list[int] = []
        self.replan_times_s: list[float] = []
        self.plans: list[np.ndarray] = []
        self.predictions: list[np.ndarray] = []
        self.failures = 0
        self.failure_message: str | None = None

    def _fail(self, message: str) -> None:
        self.failures += 1
        if self.failure_message is None:
            self.failure_message = message


@dataclass(frozen=True)
class PlanRequest:
    """A plan :meth:`PlannerController.request` asks for: ``planner.plan(scenario, samples,
    seed, **kwargs)``, to run from ``tick`` on, around the seen people's ``prediction
    [Q, 2, T+1]`` m."""

    tick: int
    planner: object
    scenario: Scenario
    samples: int
    seed: int
    kwargs: dict
    prediction: np.ndarray


@dataclass(frozen=True)
class PlanOutcome:
    """What :func:`execute` made: the chosen sample's ``controls [2, T]`` m/s and ``states
    [2, T+1]`` m, or ``error`` (a message; the arrays ``None``), in ``elapsed_s`` s."""

    controls: np.ndarray | None
    states: np.ndarray | None
    error: str | None
    elapsed_s: float


def execute(request: PlanRequest) -> PlanOutcome:
    """Makes the plan of ``request`` and chooses its sample (:func:`select_sample`); a planner
    that raises or returns controls of the wrong shape or non-finite ones gives an ``error``.
    Touches no controller: safe on a worker thread."""
    t0 = time.perf_counter()
    try:
        plan = request.planner.plan(request.scenario, request.samples, request.seed, **request.kwargs)
        controls, states = np.asarray(plan.controls), np.asarray(plan.states)
        horizon = request.scenario.horizon
        if controls.shape[1:] != (2, horizon) or not np.all(np.isfinite(controls)):
            raise FloatingPointError(f"returned controls of shape {controls.shape} with non-finite values"
                                     if controls.shape[1:] == (2, horizon) else f"returned controls of shape {controls.shape}")
        k = select_sample(controls, states, request.scenario)
        return PlanOutcome(controls[k], states[k], None, time.perf_counter() - t0)
    except Exception as err:  # a failing planner stops the robot; the episode records it
        return PlanOutcome(None, None, f"{type(err).__name__}: {err}", time.perf_counter() - t0)


class PlannerController(_Stats):
    """A :class:`~cobl.planners.base.Planner` in receding horizon (module docstring).

    Args:
        planner: the planner.
        name: the name reported (default: the planner's).
        predictor: any object with the :class:`~cobl.sim.predictors.Predictor` methods
            (``reset``, ``observe``, ``predict``); default: the config's ``predictor`` (``cv``,
            ``linear`` or ``full``, :func:`~cobl.sim.predictors.make_predictor`), made at each reset.
    """

    def __init__(self, planner, name: str | None = None, predictor=None) -> None:
        self.planner = planner
        self.name = name or getattr(planner, "name", type(planner).__name__)
        if predictor is not None:
            missing = [m for m in ("reset", "observe", "predict") if not callable(getattr(predictor, m, None))]
            if missing:
                from cobl.errors import ConfigError

                raise ConfigError(f"predictor {type(predictor).__name__} lacks the Predictor method(s) "
                                  f"{', '.join(missing)} (cobl.sim.predictors.Predictor)")
        self.given_predictor = predictor
        self._warm = accepts_previous_plan(planner)
        refines = getattr(planner, "refine", "never") != "never" and callable(getattr(planner, "variant", None))
        self.approach_planner = planner.variant(refine="always") if refines else None  # the final approach's
        if refines and getattr(planner, "refine_short_of_goal", False):
            # its planning goal is a carrot that a plan at the preferred speed just reaches, not a goal it falls short of
            self.planner = planner.variant(refine_short_of_goal=False)
        self._reset_stats()

    def reset(self, scene, config: SimConfig, seed: int = 0) -> None:
        self.config = config
        self.scene_name = scene.name
        self.static = getattr(scene, "static", None)  # the map the robot has
        planned = tuple(getattr(self.planner, "robots", ("single-integrator",)))
        if config.robot_dynamics not in planned and "single-integrator" not in planned:
            from cobl.errors import ConfigError

            raise ConfigError(f"{self.name} plans for a {' or '.join(planned)} robot; the robot here is a "
                              f"{config.robot_dynamics}")
        # a velocity planner on a robot it does not plan for: its plan is tracked (cobl.sim.tracking)
        self.tracked = config.robot_dynamics not in planned
        self.robot_model = config.robot().model(config.dt)
        self.seed = int(seed)
        self.predictor = self.given_predictor if self.given_predictor is not None else make_predictor(config.predictor)
        self.predictor.reset()
        self.current: np.ndarray | None = None  # [2, T] m/s controls being executed
        self.current_states: np.ndarray | None = None
        self.last_prediction = np.zeros((0, 2, config.horizon + 1))  # [Q, 2, T+1] m, the last replan's seen people
        self.plan_tick = 0
        self._requests = 0  # plans asked for this episode (the seed of each, replan_seed)
        self._reset_stats()

    def _robot(self, obs: Observation) -> Robot:
        """The robot the planner plans for now: the world's, in its current state, or (tracked)
        a single integrator of the same size and speed limit."""
        c = self.config
        if self.tracked:
            # its velocity and acceleration known where the config tells them
            return dataclasses.replace(c.robot(velocity=obs.robot_velocity, acceleration=obs.robot_acceleration),
                                       dynamics="single-integrator")
        return c.robot(obs.robot_state, obs.robot_velocity, obs.robot_acceleration, obs.robot_turn_rate)

    def _previous_plan(self, obs: Observation):
        from cobl.types import Plan

        if self.current is None or not np.all(np.isfinite(self.current)):
            return None
        k = obs.tick - self.plan_tick
        controls = np.concatenate([self.current[:, k:], np.repeat(self.current[:, -1:], k, axis=1)], axis=1)[None]
        states = self._robot(obs).positions(obs.robot_position, obs.goal, controls, self.config.dt)
        return Plan(self.name, controls, states, np.zeros(1))

    def replan(self, obs: Observation) -> None:
        """A plan from ``obs``, made now and executed from ``obs.tick`` on."""
        request = self.request(obs)
        self.accept(request, execute(request))

    def request(self, obs: Observation) -> "PlanRequest":
        """What a plan from ``obs`` asks of the planner (the people predicted, the scenario, the
        seed); :func:`execute` makes it, on any thread, and :meth:`accept` takes it. Split so that
        a caller (:class:`cobl.ros2.node.PlanningNode`) can make plans on worker threads while
        this controller is only ever touched by one."""
        c = self.config
        prediction = self.predictor.predict(obs, c.horizon, c.dt)  # [P, 2, T+1]
        seen = obs.seen
        known = prediction[seen]
        # people larger than the config's human_radius widen everyone's barrier by the largest excess seen
        wider = 0.0 if obs.people_radii is None or not seen.any() else max(0.0, float(obs.people_radii[seen].max()) - c.human_radius)
        barrier = goal_clear_barrier(c.barrier_radius + wider, c.collision_distance + wider, obs.goal, known,
                                     c.goal_tolerance)
        approach = self.approach_planner is not None and bool(np.linalg.norm(obs.goal - obs.robot_position) < c.approach_distance)
        goal = (reachable_goal(obs.goal, c.goal_tolerance, barrier, known, obs.robot_position) if approach
                else planning_goal(obs.robot_position, obs.goal, c, self.static, known))
        scenario = Scenario(
            name=f"{self.scene_name}@{obs.tick}", start=obs.robot_position, goal=goal,
            obstacles=known, known_obstacles=known, dt=c.dt, horizon=c.horizon,
            barrier_radius=barrier, collision_radius=c.collision_distance + wider,
            robot=self._robot(obs), static=self.static,
            metadata={"suite": "closed-loop", "tick": obs.tick, **({"known_index": 0} if c.tell_extrapolated else {})},
        )
        kwargs = {}
        if self._warm:
            kwargs["previous_plan"] = self._previous_plan(obs)
        self._requests += 1
        return PlanRequest(obs.tick, self.approach_planner if approach else self.planner, scenario,
                           c.samples, replan_seed(self.seed, self._requests - 1), kwargs, known)

    def accept(self, request: "PlanRequest", outcome: "PlanOutcome") -> None:
        """Executes ``outcome`` (of :func:`execute`) from ``request.tick`` on; a failed plan
        (its ``error``) stops the robot until the next."""
        c = self.config
        controls, states = outcome.controls, outcome.states
        if outcome.error is not None:
            self._fail(outcome.error)
            controls = np.zeros((2, c.horizon))
            states = np.full((2, c.horizon + 1), np.nan)
        self.current, self.current_states, self.plan_tick = controls, states, request.tick
        self.replan_ticks.append(request.tick)
        self.replan_times_s.append(outcome.elapsed_s)
        self.plans.append(states)
        self.last_prediction = request.prediction
        if c.record_predictions:
            self.predictions.append(request.prediction)

    def act(self, obs: Observation) -> np.ndarray:
        self.predictor.observe(obs)
        k = None if self.current is None else obs.tick - self.plan_tick
        if k is None or k >= self.config.replan_every or k >= self.current.shape[1]:
            self.replan(obs)
            k = 0
        if self.tracked:
            return track_velocity(self.current[:, k], obs.robot_state, self.robot_model)
        return self.current[:, k].copy()


class ORCAPolicy(_Stats):
    """RVO2's ORCA as the robot's policy (module docstring); defaults as CrowdNav's.

    Args:
        safety_space: m added to the robot's radius in ORCA (CrowdNav's ``safety_space``).
        people_safety_space: m added to every person's radius in ORCA.
        time_horizon: s ORCA's look-ahead for other agents.
        neighbor_dist: m, how far ORCA looks for neighbours; ``None``: the scene's people's own
            setting (``Scene.crowd.orca``), else 10 m.
        max_neighbors: how many neighbours ORCA considers; ``None``: every person.
        remember_unseen: a person once seen and now unseen stays where their last observed
            velocity takes them (CrowdNav++'s robot does this); ``False``: only the seen people.
        route: among static geometry that hides the goal, head for the route's next vertex.
    """

    name = ORCA_NAME

    def __init__(self, safety_space: float = 0.0, time_horizon: float = 5.0, neighbor_dist: float | None = 10.0,
                 max_neighbors: int | None = 10, route: bool = True, people_safety_space: float = 0.0,
                 remember_unseen: bool = False) -> None:
        self.route = bool(route)
        self.safety_space = float(safety_space)
        self.people_safety_space = float(people_safety_space)
        self.time_horizon = float(time_horizon)
        self.neighbor_dist = None if neighbor_dist is None else float(neighbor_dist)
        self.max_neighbors = None if max_neighbors is None else int(max_neighbors)
        self.remember_unseen = bool(remember_unseen)
        self._reset_stats()

    def reset(self, scene, config: SimConfig, seed: int = 0) -> None:
        self.config = config
        self.static = getattr(scene, "static", None)
        self.walls = None if self.static is None else self.static.boundary_segments()  # the map the robot has
        self.robot_model = config.robot().model(config.dt)  # its velocity is tracked on other robots
        crowd = getattr(getattr(scene, "crowd", None), "orca", None)
        self.reach = self.neighbor_dist if self.neighbor_dist is not None else (
            float(crowd.neighbor_dist) if crowd is not None else 10.0)
        self.memory: dict[int, tuple] = {}  # row -> (id, position [2], velocity [2], tick) last seen
        self._reset_stats()

    def _people(self, obs: Observation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The people ORCA is told: ``(positions [K, 2] m, velocities [K, 2] m/s, radii [K] m)``,
        the seen ones and, with ``remember_unseen``, the remembered ones moved on."""
        c = self.config
        seen = obs.seen
        radii = np.full(len(seen), c.human_radius) if obs.people_radii is None else np.asarray(obs.people_radii, float)
        positions = np.asarray(obs.people_positions, dtype=np.float64).copy()
        velocities = np.where(np.isfinite(obs.people_velocities), obs.people_velocities, 0.0)
        told = seen.copy()
        if self.remember_unseen:
            ids = obs.people_ids if obs.people_ids is not None else np.arange(len(seen))
            for p in range(len(seen)):
                if seen[p]:
                    self.memory[p] = (int(ids[p]), positions[p].copy(), velocities[p].copy(), obs.tick)
                elif p in self.memory and self.memory[p][0] == int(ids[p]):
                    _, position, velocity, tick = self.memory[p]
                    positions[p] = position + velocity * (obs.tick - tick) * c.dt
                    velocities[p] = velocity
                    told[p] = True
        return positions[told], velocities[told], radii[told]

    def act(self, obs: Observation) -> np.ndarray:
        check_installed("pyrvo")
        import pyrvo

        from cobl.sim.people import ORCA_RADIUS_MARGIN, add_orca_walls

        c = self.config
        t0 = time.perf_counter()
        positions, velocities, radii = self._people(obs)
        neighbours = len(radii) if self.max_neighbors is None else self.max_neighbors
        args = (self.reach, max(neighbours, 1), self.time_horizon, self.time_horizon)
        robot_radius = c.robot_radius + ORCA_RADIUS_MARGIN + self.safety_space
        sim = pyrvo.RVOSimulator(c.dt, *args, robot_radius, c.preferred_speed)
        add_orca_walls(sim, self.walls)
        robot = sim.add_agent(tuple(map(float, obs.robot_position)), *args, robot_radius, c.preferred_speed,
                              tuple(map(float, obs.robot_velocity)))
        delta = self._heading(obs.robot_position, obs.goal) - obs.robot_position
        distance = float(np.linalg.norm(delta))
        speed = min(c.preferred_speed, distance / c.dt)
        pref = delta / distance * speed if distance > 0 else np.zeros(2)
        sim.set_agent_pref_velocity(robot, (float(pref[0]), float(pref[1])))
        for p, v, r in zip(positions, velocities, radii):
            agent = sim.add_agent(tuple(map(float, p)), *args, float(r) + ORCA_RADIUS_MARGIN + self.people_safety_space,
                                  max(float(np.linalg.norm(v)), 1e-3), tuple(map(float, v)))
            sim.set_agent_pref_velocity(agent, (float(v[0]), float(v[1])))
        sim.do_step()
        out = sim.get_agent_velocity(robot)
        u = track_velocity(np.array([out.x, out.y], dtype=np.float64), obs.robot_state, self.robot_model)
        self.replan_ticks.append(obs.tick)
        self.replan_times_s.append(time.perf_counter() - t0)
        return u

    def _heading(self, position: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """``[2]`` m: the goal, or among static geometry that hides it the route's next vertex
        more than ``LOOKAHEAD`` m away (:func:`~cobl.geometry.route.plan_route`)."""
        if self.static is None or not self.route:
            return goal
        from cobl.config import GuidanceConfig
        from cobl.geometry.route import LOOKAHEAD, plan_route

        vertices = plan_route(self.static, position, goal, self.config.robot_radius + GuidanceConfig().static_margin).vertices
        far = np.flatnonzero(np.linalg.norm(vertices[1:] - position, axis=1) > LOOKAHEAD)
        return vertices[1 + far[0]] if far.size else goal


class ScriptedController(_Stats):
    """Executes ``controls [2, N]`` (then zeros); for tests and replays of recorded actions."""

    def __init__(self, controls, name: str = "scripted") -> None:
        self.script = np.asarray(controls, dtype=np.float64)
        self.name = name
        self._reset_stats()

    def reset(self, scene, config: SimConfig, seed: int = 0) -> None:
        self._reset_stats()

    def act(self, obs: Observation) -> np.ndarray:
        if obs.tick < self.script.shape[1]:
            return self.script[:, obs.tick].copy()
        return np.zeros(self.script.shape[0])


class RecordedRobot(_Stats):
    """The scene's recorded robot (``Scene.robot_track``) driven again (module docstring).

    Raises (at :meth:`reset`):
        ConfigError: a scene without a recorded robot.
    """

    name = "human"

    def __init__(self) -> None:
        self._reset_stats()

    def reset(self, scene, config: SimConfig, seed: int = 0) -> None:
        from cobl.errors import ConfigError

        track = getattr(scene, "robot_track", None)
        if track is None:
            raise ConfigError(f"planner 'human' replays a recorded robot, and scene {scene.name!r} has none "
                              "(a ROS 2 bag with /odom has one)")
        self.track = np.asarray(track, dtype=np.float64)
        self.config = config
        self.robot_model = config.robot().model(config.dt)
        self._reset_stats()

    def act(self, obs: Observation) -> np.ndarray:
        k = min(obs.tick + 1, self.track.shape[1] - 1)
        velocity = (self.track[:, k] - obs.robot_position) / self.config.dt
        return track_velocity(velocity, obs.robot_state, self.robot_model)


def make_controller(name: str, planner_options: dict | None = None, orca_options: dict | None = None):
    """``orca`` -> :class:`ORCAPolicy` (with ``orca_options``, e.g. a protocol's
    ``orca_robot``); ``human`` -> :class:`RecordedRobot`; any other registry planner name ->
    :class:`PlannerController`.

    Raises:
        ConfigError: an unknown name.
    """
    from cobl.errors import ConfigError
    from cobl.planners.registry import PLANNERS, make_planner

    if name == ORCA_NAME:
        return ORCAPolicy(**(orca_options or {}))
    if name == "human":
        return RecordedRobot()
    if name not in PLANNERS:
        known = ", ".join(sorted([*(n for n in PLANNERS if n != "human"), ORCA_NAME]))
        raise ConfigError(f"unknown planner {name!r}; known in the closed loop: {known}")
    return PlannerController(make_planner(name, **(planner_options or {})), name=name)
