"""``cobl ros2 latency``: how long from a people message to the ``cmd_vel`` planned from it.

One process plays the robot and its people tracker beside a :class:`~cobl.ros2.node.PlanningNode`
on the loopback interface (a random ROS domain): the robot, a single integrator, drives the
node's ``cmd_vel`` from (0, 0) to (8, 0) and back, five people walk across its way at 1 m/s, the
tracker publishes them at 10 Hz stamped with the wall clock and odometry goes out at 50 Hz (on
a thread of their own; the node runs as ``cobl ros2 run`` runs it, :meth:`PlanningNode.run`). The
latency of a people message runs from its stamp to the write of the ``cmd_vel`` the node
planned from it (delivery over DDS included). Beside it, in the same run, batch-1 plans of the
single-agent scene by the same planner, made in this process with nothing else running, one per
tracker tick (the node's cadence: a plan per people message) for as long as the node runs, half
before it and half after: the machine's speed drifts over seconds (a plan takes 1.5× its median
in about one second of six on the 2-core reference machine), so the plans alone sample the
same stretch of time as the node's. The target is a p95 latency within the p95 of those plans
+ 20 ms (a percentile against the same percentile); the median plan + 20 ms is reported beside it.
"""

from __future__ import annotations

import math
import random
import statistics
import threading
import time

import numpy as np

from cobl.ros2 import messages as m
from cobl.ros2.convert import quaternion_of
from cobl.ros2.dds import Participant
from cobl.ros2.node import NodeConfig, PlanningNode

TRACKER_HZ = 10.0
ODOM_HZ = 50.0
GOALS = (np.array([8.0, 0.0]), np.array([0.0, 0.0]))


def _people(t: float) -> tuple[np.ndarray, np.ndarray]:
    """Five walkers crossing y = 0 at x = 2, 3.5, 5, 6.5 and 8 m, back and forth over ±4 m at 1 m/s."""
    xs = np.array([2.0, 3.5, 5.0, 6.5, 8.0])
    phase = (t + np.arange(5) * 1.7) % 16.0
    y = np.where(phase < 8.0, -4.0 + phase, 12.0 - phase)
    vy = np.where(phase < 8.0, 1.0, -1.0)
    return np.stack([xs, y], axis=1), np.stack([np.zeros(5), vy], axis=1)


def plan_times(planner, seconds: float, period_s: float = 1.0 / TRACKER_HZ) -> list[float]:
    """s, batch-1 plans of the single-agent scene by ``planner`` (after one warm-up), one starting
    at each ``period_s`` tick (a plan that runs over a tick starts the next at the one after it)
    for ``seconds`` s."""
    from cobl.scenarios.single_agent import single_agent_scenario

    scenario = single_agent_scenario()
    planner.plan(scenario, 1, 0)
    times = []
    start = tick = time.monotonic()
    while tick - start < seconds - 1e-9:
        time.sleep(max(0.0, tick - time.monotonic()))
        t0 = time.perf_counter()
        planner.plan(scenario, 1, len(times))
        times.append(time.perf_counter() - t0)
        tick += period_s * max(1, math.ceil((time.monotonic() - tick) / period_s))
    return times


