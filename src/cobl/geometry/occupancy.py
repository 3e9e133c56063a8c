"""Maps: an occupancy grid in the ROS ``map_server`` format, as a signed distance field.

The map is a YAML file (``image``, ``resolution`` m/pixel, ``origin [x, y, yaw]`` the pose of the
lower-left pixel, ``negate``, ``occupied_thresh``, ``free_thresh``, optional ``mode``) and an
image (PGM or PNG, read with Pillow) named relative to it. As ``map_server`` reads it: a pixel
of value x (channels averaged) has occupancy p = (255 − x)/255 (``negate: 1``: p = x/255); p >
``occupied_thresh`` is occupied, p < ``free_thresh`` free, anything between unknown, which is
treated as occupied (a robot must not plan through what the map does not know), and so is
everything outside the map. Only the ``trinary`` mode and a zero yaw are supported; anything
else is a clear error.

The signed distance at every cell centre comes from ``scipy.ndimage.distance_transform_edt``
on the grid ringed by one occupied cell (free cells: the distance to the nearest occupied cell's
centre, less half a cell; occupied: minus the same to the nearest free cell), in metres, and is
interpolated bilinearly between cell centres; beyond the ring it keeps falling with the distance
from the ring, so the map's edge is a wall.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from cobl.errors import ConfigError, quoted
from cobl.geometry.base import EPS, check_points

# m, the distance reported everywhere in a map without a single free cell
EMPTY_MAP_DISTANCE = 1.0e4
MAP_KEYS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh", "mode")
MAX_MAP_PIXELS = 4096 * 4096  # a 200 m × 200 m floor at 5 cm per pixel is 4000 × 4000


class MapFormatError(ConfigError):
    """A map YAML file or its image is missing, unreadable or not in the map_server format."""


def occupancy_from_pixels(pixels: np.ndarray, negate: bool, free_thresh: float) -> np.ndarray:
    """``[H, W]`` bool occupied (unknown counts as occupied) from 8-bit ``pixels [H, W]``."""
    p = pixels.astype(np.float64) / 255.0 if negate else (255.0 - pixels.astype(np.float64)) / 255.0
    return p >= free_thresh  # occupied (p > occupied_thresh) or unknown (in between)


@dataclass(frozen=True)
class OccupancyGrid:
    """A grid of occupied cells and its signed distance field.

    Attributes:
        occupied: ``[H, W]`` bool, row 0 the lowest y (the image's bottom row).
        resolution: m per cell.
        origin: ``[2]`` m, the lower-left corner of cell (0, 0).
        source: the YAML file it was loaded from (``None`` when built in code).
        field: ``[H + 2, W + 2]`` m signed distance at the centres of the cells and of the
            occupied ring around them (computed).
    """

    occupied: np.ndarray
    resolution: float
    origin: np.ndarray
    source: str | None = None
    field: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        from scipy.ndimage import distance_transform_edt

        occupied = np.asarray(self.occupied, dtype=bool)
        if occupied.ndim != 2 or min(occupied.shape) < 1:
            raise ValueError(f"occupied must be a non-empty [H, W] grid, got shape {list(occupied.shape)}")
        if not (math.isfinite(self.resolution) and self.resolution > 0):
            raise ValueError(f"resolution must be a positive number of metres, got {self.resolution!r}")
        origin = np.asarray(self.origin, dtype=np.float64)
        if origin.shape != (2,) or not np.all(np.isfinite(origin)):
            raise ValueError(f"origin must be a finite [x, y], got {origin.tolist()}")
        half = 0.5 * self.resolution
        ringed = np.pad(occupied, 1, constant_values=True)
        if ringed.all():
            sdf = np.full(ringed.shape, -EMPTY_MAP_DISTANCE)
        else:
            outside = distance_transform_edt(~ringed) * self.resolution - half
            inside = distance_transform_edt(ringed) * self.resolution - half
            sdf = np.where(ringed, -inside, outside)
        object.__setattr__(self, "occupied", occupied)
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "resolution", float(self.resolution))
        object.__setattr__(self, "field", sdf)

    @classmethod
    def load(cls, path: str | Path) -> "OccupancyGrid":
        """Read a map_server YAML file and its image (module docstring).

        Raises:
            MapFormatError: naming the file and the field.
        """
        from cobl.config import read_data_file

        path = Path(path)
        data = read_data_file(path)
        if not isinstance(data, dict):
            raise MapFormatError(f"{path}: expected a YAML mapping of {', '.join(MAP_KEYS)}")
        unknown = sorted(str(k) for k in data if k not in MAP_KEYS)
        if unknown:
            raise MapFormatError(f"{path}: unknown keys {unknown}; allowed: {list(MAP_KEYS)}")
        for key in ("image", "resolution", "origin", "occupied_thresh", "free_thresh"):
            if key not in data:
                raise MapFormatError(f"{path}: {key}: missing required key")
        resolution = _number(data["resolution"], path, "resolution")
        if resolution <= 0:
            raise MapFormatError(f"{path}: resolution: must be positive (m per pixel), got {quoted(data['resolution'])}")
        origin = data["origin"]
        if not (isinstance(origin, list) and len(origin) == 3):
            raise MapFormatError(f"{path}: origin: expected [x, y, yaw], got {quoted(origin)}")
        x0, y0, yaw = (_number(v, path, f"origin[{i}]") for i, v in enumerate(origin))
        if yaw != 0.0:
            raise MapFormatError(f"{path}: origin: a rotated map (yaw {yaw:g} rad) is not supported; "
                                 "rotate the image and give yaw 0")
        thresholds = {k: _number(data[k], path, k) for k in ("occupied_thresh", "free_thresh")}
        for key, value in thresholds.items():
            if not 0.0 <= value <= 1.0:
                raise MapFormatError(f"{path}: {key}: must be in [0, 1], got {quoted(data[key])}")
        if thresholds["free_thresh"] > thresholds["occupied_thresh"]:
            raise MapFormatError(f"{path}: free_thresh {thresholds['free_thresh']:g} is above occupied_thresh "
                                 f"{thresholds['occupied_thresh']:g}")
        negate = data.get("negate", 0)
        if negate not in (0, 1) or isinstance(negate, float):
            raise MapFormatError(f"{path}: negate: expected 0 or 1, got {quoted(negate)}")
        if data.get("mode", "trinary") != "trinary":
            raise MapFormatError(f"{path}: mode: only 'trinary' is supported, got {quoted(data['mode'])}")
        if not isinstance(data["image"], str) or not data["image"]:
            raise MapFormatError(f"{path}: image: expected a file name, got {quoted(data['image'])}")
        pixels = read_map_image(path.parent / data["image"], path)
        occupied = occupancy_from_pixels(pixels, bool(negate), thresholds["free_thresh"])
        return cls(occupied[::-1].copy(), resolution, np.array([x0, y0]), str(path))

    # ------------------------------------------------------------------ queries
    def _grid(self, points: torch.Tensor):
        """``points`` in units of the ringed field's cell centres ``[..., 2]`` (x: column, y: row),
        clamped to them, and the gap ``[..., 2]`` m from the clamped point to the query."""
        ringed_origin = torch.as_tensor(self.origin - self.resolution, dtype=points.dtype, device=points.device)
        grid = (points - ringed_origin) / self.resolution - 0.5
        H, W = self.field.shape
        top = torch.tensor([W - 1.0, H - 1.0], dtype=points.dtype, device=points.device)
        clamped = torch.minimum(torch.maximum(grid, torch.zeros_like(top)), top)
        return grid, clamped, (grid - clamped) * self.resolution

    def _bilinear(self, clamped: torch.Tensor):
        """The four neighbours' values and the weights at ``clamped`` grid coordinates."""
        H, W = self.field.shape
        col, row = clamped[..., 0], clamped[..., 1]
        c0 = col.detach().floor().clamp(max=W - 2).long()
        r0 = row.detach().floor().clamp(max=H - 2).long()
        sdf = torch.as_tensor(self.field, dtype=clamped.dtype, device=clamped.device)
        return (col - c0, row - r0, sdf[r0, c0], sdf[r0, c0 + 1], sdf[r0 + 1, c0], sdf[r0 + 1, c0 + 1])

    def distance(self, points: torch.Tensor) -> torch.Tensor:
        points = check_points(points)
        _, clamped, gap = self._grid(points)
        fc, fr, v00, v01, v10, v11 = self._bilinear(clamped)
        inner = (1 - fr) * ((1 - fc) * v00 + fc * v01) + fr * ((1 - fc) * v10 + fc * v11)
        return inner - (gap * gap).sum(-1).clamp_min(EPS * EPS).sqrt() + EPS

    def distance_and_gradient(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The interpolated distance and its exact gradient (beyond the ring: the ring's value
        less the distance to it)."""
        points = check_points(points)
        grid, clamped, gap = self._grid(points)
        fc, fr, v00, v01, v10, v11 = self._bilinear(clamped)
        inner = (1 - fr) * ((1 - fc) * v00 + fc * v01) + fr * ((1 - fc) * v10 + fc * v11)
        away = (gap * gap).sum(-1).clamp_min(EPS * EPS).sqrt()
        free = (grid == clamped).to(points.dtype)  # per axis: not clamped
        dx = ((1 - fr) * (v01 - v00) + fr * (v11 - v10)) / self.resolution
        dy = ((1 - fc) * (v10 - v00) + fc * (v11 - v01)) / self.resolution
        gradient = torch.stack([dx, dy], dim=-1) * free - gap / away[..., None] * (away[..., None] > EPS)
        return inner - away + EPS, gradient

    @property
    def bounds(self) -> np.ndarray:
        H, W = self.occupied.shape
        return np.stack([self.origin, self.origin + self.resolution * np.array([W, H])])


def _number(value, path: Path, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise MapFormatError(f"{path}: {key}: expected a finite number, got {quoted(value)}")
    return float(value)


def read_map_image(image: Path, yaml_path: Path) -> np.ndarray:
    """``[H, W]`` 8-bit grey values of a map image (colour channels averaged, alpha ignored),
    row 0 the image's top row.

    Raises:
        MapFormatError: missing, unreadable, not an image, not 8-bit, or larger than
            :data:`MAX_MAP_PIXELS`.
    """
    from PIL import Image, UnidentifiedImageError

    from cobl.files import FileLimitError, open_regular

    try:
        with open_regular(image) as handle, Image.open(handle) as picture:
            if picture.width * picture.height > MAX_MAP_PIXELS:
                raise MapFormatError(f"{yaml_path}: image {image.name}: {picture.width} × {picture.height} pixels; "
                                     f"at most {MAX_MAP_PIXELS} are supported")
            if picture.mode == "P":
                picture = picture.convert("RGBA")
            pixels = np.asarray(picture)
    except FileLimitError as error:
        raise MapFormatError(f"{yaml_path}: image {image}: {error}") from None
    except OSError as error:
        if isinstance(error, UnidentifiedImageError):
            raise MapFormatError(f"{yaml_path}: image {image}: not an image Pillow can read") from None
        raise MapFormatError(f"{yaml_path}: image {image}: cannot read: {error.strerror or error}") from None
    if pixels.dtype != np.uint8:
        raise MapFormatError(f"{yaml_path}: image {image.name}: expected 8-bit pixels, got {pixels.dtype}")
    if pixels.ndim == 3:
        pixels = pixels[..., :3].mean(axis=2) if pixels.shape[2] >= 3 else pixels[..., 0]
    return np.asarray(pixels)
