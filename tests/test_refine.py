"""Refining a plan by sampling around it (:mod:`cobl.planners.refine`) and holding a finished
plan off the walls (:meth:`Guidance.hold_off`): costs by hand, never worse, reproducible, within
the speed limit, and through a door a guided sample stops in front of."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from cobl.config import GuidanceConfig
from cobl.dynamics import SingleIntegrator
from cobl.errors import ConfigError
from cobl.geometry import StaticGeometry
from cobl.geometry.route import plan_route
from cobl.guidance import Guidance, StaticField
from cobl.planners import refine as R
from cobl.planners.base import rollout_np
from cobl.types import Robot, Scenario

T = 80
WALL = StaticGeometry.build(walls=[[[2.0, -10.0], [2.0, 10.0]]])  # a wall at x = 2
DOOR = StaticGeometry.build(walls=[[[2.0, -10.0], [2.0, -0.6]], [[2.0, 0.6], [2.0, 10.0]]])


def _scenario(static=None, people=None, start=(0.0, 0.0), goal=(4.0, 0.0)) -> Scenario:
    obstacles = np.zeros((0, 2, T + 1)) if people is None else people
    return Scenario("refine", start=list(start), goal=list(goal), obstacles=obstacles, static=static,
                    barrier_radius=1.0, collision_radius=0.7)


def _walk(velocity) -> np.ndarray:
    return np.repeat(np.asarray(velocity, float)[:, None], T, axis=1)[None]  # [1, 2, T]


def test_costs_by_hand():
    # 0.5 m/s along x for 8 s from (0, 0): ends at (4, 0), the goal; state t is 4 − 0.05 t m short,
    # 4 − 0.05 · 40.5 = 1.975 m on average over t = 1 … 80; no smoothness cost
    s = _scenario(goal=(4.0, 0.0))
    walk = R.plan_costs(torch.tensor(_walk([0.5, 0.0]), dtype=R.DTYPE), s, None, 0.1).item()
    assert walk == pytest.approx(R.PROGRESS * 1.975, rel=1e-5)
    # standing still: 4 m short at the end and on average; a person standing 0.5 m away the whole
    # time intrudes 0.5 m into the 1 m barrier radius and 0.25 m into the 0.7 + 0.05 m collision
    # radius for 8 s
    person = np.broadcast_to(np.array([0.0, 0.5])[:, None], (1, 2, T + 1)).copy()
    s = _scenario(people=person)
    cost = R.plan_costs(torch.zeros(1, 2, T, dtype=R.DTYPE), s, None, 0.1).item()
    assert cost == pytest.approx(4.0 + R.PROGRESS * 4.0 + 8.0 * (R.PEOPLE * 0.5 + R.COLLISION * 0.25), rel=1e-5)
    # standing 2 m from a wall costs nothing for the wall
    s = _scenario(static=WALL)
    assert R.plan_costs(torch.zeros(1, 2, T, dtype=R.DTYPE), s, None, 0.1).item() == pytest.approx(4.0 + R.PROGRESS * 4.0, rel=1e-6)
    # standing 4 s, then 0.1 m/s to the goal 0.4 m away: 0.4 m short for t = 1 … 40, then
    # 0.4 − 0.01 k for k = 1 … 40, (16 + 16 − 8.2) / 80 = 0.2975 m on average; one change of
    # control of 0.1 m/s
    u = torch.zeros(1, 2, T, dtype=R.DTYPE)
    u[0, 0, T // 2:] = 0.1
    s = _scenario(goal=(0.4, 0.0))
    expected = R.PROGRESS * 0.2975 + R.SMOOTH * 0.1 * 0.1**2
    assert R.plan_costs(u, s, None, 0.1).item() == pytest.approx(expected, abs=1e-5)  # float32 rollout


def test_of_two_plans_that_end_at_the_goal_the_one_that_gets_there_first_costs_less():
    # 1 m/s for 4 s then standing, against 0.5 m/s for 8 s: both end at (4, 0)
    s = _scenario(goal=(4.0, 0.0))
    early = torch.zeros(1, 2, T, dtype=R.DTYPE)
    early[0, 0, : T // 2] = 1.0
    late = torch.tensor(_walk([0.5, 0.0]), dtype=R.DTYPE)
    costs = R.plan_costs(torch.cat([early, late]), s, None, 0.1)
    assert costs[0] < costs[1] - 0.9  # average shortfall 1.0 against 1.975 m, less one control change


def test_refining_never_raises_the_cost_stays_in_the_speed_limit_and_is_reproducible():
    s = _scenario(static=WALL, goal=(4.0, 0.0))
    route = plan_route(WALL, s.start, s.goal, 0.4)
    plans = np.concatenate([_walk([0.5, 0.0]), _walk([0.0, 0.3]), _walk([3.0, 0.0])])
    config = R.Refinement(samples=32, iterations=4)
    out = R.refine(plans, s, route, 0.1, config, seed=0)
    before = R.plan_costs(torch.tensor(plans, dtype=R.DTYPE), s, route, 0.1)
    after = R.plan_costs(torch.tensor(out, dtype=R.DTYPE), s, route, 0.1)
    assert torch.all(after <= before + 1e-6)
    assert np.linalg.norm(out[:2], axis=1).max() <= s.robot.max_speed + 1e-6  # the refined ones
    np.testing.assert_array_equal(out, R.refine(plans, s, route, 0.1, config, seed=0))
    assert not np.array_equal(out, R.refine(plans, s, route, 0.1, config, seed=1))
    np.testing.assert_array_equal(out[:2], R.refine(plans[:2], s, route, 0.1, config, seed=0))  # j's own draws
    np.testing.assert_array_equal(out[1:], R.refine(plans[1:], s, route, 0.1, config, seed=0, keys=[1, 2]))
    with pytest.raises(ValueError, match="1 keys for 2 plans"):
        R.refine(plans[1:], s, route, 0.1, config, seed=0, keys=[1])


def test_a_plan_stopped_in_front_of_a_door_is_refined_through_it():
    """The goal is behind the wall at x = 2, the door at y in [-0.6, 0.6]; a plan walking at
    the wall beside the door (4.3 m of route short of the goal) is carried through the door to
    within 1 m of the goal without touching the wall."""
    s = _scenario(static=DOOR, start=(0.0, -2.0), goal=(4.0, -2.0))
    route = plan_route(DOOR, s.start, s.goal, 0.4)
    stuck = np.zeros((1, 2, T))
    stuck[0, 0, :30] = 0.5  # to (1.5, -2), then stands
    out = R.refine(stuck, s, route, 0.1, R.Refinement(), seed=0)
    x = rollout_np(s.start, out, s.dt)[0]
    assert np.linalg.norm(x[:, -1] - s.goal) < 1.0
    assert DOOR.distance_np(x.T).min() > s.robot.radius


def test_hold_off_pushes_a_finished_plan_off_a_wall():
    """A plan that walks into the wall at x = 2 ends no closer to it than the robot's radius +
    margin after the hold-off pushes; with the push's sign flipped it would end inside."""
    dt = 0.1
    rollout = SingleIntegrator(dt).rollout
    u = torch.tensor(_walk([0.5, 0.0]), dtype=torch.float64)  # to x = 4, through the wall
    field = StaticField(WALL, torch.zeros(1, 2, dtype=torch.float64), 0.4)
    held = Guidance(GuidanceConfig(hold_off_iterations=200), dt).hold_off(rollout, torch.zeros(1, 2, dtype=torch.float64), u, field)
    x = rollout(torch.zeros(1, 2, dtype=torch.float64), held)
    assert WALL.distance_np(x[0].T.numpy()).min() >= 0.4 - 0.05
    assert x[0, 0].max() < 2.0  # it never crossed
    assert (held - u).abs().max().item() > 0  # it did push
    none = Guidance(GuidanceConfig(hold_off_iterations=0), dt).hold_off(rollout, torch.zeros(1, 2, dtype=torch.float64), u, field)
    assert torch.equal(none, u)


