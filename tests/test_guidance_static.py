"""The wall barrier of the guidance: its value by hand, the closed-form gradient through the
dynamics equal to autograd, its sign (a flipped barrier must fail these tests), and CoBL plans
kept off a wall."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from cobl.config import GuidanceConfig
from cobl.dynamics import SingleIntegrator
from cobl.geometry import Segments, StaticGeometry
from cobl.guidance import Guidance, ObstacleSet, StaticField

DT = 0.1
ROLL = SingleIntegrator(DT).rollout
F64 = torch.float64
WALL = Segments([[[-10.0, 1.0], [10.0, 1.0]]])  # a wall along y = 1


def _no_people(B: int, T: int) -> ObstacleSet:
    return ObstacleSet(torch.zeros(B, 0, 2, T + 1, dtype=F64), torch.zeros(B, 0, 2, T, dtype=F64),
                       torch.zeros(B, 0, T + 1, dtype=torch.bool), torch.full((B, T + 1), 1.0, dtype=F64))


def _field(geometry, offsets, radius=0.4) -> StaticField:
    return StaticField(geometry, torch.as_tensor(offsets, dtype=F64), radius)


def test_wall_barrier_value_by_hand():
    # at (0, 0) moving up at 1 m/s toward the wall at y = 1: d = 1, n = (0, -1), h = 1 - 0.4
    x = torch.tensor([[[0.0, 0.0], [0.0, 0.1]]], dtype=F64)  # [1, 2, T+1], T = 1
    u = torch.tensor([[[0.0], [1.0]]], dtype=F64)
    value, normal = Guidance(GuidanceConfig(alpha=3.0), DT).static_terms(x, u, _field(WALL, [[0.0, 0.0]]))
    assert normal[0, :, 0].tolist() == pytest.approx([0.0, -1.0])
    assert value.item() == pytest.approx(-1.0 + 3.0 * 0.6)


def test_the_frame_offset_moves_the_queries_into_the_world():
    x = torch.zeros(1, 2, 2, dtype=F64)
    value, _ = Guidance(GuidanceConfig(alpha=1.0), DT).static_terms(x, torch.zeros(1, 2, 1, dtype=F64),
                                                                    _field(WALL, [[0.0, 0.5]]))
    assert value.item() == pytest.approx(0.5 - 0.4)  # the sample starts at (0, 0.5) in the world


GEOMETRY = StaticGeometry.build(walls=[[[-3.0, 1.0], [3.0, 1.0]], [[2.0, -2.0], [2.0, 2.0]]],
                                polygons=[np.array([[-1.0, -1.5], [0.0, -1.5], [0.0, -0.8], [-1.0, -0.8]])])


@pytest.mark.parametrize("route", [False, True])
@pytest.mark.parametrize("people", [False, True])
@pytest.mark.parametrize("mask", [True, False])
def test_closed_form_wall_gradient_equals_autograd(people, mask, route):
    g = torch.Generator().manual_seed(0)
    B, T = 4, 12
    u = torch.randn(B, 2, T, generator=g, dtype=F64)
    start = 0.3 * torch.randn(B, 2, generator=g, dtype=F64)
    goal = torch.randn(B, 2, generator=g, dtype=F64)
    obstacles = _no_people(B, T)
    if people:
        xq = 0.8 * torch.randn(B, 2, 2, T + 1, generator=g, dtype=F64)
        obstacles = ObstacleSet(xq, torch.diff(xq, dim=-1) / DT, torch.ones(B, 2, T + 1, dtype=torch.bool),
                                torch.full((B, T + 1), 0.6, dtype=F64))
    field = _field(GEOMETRY, 0.2 * torch.randn(B, 2, generator=g, dtype=F64))
    if route:  # the goal reward pulls along a bent route: the goal per state is held constant
        corner = torch.tensor([[1.0, -1.0]], dtype=F64).expand(B, 2)
        field = dataclasses.replace(field, route=torch.stack([torch.zeros(B, 2, dtype=F64), corner, goal], dim=1))
    obstacles = obstacles.with_static(field)
    config = GuidanceConfig(mask=mask)
    closed = Guidance(config, DT).gradient(ROLL, start, u, goal, obstacles)
    auto = Guidance(dataclasses.replace(config, gradient="autograd"), DT).gradient(ROLL, start, u, goal, obstacles)
    assert closed.abs().max() > 0
    np.testing.assert_allclose(closed.numpy(), auto.numpy(), rtol=1e-9, atol=1e-9)


def test_a_wall_push_moves_the_plan_away_from_the_wall():
    """One guidance step on controls heading into the wall at y = 1 turns them away; with the
    barrier's sign flipped (h = r - d) this test fails."""
    T = 20
    u = torch.zeros(1, 2, T, dtype=F64)
    u[:, 1] = 1.0  # straight at the wall
    obstacles = _no_people(1, T).with_static(_field(WALL, [[0.0, 0.0]]))
    config = GuidanceConfig(goal="none")
    grad = Guidance(config, DT).gradient(ROLL, torch.zeros(1, 2, dtype=F64), u, torch.zeros(1, 2, dtype=F64), obstacles)
    assert grad[0, 1].sum() < 0  # pushed down, away from the wall
    assert torch.all(grad[0, 0].abs() < 1e-12)  # and not sideways


