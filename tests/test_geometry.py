"""Static geometry: signed distances of walls, polygons and maps against hand-computed values,
their closed-form gradients against autograd and finite differences, and map loading in the ROS
map_server format (every option, and the refused ones)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from PIL import Image

from cobl.errors import ConfigError
from cobl.geometry import MapFormatError, OccupancyGrid, Polygons, Segments, StaticGeometry

F64 = torch.float64


def _t(points):
    return torch.tensor(points, dtype=F64)


# ---------------------------------------------------------------------------- walls
WALL = Segments([[[0.0, 0.0], [4.0, 0.0]], [[4.0, 0.0], [4.0, 3.0]]])  # an L: along x, then up


@pytest.mark.parametrize(("point", "distance", "gradient"), [
    ((2.0, 1.0), 1.0, (0.0, 1.0)),          # above the first wall's middle
    ((2.0, -0.5), 0.5, (0.0, -1.0)),        # below it
    ((-3.0, 4.0), 5.0, (-0.6, 0.8)),        # beyond the end (0, 0): a 3-4-5 triangle
    ((5.0, 1.5), 1.0, (1.0, 0.0)),          # right of the second wall
    ((3.0, 1.0), 1.0, (0.0, 1.0)),          # as far from both: the first listed wins
    ((7.0, 7.0), 5.0, (0.6, 0.8)),          # beyond the corner (4, 3)
])
def test_wall_distance_and_gradient_by_hand(point, distance, gradient):
    d, g = WALL.distance_and_gradient(_t([point]))
    assert d.item() == pytest.approx(distance)
    assert g[0].tolist() == pytest.approx(gradient)
    assert WALL.distance(_t([point])).item() == pytest.approx(distance)


def test_a_point_on_a_wall_has_distance_zero_and_the_wall_normal():
    d, g = Segments([[[0.0, 0.0], [2.0, 0.0]]]).distance_and_gradient(_t([[1.0, 0.0]]))
    assert d.item() == pytest.approx(0.0, abs=1e-8) and g[0].tolist() == pytest.approx([0.0, 1.0])


# ---------------------------------------------------------------------------- polygons
TABLE = Polygons(([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0]],         # a 2 × 1 table, ccw
                  [[5.0, 5.0], [5.0, 6.0], [6.0, 6.0], [6.0, 5.0]]))        # a pillar, clockwise


@pytest.mark.parametrize(("point", "distance", "gradient"), [
    ((1.0, 0.8), -0.2, (0.0, 1.0)),        # inside, near the top edge: out through the top
    ((0.1, 0.5), -0.1, (-1.0, 0.0)),       # inside, near the left edge
    ((3.0, 0.5), 1.0, (1.0, 0.0)),         # right of it
    ((-3.0, 5.0), 5.0, (-0.6, 0.8)),       # beyond the corner (0, 1)
    ((5.5, 5.25), -0.25, (0.0, -1.0)),     # inside the clockwise pillar, near its bottom
    ((5.5, 7.0), 1.0, (0.0, 1.0)),         # above the pillar
])
def test_polygon_signed_distance_and_gradient_by_hand(point, distance, gradient):
    d, g = TABLE.distance_and_gradient(_t([point]))
    assert d.item() == pytest.approx(distance)
    assert g[0].tolist() == pytest.approx(gradient)
    assert TABLE.distance(_t([point])).item() == pytest.approx(distance)


def test_inside_test_of_a_concave_polygon():
    ell = Polygons(([[0, 0], [3, 0], [3, 1], [1, 1], [1, 3], [0, 3]],))
    inside = ell.inside(_t([[0.5, 0.5], [2.5, 0.5], [0.5, 2.5], [2.0, 2.0], [-1.0, 0.5]]))
    assert inside.tolist() == [True, True, True, False, False]


@pytest.mark.parametrize("bad", [[[0, 0], [1, 1]], [[0, 0], [1, 1], [2, 2]], [[0, 0], [1, np.nan], [1, 1]]])
def test_degenerate_polygons_are_refused(bad):
    with pytest.raises(ValueError):
        Polygons((bad,))


# ---------------------------------------------------------------------------- maps
def _grid(occupied, resolution=0.5, origin=(0.0, 0.0)):
    return OccupancyGrid(np.asarray(occupied, dtype=bool), resolution, np.asarray(origin, dtype=float))


def test_map_distance_field_by_hand():
    # 7 × 7 cells of 0.5 m, the middle one occupied: centres at 0.25, 0.75, …, 3.25; the middle (1.75, 1.75)
    occupied = np.zeros((7, 7), bool)
    occupied[3, 3] = True
    grid = _grid(occupied)
    d = grid.distance(_t([[1.75, 1.75], [1.25, 1.75], [0.75, 1.75], [1.5, 1.75]]))
    # inside: -(0.5 - 0.25); the next cell: 0.5 - 0.25; two cells away: 1.0 - 0.25; halfway: 0
    assert d.tolist() == pytest.approx([-0.25, 0.25, 0.75, 0.0])
    # the map's edge is a wall: at the border cell 0.25 m from it, outside the distance falls
    assert grid.distance(_t([[0.25, 1.75], [0.0, 1.75], [-4.0, 1.75]])).tolist() == pytest.approx([0.25, 0.0, -4.0])


def test_a_map_without_occupied_cells_is_a_walled_room():
    grid = _grid(np.zeros((4, 4), bool))  # 2 m × 2 m
    assert grid.distance(_t([[1.0, 1.0], [0.25, 1.0]])).tolist() == pytest.approx([0.75, 0.25], abs=0.02)


GEOMETRIES = {
    "walls": WALL,
    "polygons": TABLE,
    "map": _grid(np.pad(np.ones((3, 4), bool), 3), resolution=0.25, origin=(-1.0, 2.0)),
    "together": StaticGeometry.build(walls=WALL.ends, polygons=TABLE.vertices,
                                     maps=[_grid(np.pad(np.ones((2, 2), bool), 2), origin=(8.0, -3.0))]),
}


@pytest.mark.parametrize("name", sorted(GEOMETRIES))
def test_closed_form_gradient_equals_autograd_and_finite_differences(name):
    geometry = GEOMETRIES[name]
    low, high = geometry.bounds
    rng = np.random.default_rng(0)
    points = _t(rng.uniform(low - 1.5, high + 1.5, size=(400, 2)))
    d, g = geometry.distance_and_gradient(points)
    x = points.clone().requires_grad_(True)
    value = geometry.distance(x)
    (auto,) = torch.autograd.grad(value.sum(), x)
    assert torch.allclose(d, value.detach(), atol=1e-9)
    assert torch.allclose(g, auto, atol=1e-7)
    eps = 1e-6
    for axis in range(2):
        step = torch.zeros(2, dtype=F64)
        step[axis] = eps
        numeric = (geometry.distance(points + step) - geometry.distance(points - step)) / (2 * eps)
        smooth = (numeric - g[:, axis]).abs() < 1e-4
        assert smooth.float().mean() > 0.97, name  # kinks (ridges between walls, cell edges) are rare


def test_batched_query_shapes_and_dtype():
    d, g = WALL.distance_and_gradient(torch.zeros(3, 4, 81, 2))
    assert d.shape == (3, 4, 81) and g.shape == (3, 4, 81, 2) and d.dtype == torch.float32


def _write_map(folder, pixels, **fields):
    image = folder / fields.pop("image_name", "map.pgm")
    Image.fromarray(np.asarray(pixels, dtype=np.uint8)).save(image)
    meta = {"image": image.name, "resolution": 0.5, "origin": [0.0, 0.0, 0.0], "negate": 0,
            "occupied_thresh": 0.65, "free_thresh": 0.196, **fields}
    path = folder / "map.yaml"
    path.write_text("\n".join(f"{k}: {v}" for k, v in meta.items()) + "\n")
    return path


# top image row = highest y; 0 = black = occupied, 255 = white = free, 128 = unknown (p = 0.498)
PIXELS = [[0, 255, 255],
          [255, 128, 255]]


@pytest.mark.parametrize("image_name", ["map.pgm", "map.png"])
def test_map_loading_flips_rows_and_treats_unknown_as_occupied(tmp_path, image_name):
    grid = OccupancyGrid.load(_write_map(tmp_path, PIXELS, image_name=image_name))
    assert grid.occupied.tolist() == [[False, True, False], [True, False, False]]  # row 0 = bottom
    assert grid.bounds.tolist() == [[0.0, 0.0], [1.5, 1.0]]


def test_map_negate_thresholds_and_origin(tmp_path):
    grid = OccupancyGrid.load(_write_map(tmp_path, PIXELS, negate=1, origin=[-2.0, 3.0, 0.0]))
    # negate: p = x / 255, so white (p = 1) is occupied and black free; unknown stays occupied
    assert grid.occupied.tolist() == [[True, True, True], [False, True, True]]
    assert grid.origin.tolist() == [-2.0, 3.0]
    # a free threshold above 0.498 makes the grey cell free
    grid = OccupancyGrid.load(_write_map(tmp_path, PIXELS, free_thresh=0.6))
    assert grid.occupied.tolist() == [[False, False, False], [True, False, False]]


@pytest.mark.parametrize(("fields", "fragment"), [
    ({"origin": [0.0, 0.0, 0.5]}, "a rotated map (yaw 0.5 rad) is not supported"),
    ({"resolution": 0}, "resolution: must be positive"),
    ({"resolution": "fine"}, "resolution: expected a finite number"),
    ({"free_thresh": 0.9}, "free_thresh 0.9 is above occupied_thresh 0.65"),
    ({"occupied_thresh": 1.5}, "occupied_thresh: must be in [0, 1]"),
    ({"negate": 2}, "negate: expected 0 or 1"),
    ({"mode": "scale"}, "mode: only 'trinary' is supported"),
    ({"origin": [0.0, 0.0]}, "origin: expected [x, y, yaw]"),
    ({"colour": 1}, "unknown keys ['colour']"),
    ({"image": "missing.pgm"}, "image"),
])
def test_bad_maps_are_one_line_errors_naming_the_file(tmp_path, fields, fragment):
    path = _write_map(tmp_path, PIXELS, **fields)
    with pytest.raises(MapFormatError) as error:
        OccupancyGrid.load(path)
    assert isinstance(error.value, ConfigError) and str(path) in str(error.value) and fragment in str(error.value)


def test_a_map_image_that_is_not_an_image_is_refused(tmp_path):
    path = _write_map(tmp_path, PIXELS)
    (tmp_path / "map.pgm").write_bytes(b"not an image")
    with pytest.raises(MapFormatError, match="not an image Pillow can read"):
        OccupancyGrid.load(path)


# ---------------------------------------------------------------------------- scenario files
def test_a_scenario_file_with_walls_polygons_and_a_map(tmp_path):
    import json

    from cobl.scenarios import load_scenario, save_scenario
    from cobl.scenarios.io import scenario_schema
    import jsonschema

    maps = tmp_path / "maps"
    maps.mkdir()
    _write_map(maps, PIXELS, origin=[10.0, 10.0, 0.0])
    data = {"start": [0, 0], "goal": [4, 1], "obstacles": [], "horizon": 4,
            "walls": [[[-1, 2], [5, 2]]], "polygons": [[[1, -1], [2, -1], [2, -0.5]]], "map": "maps/map.yaml"}
    jsonschema.validate(data, scenario_schema())
    (tmp_path / "room.json").write_text(json.dumps(data))
    scenario = load_scenario(tmp_path / "room.json")
    walls, polygons, grid = (scenario.static.part(k) for k in (Segments, Polygons, OccupancyGrid))
    assert walls.ends.tolist() == [[[-1, 2], [5, 2]]] and len(polygons.vertices) == 1
    assert grid.origin.tolist() == [10.0, 10.0]
    assert walls.distance(torch.zeros(1, 2, dtype=F64)).item() == 2.0
    assert scenario.static.distance_np([[10.25, 10.25]]).item() == pytest.approx(0.25)  # inside the map
    assert scenario.static.distance_np([[0.0, 0.0]]).item() < 0  # outside the map: unknown, not free
    save_scenario(scenario, tmp_path / "again.json")
    again = load_scenario(tmp_path / "again.json")
    assert again.static.distance_np([[3.0, 0.0]]) == pytest.approx(scenario.static.distance_np([[3.0, 0.0]]))


@pytest.mark.parametrize(("static", "fragment"), [
    ({"walls": [[[0, 0], [0, 0]]]}, "walls[0]: the two ends are the same point"),
    ({"walls": [[[0, 0]]]}, "walls[0]: expected [[x1, y1], [x2, y2]]"),
    ({"walls": [[[0, 0], [1, 1e9]]]}, "walls[0][1][1]: must be within"),
    ({"polygons": [[[0, 0], [1, 1]]]}, "polygons[0]: expected at least 3"),
    ({"polygons": [[[0, 0], [1, 1], [2, 2]]]}, "polygons[0]: has zero area"),
    ({"map": "nowhere.yaml"}, "map: cannot read config"),
    ({"map": 3}, "map: expected the path of a map YAML file"),
])
def test_bad_static_geometry_in_a_scenario_file_names_the_file_and_field(tmp_path, static, fragment):
    import json

    from cobl.scenarios import ScenarioFormatError, load_scenario

    path = tmp_path / "bad.json"
    path.write_text(json.dumps({"start": [0, 0], "goal": [1, 0], "obstacles": [], **static}))
    with pytest.raises(ScenarioFormatError) as error:
        load_scenario(path)
    assert str(error.value).startswith(f"{path}: ") and fragment in str(error.value)


# ---------------------------------------------------------------------------- paths
def test_a_path_that_jumps_a_wall_is_behind_it_until_it_comes_back():
    wall = Segments([[[0.0, -1.0], [0.0, 1.0]]])  # x = 0, y in [-1, 1]
    path = _t([[[-1.0, 0.0], [-0.2, 0.0], [0.3, 0.0], [0.6, 0.5], [-0.4, 0.5], [0.5, 3.0], [2.0, 3.0]]])
    d = wall.path_distance(path)[0]
    # before / after the jump; back through; then past the wall's end (no crossing): positive
    assert d.tolist() == pytest.approx([1.0, 0.2, -0.3, -0.6, 0.4, np.hypot(0.5, 2.0), np.hypot(2.0, 2.0)])
    assert wall.distance(path)[0, 2].item() == pytest.approx(0.3)  # point-wise it looked free


def test_path_distance_closed_form_gradient_equals_autograd():
    geometry = GEOMETRIES["together"]
    rng = np.random.default_rng(1)
    paths = _t(np.cumsum(rng.normal(0.0, 0.4, size=(16, 30, 2)), axis=1))
    d, g = geometry.path_distance_and_gradient(paths)
    x = paths.clone().requires_grad_(True)
    value = geometry.path_distance(x)
    (auto,) = torch.autograd.grad(value.sum(), x)
    assert torch.allclose(d, value.detach(), atol=1e-9) and (d < 0).any()
    assert torch.allclose(g, auto, atol=1e-7)
