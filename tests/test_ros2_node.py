"""The planning node on the DDS wire (loopback only, a random domain): a robot published as
odometry heads to its goal from the node's cmd_vel, stops when its inputs go stale, and the
message conversions by hand."""

import math
import random
import threading
import time

import numpy as np
import pytest

pytest.importorskip("cyclonedds")

from cobl.ros2 import messages as m  # noqa: E402
from cobl.ros2.convert import (PeopleRows, path_from_states, quaternion_of, robot_from_odometry,  # noqa: E402
                               static_from_grid, turn_rate_from_odometry, twist_from_control, yaw_of)
from cobl.ros2.dds import Participant, domain_id  # noqa: E402
from cobl.ros2.node import NodeConfig, PlanningNode  # noqa: E402


def _odom(x, y, yaw, vx=0.0, vy=0.0, frame="odom", wz=0.0):
    return m.Odometry(m.Header(m.Time(0, 0), frame), "base_link",
                      m.PoseWithCovariance(m.Pose(m.Point(x, y, 0.0), quaternion_of(yaw))),
                      m.TwistWithCovariance(m.Twist(m.Vector3(vx, vy, 0.0), m.Vector3(0.0, 0.0, wz))))


def test_yaw_and_the_odometry_twist_in_the_fixed_frame():
    assert yaw_of(quaternion_of(1.2)) == pytest.approx(1.2)
    position, velocity, state = robot_from_odometry(_odom(1.0, 2.0, math.pi / 2, vx=0.5), "single-integrator")
    np.testing.assert_allclose(position, [1.0, 2.0])
    np.testing.assert_allclose(velocity, [0.0, 0.5], atol=1e-12)  # forward along +y
    assert robot_from_odometry(_odom(1.0, 2.0, 0.3), "unicycle")[2][2] == pytest.approx(0.3)


def test_a_unicycles_turn_rate_is_the_odometrys_yaw_rate():
    assert turn_rate_from_odometry(_odom(1.0, 2.0, 0.3, vx=0.5, wz=-0.7), "unicycle") == pytest.approx(-0.7)
    assert turn_rate_from_odometry(_odom(1.0, 2.0, 0.3, wz=-0.7), "single-integrator") is None
    assert turn_rate_from_odometry(_odom(1.0, 2.0, 0.3, wz=float("nan")), "unicycle") is None


def test_cmd_vel_in_the_base_frame():
    t = twist_from_control(np.array([0.0, 1.0]), "single-integrator", math.pi / 2, np.zeros(2), 0.1)
    assert (t.linear.x, t.linear.y) == pytest.approx((1.0, 0.0))  # world +y is straight ahead
    t = twist_from_control(np.array([0.7, -0.4]), "unicycle", 1.0, np.zeros(2), 0.1)
    assert (t.linear.x, t.angular.z) == (0.7, -0.4)
    t = twist_from_control(np.array([2.0, 0.0]), "double-integrator", 0.0, np.array([0.5, 0.0]), 0.1)
    assert t.linear.x == pytest.approx(0.7)  # v + a·dt


def test_people_keep_their_rows_by_name():
    rows = PeopleRows(capacity=2, forget_after_s=1.0)
    people = lambda *names: m.People(m.Header(), [m.Person(n, m.Point(float(i), 0.0, 0.0)) for i, n in enumerate(names)])
    p, _ = rows.update(people("a", "b"), 0.0)
    np.testing.assert_allclose(p[:, 0], [0.0, 1.0])
    p, _ = rows.update(people("b"), 0.5)  # b keeps row 1, a is unseen
    assert np.isnan(p[0]).all() and p[1, 0] == 0.0
    p, _ = rows.update(people("b", "c"), 0.6)  # no row for c while a might come back
    assert rows.dropped == 1
    p, _ = rows.update(people("b", "c"), 1.2)  # a forgotten: c takes its row
    assert rows.rows == {"b": 1, "c": 0} and p[0, 0] == 1.0


def test_a_map_becomes_static_geometry():
    grid = m.OccupancyGrid(m.Header(), m.MapMetaData(m.Time(), 0.5, 4, 2, m.Pose(m.Point(-1.0, 0.0, 0.0))),
                           [0, 0, 0, 100, 0, 0, -1, 0])
    static = static_from_grid(grid)
    assert static.distance_np(np.array([[0.75, 0.25]]))[0] < 0  # cell (row 0, col 3) occupied
    assert static.distance_np(np.array([[-0.75, 0.25]]))[0] > 0
    assert static_from_grid(grid, unknown_occupied=False).distance_np(np.array([[0.25, 0.75]]))[0] > 0
    assert path_from_states(np.array([[0.0, 1.0], [0.0, 0.0]]), "odom", m.Time(1, 0), 0.1).poses[1].header.stamp == m.Time(1, 100_000_000)


