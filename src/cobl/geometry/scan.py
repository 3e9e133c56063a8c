"""A 2-D laser scan of static geometry: the range along each of ``beams`` evenly spaced rays,
found by sphere tracing the signed distance (step by the distance until it is below
:data:`HIT` or the ray is longer than ``max_range``)."""

from __future__ import annotations

import numpy as np

HIT = 0.01  # m, a ray whose point is this close to the geometry has hit it
MAX_STEPS = 64  # sphere-tracing steps per ray (a free ray of 6 m beside a wall takes about 30)


def range_scan(static, origin, beams: int = 72, max_range: float = 6.0) -> np.ndarray:
    """``[beams]`` m: the distance from ``origin [2]`` m to ``static`` geometry along the rays at
    angles ``2πk / beams`` (counter-clockwise from +x), ``max_range`` where nothing is hit
    (and everywhere when ``static`` is None); 0 when the origin is inside it."""
    ranges = np.full(beams, float(max_range))
    if static is None:
        return ranges
    angles = 2.0 * np.pi * np.arange(beams) / beams
    directions = np.stack([np.cos(angles), np.sin(angles)], axis=1)  # [beams, 2]
    origin = np.asarray(origin, dtype=np.float64)
    travelled = np.zeros(beams)
    active = np.ones(beams, dtype=bool)
    for _ in range(MAX_STEPS):
        d = static.distance_np(origin[None] + travelled[active, None] * directions[active])
        hit = d < HIT
        index = np.flatnonzero(active)
        ranges[index[hit]] = travelled[index[hit]]
        travelled[index[~hit]] += d[~hit]
        active[index[hit]] = False
        active &= travelled < max_range
        if not active.any():
            break
    return np.minimum(ranges, max_range)