def test_the_route_walk_goes_at_walk_speed_or_faster_where_the_route_is_long():
    near = _scenario(goal=(0.5, 0.0))
    np.testing.assert_allclose(R.route_walk(near, None)[0, :5], R.WALK_SPEED)  # 0.5 m at 1 m/s: 5 steps
    assert np.abs(R.route_walk(near, None)[:, 5:]).max() == 0.0
    far = _scenario(goal=(16.0, 0.0))  # 16 m in 8 s: 2 m/s, the speed limit
    np.testing.assert_allclose(R.route_walk(far, None)[0], 2.0)
    slow = Scenario("refine", start=[0.0, 0.0], goal=[16.0, 0.0], obstacles=np.zeros((0, 2, T + 1)),
                    robot=Robot(max_speed=1.5))
    np.testing.assert_allclose(R.route_walk(slow, None)[0], 1.5)


def test_the_walk_refined_beside_the_plans_lets_a_person_in_the_way_go_first():
    """A person stands at x = 1.5 m on the way to the goal for 2 s, then is gone. Walked at once
    (1 m/s) the robot reaches 0.75 m of them at 0.75 s, walked after 1 s it is 0.5 m from them
    at 2 s: collisions (0.7 m + the 5 cm margin). After 2 s it never comes within 1.5 m; after 3 s
    it is later for nothing. With nobody there the walk goes at once."""
    people = np.full((1, 2, T + 1), np.nan)
    people[0, :, :21] = np.array([1.5, 0.0])[:, None]
    s = _scenario(people=people)
    np.testing.assert_array_equal(R.start_walk(s, None, 0.1), R.route_walk(s, None, 2.0))
    assert np.abs(R.route_walk(s, None, 2.0)[:, :20]).max() == 0.0 and R.route_walk(s, None, 2.0)[0, 20] == 1.0
    np.testing.assert_array_equal(R.start_walk(_scenario(), None, 0.1), R.route_walk(_scenario(), None))