def test_parameters_from_a_ros2_parameter_file(tmp_path, monkeypatch):
    f = tmp_path / "cobl.yaml"
    f.write_text("cobl:\n  ros__parameters:\n    planner: vo\n    cmd_rate_hz: 10.0\n")
    config = NodeConfig.load(f, max_speed=0.8)
    assert (config.planner, config.cmd_rate_hz, config.max_speed) == ("vo", 10.0, 0.8)
    from cobl.errors import ConfigError

    with pytest.raises(ConfigError, match="unknown ros2 parameter"):
        NodeConfig.load(None, speed=1.0)
    monkeypatch.setenv("ROS_DOMAIN_ID", "7")
    assert domain_id() == 7
    with pytest.raises(ConfigError, match="domain id"):
        domain_id(300)


def test_the_node_drives_a_robot_to_its_goal_and_stops_on_stale_input():
    domain = random.randint(100, 200)
    node_side, robot_side = Participant(domain, "lo"), Participant(domain, "lo")
    config = NodeConfig(planner="straight", stale_after_s=0.3, max_speed=1.0)
    node = PlanningNode(config, node_side)
    odom_w = robot_side.writer("/odom", m.Odometry)
    people_w = robot_side.writer("/people", m.People)
    goal_w = robot_side.writer("/goal_pose", m.PoseStamped)
    cmd_r = robot_side.reader("/cmd_vel", m.Twist)
    plan_r = robot_side.reader("/cobl/plan", m.Path)
    time.sleep(0.5)  # discovery
    x = np.array([0.0, 0.0])
    yaw = math.pi / 2  # facing +y: the holonomic command must come out in the base frame
    goal_w.write(m.PoseStamped(m.Header(m.Time(0, 0), "odom"), m.Pose(m.Point(2.0, 0.0, 0.0))))
    v = np.zeros(2)
    last = time.monotonic()
    start = last
    commands = []
    while time.monotonic() - start < 4.0:
        now = time.monotonic()
        x = x + v * (now - last)
        last = now
        odom_w.write(_odom(float(x[0]), float(x[1]), yaw))
        people_w.write(m.People(m.Header(m.Time(0, 0), "odom"), [m.Person("far", m.Point(0.0, 10.0, 0.0))]))
        node.step()
        for twist in cmd_r.take(N=16):
            c, s = math.cos(yaw), math.sin(yaw)
            v = np.array([c * twist.linear.x - s * twist.linear.y, s * twist.linear.x + c * twist.linear.y])
            commands.append(v)
        time.sleep(0.02)
    assert np.linalg.norm(x - [2.0, 0.0]) < 0.3  # arrived (within the goal tolerance)
    assert max(c[0] for c in commands) > 0.5  # it drove toward +x
    assert plan_r.take(N=100)  # and published its plans
    assert node.stop_reason == "goal reached"
    goal_w.write(m.PoseStamped(m.Header(m.Time(0, 0), "odom"), m.Pose(m.Point(2.0, 3.0, 0.0))))
    for _ in range(10):
        odom_w.write(_odom(float(x[0]), float(x[1]), yaw))
        people_w.write(m.People(m.Header(m.Time(0, 0), "odom"), []))
        node.step()
        time.sleep(0.02)
    assert node.stop_reason is None  # moving to the new goal
    cmd_r.take(N=100)
    stale_from = time.monotonic()
    while time.monotonic() - stale_from < 0.6:  # odometry stops
        node.step()
        time.sleep(0.02)
    assert node.stop_reason.startswith("no odometry")
    last_twist = cmd_r.take(N=100)[-1]
    assert (last_twist.linear.x, last_twist.linear.y, last_twist.angular.z) == (0.0, 0.0, 0.0)


def test_the_latency_command_reports_beside_the_plan_time(tmp_path, capsys):
    from cobl.cli import main
    import json

    assert main(["ros2", "latency", "--planner", "straight", "--seconds", "2", "--out", str(tmp_path / "lat")]) == 0
    result = json.loads((tmp_path / "lat" / "results.json").read_text())
    assert result["latency_s"]["n"] >= 10  # about one per people message at 10 Hz
    assert 0 < result["latency_s"]["p50"] < 1.0 and result["plan_s"]["n"] == 20
    assert "people message -> cmd_vel" in capsys.readouterr().out


