"""The figures say what they show: a legend naming every mark, time marks coloured by time (the
same colour is the same moment for the robot and the people), the barrier radius."""

from __future__ import annotations

import numpy as np
from matplotlib.collections import PathCollection
from matplotlib.patches import Circle

from cobl.cli import main
from cobl.planners.registry import make_planner
from cobl.scenarios import get_suite
from cobl.viz import plot_episode, plot_trajectories
from cobl.viz.plots import TIME_MARK_S


def _legend_labels(fig) -> list[str]:
    return [text.get_text() for legend in fig.legends for text in legend.get_texts()]


def _time_marks(ax) -> list[PathCollection]:
    return [c for c in ax.collections if isinstance(c, PathCollection)]


def test_trajectory_figure_has_a_legend_time_marks_and_the_barrier_radius():
    scenario = get_suite("single-agent")[0]
    plan = make_planner("straight").plan(scenario)
    fig = plot_trajectories({"straight": plan}, scenario, collided=[np.array([True])])
    labels = _legend_labels(fig)
    for expected in ("robot", "robot, collides", "person / obstacle", f"collision radius {scenario.collision_radius:g} m",
                     f"barrier radius {scenario.barrier_radius:g} m", "start", "goal", f"every {TIME_MARK_S:g} s (colour: time)"):
        assert expected in labels, labels
    ax = fig.axes[0]
    marks = _time_marks(ax)
    assert len(marks) == 2  # the pedestrian's and the robot's
    horizon_s = scenario.horizon * scenario.dt
    for collection in marks:  # one dot a second from 0 to 8 s, coloured by that time
        assert np.allclose(collection.get_array(), np.arange(0, horizon_s + 1e-9, TIME_MARK_S))
    robot = next(c for c in marks if np.allclose(c.get_offsets()[0], scenario.start))
    assert np.allclose(robot.get_offsets()[-1], plan.states[0, :, -1])
    dashed = [p for p in ax.patches if isinstance(p, Circle) and p.get_linestyle() == "--"]
    assert [p.get_radius() for p in dashed] == [scenario.barrier_radius]
    assert fig.axes[-1].get_ylabel() == "time [s]"  # the colour bar


def test_episode_figure_marks_the_same_times_for_robot_and_people():
    dt, ticks = 0.1, 25
    t = np.arange(ticks + 1) * dt
    robot = np.stack([t, np.zeros_like(t)])
    people = np.stack([np.stack([2.5 - t, np.ones_like(t)])])
    people[0, :, :5] = np.nan  # appears at 0.5 s
    fig = plot_episode(robot, people, robot[:, 0], robot[:, -1], dt, person_radius=0.3, title="x")
    assert {"robot", "person / obstacle", "person radius 0.3 m", "start", "goal"} <= set(_legend_labels(fig))
    marks = _time_marks(fig.axes[0])
    times = sorted(tuple(np.round(c.get_array(), 6)) for c in marks)
    assert times == [(0.0, 1.0, 2.0), (1.0, 2.0)]  # the robot; the person, absent at 0 s


def test_simulate_writes_a_picture_and_a_csv_row_per_episode(tmp_path, capsys):
    out = tmp_path / "sim"
    assert main(["simulate", "--scene", "circle", "--people", "2", "--planners", "straight,vo", "--episodes", "2",
                 "--out", str(out), "--no-progress"]) == 0
    assert (out / "episode_straight.png").stat().st_size > 10_000 and (out / "episode_vo.png").is_file()
    rows = (out / "episodes.csv").read_text().splitlines()
    assert rows[0].startswith("planner,scene,index,outcome,") and len(rows) == 1 + 2 * 2
    assert [r.split(",")[0] for r in rows[1:]] == ["straight", "straight", "vo", "vo"]
    assert "Key: rates in % of episodes" in (out / "table.md").read_text()


def test_walls_polygons_and_maps_are_drawn():
    from matplotlib.image import AxesImage
    from matplotlib.patches import Polygon

    from cobl.geometry import OccupancyGrid, StaticGeometry
    from cobl.types import Scenario

    occupied = np.zeros((8, 8), bool)
    occupied[:, 0] = True
    static = StaticGeometry.build(walls=[[[3, -2], [3, 1]]], polygons=[np.array([[5, -3], [6, -3], [6, -2]])],
                                  maps=[OccupancyGrid(occupied, 0.5, np.array([-1.0, -2.0]))])
    scenario = Scenario("walls", start=[0.0, 0.0], goal=[6.0, 0.0], obstacles=np.zeros((0, 2, 81)), static=static)
    fig = plot_trajectories({"straight": make_planner("straight").plan(scenario)}, scenario)
    ax = fig.axes[0]
    assert "walls, furniture, map" in _legend_labels(fig)
    assert [line.get_xydata().tolist() for line in ax.lines if line.get_linewidth() == 3.0] == [[[3, -2], [3, 1]]]
    assert len([p for p in ax.patches if isinstance(p, Polygon)]) == 1
    (image,) = [i for i in ax.get_images() if isinstance(i, AxesImage)]
    assert list(image.get_extent()) == [-1.0, 3.0, -2.0, 2.0]