def test_where_every_route_walk_runs_into_someone_in_the_door_the_walk_steps_aside_and_waits():
    """Someone stands in the door (2, 0) for the whole horizon: every route walk, whenever it
    sets off, walks into them (their collision radius). The walk through space and time keeps
    1 m from them, standing aside, and costs less; it is the one refined. With the door free the
    route walk that goes at once is."""
    s = _scenario(static=DOOR, people=np.repeat(np.array([[2.0, 0.0]])[:, :, None], T + 1, axis=2))
    route = plan_route(DOOR, s.start, s.goal, 0.4)
    for delay in R.WALK_DELAYS:
        walked = rollout_np(s.start, R.route_walk(s, route, delay)[None], s.dt)[0]
        assert np.linalg.norm(walked - [[2.0], [0.0]], axis=0).min() < 0.75
    chosen = R.start_walk(s, route, 0.1)
    np.testing.assert_array_equal(chosen, R.people_walk(s, route, 0.1))
    x = rollout_np(s.start, chosen[None], s.dt)[0]
    assert np.linalg.norm(x - [[2.0], [0.0]], axis=0).min() >= 1.0 - 1e-9
    free = _scenario(static=DOOR)
    np.testing.assert_array_equal(R.start_walk(free, route, 0.1), R.route_walk(free, route))
    # a unicycle cannot follow the walk through space and time (it turns on the spot): it keeps
    # the cheapest route walk
    unicycle = dataclasses.replace(s, robot=Robot(dynamics="unicycle"))
    walks = [R.route_walk(unicycle, route, delay) for delay in R.WALK_DELAYS]
    assert any(np.array_equal(R.start_walk(unicycle, route, 0.1), w) for w in walks)


def test_a_unicycles_route_walks_turned_into_controls_together_are_each_as_turned_alone():
    # the four walks share one pass of controls_from_positions over time; each row must stay its own
    s = dataclasses.replace(_scenario(static=DOOR, goal=(4.0, 1.5)), robot=Robot(dynamics="unicycle", heading=1.0))
    route = plan_route(DOOR, s.start, s.goal, 0.4)
    together = R.route_walks(s, route, R.WALK_DELAYS)
    assert together.shape == (len(R.WALK_DELAYS), 2, T)
    assert len({together[k].tobytes() for k in range(len(R.WALK_DELAYS))}) == len(R.WALK_DELAYS)  # four different walks
    for k, delay in enumerate(R.WALK_DELAYS):
        np.testing.assert_allclose(together[k], R.route_walks(s, route, (delay,))[0], rtol=0, atol=1e-12)


