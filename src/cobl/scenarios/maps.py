"""The maps the project ships, drawn by code and saved in the ROS ``map_server`` format.

``office``: a 24 m × 14 m floor at 5 cm per pixel: outer walls, a hall 4 m wide along the
middle (y from 5 to 9 m), three rooms on either side of it (walls at x = 8 and 16 m) each with a
1.2 m door onto the hall, two pillars in the hall and a table in every room. Written to
``cobl/scenarios/maps/office.{pgm,yaml}`` by ``python -m cobl.scenarios.maps`` (a test checks
the shipped files are what it draws).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

MAPS_DIR = Path(__file__).with_name("maps")
RESOLUTION = 0.05  # m per pixel
SIZE = (24.0, 14.0)  # m, width × height of the office
WALL = 0.15  # m thickness of drawn walls
HALL = (5.0, 9.0)  # m, y range of the hall
ROOM_WALLS_X = (8.0, 16.0)  # m
DOOR = 1.2  # m
FREE, OCCUPIED = 254, 0  # pixel values (map_server: white free, black occupied)


def _box(image: np.ndarray, x0: float, y0: float, x1: float, y1: float) -> None:
    """Mark the box [x0, x1] × [y0, y1] m occupied (y up; row 0 of the image is the top)."""
    height = image.shape[0]
    c0, c1 = int(round(x0 / RESOLUTION)), int(round(x1 / RESOLUTION))
    r0, r1 = height - int(round(y1 / RESOLUTION)), height - int(round(y0 / RESOLUTION))
    image[max(r0, 0) : max(r1, 0), max(c0, 0) : max(c1, 0)] = OCCUPIED


def draw_office() -> np.ndarray:
    """``[H, W]`` uint8 pixels of the office map (module docstring)."""
    width, height = SIZE
    image = np.full((int(round(height / RESOLUTION)), int(round(width / RESOLUTION))), FREE, dtype=np.uint8)
    for box in ((0, 0, width, WALL), (0, height - WALL, width, height), (0, 0, WALL, height), (width - WALL, 0, width, height)):
        _box(image, *box)
    low, high = HALL
    rooms = (0.0, *ROOM_WALLS_X, width)
    for y in (low, high):  # the hall's walls, with a door onto every room
        edges = [0.0]
        for a, b in zip(rooms[:-1], rooms[1:]):
            centre = (a + b) / 2
            edges += [centre - DOOR / 2, centre + DOOR / 2]
        edges.append(width)
        for a, b in zip(edges[::2], edges[1::2]):
            _box(image, a, y - WALL / 2, b, y + WALL / 2)
    for x in ROOM_WALLS_X:  # walls between the rooms
        _box(image, x - WALL / 2, 0, x + WALL / 2, low)
        _box(image, x - WALL / 2, high, x + WALL / 2, height)
    for x in (6.0, 18.0):  # pillars in the hall, 0.4 m square
        _box(image, x - 0.2, (low + high) / 2 + 0.8, x + 0.2, (low + high) / 2 + 1.2)
    for a, b in zip(rooms[:-1], rooms[1:]):  # a table in every room, 1.6 m × 0.8 m
        centre = (a + b) / 2
        _box(image, centre - 0.8, 1.6, centre + 0.8, 2.4)
        _box(image, centre - 0.8, height - 2.4, centre + 0.8, height - 1.6)
    return image


def office_yaml() -> str:
    return ("image: office.pgm\nresolution: 0.05\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n"
            "occupied_thresh: 0.65\nfree_thresh: 0.196\n")


def office_map():
    """The shipped office map as an :class:`~cobl.geometry.OccupancyGrid`."""
    from cobl.geometry import OccupancyGrid

    return OccupancyGrid.load(MAPS_DIR / "office.yaml")


def write_office(folder: Path = MAPS_DIR) -> None:
    """Write ``office.pgm`` and ``office.yaml`` into ``folder``."""
    from PIL import Image

    folder.mkdir(parents=True, exist_ok=True)
    Image.fromarray(draw_office()).save(folder / "office.pgm")
    (folder / "office.yaml").write_text(office_yaml())


if __name__ == "__main__":
    write_office()
    print(f"wrote {MAPS_DIR / 'office.pgm'} and office.yaml")
