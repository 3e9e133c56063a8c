"""A walk through space and time: the fastest way to the goal that keeps clear of walls and of
people moving along known trajectories.

A route around static geometry (:mod:`cobl.geometry.route`) knows the walls but not the
people: walked after standing 0–3 s it lets a person in a door go first, but where people cross
the way one after another every such walk runs into one of them, and a local search around it
(:mod:`cobl.planners.refine`) cannot unwind it into a walk that steps aside, waits and goes.
:func:`timed_walk` searches the (x, y, t) grid instead: the set of cells the robot's centre can
be in at step t, ``R_t``, grows from the start by one step's reach (a disc of ``speed · dt`` m)
and loses every cell within ``wall_clearance`` m of the geometry or within the person clearance
of a person at t (people absent at t, NaN, block nothing). The walk ends in the cell of ``R_T``
nearest the goal by ``to_goal`` (the route length, or the straight distance), and is traced back
by stepping, at each step, to the nearest cell of ``R_{t-1}`` in reach (standing where that
cell was already reachable). The person clearances are tried in turn (the barrier radius, then
the collision radius): where no cell survives the whole horizon keeping the first, the next is
used; where none does, there is no walk. Near people it may go slower: a step that sets off
within ``near_band`` m beyond the clearance of someone, before ``near_time`` s, reaches a disc
of ``near_speed · dt`` m (on the grid, cells within that radius: cells are at most that wide, so
a slow step moves), and the trace back keeps to it.

Cells are ``resolution`` m, at most a third of a step's reach: a step reaches the cells of a disc
three cells in radius, which goes at least 89 % of the speed in every direction (two cells would
go 71 % of it along the diagonals: the walk round a person would be a third slower). A wall of zero thickness is never jumped, since a step (``speed · dt``) is shorter than
the free band twice ``wall_clearance`` wide that it would have to cross.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import torch
from scipy.ndimage import binary_dilation

RESOLUTION = 0.1  # m, the coarsest cell
PAD = 2.0  # m, the grid spans the start, the goal and the route's vertices grown by this


def timed_walk(start, goal, people: np.ndarray, dt: float, speed: float, clearances: Sequence[float],
               geometry=None, wall_clearance: float = 0.0, vertices: np.ndarray | None = None,
               to_goal: Callable[[torch.Tensor], torch.Tensor] | None = None,
               near_speed: float | None = None, near_band: float = 0.0, near_time: float = np.inf,
               resolution: float = RESOLUTION, pad: float = PAD) -> np.ndarray | None:
    """``[2, T+1]`` m: the walk from ``start [2]`` m for the ``T`` steps of ``people [Q, 2, T+1]``
    m (module docstring), or ``None`` where no clearance of ``clearances`` (m, tried in turn)
    keeps a cell for the whole horizon. ``geometry``: a :class:`~cobl.geometry.SignedDistance`
    or ``None``; ``vertices [K + 1, 2]`` m: the route, to size the grid; ``to_goal``: ``[N, 2]``
    m -> ``[N]`` m, what the end cell minimises (default: the straight distance to ``goal``);
    ``near_speed`` m/s: the most a step goes that sets off within ``near_band`` m beyond the
    clearance of anyone before ``near_time`` s (``None``: ``speed`` everywhere)."""
    start, goal = np.asarray(start, np.float64), np.asarray(goal, np.float64)
    people = np.asarray(people, np.float64)
    steps = people.shape[-1] - 1
    reach = speed * dt
    if reach <= 0 or steps < 1:
        raise ValueError(f"a timed walk needs speed > 0 and at least one step, got {speed} m/s and {steps} steps")
    if near_speed is not None and near_speed <= 0:
        raise ValueError(f"a timed walk's near speed must be > 0, got {near_speed} m/s")
    resolution = min(resolution, reach / 3, np.inf if near_speed is None else near_speed * dt)  # a slow step: a cell at least
    corners = np.stack([start, goal]) if vertices is None else np.concatenate([np.stack([start, goal]), vertices])
    low = corners.min(0) - pad
    shape = tuple((np.ceil((corners.max(0) + pad - low) / resolution).astype(int) + 1))  # (x, y)
    ix, iy = np.indices(shape)
    cells = low + np.stack([ix, iy], axis=-1) * resolution  # [X, Y, 2] cell centres, m
    free = np.ones(shape, bool)
    if geometry is not None:
        with torch.no_grad():
            free = geometry.distance(torch.as_tensor(cells.reshape(-1, 2))).numpy().reshape(shape) > wall_clearance
    first = tuple(np.clip(np.round((start - low) / resolution).astype(int), 0, np.array(shape) - 1))
    free[first] = True  # the robot is where it is
    k = int(np.ceil(reach / resolution))
    dx, dy = np.mgrid[-k:k + 1, -k:k + 1]
    disc = dx * dx + dy * dy <= (reach / resolution) ** 2 + 1e-9
    slow = disc if near_speed is None else dx * dx + dy * dy <= (min(near_speed, speed) * dt / resolution) ** 2 + 1e-9
    if near_speed is None:
        slow_steps = 0  # no step is slow
    else:
        slow_steps = steps + 1 if np.isinf(near_time) else int(np.ceil(near_time / dt - 1e-9))  # those that set off slow
    for clearance in clearances:
        found = _reachable(first, free, (disc, slow), people, low, resolution, clearance, near_band, slow_steps)
        if found is not None:
            reachable, near = found
            break
    else:
        return None
    if to_goal is None:
        left = np.linalg.norm(cells - goal, axis=-1)
    else:
        with torch.no_grad():
            left = to_goal(torch.as_tensor(cells.reshape(-1, 2))).numpy().reshape(shape)
    end = np.unravel_index(np.where(reachable[-1], left, np.inf).argmin(), shape)
    path = [end]
    for t in range(steps - 1, -1, -1):
        x, y = path[-1]
        x0, x1, y0, y1 = max(0, x - k), min(shape[0], x + k + 1), max(0, y - k), min(shape[1], y + k + 1)
        offsets = (slice(x0 - x + k, x1 - x + k), slice(y0 - y + k, y1 - y + k))
        near_here = near[t, x0:x1, y0:y1]
        window = reachable[t, x0:x1, y0:y1] & np.where(near_here, slow[offsets], disc[offsets])
        wx, wy = np.nonzero(window)
        nearest = ((wx + x0 - x) ** 2 + (wy + y0 - y) ** 2).argmin()
        path.append((int(wx[nearest] + x0), int(wy[nearest] + y0)))
    points = cells[tuple(np.array(path[::-1]).T)].T  # [2, T+1]
    points[:, 0] = start
    return points


def _reachable(first, free: np.ndarray, discs: tuple[np.ndarray, np.ndarray], people: np.ndarray,
               low: np.ndarray, resolution: float, clearance: float, band: float, slow_steps: int
               ) -> tuple[np.ndarray, np.ndarray] | None:
    """``([T+1, X, Y], [T+1, X, Y])`` bool: the cells reachable at every step keeping
    ``clearance`` m from everyone (the start cell is reachable at step 0 whoever is near it), and
    those within ``band`` m beyond it at steps before ``slow_steps``, from which a step reaches
    ``discs[1]`` instead of ``discs[0]``; ``None`` where at some step no cell is reachable."""
    steps = people.shape[-1] - 1
    shape = free.shape
    disc, slow = discs
    reachable = np.zeros((steps + 1, *shape), bool)
    near = np.zeros((steps + 1, *shape), bool)
    reachable[0][first] = True
    if slow_steps > 0:
        near[0] = _within(people[:, :, 0], low, resolution, clearance + band, shape)
    k = disc.shape[0] // 2
    low_cell, high_cell = np.array(first), np.array(first) + 1  # the box R_{t-1} lies in
    for t in range(1, steps + 1):
        low_cell, high_cell = np.maximum(low_cell - k, 0), np.minimum(high_cell + k, shape)
        box = (slice(low_cell[0], high_cell[0]), slice(low_cell[1], high_cell[1]))
        before, close = reachable[t - 1][box], near[t - 1][box]
        now = np.zeros(shape, bool)  # only R_{t-1}'s box grown by a step
        grown = binary_dilation(before & ~close, disc)
        if t <= slow_steps:  # some may set off slow
            grown |= binary_dilation(before & close, slow)
        now[box] = grown & free[box]
        now &= ~_within(people[:, :, t], low, resolution, clearance, shape)
        if not now.any():
            return None
        reachable[t] = now
        if t < slow_steps:
            near[t] = _within(people[:, :, t], low, resolution, clearance + band, shape)
    return reachable, near


def _within(centres: np.ndarray, low: np.ndarray, resolution: float, radius: float, shape) -> np.ndarray:
    """``centres [Q, 2]`` m (NaN rows: absent, near nothing) -> ``[X, Y]`` bool: the cells whose
    centre is closer than ``radius`` m to one of them."""
    mask = np.zeros(shape, bool)
    centres = centres[np.isfinite(centres).all(axis=1)]
    if not len(centres) or radius <= 0:
        return mask
    r = int(np.ceil(radius / resolution))
    ox, oy = np.mgrid[-r:r + 1, -r:r + 1]
    c = (centres - low) / resolution  # fractional cells
    base = np.round(c).astype(int)
    x, y = base[:, 0, None, None] + ox, base[:, 1, None, None] + oy  # [Q, 2r+1, 2r+1]
    inside = ((x - c[:, 0, None, None]) ** 2 + (y - c[:, 1, None, None]) ** 2) * resolution**2 < radius**2
    inside &= (x >= 0) & (x < shape[0]) & (y >= 0) & (y < shape[1])
    mask[x[inside], y[inside]] = True
    return mask
