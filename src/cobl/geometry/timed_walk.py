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
used; where none does, there is no walk.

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
               resolution: float = RESOLUTION, pad: float = PAD) -> np.ndarray | None:
    """``[2, T+1]`` m: the walk from ``start [2]`` m for the ``T`` steps of ``people [Q, 2, T+1]``
    m (module docstring), or ``None`` where no clearance of ``clearances`` (m, tried in turn)
    keeps a cell for the whole horizon. ``geometry``: a :class:`~cobl.geometry.SignedDistance`
    or ``None``; ``vertices [K + 1, 2]`` m: the route, to size the grid; ``to_goal``: ``[N, 2]``
    m -> ``[N]`` m, what the end cell minimises (default: the straight distance to ``goal``)."""
    start, goal = np.asarray(start, np.float64), np.asarray(goal, np.float64)
    people = np.asarray(people, np.float64)
    steps = people.shape[-1] - 1
    reach = speed * dt
    if reach <= 0 or steps < 1:
        raise ValueError(f"a timed walk needs speed > 0 and at least one step, got {speed} m/s and {steps} steps")
    resolution = min(resolution, reach / 3)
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
    for clearance in clearances:
        reachable = _reachable(first, free, disc, people, low, resolution, clearance)
        if reachable is not None:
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
        window = reachable[t, x0:x1, y0:y1] & disc[x0 - x + k:x1 - x + k, y0 - y + k:y1 - y + k]
        wx, wy = np.nonzero(window)
        nearest = ((wx + x0 - x) ** 2 + (wy + y0 - y) ** 2).argmin()
        path.append((int(wx[nearest] + x0), int(wy[nearest] + y0)))
    points = cells[tuple(np.array(path[::-1]).T)].T  # [2, T+1]
    points[:, 0] = start
    return points


def _reachable(first, free: np.ndarray, disc: np.ndarray, people: np.ndarray, low: np.ndarray,
               resolution: float, clearance: float) -> np.ndarray | None:
    """``[T+1, X, Y]`` bool: the cells reachable at every step keeping ``clearance`` m from
    everyone (the start cell is reachable at step 0 whoever is near it), or ``None`` where at
    some step none is."""
    steps = people.shape[-1] - 1
    shape = free.shape
    r = int(np.ceil(clearance / resolution))
    ox, oy = np.mgrid[-r:r + 1, -r:r + 1]
    reachable = np.zeros((steps + 1, *shape), bool)
    reachable[0][first] = True
    k = disc.shape[0] // 2
    low_cell, high_cell = np.array(first), np.array(first) + 1  # the box R_{t-1} lies in
    for t in range(1, steps + 1):
        low_cell, high_cell = np.maximum(low_cell - k, 0), np.minimum(high_cell + k, shape)
        box = (slice(low_cell[0], high_cell[0]), slice(low_cell[1], high_cell[1]))
        now = np.zeros(shape, bool)
        now[box] = binary_dilation(reachable[t - 1][box], disc) & free[box]  # only R_{t-1}'s box grown by a step
        centres = people[:, :, t]
        centres = centres[np.isfinite(centres).all(axis=1)]  # [Q', 2] those present at t
        c = (centres - low) / resolution  # fractional cells
        base = np.round(c).astype(int)
        x, y = base[:, 0, None, None] + ox, base[:, 1, None, None] + oy  # [Q', 2r+1, 2r+1]
        near = ((x - c[:, 0, None, None]) ** 2 + (y - c[:, 1, None, None]) ** 2) * resolution**2 < clearance**2
        near &= (x >= 0) & (x < shape[0]) & (y >= 0) & (y < shape[1])
        now[x[near], y[near]] = False
        if not now.any():
            return None
        reachable[t] = now
    return reachable