def test_a_plan_that_wanders_near_its_goal_is_replaced_by_the_refined_route_walk():
    """The goal is 0.5 m away; the plan walks a circle of 0.6 m radius for 8 s, ending where it
    started. Refined on its own it still loiters; with the walk start it is within 5 cm of the
    goal after 0.6 s, and costs less."""
    s = _scenario(goal=(0.5, 0.0))
    angle = 2 * np.pi * np.arange(T) / T
    circle = (2 * np.pi * 0.6 / (T * 0.1)) * np.stack([-np.sin(angle), np.cos(angle)])[None]  # [1, 2, T]
    alone = R.refine(circle, s, None, 0.1, R.Refinement(samples=64, iterations=8, walk_start=False), seed=0)
    walked = R.refine(circle, s, None, 0.1, R.Refinement(samples=64, iterations=8), seed=0)
    costs = R.plan_costs(torch.tensor(np.concatenate([alone, walked]), dtype=R.DTYPE), s, None, 0.1)
    assert costs[1] < costs[0] - 0.1
    x = rollout_np(s.start, walked, s.dt)[0]
    assert np.linalg.norm(x[:, 6] - s.goal) < 0.05
    assert np.linalg.norm(rollout_np(s.start, alone, s.dt)[0][:, 6] - s.goal) > 0.2


@pytest.mark.parametrize("field,value", [("samples", 0), ("iterations", 1.5), ("noise", -0.1), ("knot_s", 0.0),
                                         ("shrink", 1.5), ("elite", 0.0), ("noise", float("nan"))])
def test_a_refinement_out_of_range_is_refused(field, value):
    with pytest.raises(ConfigError, match=f"refinement {field}"):
        R.Refinement(**{field: value})


def test_the_planner_refuses_an_unknown_refine_mode():
    from cobl.planners.registry import make_planner

    with pytest.raises(ConfigError, match="refine"):
        make_planner("cobl", refine="sometimes")


