"""Trajectory figures in the style of the paper's Fig. 3 and Fig. 4.

Figures are built with :class:`matplotlib.figure.Figure` and the Agg canvas directly, so no
pyplot state or GUI backend is involved and nothing needs closing; save them with
:func:`save_figure` (or ``fig.savefig``). Colours: robot samples blue, colliding samples red,
pedestrians / obstacles purple, start a red dot, goals blue markers. Which samples collided is
an input (``collided``, e.g. the ``collision`` metric of :mod:`cobl.eval.metrics`): the
figures draw values, they do not score plans.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle
from matplotlib.patches import Polygon as MplPolygon

from cobl.output import write_bytes
from cobl.types import Plan, Scenario

ROBOT = "tab:blue"
COLLIDED = "tab:red"
PEDESTRIAN = "tab:purple"
GOAL = "tab:blue"
START = "tab:red"


def _new_figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig: Figure, path: str | Path, dpi: int = 120) -> Path:
    """Write ``fig`` to ``path`` (the format from the suffix, e.g. PNG) through a temporary
    file and a rename, so that ``path`` is never a partial image; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    fig.savefig(buffer, dpi=dpi, bbox_inches="tight", format=path.suffix.lstrip(".") or "png")
    return write_bytes(path, buffer.getvalue())


def _as_named_plans(plans) -> list[tuple[str, Plan]]:
    if isinstance(plans, Plan):
        return [(plans.planner, plans)]
    if isinstance(plans, Mapping):
        return [(str(k), v) for k, v in plans.items()]
    return [(p.planner, p) for p in plans]


def _flags(collided, plans: Sequence[Plan]) -> list[np.ndarray | None]:
    """Per-plan ``[n]`` bool collision flags (``None`` entries: not known)."""
    if collided is None:
        return [None] * len(plans)
    if len(collided) != len(plans):
        raise ValueError(f"got {len(collided)} collision flag arrays for {len(plans)} plans")
    flags = [np.asarray(c, dtype=bool).reshape(-1) for c in collided]
    for c, plan in zip(flags, plans):
        if c.shape != (plan.n_samples,):
            raise ValueError(f"collision flags must have shape [{plan.n_samples}], got {c.shape}")
    return flags


TIME_MARK_S = 1.0  # s between the time marks on every trajectory
TIME_MAP = "viridis"  # the colour of a time mark is its time, the same for the robot and the people


def _time_norm(steps: int, dt: float) -> Normalize:
    return Normalize(0.0, max(steps * dt, dt))


WALL = "0.2"  # walls, polygons and occupied map cells: dark grey


def draw_static(ax, static) -> None:
    """Walls (thick lines), polygons (filled) and maps (occupied cells) of a
    :class:`~cobl.geometry.StaticGeometry` (``None``: nothing)."""
    if static is None:
        return
    from cobl.geometry import OccupancyGrid, Polygons, Segments

    for part in static.parts:
        if isinstance(part, Segments):
            for k, (a, b) in enumerate(part.ends):
                ax.plot([a[0], b[0]], [a[1], b[1]], color=WALL, lw=3.0, solid_capstyle="round", zorder=1,
                        label="wall" if k == 0 else None)
        elif isinstance(part, Polygons):
            for k, vertices in enumerate(part.vertices):
                ax.add_patch(MplPolygon(vertices, closed=True, color=WALL, alpha=0.6, zorder=1,
                                        label="furniture" if k == 0 else None))
        elif isinstance(part, OccupancyGrid):
            (x0, y0), (x1, y1) = part.bounds
            ax.imshow(np.where(part.occupied, 1.0, np.nan), origin="lower", extent=(x0, x1, y0, y1), cmap="Greys",
                      vmin=0.0, vmax=1.4, interpolation="nearest", zorder=0)


def _draw_time_marks(ax, trajectory: np.ndarray, dt: float, norm: Normalize) -> None:
    """Dots every :data:`TIME_MARK_S` on ``trajectory [2, T+1]`` m, coloured by their time."""
    every = max(1, int(round(TIME_MARK_S / dt)))
    steps = np.arange(0, trajectory.shape[1], every)
    steps = steps[np.all(np.isfinite(trajectory[:, steps]), axis=0)]
    ax.scatter(trajectory[0, steps], trajectory[1, steps], c=steps * dt, cmap=TIME_MAP, norm=norm, s=14,
               edgecolors="black", linewidths=0.3, zorder=4)