def test_cobl_plans_keep_off_a_wall_they_would_otherwise_cross():
    """The goal lies behind a wall: told of it, no sample touches it (the barrier holds them in
    front of it: getting round needs a route, which the barrier alone does not give); not told,
    samples cut through it."""
    from cobl.planners.registry import make_planner
    from cobl.types import Scenario

    wall = StaticGeometry.build(walls=[[[3.0, -4.0], [3.0, 1.0]]])
    scenario = Scenario("wall", start=[0.0, 0.0], goal=[6.0, 0.0], obstacles=np.zeros((0, 2, 81)), static=wall)
    planner = make_planner("cobl")
    plan = planner.plan(scenario, n_samples=8, seed=0)
    clearance = wall.distance_np(plan.states.transpose(0, 2, 1)).min(axis=1)  # [n] m
    assert np.all(clearance > 0.5 * scenario.robot.radius), clearance
    blind = planner.plan(Scenario("open", start=[0.0, 0.0], goal=[6.0, 0.0], obstacles=np.zeros((0, 2, 81))), 8, 0)
    assert np.all(wall.distance_np(blind.states.transpose(0, 2, 1)).min(axis=1) < 0.1)


@pytest.mark.parametrize("config", [GuidanceConfig(), GuidanceConfig(goal="none"), GuidanceConfig(mask=False, iterations=2)])
@pytest.mark.parametrize("numpy_up_to", [8, 0])
@pytest.mark.parametrize("people", [False, True])
def test_fused_pushes_with_walls_and_a_route_equal_the_gradient_loop(config, numpy_up_to, people, monkeypatch):
    """With static geometry the fused pushes (NumPy for small batches, TorchScript otherwise)
    take the step's linearised geometry and route goals (StaticField.at_step) and give the
    numbers of ``iterations`` calls of Guidance.gradient on the same stepped field."""
    import cobl.guidance.compose as compose

    monkeypatch.setattr(compose, "NUMPY_PUSHES_UP_TO", numpy_up_to)
    g = torch.Generator().manual_seed(3)
    B, T = 3, 12
    u = torch.randn(B, 2, T, generator=g, dtype=F64)
    start = 0.3 * torch.randn(B, 2, generator=g, dtype=F64)
    goal = 2 * torch.randn(B, 2, generator=g, dtype=F64)
    obstacles = _no_people(B, T)
    if people:
        xq = 0.8 * torch.randn(B, 2, 2, T + 1, generator=g, dtype=F64)
        obstacles = ObstacleSet(xq, torch.diff(xq, dim=-1) / DT, torch.ones(B, 2, T + 1, dtype=torch.bool),
                                torch.full((B, T + 1), 0.6, dtype=F64))
    corner = torch.tensor([[1.0, -1.0]], dtype=F64).expand(B, 2)
    field = dataclasses.replace(_field(GEOMETRY, 0.2 * torch.randn(B, 2, generator=g, dtype=F64)),
                                route=torch.stack([torch.zeros(B, 2, dtype=F64), corner, goal], dim=1))
    probe = 0.7 * u
    stepped = obstacles.with_static(field.at_step(ROLL(start, probe), goal))
    guidance = Guidance(config, DT)
    fused = guidance.fused_pushes(ROLL, obstacles.with_static(field))(u, probe, start, goal, 0.3, 0.5, stepped.static)
    for _ in range(config.iterations):
        step = guidance.gradient(ROLL, start, probe, goal, stepped)
        u, probe = u + 0.3 * step, probe + 0.5 * step
    np.testing.assert_allclose(fused.numpy(), u.numpy(), rtol=1e-12, atol=1e-12)


def test_the_stepped_field_is_the_field_where_it_was_taken():
    g = torch.Generator().manual_seed(4)
    x = torch.randn(2, 2, 9, generator=g, dtype=F64)
    field = _field(GEOMETRY, torch.zeros(2, 2, dtype=F64))
    stepped = field.at_step(x, torch.zeros(2, 2, dtype=F64))
    d, n = field.distance_and_gradient(x[..., :-1])
    torch.testing.assert_close(stepped.distance(x[..., :-1]), d)
    torch.testing.assert_close(stepped.distance_and_gradient(x[..., :-1])[1], n)
    # and linear away from it: a step along the normal changes it by its length
    torch.testing.assert_close(stepped.distance(x[..., :-1] + 0.01 * n), d + 0.01 * n.pow(2).sum(dim=1))
