"""Walls: line segments of zero thickness, distance ``d(x) = min_k ‖x − c_k(x)‖`` to the closest
point ``c_k`` of each segment (never negative: a wall has no inside)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from cobl.geometry.base import EPS, check_points, segment_closest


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
        nearest_gap = torch.take_along_dim(gap, k[..., None, None].expand(*k.shape, 1, 2), dim=-2)[..., 0, :]
        ab = (b - a)[k]  # [..., 2]
        normal = torch.stack([-ab[..., 1], ab[..., 0]], dim=-1) / (ab.norm(dim=-1, keepdim=True) + EPS)
        on_wall = d[..., None] <= EPS
        gradient = torch.where(on_wall, normal, nearest_gap / d[..., None].clamp_min(EPS))
        return d.clamp_min(EPS), gradient

    @property
    def bounds(self) -> np.ndarray:
        points = self.ends.reshape(-1, 2)
        return np.stack([points.min(axis=0), points.max(axis=0)])