def _draw_obstacles(ax, obstacles: np.ndarray, radius, label: str = "pedestrian",
                    barrier_radius: float | None = None, dt: float | None = None, norm: Normalize | None = None) -> None:
    """``radius``: m, one for all, ``[Q]`` one per obstacle, or None (no circles)."""
    radii = None if radius is None else np.broadcast_to(np.asarray(radius, dtype=np.float64), (len(obstacles),))
    for q, trajectory in enumerate(obstacles):
        present = np.flatnonzero(np.all(np.isfinite(trajectory), axis=0))
        if present.size == 0:
            continue
        ax.plot(trajectory[0], trajectory[1], color=PEDESTRIAN, lw=2.0, alpha=0.5, zorder=2,
                label=label if q == 0 else None)
        first = trajectory[:, present[0]]
        if radii is not None:
            ax.add_patch(Circle(first, float(radii[q]), fill=False, color=PEDESTRIAN, lw=1.0, alpha=0.8, zorder=2))
        if barrier_radius is not None:
            ax.add_patch(Circle(first, barrier_radius, fill=False, color=PEDESTRIAN, lw=0.8, ls="--", alpha=0.6, zorder=2))
        ax.plot(*first, "o", color=PEDESTRIAN, ms=3, zorder=2)
        last = trajectory[:, present[-1]]
        if present.size > 1:  # an arrowhead at the end shows the direction of motion
            before = trajectory[:, present[-2]]
            ax.annotate("", last, before, arrowprops={"arrowstyle": "-|>", "color": PEDESTRIAN, "lw": 1.0}, zorder=2)
        if dt is not None:
            _draw_time_marks(ax, trajectory, dt, norm)


def _draw_samples(ax, states: np.ndarray, collided: np.ndarray, max_samples: int,
                  dt: float | None = None, norm: Normalize | None = None) -> None:
    """The robot samples (colliding ones red); time marks on the first one drawn on top."""
    order = np.argsort(collided, kind="stable")[::-1]  # colliding first, so they stay in view
    shown = order[:max_samples] if max_samples else order
    for i in shown[::-1]:
        ax.plot(states[i, 0], states[i, 1], color=COLLIDED if collided[i] else ROBOT, lw=1.2, alpha=0.7, zorder=3)
    if dt is not None and len(shown):
        _draw_time_marks(ax, states[shown[0]], dt, norm)


def _legend(fig, radius, barrier_radius: float | None, collided: bool, time_marks: bool,
            radius_name: str = "collision radius", static: bool = False) -> None:
    """One legend for the figure: what each colour, marker and circle means (``radius``: m, one,
    ``[Q]``, or None)."""
    handles = [Line2D([], [], color=ROBOT, lw=1.5, label="robot")]
    if static:
        handles.append(Line2D([], [], color=WALL, lw=3.0, label="walls, furniture, map"))
    if collided:
        handles.append(Line2D([], [], color=COLLIDED, lw=1.5, label="robot, collides"))
    handles.append(Line2D([], [], color=PEDESTRIAN, lw=2.0, alpha=0.5, label="person / obstacle"))
    if radius is not None:
        low, high = float(np.min(radius, initial=np.inf)), float(np.max(radius, initial=-np.inf))
        size = f"{low:g} m" if not low < high else f"{low:.2f}–{high:.2f} m"
        handles.append(Line2D([], [], color=PEDESTRIAN, lw=1.0, marker="o", ms=9, mfc="none", ls="none",
                              label=f"{radius_name} {size}"))
    if barrier_radius is not None:
        handles.append(Line2D([], [], color=PEDESTRIAN, lw=0.8, ls="--", label=f"barrier radius {barrier_radius:g} m"))
    handles += [Line2D([], [], color=START, marker="o", ls="none", label="start"),
                Line2D([], [], color=GOAL, marker="*", ms=10, ls="none", label="goal")]
    if time_marks:
        handles.append(Line2D([], [], color="grey", marker="o", ms=4, mec="black", mew=0.3, ls="none",
                              label=f"every {TIME_MARK_S:g} s (colour: time)"))
    fig.legend(handles=handles, loc="lower center", ncol=min(4, len(handles)), fontsize=7, frameon=False)


