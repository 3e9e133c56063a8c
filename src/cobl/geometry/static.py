"""The static part of a robot's world: walls, polygons and maps together, behind the one
signed-distance interface (the smallest of their distances, the gradient of the nearest)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from cobl.geometry.base import SignedDistance, check_points, take_nearest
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
        return d, take_nearest(g, k)

    def path_distance(self, paths: torch.Tensor) -> torch.Tensor:
        """``paths [..., N, 2]`` m -> ``[..., N]``: as :meth:`distance`, with walls signed by the
        path's crossings (:meth:`Segments.path_distance`); differentiable."""
        paths = check_points(paths)
        return torch.stack([p.path_distance(paths) if isinstance(p, Segments) else p.distance(paths)
                            for p in self.parts], dim=-1).amin(-1)

    def path_distance_and_gradient(self, paths: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`path_distance` and its gradient in closed form."""
        paths = check_points(paths)
        if len(self.parts) == 1:  # the common case, without stacking one part
            part = self.parts[0]
            return part.path_distance_and_gradient(paths) if isinstance(part, Segments) else part.distance_and_gradient(paths)
        values, gradients = zip(*(p.path_distance_and_gradient(paths) if isinstance(p, Segments)
                                  else p.distance_and_gradient(paths) for p in self.parts))
        d, k = torch.stack(values, dim=-1).min(-1)
        g = torch.stack(gradients, dim=-2)
        return d, take_nearest(g, k)

    def boundary_segments(self) -> np.ndarray:
        """``[K, 2, 2]`` m: every part's boundary as line segments, for simulators that take
        obstacles as segments (RVO2, pysocialforce): the walls, the polygons' edges, and the
        edges between a map's occupied and free cells, merged along rows and columns."""
        pieces = [np.zeros((0, 2, 2))]
        for part in self.parts:
            if isinstance(part, Segments):
                pieces.append(part.ends)
            elif isinstance(part, Polygons):
                pieces += [np.stack([v, np.roll(v, -1, axis=0)], axis=1) for v in part.vertices]
            elif isinstance(part, OccupancyGrid):
                pieces.append(_grid_edges(part))
        return np.concatenate(pieces)

    def distance_np(self, points: np.ndarray) -> np.ndarray:
        """:meth:`distance` for NumPy callers (metrics, pictures): ``[..., 2]`` -> ``[...]`` m."""
        with torch.no_grad():
            return self.distance(torch.as_tensor(np.asarray(points, dtype=np.float64))).numpy()

    @property
    def bounds(self) -> np.ndarray:
        b = np.stack([p.bounds for p in self.parts])
        return np.stack([b[:, 0].min(axis=0), b[:, 1].max(axis=0)])


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``(start, end)`` index runs of True in a 1-D bool array (end exclusive)."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return list(zip(edges[::2], edges[1::2]))


def _grid_edges(grid: OccupancyGrid) -> np.ndarray:
    """``[K, 2, 2]`` m: the cell edges where occupied meets free, inside the grid and along its
    border (outside the map counts as occupied), merged into maximal straight runs."""
    ringed = np.pad(grid.occupied, 1, constant_values=True)
    res, (x0, y0) = grid.resolution, grid.origin - grid.resolution  # the ring's lower-left corner
    segments = []
    change = ringed[1:, :] != ringed[:-1, :]  # [H+1, W+2]: a horizontal edge above row r
    for r, row in enumerate(change):
        for a, b in _runs(row):
            y = y0 + (r + 1) * res
            segments.append([[x0 + a * res, y], [x0 + b * res, y]])
    change = ringed[:, 1:] != ringed[:, :-1]  # [H+2, W+1]: a vertical edge right of column c
    for c, column in enumerate(change.T):
        for a, b in _runs(column):
            x = x0 + (c + 1) * res
            segments.append([[x, y0 + a * res], [x, y0 + b * res]])
    return np.asarray(segments, dtype=np.float64).reshape(-1, 2, 2)
