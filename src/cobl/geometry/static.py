"""The static part of a robot's world: walls, polygons and maps together, behind the one
signed-distance interface (the smallest of their distances, the gradient of the nearest)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from cobl.geometry.base import SignedDistance, check_points
from cobl.geometry.occupancy import OccupancyGrid
from cobl.geometry.polygons import Polygons
from cobl.geometry.segments import Segments


@dataclass(frozen=True)
class StaticGeometry:
    """Any number of :class:`~cobl.geometry.base.SignedDistance` parts (``parts``, at least
    one); build it with :meth:`build` from walls, polygons and maps."""

    parts: tuple[SignedDistance, ...]

    def __post_init__(self) -> None:
        if not self.parts:
            raise ValueError("StaticGeometry needs at least one part")

    @classmethod
    def build(cls, walls=None, polygons=None, maps=()) -> "StaticGeometry | None":
        """From wall segments ``[K, 2, 2]`` m, polygon vertex lists and :class:`OccupancyGrid`
        maps; ``None`` when all are empty (a scenario without static geometry)."""
        parts: list[SignedDistance] = []
        if walls is not None and len(walls):
            parts.append(Segments(np.asarray(walls, dtype=np.float64)))
        if polygons:
            parts.append(Polygons(tuple(polygons)))
        parts += [m for m in maps if isinstance(m, OccupancyGrid)]
        return cls(tuple(parts)) if parts else None

    def part(self, kind: type):
        """The part of type ``kind`` (e.g. :class:`Segments`), or ``None``."""
        return next((p for p in self.parts if isinstance(p, kind)), None)

    def distance(self, points: torch.Tensor) -> torch.Tensor:
        points = check_points(points)
        return torch.stack([p.distance(points) for p in self.parts], dim=-1).amin(-1)

    def distance_and_gradient(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        points = check_points(points)
        values, gradients = zip(*(p.distance_and_gradient(points) for p in self.parts))
        d, k = torch.stack(values, dim=-1).min(-1)
        g = torch.stack(gradients, dim=-2)  # [..., P, 2]
        return d, torch.take_along_dim(g, k[..., None, None].expand(*k.shape, 1, 2), dim=-2)[..., 0, :]

    def distance_np(self, points: np.ndarray) -> np.ndarray:
        """:meth:`distance` for NumPy callers (metrics, pictures): ``[..., 2]`` -> ``[...]`` m."""
        with torch.no_grad():
            return self.distance(torch.as_tensor(np.asarray(points, dtype=np.float64))).numpy()

    @property
    def bounds(self) -> np.ndarray:
        b = np.stack([p.bounds for p in self.parts])
        return np.stack([b[:, 0].min(axis=0), b[:, 1].max(axis=0)])