def _time_bar(fig, axes, norm: Normalize) -> None:
    bar = fig.colorbar(ScalarMappable(norm=norm, cmap=TIME_MAP), ax=axes, shrink=0.8, pad=0.02)
    bar.set_label("time [s]", fontsize=8)
    bar.ax.tick_params(labelsize=7)


def plot_trajectories(
    plans,
    scenario_or_obstacles: Scenario | np.ndarray,
    *,
    collided: Sequence[np.ndarray] | None = None,
    collision_radius: float | None = None,
    start: Sequence[float] | None = None,
    goal: Sequence[float] | None = None,
    max_samples: int = 100,
    panel_size: float = 3.6,
    title: str | None = None,
) -> Figure:
    """Fig. 3: one panel per planner with its robot trajectories on one scenario.

    Args:
        plans: a :class:`Plan`, a list of them, or ``{title: Plan}``.
        scenario_or_obstacles: the :class:`Scenario` (its true obstacles, radius, start and
            goal are used) or an obstacle array ``[Q, 2, T+1]`` m.
        collided: one ``[n]`` bool array per plan (in the order of ``plans``): the samples
            drawn red and counted in the panel title; ``None`` marks nothing.
        collision_radius: m, the radius of the circles drawn around the obstacles' first
            positions; overrides the scenario's.
        start, goal: ``[2]`` m markers, override the scenario's.
        max_samples: at most this many samples drawn per panel (colliding ones first).
    """
    barrier_radius, dt, static = None, None, None
    if isinstance(scenario_or_obstacles, Scenario):
        scenario = scenario_or_obstacles
        obstacles, static = scenario.obstacles, scenario.static
        radius = scenario.collision_radius if collision_radius is None else collision_radius
        barrier_radius, dt = scenario.barrier_radius, scenario.dt
        start = scenario.start if start is None else start
        goal = scenario.goal if goal is None else goal
    else:
        obstacles = np.asarray(scenario_or_obstacles, dtype=np.float64)
        radius = collision_radius
    named = _as_named_plans(plans)
    if not named:
        raise ValueError("plot_trajectories needs at least one plan")
    flags = _flags(collided, [plan for _, plan in named])
    norm = None if dt is None else _time_norm(named[0][1].states.shape[-1] - 1, dt)
    cols = min(3, len(named))
    rows = -(-len(named) // cols)
    fig = _new_figure(panel_size * cols + 0.8, panel_size * rows + 0.6)
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax in axes.flat[len(named):]:
        ax.set_visible(False)
    for ax, (name, plan), flag in zip(axes.flat, named, flags):
        hit = np.zeros(plan.n_samples, bool) if flag is None else flag
        draw_static(ax, static)
        _draw_obstacles(ax, obstacles, radius, label="obstacle", barrier_radius=barrier_radius, dt=dt, norm=norm)
        _draw_samples(ax, plan.states, hit, max_samples, dt, norm)
        if start is not None:
            ax.plot(*np.asarray(start), "o", color=START, ms=6, zorder=5)
        if goal is not None:
            ax.plot(*np.asarray(goal), "*", color=GOAL, ms=10, zorder=5)
        rate = "" if flag is None else f", {100.0 * hit.mean():.0f}% collide"
        ax.set_title(f"{name} (n={plan.n_samples}{rate})", fontsize=9)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, lw=0.3, alpha=0.5)
        ax.set_xlabel("x [m]", fontsize=8)
        ax.set_ylabel("y [m]", fontsize=8)
        ax.tick_params(labelsize=7)
    if title:
        fig.suptitle(title)
    fig.tight_layout(rect=(0, 0.1 / rows, 1, 1))
    if norm is not None:
        _time_bar(fig, axes.ravel().tolist(), norm)
    _legend(fig, radius, barrier_radius, any(f is not None and f.any() for f in flags), dt is not None,
            static=static is not None)
    return fig


