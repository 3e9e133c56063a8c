"""Routes around static geometry: the shortest way from a start to a goal that a robot's disc fits
along, and the goal it points a sample at from anywhere near it.

A barrier keeps a plan off a wall but has no notion of a way round it: a CLF that pulls straight
at a goal behind a wall holds the plan in front of the wall. :func:`plan_route` finds the
way on a grid (``resolution`` m cells of the signed distance; a cell is free where the robot's
centre keeps ``clearance`` m from the geometry; Dijkstra over the 8-neighbour graph with each
step's length weighted up where the clearance is below ``preferred``, so the route keeps to the
middle of doors and corridors), then pulls it tight: from each vertex, the farthest later grid
point that a straight segment reaches without passing closer to the geometry than the grid path
it replaces (capped at ``preferred``). A goal in line of sight gives the route ``[start, goal]``.
The same search gives every grid cell's route length to the goal (:meth:`Route.distance_to_goal`,
by which :mod:`cobl.planners.refine` scores where a plan ends).

:func:`route_goals` turns a route into a goal per point: the next vertex of the route, moved on
along the direction toward it by the rest of the route's length, so the squared distance to it
is the squared route distance and its gradient points along the route. On the route's last leg
that goal is the goal itself, and a route in line of sight is its goal everywhere.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.ndimage import distance_transform_edt
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from cobl.geometry.base import EPS

RESOLUTION = 0.1  # m, grid cell of the route search
PAD = 4.0  # m, the search grid spans the start and goal's bounding box grown by this
PREFERRED = 1.0  # m, clearance below which a step costs more (the middle of a door is preferred)
NARROW_COST = 1.0  # a step at zero clearance costs this many times its length more
LOOKAHEAD = 0.5  # m, within this of a route vertex a point heads for the next one
# a cell's 8 neighbours as 4 (row, column) steps, each edge taken both ways (the graph is undirected)
_STEPS = np.array([(0, 1), (1, 0), (1, 1), (1, -1)])


@dataclass(frozen=True)
class Route:
    """The way from a start to a goal around static geometry (module docstring).

    Attributes:
        vertices: ``[K + 1, 2]`` m, the route pulled tight, from the start to the goal
            (``[start, goal]`` in line of sight, or where no route keeps the clearance).
        low: ``[2]`` m, the centre of the search grid's first cell (x, y).
        resolution: m, the grid's cell size.
        to_goal: ``[H, W]`` m, each cell's route length to the goal over the 8-neighbour grid
            (free cells; an occupied or unreachable cell: that of the nearest reachable cell plus
            the way there), or ``None`` when the goal is in line of sight.
    """

    vertices: np.ndarray
    low: np.ndarray
    resolution: float
    to_goal: np.ndarray | None = None

    def distance_to_goal(self, points: torch.Tensor) -> torch.Tensor:
        """``points [..., 2]`` m -> the route length to the goal ``[...]`` m (bilinear in the grid,
        plus the way back to the grid for points outside it; the straight distance in line of
        sight)."""
        goal = torch.as_tensor(self.vertices[-1], dtype=points.dtype)
        if self.to_goal is None:
            gap = points - goal
            return (gap[..., 0].square() + gap[..., 1].square()).sqrt()  # torch's norm over 2 is slow
        grid = torch.as_tensor(self.to_goal, dtype=points.dtype)
        H, W = grid.shape
        cell = (points - torch.as_tensor(self.low, dtype=points.dtype)) / self.resolution  # [..., 2] (col, row)
        inside = torch.stack([cell[..., 0].clamp(0, W - 1), cell[..., 1].clamp(0, H - 1)], dim=-1)
        off = cell - inside
        outside = (off[..., 0].square() + off[..., 1].square()).sqrt() * self.resolution
        c0 = inside.floor().long()
        c0 = torch.stack([c0[..., 0].clamp(max=W - 2), c0[..., 1].clamp(max=H - 2)], dim=-1)
        f = inside - c0
        v00, v01 = grid[c0[..., 1], c0[..., 0]], grid[c0[..., 1], c0[..., 0] + 1]
        v10, v11 = grid[c0[..., 1] + 1, c0[..., 0]], grid[c0[..., 1] + 1, c0[..., 0] + 1]
        fx, fy = f[..., 0], f[..., 1]
        return (v00 * (1 - fx) + v01 * fx) * (1 - fy) + (v10 * (1 - fx) + v11 * fx) * fy + outside


def plan_route(geometry, start, goal, clearance: float, preferred: float = PREFERRED,
               resolution: float = RESOLUTION, pad: float = PAD) -> Route:
    """The :class:`Route` from ``start [2]`` to ``goal [2]`` m around ``geometry`` (a
    :class:`~cobl.geometry.SignedDistance`) for a robot whose centre keeps ``clearance`` m from
    it (module docstring)."""
    start, goal = np.asarray(start, np.float64), np.asarray(goal, np.float64)
    low = np.minimum(start, goal) - pad
    if _clear(geometry, start, goal[None], np.array([clearance]))[0]:
        return Route(np.stack([start, goal]), low, resolution)
    shape = (np.ceil((np.maximum(start, goal) + pad - low) / resolution).astype(int) + 1)[::-1]  # rows (y), cols (x)
    ys, xs = np.mgrid[: shape[0], : shape[1]]
    cells = low + np.stack([xs, ys], axis=-1) * resolution  # [H, W, 2] cell centres
    d = _distance(geometry, cells.reshape(-1, 2)).reshape(shape)
    first, last = (tuple(np.round((p - low) / resolution).astype(int)[::-1]) for p in (start, goal))
    free = d > clearance
    free[first] = free[last] = True  # the robot is where it is; the goal is where it is asked to go
    index = np.ravel_multi_index(np.indices(shape), shape)
    rows, cols, lengths, weights = [], [], [], []
    for dy, dx in _STEPS:
        a = (slice(max(0, -dy), shape[0] - max(0, dy)), slice(max(0, -dx), shape[1] - max(0, dx)))
        b = (slice(max(0, dy), shape[0] - max(0, -dy)), slice(max(0, dx), shape[1] - max(0, -dx)))
        both = free[a] & free[b]
        gap = np.minimum(d[a], d[b])[both]
        rows.append(index[a][both])
        cols.append(index[b][both])
        lengths.append(np.full(len(gap), np.hypot(dx, dy) * resolution))
        weights.append(lengths[-1] * (1 + NARROW_COST * np.clip(1 - gap / preferred, 0, 1)))
    n = shape[0] * shape[1]
    edges = (np.concatenate(rows), np.concatenate(cols))
    source, target = index[first], index[last]
    graph = coo_matrix((np.concatenate(lengths), edges), shape=(n, n)).tocsr()
    to_goal = dijkstra(graph, directed=False, indices=target).reshape(shape)
    if not np.isfinite(to_goal[first]):
        return Route(np.stack([start, goal]), low, resolution)
    reachable = np.isfinite(to_goal)
    gaps, (near_r, near_c) = distance_transform_edt(~reachable, return_indices=True)
    to_goal = to_goal[near_r, near_c] + gaps * resolution
    weighted = coo_matrix((np.concatenate(weights), edges), shape=(n, n)).tocsr()
    _, previous = dijkstra(weighted, directed=False, indices=source, return_predecessors=True)
    chain = [target]
    while chain[-1] != source:
        chain.append(previous[chain[-1]])
    points = cells.reshape(-1, 2)[chain[::-1]]
    points[0], points[-1] = start, goal
    vertices = _pull_tight(geometry, points, np.minimum(d.reshape(-1)[chain[::-1]], preferred), clearance)
    return Route(vertices, low, resolution, to_goal)


def walk(vertices, steps: int, dt: float, speed: float) -> np.ndarray:
    """``[2, steps]`` m/s: the polyline ``vertices [K + 1, 2]`` m walked from its first vertex at
    ``speed`` m/s, standing once at its last (the step that gets there goes only the rest of the
    way)."""
    vertices = np.asarray(vertices, np.float64)
    legs = np.linalg.norm(np.diff(vertices, axis=0), axis=1)
    ends = np.concatenate([[0.0], np.cumsum(legs)])
    arc = np.minimum(speed * dt * np.arange(steps + 1), ends[-1])  # [steps + 1] m along it
    points = np.stack([np.interp(arc, ends, vertices[:, 0]), np.interp(arc, ends, vertices[:, 1])])
    return np.diff(points, axis=1) / dt


def free_extent(geometry, point, direction, length: float, clearance: float) -> float:
    """m, how far from ``point [2]`` m along the unit ``direction [2]`` (at most ``length`` m) a
    robot's centre keeps ``clearance`` m from ``geometry`` (checked every quarter clearance, at
    most 5 cm); 0 where ``point`` itself is closer."""
    if length <= 0:
        return 0.0
    step = min(max(clearance, 0.02) / 4, 0.05)
    s = np.append(np.arange(0.0, length, step), length)
    points = np.asarray(point, np.float64) + s[:, None] * np.asarray(direction, np.float64)
    blocked = np.flatnonzero(_distance(geometry, points) < clearance - EPS)
    if blocked.size == 0:
        return float(length)
    return float(s[blocked[0] - 1]) if blocked[0] > 0 else 0.0


def _distance(geometry, points: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return geometry.distance(torch.as_tensor(points, dtype=torch.float64)).numpy()


def _clear(geometry, a: np.ndarray, ends: np.ndarray, needed: np.ndarray) -> np.ndarray:
    """``[J]`` bool: whether the segment from ``a [2]`` to each of ``ends [J, 2]`` keeps at least
    ``needed [J]`` m from the geometry (checked at points a quarter of the needed gap apart, so a
    zero-thickness wall crossing it is always seen)."""
    length = np.linalg.norm(ends - a, axis=1).max(initial=0.0)
    spacing = max(float(needed.min(initial=1.0)), 0.02) / 4
    s = np.linspace(0.0, 1.0, int(np.ceil(length / spacing)) + 2)
    points = a + s[None, :, None] * (ends - a)[:, None, :]  # [J, M, 2]
    return np.all(_distance(geometry, points) >= needed[:, None] - EPS, axis=1)


def _pull_tight(geometry, points: np.ndarray, gaps: np.ndarray, clearance: float) -> np.ndarray:
    """The grid path ``points [N, 2]`` (clearances ``gaps [N]``, capped) shortened to the
    vertices from which each next one is the farthest reachable (module docstring)."""
    vertices, i = [points[0]], 0
    while i < len(points) - 1:
        later = np.arange(i + 1, len(points))
        needed = np.maximum(np.minimum.accumulate(gaps[later]), clearance) * 0.999
        needed = np.minimum(needed, np.minimum(gaps[i], needed))  # the segment starts where the path does
        ok = _clear(geometry, points[i], points[later], needed)
        i = int(later[np.flatnonzero(ok)[-1]]) if ok.any() else i + 1
        vertices.append(points[i])
    return np.stack(vertices)


def route_goals(route: torch.Tensor, x: torch.Tensor, lookahead: float = LOOKAHEAD) -> torch.Tensor:
    """``x [B, 2, N]`` m -> ``[B, 2, N]`` m: each point's goal along ``route [B, K + 1, 2]`` m
    (vertices from the start; a shorter route padded with repeats of its goal): the end vertex
    of the route leg nearest to the point (the one after it when the point is within
    ``lookahead`` m of it), moved on along the direction from the point toward it by the route's
    length after it, so that ``‖x − goal‖`` is the route distance from ``x``; the goal itself
    when that vertex is the goal."""
    a, b = route[:, :-1], route[:, 1:]  # [B, K, 2] legs
    leg = b - a
    length = leg.norm(dim=-1)  # [B, K]
    after = length.flip(-1).cumsum(-1).flip(-1) - length  # [B, K] route length after each leg's end
    p = x.transpose(1, 2)  # [B, N, 2]
    t = (((p[:, :, None] - a[:, None]) * leg[:, None]).sum(-1) / length[:, None].pow(2).clamp_min(EPS)).clamp(0, 1)
    gap = (p[:, :, None] - (a[:, None] + t[..., None] * leg[:, None])).norm(dim=-1)  # [B, N, K]
    gap = torch.where(length[:, None] > EPS, gap, torch.full_like(gap, float("inf")))
    k = gap.argmin(-1)  # [B, N] the nearest leg
    last = route.shape[1] - 2
    vertex = _gather(b, k)
    near = ((vertex - p).norm(dim=-1) < lookahead) & (k < last)
    k = torch.where(near, k + 1, k)
    vertex, rest = _gather(b, k), torch.gather(after, 1, k)
    to = vertex - p
    far = to.norm(dim=-1, keepdim=True)
    unfolded = vertex + to / far.clamp_min(EPS) * rest[..., None]
    goal = torch.where((rest[..., None] <= EPS) | (far <= EPS), route[:, -1:].expand_as(p), unfolded)
    return goal.transpose(1, 2)


def _gather(points: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
    """``points [B, K, 2]`` at ``k [B, N]`` -> ``[B, N, 2]``."""
    return torch.gather(points, 1, k[..., None].expand(*k.shape, 2))