def test_the_run_command_stops_after_its_duration(tmp_path, capsys):
    from cobl.cli import main

    params = tmp_path / "p.yaml"
    params.write_text("planner: straight\ncmd_rate_hz: 10.0\n")
    assert main(["ros2", "run", "--params", str(params), "--domain-id", str(random.randint(100, 200)), "--interface", "lo",
                 "--duration", "0.5"]) == 0
    assert "straight for a single-integrator" in capsys.readouterr().out


def test_a_late_node_gets_the_latched_map_and_commands_are_stamped_on_request():
    domain = random.randint(100, 200)
    world = Participant(domain, "lo")
    map_w = world.writer("/map", m.OccupancyGrid, latched=True)
    grid = m.OccupancyGrid(m.Header(m.Time(0, 0), "odom"),
                           m.MapMetaData(m.Time(), 0.5, 4, 4, m.Pose(m.Point(-1.0, -1.0, 0.0))), [0] * 15 + [100])
    map_w.write(grid)  # before the node exists: transient local keeps it for a late subscriber
    time.sleep(0.2)
    node = PlanningNode(NodeConfig(planner="straight", stamped_cmd_vel=True), Participant(domain, "lo"))
    cmd_r = world.reader("/cmd_vel", m.TwistStamped)
    deadline = time.monotonic() + 3.0
    while node.static is None and time.monotonic() < deadline:
        node.step()
        time.sleep(0.02)
    assert node.static is not None and node.static.distance_np(np.array([[0.75, 0.75]]))[0] < 0
    assert node.stop_reason == "no goal yet"
    time.sleep(0.1)
    node.step()
    time.sleep(0.1)
    stamped = cmd_r.take(N=16)
    assert stamped and all(isinstance(s, m.TwistStamped) and s.header.stamp.sec > 0 for s in stamped)


@pytest.mark.parametrize("background", [True, False])
def test_cmd_vel_goes_on_at_its_rate_while_a_slow_plan_is_made_in_the_background(background):
    """A planner that takes 0.4 s a plan: planned on the worker thread, cmd_vel keeps coming at
    20 Hz from the current plan (no gap over 0.15 s); planned in the loop, the loop waits for
    each plan and the gaps reach the plan's time."""
    from cobl.sim.controllers import PlannerController

    domain = random.randint(100, 200)
    node_side, robot_side = Participant(domain, "lo"), Participant(domain, "lo")
    config = NodeConfig(planner="straight", max_speed=1.0, plan_in_background=background, stale_after_s=2.0)
    node = PlanningNode(config, node_side, controller=PlannerController(_SlowPlanner(0.4)))
    odom_w, people_w = robot_side.writer("/odom", m.Odometry), robot_side.writer("/people", m.People)
    goal_w, cmd_r = robot_side.writer("/goal_pose", m.PoseStamped), robot_side.reader("/cmd_vel", m.Twist)
    time.sleep(0.5)  # discovery
    goal_w.write(m.PoseStamped(m.Header(m.Time(0, 0), "odom"), m.Pose(m.Point(20.0, 0.0, 0.0))))
    arrivals, start = [], time.monotonic()
    while time.monotonic() - start < 2.0:
        odom_w.write(_odom(0.0, 0.0, 0.0))
        people_w.write(m.People(m.Header(m.Time(0, 0), "odom"), [m.Person("far", m.Point(0.0, 10.0, 0.0))]))
        node.step()
        arrivals += [time.monotonic() for twist in cmd_r.take(N=16) if twist.linear.x > 0.5]
        time.sleep(0.005)
    node.close()
    gaps = np.diff(arrivals[2:])
    assert node.replans >= 2
    if background:
        assert gaps.max() < 0.15 and len(arrivals) > 25
    else:
        assert gaps.max() > 0.35


class _SlowPlanner:
    """The straight-line planner, its plans after the first (warm-up included) taking ``plan_s``
    s more each; ``workers`` plans may run at once (as a ProcessPlanner's)."""

    name, refine, robots = "slow", "never", ("single-integrator",)

    def __init__(self, plan_s: float, workers: int = 1) -> None:
        from cobl.planners.registry import make_planner

        self.inner, self.plan_s, self.workers, self.calls = make_planner("straight"), plan_s, workers, 0
        self.lock = threading.Lock()

    def plan(self, scenario, n_samples=1, seed=0):
        with self.lock:
            self.calls += 1
            slow = self.calls > 2
        if slow:
            time.sleep(self.plan_s)
        return self.inner.plan(scenario, n_samples, seed)