def plot_episode(robot: np.ndarray, people: np.ndarray, start: Sequence[float], goal: Sequence[float], dt: float,
                 *, person_radius: float | None = None, title: str | None = None, size: float = 6.0,
                 static=None) -> Figure:
    """One closed-loop episode: the robot's executed path ``robot [2, N+1]`` m and the people's
    ``people [P, 2, N+1]`` m (NaN where absent), with time marks every :data:`TIME_MARK_S`
    coloured by time (the same colour is the same moment for the robot and the people, so who
    passed whom first can be read off) and ``person_radius`` circles at each person's first
    position; ``static``: the walls, polygons and maps (:func:`draw_static`)."""
    robot = np.asarray(robot, dtype=np.float64)
    people = np.asarray(people, dtype=np.float64).reshape(-1, 2, robot.shape[1])
    norm = _time_norm(robot.shape[1] - 1, dt)
    fig = _new_figure(size + 1.0, size + 0.6)
    ax = fig.add_subplot(1, 1, 1)
    draw_static(ax, static)
    _draw_obstacles(ax, people, person_radius, dt=dt, norm=norm)
    ax.plot(robot[0], robot[1], color=ROBOT, lw=1.8, zorder=3)
    _draw_time_marks(ax, robot, dt, norm)
    ax.plot(*np.asarray(start), "o", color=START, ms=7, zorder=5)
    ax.plot(*np.asarray(goal), "*", color=GOAL, ms=12, zorder=5)
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if title:
        ax.set_title(title, fontsize=10)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    _time_bar(fig, [ax], norm)
    _legend(fig, person_radius, None, False, True, radius_name="person radius", static=static is not None)
    return fig


def plot_scene(
    scenarios: Sequence[Scenario],
    plans: Sequence[Plan] | None = None,
    *,
    collided: Sequence[np.ndarray] | None = None,
    title: str | None = None,
    max_samples: int = 25,
    size: float = 6.0,
) -> Figure:
    """Fig. 4: the pedestrians' trajectories (purple, circles of the collision radius at their
    initial positions), the robot start (red dot), every scenario's goal (blue dots, labelled
    by index) and, optionally, robot trajectories (``plans[i]`` for ``scenarios[i]``; the
    samples flagged in ``collided[i]`` (``[n]`` bool) red). Obstacles are drawn from
    ``scenarios[0]`` (the ucy goals share them)."""
    if not scenarios:
        raise ValueError("plot_scene needs at least one scenario")
    if plans is not None and len(plans) != len(scenarios):
        raise ValueError(f"got {len(plans)} plans for {len(scenarios)} scenarios")
    fig = _new_figure(size, size)
    ax = fig.add_subplot(1, 1, 1)
    first = scenarios[0]
    draw_static(ax, first.static)
    _draw_obstacles(ax, first.obstacles, first.collision_radius)
    collided_total = 0
    samples_total = 0
    if plans is not None:
        flags = _flags(collided, plans)
        for plan, flag in zip(plans, flags):
            hit = np.zeros(plan.n_samples, bool) if flag is None else flag
            collided_total += int(hit.sum())
            samples_total += plan.n_samples
            _draw_samples(ax, plan.states, hit, max_samples)
    for k, scenario in enumerate(scenarios):
        ax.plot(*scenario.goal, "o", color=GOAL, ms=7, zorder=5)
        ax.annotate(str(scenario.metadata.get("goal_index", k)), scenario.goal, textcoords="offset points",
                    xytext=(4, 4), fontsize=8, color=GOAL)
    ax.plot(*first.start, "o", color=START, ms=8, zorder=6)
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    label = title or first.name.split("/")[0]
    if plans is not None:
        planner = plans[0].planner if plans else ""
        rate = "" if collided is None else f", {100.0 * collided_total / max(samples_total, 1):.1f}% collide"
        label = f"{label}: {planner} (n={samples_total}{rate})"
    ax.set_title(label, fontsize=10)
    fig.tight_layout()
    return fig
