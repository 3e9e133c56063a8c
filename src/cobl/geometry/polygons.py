"""Furniture and pillars: solid simple polygons, signed distance to their boundary (negative
inside). Polygons are expected not to overlap one another; inside an overlap the distance is
that to the nearest edge of either."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from cobl.geometry.base import EPS, check_points, segment_closest, take_nearest


def _signed_area(vertices: np.ndarray) -> float:
    x, y = vertices[:, 0], vertices[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


@dataclass(frozen=True)
class Polygons:
    """Solid polygons, each ``[V, 2]`` m vertices (V ≥ 3, either orientation, not closed by
    repeating the first vertex).

    Raises:
        ValueError: fewer than one polygon, one with fewer than 3 vertices, a non-finite
            coordinate, or a degenerate (zero-area) polygon.
    """

    vertices: tuple[np.ndarray, ...]

    def __post_init__(self) -> None:
        polygons = tuple(np.asarray(v, dtype=np.float64) for v in self.vertices)
        if not polygons:
            raise ValueError("Polygons needs at least one polygon")
        starts, ends, owner, outward = [], [], [], []
        for i, v in enumerate(polygons):
            if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
                raise ValueError(f"polygon {i} must have shape [V, 2] with V >= 3, got {list(v.shape)}")
            if not np.all(np.isfinite(v)):
                raise ValueError(f"polygon {i} must have finite coordinates")
            area = _signed_area(v)
            if abs(area) < 1e-12:
                raise ValueError(f"polygon {i} has zero area")
            nxt = np.roll(v, -1, axis=0)
            edge = nxt - v
            normal = np.stack([edge[:, 1], -edge[:, 0]], axis=1) * np.sign(area)  # outward
            starts.append(v)
            ends.append(nxt)
            owner.append(np.full(len(v), i))
            outward.append(normal / np.linalg.norm(normal, axis=1, keepdims=True))
        object.__setattr__(self, "vertices", polygons)
        object.__setattr__(self, "_edges", (np.concatenate(starts), np.concatenate(ends), np.concatenate(owner),
                                            np.concatenate(outward)))

    def _tensors(self, points: torch.Tensor):
        a, b, owner, outward = self._edges
        as_t = lambda x: torch.as_tensor(x, dtype=points.dtype, device=points.device)  # noqa: E731
        return as_t(a), as_t(b), torch.as_tensor(owner, device=points.device), as_t(outward)

    def inside(self, points: torch.Tensor) -> torch.Tensor:
        """``[...]`` bool: inside some polygon (even-odd crossing test)."""
        points = check_points(points)
        a, b, owner, _ = self._tensors(points)
        px, py = points[..., None, 0], points[..., None, 1]
        straddles = (a[:, 1] > py) != (b[:, 1] > py)  # [..., E]
        dy = torch.where(straddles, b[:, 1] - a[:, 1], torch.ones_like(b[:, 1] - a[:, 1]))
        cross_x = a[:, 0] + (py - a[:, 1]) * (b[:, 0] - a[:, 0]) / dy
        crossings = (straddles & (px < cross_x)).to(torch.int64).reshape(-1, owner.shape[0])  # [N, E]
        per_polygon = torch.zeros(crossings.shape[0], len(self.vertices), dtype=torch.int64, device=points.device)
        per_polygon.index_add_(1, owner, crossings)
        return (per_polygon % 2 == 1).any(-1).reshape(points.shape[:-1])

    def distance(self, points: torch.Tensor) -> torch.Tensor:
        points = check_points(points)
        a, b, _, _ = self._tensors(points)
        closest, _ = segment_closest(points, a, b)
        gap = points[..., None, :] - closest
        unsigned = (gap * gap).sum(-1).clamp_min(EPS * EPS).sqrt().amin(-1)
        return torch.where(self.inside(points), -unsigned, unsigned)

    def distance_and_gradient(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The signed distance and its gradient: the unit vector from the nearest boundary
        point, flipped inside (it points out of the polygon either way; on the boundary, the
        edge's outward normal)."""
        points = check_points(points)
        a, b, _, outward = self._tensors(points)
        closest, _ = segment_closest(points, a, b)
        gap = points[..., None, :] - closest
        each = (gap * gap).sum(-1).sqrt()
        d, k = each.min(-1)
        nearest_gap = take_nearest(gap, k)
        sign = torch.where(self.inside(points), -1.0, 1.0).to(points.dtype)
        gradient = torch.where(d[..., None] <= EPS, outward[k], sign[..., None] * nearest_gap / d[..., None].clamp_min(EPS))
        return sign * d.clamp_min(EPS), gradient

    @property
    def bounds(self) -> np.ndarray:
        points = np.concatenate(self.vertices)
        return np.stack([points.min(axis=0), points.max(axis=0)])