def _slow_node(domain, plan_s=0.3, workers=1):
    """A node whose plans (after the first) take ``plan_s`` s, its robot, people and goal writers."""
    from cobl.sim.controllers import PlannerController

    node = PlanningNode(NodeConfig(planner="straight", stale_after_s=2.0), Participant(domain, "lo"),
                        controller=PlannerController(_SlowPlanner(plan_s, workers)))
    robot = Participant(domain, "lo")
    return node, robot.writer("/odom", m.Odometry), robot.writer("/people", m.People), robot.writer("/goal_pose", m.PoseStamped)


def _until(condition, node, seconds=3.0):
    deadline = time.monotonic() + seconds
    while not condition() and time.monotonic() < deadline:
        node.step()
        node.wait(0.02)
    return condition()


def _a_slow_plan_in_flight(node, odom_w, people_w, goal_w):
    """A goal, the quick first plan, then (more than half a tick after the message that one was
    made from) a people message whose slow plan is in flight, 0.06 s ago -> (node, odom writer,
    people writer, the people message)."""
    time.sleep(0.5)  # discovery
    goal_w.write(m.PoseStamped(m.Header(m.Time(0, 0), "odom"), m.Pose(m.Point(5.0, 0.0, 0.0))))
    far = m.People(m.Header(m.Time(0, 0), "odom"), [m.Person("far", m.Point(0.0, 10.0, 0.0))])
    odom_w.write(_odom(0.0, 0.0, 0.0))
    people_w.write(far)
    assert _until(lambda: node.replans >= 1, node)  # the quick first plan
    time.sleep(0.06)
    odom_w.write(_odom(0.0, 0.0, 0.0))
    people_w.write(far)
    assert _until(lambda: node._planning(), node, 1.0)  # a slow plan from it is in flight
    time.sleep(0.06)
    return node, odom_w, people_w, far


def test_a_people_message_that_came_during_a_plan_is_planned_from_in_the_step_that_ends_it():
    """No wait for the next cmd_vel or tick: the step that finds the plan done starts the next
    one; and the loop's wait ends when the plan does, not at its timeout."""
    node, odom_w, people_w, far = _a_slow_plan_in_flight(*_slow_node(random.randint(100, 200)))
    odom_w.write(_odom(0.0, 0.0, 0.0))
    people_w.write(far)  # comes while it runs
    assert _until(lambda: node._pending_people_at is not None, node, 1.0)
    t0 = time.monotonic()
    while node._planning():
        node.wait(5.0)
    assert time.monotonic() - t0 < 1.0  # woken by the plan's end
    odom_w.write(_odom(0.0, 0.0, 0.0))
    time.sleep(0.05)
    first_job = node._jobs[0]
    node.step()
    assert node._jobs and node._jobs[0] is not first_job and node._planning()  # the next plan started in that step
    assert node._pending_people_at is None and node.replans == 2
    node.close()


def test_with_two_workers_a_message_during_a_plan_starts_a_second_plan_at_once_and_the_older_is_dropped():
    node, odom_w, people_w, far = _a_slow_plan_in_flight(*_slow_node(random.randint(100, 200), plan_s=0.3, workers=2))
    odom_w.write(_odom(0.0, 0.0, 0.0))
    people_w.write(far)  # comes while it runs: a second worker takes it at once
    assert _until(lambda: len(node._jobs) == 2, node, 0.2)
    first, second = node._jobs
    second.done.wait(2.0)  # the second ends; the first is made to end after it
    first.done.clear()
    node.step()
    assert node._taken == second.number and node.replans == 2
    first.done.set()
    node.step()
    assert node.dropped_plans == 1 and node._taken == second.number and node.replans == 2  # the older one dropped
    node.close()


def test_a_people_message_is_planned_from_half_a_tick_after_the_last_planned_one():
    node, *_ = _slow_node(random.randint(100, 200))
    node.controller.current = np.zeros((2, 80))  # a plan exists
    node._planned_people_at = 10.0
    assert not node._fresh(None) and not node._fresh(10.04) and node._fresh(10.05) and node._fresh(10.1)
    node.controller.current = None  # the first of a goal: always
    assert node._fresh(10.01)
