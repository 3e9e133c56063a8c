"""``cobl ros2 run``: a planning node on the DDS wire, beside ROS 2 nodes.

It subscribes to the robot's odometry (``nav_msgs/Odometry``), the tracked people
(``people_msgs/People``: name, position, velocity), the goal (``geometry_msgs/PoseStamped``)
and, where there is one, the map (``nav_msgs/OccupancyGrid``, transient local), and publishes
``cmd_vel`` (``geometry_msgs/Twist``, or ``TwistStamped``) at ``cmd_rate_hz``, the current plan
(``nav_msgs/Path`` on ``/cobl/plan``) and RViz markers of the people it planned round
(``/cobl/markers``). The planner runs in receding horizon through
:class:`~cobl.sim.controllers.PlannerController`, as in the simulator.

**Frames, tf-free:** odometry, people, goal and map are all in one fixed frame (``frame``,
default ``odom``); messages in another frame are ignored and logged. ``cmd_vel`` is in the
robot's base frame (x forward).

**When it plans:** at once on every people message that came at least half a 0.1 s tick after
the one the last plan was made from (a tracker at 10 Hz: a plan per message), on a new goal, and every
``replan_period_s`` otherwise. Between plans ``cmd_vel`` follows the current plan in time.
With ``plan_in_background`` (the default) a plan is made on a worker thread while the loop goes
on reading messages and publishing ``cmd_vel`` from the current plan at ``cmd_rate_hz``, so a
slow plan (a refined one among people takes several tenths of a second on a small CPU) never
leaves the base without commands. A people message that comes meanwhile is planned from at once
where a planner worker is free (``planner_workers`` processes, default 2: a plan that runs over
the tracker's period does not hold the next message back), else as soon as one is; a plan that
ends after a plan from newer messages was taken is dropped. Before the first plan of a goal the
robot is held still. The controller is only touched by the loop: a plan is asked for
(:meth:`~cobl.sim.controllers.PlannerController.request`) and taken
(:meth:`~cobl.sim.controllers.PlannerController.accept`) there, and only made on the worker.

**How it waits:** :meth:`PlanningNode.run` sleeps in a DDS wait set until a message comes, the
plan in flight is done or the next ``cmd_vel`` is due, never polling, and the planners run in
processes of their own (``planner_process``, :mod:`cobl.planners.process`): the planner is Python
holding the interpreter lock between its many small tensor operations, and a loop polling
every millisecond beside it took that lock from it (the ROS 2 guide's latency section).

**When it stops** (zero velocity, and the reason logged once): no goal yet, the goal reached
(within ``goal_tolerance``), odometry or people older than ``stale_after_s``, or a failed plan
(until the next plan succeeds).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cobl.errors import ConfigError
from cobl.ros2 import messages as m
from cobl.ros2.convert import (PeopleRows, markers_from_predictions, path_from_states, robot_from_odometry,
                               static_from_grid, turn_rate_from_odometry, twist_from_control, yaw_of)

LOG = logging.getLogger("cobl.ros2")
TICK_S = 0.1  # s, the planner's control period (its models' dt)
FRESH_AFTER_S = TICK_S / 2  # s, how much newer than the last planned-from people message a new one must be


@dataclass(frozen=True)
class NodeConfig:
    """The node's parameters (``cobl ros2 run --params FILE``, a flat YAML mapping or a ROS 2
    parameter file ``NODE: {ros__parameters: {...}}``; command-line values override them)."""

    planner: str = "cobl-select"  # a registry planner
    robot: str = "single-integrator"  # the robot's dynamics (Robot.dynamics)
    frame: str = "odom"  # the fixed frame of odometry, people, goal and map
    odom_topic: str = "/odom"
    people_topic: str = "/people"
    goal_topic: str = "/goal_pose"
    map_topic: str = "/map"
    cmd_vel_topic: str = "/cmd_vel"
    plan_topic: str = "/cobl/plan"
    markers_topic: str = "/cobl/markers"
    stamped_cmd_vel: bool = False  # TwistStamped instead of Twist (Nav2's enable_stamped_cmd_vel)
    cmd_rate_hz: float = 20.0  # Nav2's controller_frequency
    replan_period_s: float = 0.4  # s, the longest time between plans
    stale_after_s: float = 0.5  # s, odometry or people older than this stop the robot
    max_people: int = 64  # people tracked at once (rows of the predictor)
    use_map: bool = True
    map_occupied_threshold: int = 65  # %, cells at or above are occupied (map_server's 0.65)
    map_unknown_occupied: bool = True
    robot_radius: float = 0.3  # m
    max_speed: float = 1.0  # m/s
    preferred_speed: float = 1.0  # m/s (sets the planner's carrot distance)
    omega_max: float = 2.0  # rad/s (unicycle)
    a_max: float = 3.0  # m/s² (double integrator; the start ramp)
    barrier_radius: float = 1.0  # m kept from people's centres
    human_radius: float = 0.3  # m
    goal_tolerance: float = 0.3  # m
    plan_in_background: bool = True  # plan on a worker thread, cmd_vel going on from the current plan
    planner_process: bool = True  # the planner in a process of its own (cobl.planners.process)
    planner_workers: int = 2  # planner processes, plans in flight at once (1 without planner_process)

    def __post_init__(self) -> None:
        for name in ("cmd_rate_hz", "replan_period_s", "stale_after_s", "robot_radius", "max_speed", "preferred_speed",
                     "omega_max", "a_max", "barrier_radius", "human_radius", "goal_tolerance"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
                raise ConfigError(f"ros2 parameter {name}: expected a positive number, got {value!r}")
        for name in ("max_people", "planner_workers"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"ros2 parameter {name}: expected a positive integer, got {value!r}")
        for name in ("stamped_cmd_vel", "use_map", "map_unknown_occupied", "plan_in_background", "planner_process"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"ros2 parameter {name}: expected true or false, got {getattr(self, name)!r}")

    @classmethod
    def load(cls, path: str | Path | None = None, **overrides) -> "NodeConfig":
        """The parameters of ``path`` (``None``: the defaults) with ``overrides`` (``None`` values
        ignored); :class:`ConfigError` for an unknown parameter or a bad value."""
        values: dict = {}
        if path is not None:
            import yaml

            try:
                data = yaml.safe_load(Path(path).read_text(encoding="utf-8")) or {}
            except (OSError, yaml.YAMLError) as err:
                raise ConfigError(f"{path}: cannot read the parameters: {err}") from None
            if isinstance(data, dict) and len(data) == 1:
                inner = next(iter(data.values()))
                if isinstance(inner, dict) and isinstance(inner.get("ros__parameters"), dict):
                    data = inner["ros__parameters"]  # a ROS 2 parameter file
            if not isinstance(data, dict):
                raise ConfigError(f"{path}: expected a mapping of parameters")
            values.update(data)
        values.update({k: v for k, v in overrides.items() if v is not None})
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ConfigError(f"unknown ros2 parameter(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
        return cls(**values)

    def sim_config(self):
        """The :class:`~cobl.sim.config.SimConfig` the planner runs under."""
        from cobl.sim.config import SimConfig

        return SimConfig(dt=TICK_S, replan_every=max(1, round(self.replan_period_s / TICK_S)), robot_radius=self.robot_radius,
                         human_radius=self.human_radius, barrier_radius=self.barrier_radius, max_speed=self.max_speed,
                         preferred_speed=self.preferred_speed, robot_dynamics=self.robot, omega_max=self.omega_max,
                         a_max=self.a_max, goal_tolerance=self.goal_tolerance)


def _take(reader, message_type, n: int) -> list:
    """Up to ``n`` new samples of ``reader``, without the notices DDS delivers beside them (a
    writer that left, an instance disposed)."""
    return [s for s in reader.take(N=n) if isinstance(s, message_type)]


def _wait_set(participant, readers):
    """A DDS wait set on ``participant`` woken by new samples on ``readers`` (``None`` skipped),
    the guard condition that wakes it when a plan is done, and the read conditions (kept alive
    beside it): ``(WaitSet, GuardCondition, [ReadCondition])``."""
    from cyclonedds.core import GuardCondition, InstanceState, ReadCondition, SampleState, ViewState, WaitSet

    waitset, done = WaitSet(participant.participant), GuardCondition(participant.participant)
    conditions = [ReadCondition(r, SampleState.NotRead | ViewState.Any | InstanceState.Any) for r in readers if r is not None]
    for condition in [*conditions, done]:
        waitset.attach(condition)
    return waitset, done, conditions


@dataclass(eq=False)
class _Job:
    """A plan in flight: the ``number``-th started, its request, and when the newest people
    message it was asked with came (s)."""

    number: int
    request: object
    people_up_to: float
    thread: threading.Thread | None = None
    outcome: object = None
    done: threading.Event = dataclasses.field(default_factory=threading.Event)


class PlanningNode:
    """The node (module docstring). ``participant``: a :class:`~cobl.ros2.dds.Participant`;
    ``controller``: default a :class:`~cobl.sim.controllers.PlannerController` of
    ``config.planner``; ``clock() -> s`` monotonic time."""

    def __init__(self, config: NodeConfig, participant, controller=None, clock=time.monotonic, seed: int = 0) -> None:
        from cobl.sim.controllers import PlannerController

        self.config, self.sim = config, config.sim_config()
        if controller is None:
            from cobl.planners.process import ProcessPlanner
            from cobl.planners.registry import make_planner

            planner = (ProcessPlanner(config.planner, workers=config.planner_workers) if config.planner_process
                       else make_planner(config.planner))
            controller = PlannerController(planner, name=config.planner)
        self.controller, self.clock, self.seed = controller, clock, int(seed)
        c = config
        self.odom_reader = participant.reader(c.odom_topic, m.Odometry)
        self.people_reader = participant.reader(c.people_topic, m.People)
        self.goal_reader = participant.reader(c.goal_topic, m.PoseStamped)
        self.map_reader = participant.reader(c.map_topic, m.OccupancyGrid, latched=True) if c.use_map else None
        self.cmd_writer = participant.writer(c.cmd_vel_topic, m.TwistStamped if c.stamped_cmd_vel else m.Twist)
        self.plan_writer = participant.writer(c.plan_topic, m.Path)
        self.markers_writer = participant.writer(c.markers_topic, m.MarkerArray)
        self.people = PeopleRows(c.max_people)
        self.odom: m.Odometry | None = None
        self.odom_time = self.people_time = -math.inf
        self.positions = np.full((c.max_people, 2), np.nan)
        self.velocities = np.full((c.max_people, 2), np.nan)
        self.goal: np.ndarray | None = None
        self.static = None
        self.t0 = 0.0  # s, when the current goal came (tick 0)
        self.replans = 0  # plans published
        self.stop_reason: str | None = "no goal yet"
        self.next_cmd = -math.inf
        # s, each people message stamped -> the first cmd_vel written from a plan made from it or
        # from newer people messages (a message left unplanned counts till a newer one's plan is out)
        self.latencies_s: list[float] = []
        self.overheads_s: list[float] = []  # each of those less the time of the plan that took it out
        self.replan_times_s: list[float] = []  # s, every plan's planning time (across goals, dropped plans too)
        self.dropped_plans = 0  # plans that ended after a plan from newer messages was taken
        self._unreflected: list[tuple[float, float]] = []  # (came at, its delivery s) of people messages
        self._workers = max(1, int(getattr(self.controller.planner, "workers", 1)))  # plans in flight at once
        self._jobs: list[_Job] = []  # the plans in flight (plan_in_background), oldest first
        self._started = self._taken = 0  # plans started; the last taken (in start order)
        self._pending_people_at: float | None = None  # a people message not yet planned from
        self._planned_people_at = -math.inf  # when the people message the newest plan started from came
        readers = [self.odom_reader, self.people_reader, self.goal_reader, self.map_reader]
        self._waitset, self._plan_done, self._conditions = _wait_set(participant, readers)
        self._warm_up()

    def _warm_up(self) -> None:
        """One plan of the single-agent scene for this robot before any goal, so that the first
        plan of the first goal does not also pay for loading and tracing the network."""
        import dataclasses

        from cobl.scenarios.single_agent import single_agent_scenario

        scenario = dataclasses.replace(single_agent_scenario(), robot=self.sim.robot())
        planner = self.controller.planner
        warm_up = getattr(planner, "warm_up", None)  # a ProcessPlanner: every child
        warm_up(scenario) if callable(warm_up) else planner.plan(scenario, 1, 0)

    def close(self) -> None:
        """Waits for the plans in flight and ends the planner's processes, if it has any."""
        self._drop_jobs()
        close = getattr(self.controller.planner, "close", None)
        if callable(close):
            close()

    # ------------------------------------------------------------ inputs
    def _in_frame(self, header: m.Header, what: str) -> bool:
        if header.frame_id and header.frame_id != self.config.frame:
            LOG.warning("ignoring %s in frame %r: the node plans in %r (odometry, people, goal and map share one frame)",
                        what, header.frame_id, self.config.frame)
            return False
        return True

    def poll(self, now: float) -> float | None:
        """Takes every new message; returns the time a people message came, if one did."""
        for odom in _take(self.odom_reader, m.Odometry, 64):
            if self._in_frame(odom.header, "odometry"):
                self.odom, self.odom_time = odom, now
        people_at = None
        for people in _take(self.people_reader, m.People, 64):
            if self._in_frame(people.header, "people"):
                self.positions, self.velocities = self.people.update(people, now)
                self.people_time = people_at = now
                stamp = people.header.stamp.seconds()  # wall clock of its sender, where it stamps
                self._unreflected.append((now, time.time() - stamp if stamp > 0 else 0.0))
        if self.map_reader is not None:
            for grid in _take(self.map_reader, m.OccupancyGrid, 4):
                if self._in_frame(grid.header, "the map"):
                    try:
                        self.static = static_from_grid(grid, self.config.map_occupied_threshold, self.config.map_unknown_occupied)
                    except ConfigError as err:
                        LOG.error("ignoring the map: %s", err)
                    else:
                        self.controller.static = self.static
        for goal in _take(self.goal_reader, m.PoseStamped, 8):
            if self._in_frame(goal.header, "the goal"):
                self._new_goal(np.array([goal.pose.position.x, goal.pose.position.y]), now)
        return people_at

    def _new_goal(self, goal: np.ndarray, now: float) -> None:
        from cobl.sim.scenes import Scene

        self._drop_jobs()  # plans for the old goal
        self._pending_people_at = None
        self.goal, self.t0 = goal, now
        start = goal if self.odom is None else robot_from_odometry(self.odom, self.config.robot)[0]
        scene = Scene(name="ros2", start=start, goal=goal, people_start=np.zeros((0, 2)), people_goal=None,
                      people_speed=np.zeros(0), static=self.static)
        self.controller.reset(scene, self.sim, seed=self.seed)
        LOG.info("new goal (%.2f, %.2f) in %s", goal[0], goal[1], self.config.frame)

    def _observation(self, now: float):
        from cobl.sim.records import Observation

        position, velocity, state = robot_from_odometry(self.odom, self.config.robot)
        turn_rate = turn_rate_from_odometry(self.odom, self.config.robot)
        tick = int((now - self.t0) / TICK_S)
        return Observation(tick=tick, time=tick * TICK_S, robot_position=position, robot_velocity=velocity,
                           robot_state=state, goal=self.goal.copy(), people_positions=self.positions.copy(),
                           people_velocities=self.velocities.copy(), robot_turn_rate=turn_rate)

    def _why_stop(self, now: float) -> str | None:
        c = self.config
        if self.goal is None:
            return "no goal yet"
        if now - self.odom_time > c.stale_after_s:
            return f"no odometry for {c.stale_after_s:g} s" if self.odom is not None else "no odometry yet"
        if now - self.people_time > c.stale_after_s:
            return f"no people message for {c.stale_after_s:g} s" if math.isfinite(self.people_time) else "no people message yet"
        position = robot_from_odometry(self.odom, c.robot)[0]
        if np.linalg.norm(position - self.goal) < c.goal_tolerance:
            return "goal reached"
        if self.controller.failure_message is not None and self.controller.current is not None \
                and not np.any(self.controller.current):
            return f"planner failed: {self.controller.failure_message}"
        return None

    # ------------------------------------------------------------ one step
    def step(self, now: float | None = None) -> None:
        """Take the new messages, plan where it is time, publish ``cmd_vel`` where it is due."""
        now = self.clock() if now is None else now
        people_at = self.poll(now)
        reason = self._why_stop(now)
        if reason != self.stop_reason:
            (LOG.info if reason in (None, "goal reached") else LOG.warning)("%s", "moving" if reason is None else f"stopping: {reason}")
            self.stop_reason = reason
        if reason is not None:
            self._unreflected.clear()  # nothing is planned from them
            if now >= self.next_cmd:
                self._publish_cmd(np.zeros(2), now)
            return
        if self.config.plan_in_background:
            if self._jobs and people_at is None and now < self.next_cmd and not self._any_done():
                return  # nothing to do until a plan is done, a message comes or a command is due
            self._step_in_background(self._observation(now), now, people_at)
            return
        obs = self._observation(now)
        c = self.controller
        before = len(c.replan_ticks)
        if self._fresh(people_at):
            self._planned_people_at = people_at
            c.predictor.observe(obs)
            c.replan(obs)
        control = c.act(obs)  # replans too where the period has run out
        if len(c.replan_ticks) > before:  # the command first, then what it came from
            self._publish_cmd(control, now)
            self.replan_times_s.append(c.replan_times_s[-1])
            self._reflected(now, c.replan_times_s[-1])
            self._publish_plan(c.current_states, c.last_prediction)
        elif now >= self.next_cmd:
            self._publish_cmd(control, now)

    def _reflected(self, up_to: float, plan_s: float) -> None:
        """The ``cmd_vel`` just written comes from a plan made from the people messages that came
        by ``up_to`` (s) in ``plan_s`` s: their latencies are taken."""
        written, left = self.clock(), []
        for came, delivery in self._unreflected:
            if came <= up_to:
                self.latencies_s.append(delivery + written - came)
                self.overheads_s.append(self.latencies_s[-1] - plan_s)
            else:
                left.append((came, delivery))
        self._unreflected = left

    def _step_in_background(self, obs, now: float, people_at: float | None) -> None:
        """:meth:`step` with the plans made on worker threads (``plan_in_background``)."""
        c = self.controller
        if people_at is not None:
            self._pending_people_at = people_at
        taken = None  # the newest plan just done: shown once the next one is on its way
        for job in [job for job in self._jobs if job.done.is_set()]:
            self._jobs.remove(job)
            job.thread.join()
            self.replan_times_s.append(job.outcome.elapsed_s)
            if job.number > self._taken:
                self._taken = job.number
                c.accept(job.request, job.outcome)
                taken = job
            else:
                self.dropped_plans += 1
        if taken is not None:
            self._publish_cmd(self._current_control(obs), now)  # the command first
            self._reflected(taken.people_up_to, taken.outcome.elapsed_s)
        c.predictor.observe(obs)
        # on at once: a people message that came during a plan is planned from where a worker is free
        self._start_if_due(obs)
        if taken is None and now >= self.next_cmd:
            self._publish_cmd(self._current_control(obs), now)
        if taken is not None:
            self._publish_plan(c.current_states, c.last_prediction)

    def _start_if_due(self, obs) -> bool:
        """Starts a plan on a worker thread where a worker is free and a fresh people message or
        the replan period asks for one; returns whether it did."""
        c = self.controller
        if len(self._jobs) >= self._workers:
            return False
        fresh = self._fresh(self._pending_people_at)
        due = not self._jobs and (c.current is None or obs.tick - c.plan_tick >= min(c.config.replan_every, c.current.shape[1]))
        if not (fresh or due):
            return False
        if fresh:
            self._planned_people_at = self._pending_people_at
        self._pending_people_at = None
        self._started += 1
        job = _Job(self._started, c.request(obs), self.people_time)
        job.thread = threading.Thread(target=self._run_job, args=(job,), name=f"cobl-plan-{job.number}", daemon=True)
        self._jobs.append(job)
        job.thread.start()
        return True

    def _fresh(self, people_at: float | None) -> bool:
        """Whether a people message that came at ``people_at`` (s, ``None``: none) is planned
        from: the first of a goal, or one that came half a tick or more after the one the newest
        plan was started from (a tracker at 10 Hz: a plan per message; at 30 Hz, every second one)."""
        if people_at is None:
            return False
        return self.controller.current is None or people_at - self._planned_people_at >= FRESH_AFTER_S

    def _next_wake(self, now: float) -> float:
        """s from ``now`` to the next thing due without a message: a ``cmd_vel``, or a pending
        people message turning fresh (:meth:`_fresh`) where a worker is free."""
        wake = self.next_cmd
        if self._pending_people_at is not None and len(self._jobs) < self._workers:
            wake = min(wake, self._planned_people_at + FRESH_AFTER_S)
        return wake - now

    def _run_job(self, job: "_Job") -> None:
        """A worker's job: the plan (:func:`~cobl.sim.controllers.execute`), then the loop woken
        (:meth:`wait`)."""
        from cobl.sim.controllers import execute

        try:
            job.outcome = execute(job.request)
        finally:
            job.done.set()  # before the thread has ended: the loop must not wait for that
            self._plan_done.set(True)

    def _planning(self) -> bool:
        """Whether a plan is in flight (a job not done)."""
        return any(not job.done.is_set() for job in self._jobs)

    def _any_done(self) -> bool:
        return any(job.done.is_set() for job in self._jobs)

    def _current_control(self, obs) -> np.ndarray:
        """The command at ``obs.tick`` of the controller's current plan (past its end its last
        command; none yet: held still), tracked where the controller tracks it."""
        from cobl.sim.tracking import track_velocity

        c = self.controller
        if c.current is None:
            return np.zeros(2)
        k = min(max(obs.tick - c.plan_tick, 0), c.current.shape[1] - 1)
        if getattr(c, "tracked", False):
            return track_velocity(c.current[:, k], obs.robot_state, c.robot_model)
        return c.current[:, k].copy()

    def _drop_jobs(self) -> None:
        """Waits for the plans in flight, if any, and forgets them."""
        for job in self._jobs:
            job.thread.join()
        self._jobs.clear()

    def _publish_cmd(self, control: np.ndarray, now: float) -> None:
        c = self.config
        if self.odom is None or not np.any(control):
            twist = m.Twist()
        else:
            _, velocity, _ = robot_from_odometry(self.odom, c.robot)
            twist = twist_from_control(control, c.robot, yaw_of(self.odom.pose.pose.orientation), velocity, TICK_S)
        message = m.TwistStamped(m.Header(m.Time.from_seconds(time.time()), "base_link"), twist) if c.stamped_cmd_vel else twist
        self.cmd_writer.write(message)
        self.next_cmd = now + 1.0 / c.cmd_rate_hz

    def _publish_plan(self, states: np.ndarray, prediction: np.ndarray) -> None:
        """The plan ``states [2, T+1]`` m on ``/cobl/plan``; the people it was made around
        (``prediction [Q, 2, T+1]`` m) on ``/cobl/markers``."""
        stamp = m.Time.from_seconds(time.time())
        self.plan_writer.write(path_from_states(states, self.config.frame, stamp, TICK_S))
        self.markers_writer.write(markers_from_predictions(prediction, self.config.barrier_radius, self.config.frame,
                                                           stamp))
        self.replans += 1

    def wait(self, timeout_s: float) -> None:
        """Blocks (the interpreter lock released) until a message comes to a reader, the plan in
        flight is done, or ``timeout_s`` s have passed."""
        from cyclonedds.util import duration

        self._waitset.wait(duration(seconds=max(0.0, timeout_s)))
        self._plan_done.take()

    def run(self, duration_s: float | None = None, longest_wait_s: float = 0.05) -> None:
        """Step until ``duration_s`` s have passed (``None``: until interrupted), waiting
        (:meth:`wait`) between steps until the next ``cmd_vel`` is due, at most ``longest_wait_s``
        s (how soon stale inputs are noticed); stops the robot on the way out."""
        end = math.inf if duration_s is None else self.clock() + duration_s
        try:
            while (now := self.clock()) < end:
                self.step(now)
                now = self.clock()
                self.wait(min(self._next_wake(now), longest_wait_s, end - now))
        finally:
            self._drop_jobs()
            self._publish_cmd(np.zeros(2), self.clock())
