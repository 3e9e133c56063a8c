"""The one interface of static geometry: a signed distance, batched and differentiable.

A :class:`SignedDistance` answers, for query points ``[..., 2]`` m (a torch tensor of any
batch shape), the distance ``[...]`` m to its geometry: positive outside, negative inside a
solid (a polygon, an occupied map cell), never negative for a wall (a segment has no inside).
``distance`` is written in torch operations, so autograd differentiates it (the reference);
``distance_and_gradient`` gives the value and ``∂d/∂x [..., 2]`` in closed form (the fast path,
tested equal to autograd). Every kind converts its data to the query's dtype and device.

A new obstacle kind is one module implementing these two methods and :attr:`bounds`
(:mod:`cobl.geometry.segments`, :mod:`cobl.geometry.polygons`, :mod:`cobl.geometry.occupancy`);
:class:`~cobl.geometry.StaticGeometry` combines any of them.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
import torch

# m, below this a distance counts as zero in a gradient's denominator (the direction there is
# taken from the geometry instead, e.g. a wall's normal)
EPS = 1e-9


class SignedDistance(Protocol):
    """Static geometry behind a signed distance (module docstring)."""

    def distance(self, points: torch.Tensor) -> torch.Tensor:
        """``points [..., 2]`` m -> signed distance ``[...]`` m, differentiable."""
        ...

    def distance_and_gradient(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``points [..., 2]`` m -> ``(d [...] m, ∂d/∂x [..., 2])`` in closed form."""
        ...

    @property
    def bounds(self) -> np.ndarray:
        """``[2, 2]`` m: ``[[x_min, y_min], [x_max, y_max]]`` of the geometry (for pictures)."""
        ...


def check_points(points: torch.Tensor) -> torch.Tensor:
    """``points`` as a floating tensor ``[..., 2]``, or ``ValueError`` naming its shape."""
    points = torch.as_tensor(points)
    if points.ndim < 1 or points.shape[-1] != 2:
        raise ValueError(f"query points must have shape [..., 2], got {list(points.shape)}")
    return points if points.is_floating_point() else points.to(torch.float64)


def segment_closest(points: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The closest point of each segment ``a [K, 2] → b [K, 2]`` to each of ``points [..., 2]``:
    ``(closest [..., K, 2], t [..., K])``, ``t`` in [0, 1] the position along the segment."""
    ab = b - a  # [K, 2]
    length2 = (ab * ab).sum(-1).clamp_min(EPS * EPS)  # [K]
    t = (((points[..., None, :] - a) * ab).sum(-1) / length2).clamp(0.0, 1.0)  # [..., K]
    return a + t[..., None] * ab, t


def take_nearest(values: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
    """``values [..., K, C]`` at index ``k [...]`` along K: ``[..., C]`` (the entry of the
    nearest part, wall or edge)."""
    return torch.take_along_dim(values, k[..., None, None].expand(*k.shape, 1, values.shape[-1]), dim=-2)[..., 0, :]