class _World(threading.Thread):
    """The robot and its people tracker (module docstring), on their own thread at their own
    rates: odometry at 50 Hz (the robot taking the latest ``cmd_vel`` then), people at 10 Hz."""

    def __init__(self, participant, seconds: float) -> None:
        super().__init__(name="world", daemon=True)
        self.seconds = seconds
        self.odom_w, self.people_w = participant.writer("/odom", m.Odometry), participant.writer("/people", m.People)
        self.goal_w, self.cmd_r = participant.writer("/goal_pose", m.PoseStamped), participant.reader("/cmd_vel", m.Twist)

    def _goal(self, goal: np.ndarray) -> None:
        self.goal_w.write(m.PoseStamped(m.Header(m.Time.from_seconds(time.time()), "odom"), m.Pose(m.Point(*goal, 0.0))))

    def run(self) -> None:
        x, v, goal_index = np.zeros(2), np.zeros(2), 0
        self._goal(GOALS[0])
        start = last = time.monotonic()
        next_people = start
        while (now := time.monotonic()) - start < self.seconds:
            for twist in self.cmd_r.take(N=32):
                v = np.array([twist.linear.x, twist.linear.y])  # the robot faces +x: base frame = odom frame
            x, last = x + v * (now - last), now
            if np.linalg.norm(x - GOALS[goal_index]) < 0.3:
                goal_index = 1 - goal_index
                self._goal(GOALS[goal_index])
            self.odom_w.write(m.Odometry(m.Header(m.Time.from_seconds(time.time()), "odom"), "base_link",
                                         m.PoseWithCovariance(m.Pose(m.Point(float(x[0]), float(x[1]), 0.0), quaternion_of(0.0))),
                                         m.TwistWithCovariance(m.Twist(m.Vector3(float(v[0]), float(v[1]), 0.0)))))
            if now >= next_people:
                p, pv = _people(now - start)
                self.people_w.write(m.People(m.Header(m.Time.from_seconds(time.time()), "odom"),
                                             [m.Person(f"walker{i}", m.Point(*p[i], 0.0), m.Point(*pv[i], 0.0), 1.0)
                                              for i in range(len(p))]))
                next_people += 1.0 / TRACKER_HZ
            time.sleep(max(0.0, now + 1.0 / ODOM_HZ - time.monotonic()))


def latency_benchmark(planner: str = "cobl", seconds: float = 30.0, seed: int = 0) -> dict:
    """The run of the module docstring; returns its numbers (s)."""
    domain = random.Random(seed).randint(100, 230)
    node_side, world_side = Participant(domain, "lo"), Participant(domain, "lo")
    node = PlanningNode(NodeConfig(planner=planner, max_speed=1.0), node_side, seed=seed)
    from cobl.planners.registry import make_planner

    alone = make_planner(planner)  # the reference plans: made here, not in the node's planner process
    before = plan_times(alone, seconds / 2)
    world = _World(world_side, seconds)
    time.sleep(0.5)  # discovery
    world.start()
    try:
        node.run(seconds)
    finally:
        node.close()
    world.join()
    plans = before + plan_times(alone, seconds / 2)
    return {
        "planner": planner, "seconds": seconds, "people_messages": int(seconds * TRACKER_HZ),
        "latency_s": _summary(node.latencies_s), "overhead_s": _summary(node.overheads_s), "plan_s": _summary(plans), "replan_s": _summary(node.replan_times_s),
        "dropped_plans": node.dropped_plans,
        "target_s": float(np.percentile(plans, 95)) + 0.020, "median_plan_plus_20ms_s": statistics.median(plans) + 0.020,
    }


def _summary(values) -> dict:
    a = np.asarray(values, dtype=np.float64)
    if a.size == 0:
        return {"n": 0, "p50": None, "p95": None, "max": None}
    return {"n": int(a.size), "p50": float(np.median(a)), "p95": float(np.percentile(a, 95)), "max": float(a.max())}


def report(result: dict) -> str:
    """The result as a Markdown table."""
    def ms(x):
        return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{1000 * x:.1f}"

    rows = [("people message -> cmd_vel", result["latency_s"]),
            ("the same less the time of the plan made from it", result["overhead_s"]), ("the node's replans", result["replan_s"]),
            ("batch-1 plan alone, single-agent scene, one per tick", result["plan_s"])]
    lines = [f"# ROS 2 latency, {result['planner']}, {result['seconds']:g} s", "",
             "| | n | p50 (ms) | p95 (ms) | max (ms) |", "|---|---|---|---|---|"]
    lines += [f"| {name} | {s['n']} | {ms(s['p50'])} | {ms(s['p95'])} | {ms(s['max'])} |" for name, s in rows]
    met = result["latency_s"]["p95"] is not None and result["latency_s"]["p95"] <= result["target_s"]
    lines += ["", f"Plans dropped (a plan from newer messages taken first): {result['dropped_plans']}."]
    lines += ["", f"Target: p95 latency ≤ p95 plan alone + 20 ms = {ms(result['target_s'])} ms: "
              f"{'met' if met else 'not met'}. (Median plan alone + 20 ms = {ms(result['median_plan_plus_20ms_s'])} ms.)"]
    return "\n".join(lines) + "\n"