def test_the_clearance_from_people_by_hand():
    from cobl.planners.cobl import _person_clearance

    states = np.zeros((2, 2, T + 1))
    states[1, 0] = 3.0  # standing at (3, 0)
    person = np.zeros((1, 2, T + 1))
    person[0, 1] = 2.0  # standing at (0, 2), gone for the first half
    person[0, :, : T // 2] = np.nan
    s = _scenario(people=person)
    np.testing.assert_allclose(_person_clearance(states, s), [2.0, np.hypot(3.0, 2.0)])
    assert np.all(np.isinf(_person_clearance(states, _scenario())))


@pytest.mark.parametrize("mode, changed", [("never", [False, False]), ("static", [False, False]),
                                           ("close", [True, False])])
def test_close_refines_only_the_plans_that_come_closer_to_someone_than_the_barrier_radius(mode, changed):
    """A person stands at (2, 0.5): the plan walking along y = 0 passes 0.5 m from them (inside
    the 1 m barrier radius), the one standing at the start keeps 2.06 m; "close" refines the
    first (it then keeps farther, at no higher cost) and leaves the second as it was."""
    from cobl.planners.cobl import _person_clearance
    from cobl.planners.registry import make_planner
    from cobl.types import Plan

    person = np.broadcast_to(np.array([2.0, 0.5])[:, None], (1, 2, T + 1)).copy()
    s = _scenario(people=person)
    controls = np.concatenate([_walk([0.5, 0.0]), np.zeros((1, 2, T))])
    plan = Plan("cobl", controls, rollout_np(s.start, controls, s.dt), np.zeros(2))
    planner = make_planner("cobl", refine=mode)
    planner.refinement = R.Refinement(samples=32, iterations=4)
    out = planner._refined(plan, s, seed=0)
    assert [not np.array_equal(a, b) for a, b in zip(out.controls, controls)] == changed
    if mode == "close":
        assert _person_clearance(np.asarray(out.states)[:1], s)[0] > 0.5
        costs = R.plan_costs(torch.tensor(np.concatenate([out.controls[:1], controls[:1]]), dtype=R.DTYPE), s, None, 0.1)
        assert costs[0] <= costs[1]
        assert out.plan_time_s[0] > 0 and out.plan_time_s[1] == 0


def test_close_leaves_plans_among_people_said_to_be_extrapolated_to_the_selection():
    """Told that the people's futures are extrapolated (``known_index``), the planner chose by
    intrusion probability, which the refinement's cost does not know: "close" leaves the plan."""
    from cobl.planners.registry import make_planner
    from cobl.types import Plan

    person = np.broadcast_to(np.array([2.0, 0.5])[:, None], (1, 2, T + 1)).copy()
    s = Scenario("refine", start=[0.0, 0.0], goal=[4.0, 0.0], obstacles=person, barrier_radius=1.0,
                 collision_radius=0.7, metadata={"known_index": 0})
    controls = _walk([0.5, 0.0])
    plan = Plan("cobl", controls, rollout_np(s.start, controls, s.dt), np.zeros(1))
    planner = make_planner("cobl", refine="close")
    planner.refinement = R.Refinement(samples=32, iterations=4)
    np.testing.assert_array_equal(planner._refined(plan, s, seed=0).controls, controls)


@pytest.mark.parametrize("dynamics, refined", [("single-integrator", False), ("unicycle", True), ("double-integrator", True)])
def test_close_refines_a_unicycle_or_double_integrator_plan_that_ends_short_of_its_goal(dynamics, refined):
    """Nobody near, a plan that stands still 4 m from its goal: "close" refines it for the
    robots of REFINE_SHORT_OF_GOAL_M (it then ends nearer the goal) and leaves it for the single
    integrator; a plan that ends at the goal is left for every robot."""
    import dataclasses

    from cobl.planners.cobl import REFINE_SHORT_OF_GOAL_M
    from cobl.planners.registry import make_planner
    from cobl.types import Plan

    s = _scenario()
    s = dataclasses.replace(s, robot=dataclasses.replace(s.robot, dynamics=dynamics))
    planner = make_planner("cobl", refine="close")
    planner.refinement = R.Refinement(samples=32, iterations=4)
    standing = np.zeros((1, 2, T))
    plan = Plan("cobl", standing, s.robot.positions(s.start, s.goal, standing, s.dt), np.zeros(1))
    out = planner._refined(plan, s, seed=0)
    end = np.linalg.norm(np.asarray(out.states)[0, :, -1] - np.asarray(s.goal))
    assert (not np.array_equal(out.controls, standing)) == refined == (dynamics in REFINE_SHORT_OF_GOAL_M)
    assert (end < 4.0 - 0.5) == refined
    if dynamics != "double-integrator":  # a plan that ends at the goal (0.5 m/s for 8 s: 4 m)
        walk = _walk([0.5, 0.0]) if dynamics == "single-integrator" else np.stack([np.full(T, 0.5), np.zeros(T)])[None]
        arrived = Plan("cobl", walk, s.robot.positions(s.start, s.goal, walk, s.dt), np.zeros(1))
        np.testing.assert_array_equal(planner._refined(arrived, s, seed=0).controls, walk)


def test_a_unicycle_plan_that_counts_on_a_stop_it_cannot_make_costs_more(monkeypatch):
    # 1.3 m/s for 4 steps, then 0.1 m/s: a drop of 1.2 m/s in one step, 0.9 m/s beyond a_max·dt =
    # 3 m/s² · 0.1 s; the same stop over four steps of 0.3 m/s goes beyond nothing
    jump = torch.zeros(1, 2, T, dtype=R.DTYPE)
    jump[0, 0, :4], jump[0, 0, 4:] = 1.3, 0.1
    gradual = jump.clone()
    gradual[0, 0, 4:8] = torch.tensor([1.0, 0.7, 0.4, 0.1])
    plans = torch.cat([jump, gradual])
    unicycle = dataclasses.replace(_scenario(goal=(4.0, 0.0)), robot=Robot(dynamics="unicycle", heading=0.0))
    single = _scenario(goal=(4.0, 0.0))
    with_term = [R.plan_costs(plans, s, None, 0.1) for s in (unicycle, single)]
    monkeypatch.setattr(R, "BRAKING", 0.0)
    without = [R.plan_costs(plans, s, None, 0.1) for s in (unicycle, single)]
    assert (with_term[0] - without[0]).tolist() == pytest.approx([10.0 * 0.9, 0.0], abs=1e-4)
    assert (with_term[1] - without[1]).tolist() == pytest.approx([0.0, 0.0], abs=1e-6)  # a single integrator's speed may jump
