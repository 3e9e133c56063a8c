"""Routes around static geometry: the search, the route's length field, and the goal along a
route, against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cobl.geometry import StaticGeometry
from cobl.geometry.route import plan_route, route_goals, walk

F64 = torch.float64
# a wall at x = 0 with a door 1.2 m wide at y in [-0.6, 0.6], 10 m up and down (too far to go round)
DOOR = StaticGeometry.build(walls=[[[0.0, -10.0], [0.0, -0.6]], [[0.0, 0.6], [0.0, 10.0]]])


def _length(vertices: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(vertices, axis=0), axis=1).sum())


def test_a_goal_in_line_of_sight_is_its_own_route():
    route = plan_route(DOOR, [-2.0, 0.0], [2.0, 0.0], clearance=0.4)
    np.testing.assert_allclose(route.vertices, [[-2.0, 0.0], [2.0, 0.0]])
    assert route.to_goal is None
    points = torch.tensor([[1.0, 1.0], [-3.0, 4.0]], dtype=F64)
    np.testing.assert_allclose(route.distance_to_goal(points).numpy(), [np.hypot(1, 1), np.hypot(5, 4)])


def test_the_route_through_a_door_is_the_shortest_one_the_robot_fits():
    start, goal = np.array([-2.0, -3.0]), np.array([2.0, -3.0])
    route = plan_route(DOOR, start, goal, clearance=0.4)
    np.testing.assert_allclose(route.vertices[[0, -1]], [start, goal])
    assert len(route.vertices) > 2
    # through the door: by hand, via the door's centre 2·√(2² + 3²) = 7.21 m; the route may
    # not cut the door posts closer than the clearance, which costs at most a few cm here
    assert 7.0 < _length(route.vertices) < 7.6
    s = np.linspace(0.0, 1.0, 200)[:, None]
    along = np.concatenate([a + s * (b - a) for a, b in zip(route.vertices[:-1], route.vertices[1:])])
    assert DOOR.distance_np(along).min() >= 0.4 - 1e-6  # every leg keeps the clearance
    assert np.abs(along[np.abs(along[:, 0]) < 0.05, 1]).max() <= 0.6 - 0.4 + 1e-6  # so it passes the door
    # the length field: from the start, the route length (within the 8-neighbour grid's 8 %)
    d = route.distance_to_goal(torch.tensor(np.stack([start, goal]), dtype=F64)).numpy()
    assert d[1] < 0.1
    assert d[0] == pytest.approx(_length(route.vertices), rel=0.08)
    # a point on the far side of the wall from the goal side is further than it looks
    behind = route.distance_to_goal(torch.tensor([[-0.5, -3.0]], dtype=F64)).item()
    assert behind > np.hypot(0.6, 3.0) + np.hypot(2.0, 3.0) - 0.3 > 2.5


def test_a_goal_no_route_reaches_gets_the_straight_line():
    box = StaticGeometry.build(walls=[[[1.0, -1.0], [3.0, -1.0]], [[3.0, -1.0], [3.0, 1.0]],
                                      [[3.0, 1.0], [1.0, 1.0]], [[1.0, 1.0], [1.0, -1.0]]])
    route = plan_route(box, [-2.0, 0.0], [2.0, 0.0], clearance=0.4)
    np.testing.assert_allclose(route.vertices, [[-2.0, 0.0], [2.0, 0.0]])
    assert route.to_goal is None


def test_the_goal_along_a_route_by_hand():
    route = torch.tensor([[[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]]], dtype=F64)  # [1, K + 1, 2]
    x = torch.tensor([[[1.0, 2.1, 1.0, 1.8], [0.1, 1.0, -0.5, 0.0]]], dtype=F64)  # [1, 2, N]
    goals = route_goals(route, x).numpy()[0].T
    # (1, 0.1): nearest leg the first, heading for (2, 0), moved on by the 2 m left after it
    direction = np.array([1.0, -0.1]) / np.hypot(1.0, 0.1)
    np.testing.assert_allclose(goals[0], np.array([2.0, 0.0]) + 2.0 * direction)
    assert np.linalg.norm(goals[0] - [1.0, 0.1]) == pytest.approx(np.hypot(1.0, 0.1) + 2.0)  # the route distance
    np.testing.assert_allclose(goals[1], [2.0, 2.0])  # on the last leg: the goal
    direction = np.array([1.0, 0.5]) / np.hypot(1.0, 0.5)
    np.testing.assert_allclose(goals[2], np.array([2.0, 0.0]) + 2.0 * direction)
    np.testing.assert_allclose(goals[3], [2.0, 2.0])  # within the look-ahead of (2, 0): the next vertex


def test_a_straight_or_padded_route_points_at_its_goal():
    x = torch.randn(2, 2, 5, generator=torch.Generator().manual_seed(0), dtype=F64)
    straight = torch.tensor([[[0.0, 0.0], [3.0, 1.0]], [[0.0, 0.0], [3.0, 1.0]]], dtype=F64)
    np.testing.assert_allclose(route_goals(straight, x).numpy(), np.broadcast_to([[3.0], [1.0]], (2, 2, 5)))
    padded = torch.cat([straight, straight[:, -1:], straight[:, -1:]], dim=1)
    np.testing.assert_allclose(route_goals(padded, x).numpy(), route_goals(straight, x).numpy())


def test_a_goal_per_state_is_the_same_reward_as_one_goal_broadcast():
    from cobl.guidance.clf import clf_reward, dclf_reward

    g = torch.Generator().manual_seed(1)
    x, u, goal = torch.randn(3, 2, 9, generator=g, dtype=F64), torch.randn(3, 2, 8, generator=g, dtype=F64), torch.randn(3, 2, generator=g, dtype=F64)
    each = goal[:, :, None].expand(3, 2, 9)
    for a, b in zip(clf_reward(x, u, goal, 0.1), clf_reward(x, u, each, 0.1)):
        torch.testing.assert_close(a, b)
    for a, b in zip(dclf_reward(x, u, goal, 0.1, 0.1), dclf_reward(x, u, each, 0.1, 0.1)):
        torch.testing.assert_close(a, b)


def test_a_polyline_walked_by_hand():
    # (0, 0) -> (1, 0) -> (1, 0.5) at 1 m/s, dt 0.1: ten steps of (1, 0) m/s, five of (0, 1),
    # then standing; at 3 m/s the corner falls inside step 4 (0.9 -> 1.2 m along the way)
    u = walk([[0.0, 0.0], [1.0, 0.0], [1.0, 0.5]], 20, 0.1, 1.0)
    expected = np.zeros((2, 20))
    expected[0, :10] = 1.0
    expected[1, 10:15] = 1.0
    np.testing.assert_allclose(u, expected, atol=1e-12)
    fast = walk([[0.0, 0.0], [1.0, 0.0], [1.0, 0.5]], 6, 0.1, 3.0)
    np.testing.assert_allclose(fast[:, 3], [1.0, 2.0], atol=1e-12)  # 0.1 m along x, 0.2 m up
    np.testing.assert_allclose(fast[:, 4], [0.0, 3.0], atol=1e-12)
    np.testing.assert_allclose(fast[:, 5], [0.0, 0.0], atol=1e-12)  # 0.5 m up reached at step 5
