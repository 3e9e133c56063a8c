"""Walls: line segments of zero thickness, distance ``d(x) = min_k ‖x − c_k(x)‖`` to the closest
point ``c_k`` of each segment (never negative: a wall has no inside).

Along a path a wall does have sides: :meth:`Segments.path_distance_and_gradient` counts, for
every point of a path ``[..., N, 2]``, how often the path so far has crossed each wall, and
gives the points behind an odd number of crossings the negative distance to that wall, so a
barrier on the path pushes them back through it instead of further away (a path can jump a
zero-thickness wall between two of its points, which a point-wise distance cannot see)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from cobl.geometry.base import EPS, check_points, segment_closest, take_nearest


@dataclass(frozen=True)
class Segments:
    """Walls as segments ``ends [K, 2, 2]`` m (segment k from ``ends[k, 0]`` to ``ends[k, 1]``).

    Raises:
        ValueError: a shape other than ``[K, 2, 2]`` with K ≥ 1, or a non-finite coordinate.
    """

    ends: np.ndarray

    def __post_init__(self) -> None:
        ends = np.asarray(self.ends, dtype=np.float64)
        if ends.ndim != 3 or ends.shape[1:] != (2, 2) or ends.shape[0] < 1:
            raise ValueError(f"wall segments must have shape [K, 2, 2] with K >= 1, got {list(ends.shape)}")
        if not np.all(np.isfinite(ends)):
            raise ValueError("wall segments must have finite coordinates")
        object.__setattr__(self, "ends", ends)

    def _ends(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        ends = torch.as_tensor(self.ends, dtype=points.dtype, device=points.device)
        return ends[:, 0], ends[:, 1]

    def distance(self, points: torch.Tensor) -> torch.Tensor:
        points = check_points(points)
        a, b = self._ends(points)
        closest, _ = segment_closest(points, a, b)
        gap = points[..., None, :] - closest  # [..., K, 2]
        return (gap * gap).sum(-1).clamp_min(EPS * EPS).sqrt().amin(-1)

    def distance_and_gradient(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The distance and its gradient, the unit vector from the closest wall point to the
        query point (on a wall: the segment's left normal)."""
        points = check_points(points)
        a, b = self._ends(points)
        closest, _ = segment_closest(points, a, b)
        gap = points[..., None, :] - closest
        each = (gap * gap).sum(-1).sqrt()  # [..., K]
        d, k = each.min(-1)
        nearest_gap = take_nearest(gap, k)
        ab = (b - a)[k]  # [..., 2]
        normal = torch.stack([-ab[..., 1], ab[..., 0]], dim=-1) / (ab.norm(dim=-1, keepdim=True) + EPS)
        on_wall = d[..., None] <= EPS
        gradient = torch.where(on_wall, normal, nearest_gap / d[..., None].clamp_min(EPS))
        return d.clamp_min(EPS), gradient

    def _crossing_signs(self, paths: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        """``[..., N, K]``: −1 where the path ``[..., N, 2]`` has crossed wall k an odd number of
        times before (and at) point n, else +1 (constant under differentiation)."""
        p, q = paths[..., :-1, None, :].detach(), paths[..., 1:, None, :].detach()  # [..., N-1, 1, 2]

        def orient(u, v, w):  # sign of the cross product (v − u) × (w − u)
            return (v[..., 0] - u[..., 0]) * (w[..., 1] - u[..., 1]) - (v[..., 1] - u[..., 1]) * (w[..., 0] - u[..., 0])

        crosses = (orient(a, b, p) * orient(a, b, q) < 0) & (orient(p, q, a) * orient(p, q, b) < 0)  # [..., N-1, K]
        parity = torch.cumsum(crosses.to(torch.int64), dim=-2) % 2
        parity = torch.cat([parity.new_zeros(*parity.shape[:-2], 1, parity.shape[-1]), parity], dim=-2)  # first point: 0
        return 1.0 - 2.0 * parity.to(paths.dtype)

    def path_distance(self, paths: torch.Tensor) -> torch.Tensor:
        """``paths [..., N, 2]`` m -> ``[..., N]`` m: the distance, negative behind an odd
        number of crossings (module docstring); differentiable (the signs held constant)."""
        paths = check_points(paths)
        a, b = self._ends(paths)
        closest, _ = segment_closest(paths, a, b)
        gap = paths[..., None, :] - closest
        each = (gap * gap).sum(-1).clamp_min(EPS * EPS).sqrt()
        if not _may_cross(paths, each):
            return each.amin(-1)
        return (self._crossing_signs(paths, a, b) * each).amin(-1)

    def path_distance_and_gradient(self, paths: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`path_distance` and its gradient in closed form (``[..., N]``, ``[..., N, 2]``)."""
        paths = check_points(paths)
        a, b = self._ends(paths)
        closest, _ = segment_closest(paths, a, b)
        gap = paths[..., None, :] - closest  # [..., N, K, 2]
        each = (gap * gap).sum(-1).sqrt()
        if not _may_cross(paths, each):  # no crossing: the point-wise distance
            d, k = each.clamp_min(EPS).min(-1)
            nearest_gap, nearest_sign = take_nearest(gap, k), torch.ones_like(d)
        else:
            sign = self._crossing_signs(paths, a, b)
            d, k = (sign * each.clamp_min(EPS)).min(-1)
            nearest_gap, nearest_sign = take_nearest(gap, k), take_nearest(sign[..., None], k)[..., 0]
        ab = (b - a)[k]
        normal = torch.stack([-ab[..., 1], ab[..., 0]], dim=-1) / (ab.norm(dim=-1, keepdim=True) + EPS)
        on_wall = d.abs()[..., None] <= EPS
        gradient = torch.where(on_wall, normal, nearest_sign[..., None] * nearest_gap / d.abs()[..., None].clamp_min(EPS))
        return d, gradient

    @property
    def bounds(self) -> np.ndarray:
        points = self.ends.reshape(-1, 2)
        return np.stack([points.min(axis=0), points.max(axis=0)])


def _may_cross(paths: torch.Tensor, each: torch.Tensor) -> bool:
    """Whether any step of ``paths [..., N, 2]`` can cross a wall: a step that crosses one has
    both ends within its own length of it, so none can when every point is farther from every
    wall (``each [..., N, K]`` m) than the longest step."""
    if paths.shape[-2] < 2:
        return False
    step = (paths[..., 1:, :] - paths[..., :-1, :]).detach().norm(dim=-1).amax()
    return bool(each.detach().amin() <= step)
