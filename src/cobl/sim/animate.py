"""Animations of one episode: the robot, the people with their radii, the current plan and the
prediction it was made on. MP4 when ``imageio-ffmpeg`` is installed, else an animated GIF
(matplotlib's PillowWriter)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cobl.sim.records import Episode

MAX_FRAMES = 200  # longer episodes are shown every k-th tick


def _ffmpeg() -> str | None:
    try:
        import imageio_ffmpeg
    except ImportError:
        return None
    try:
        return imageio_ffmpeg.get_ffmpeg_exe()
    except RuntimeError:
        return None


def animate_episode(ep: Episode, path: str | Path, fps: int | None = None, dpi: int = 72, fmt: str | None = None) -> Path:
    """Write ``path`` + ``.mp4`` (or ``.gif``) for ``ep``; returns the written path.

    ``fmt``: ``"gif"`` or ``"mp4"`` to force one (mp4 needs imageio-ffmpeg).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib import animation
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Circle

    from cobl.viz.plots import draw_static

    ffmpeg = _ffmpeg()
    fmt = fmt or ("mp4" if ffmpeg else "gif")
    if fmt == "mp4" and ffmpeg is None:
        raise RuntimeError("mp4 needs imageio-ffmpeg")
    path = Path(path).with_suffix(f".{fmt}")
    N = ep.ticks
    stride = max(1, int(np.ceil((N + 1) / MAX_FRAMES)))
    frames = list(range(0, N + 1, stride))
    if frames[-1] != N:
        frames.append(N)
    fps = fps or max(1, int(round(1.0 / (ep.dt * stride))))

    points = [ep.robot.T, ep.goal[None], ep.start[None]]
    people = ep.people
    if people.size:
        finite = np.transpose(people, (0, 2, 1)).reshape(-1, 2)
        points.append(finite[np.all(np.isfinite(finite), axis=1)])
    xy = np.concatenate(points)
    centre = (xy.min(axis=0) + xy.max(axis=0)) / 2
    half = float(np.max(xy.max(axis=0) - xy.min(axis=0))) / 2 + 1.0
    if half > 12.0:  # a replayed crowd spans the whole recording: frame the robot's surroundings
        lo, hi = ep.robot.min(axis=1), ep.robot.max(axis=1)
        centre = (lo + hi) / 2
        half = max(float(np.max(hi - lo)) / 2 + 3.0, 5.0)

    fig, ax = plt.subplots(figsize=(5, 5))
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    draw_static(ax, ep.static)
    ax.plot(*ep.goal, marker="*", color="tab:green", markersize=14, zorder=3, label="goal")
    trail, = ax.plot([], [], color="tab:blue", lw=1.5, label="robot path")
    plan_line, = ax.plot([], [], color="tab:orange", lw=1.2, ls="--", label="current plan")
    predictions = LineCollection([], colors="0.6", linewidths=0.8, linestyles=":", label="prediction")
    ax.add_collection(predictions)
    robot = Circle(tuple(ep.robot[:, 0]), ep.robot_radius, color="tab:blue", zorder=4)
    ax.add_patch(robot)
    nose, = ax.plot([], [], color="white", lw=2, zorder=5)  # a unicycle's heading
    radii = np.full(people.shape[0], ep.human_radius) if ep.people_radii is None else ep.people_radii
    circles = [Circle((0, 0), float(r), facecolor="tab:red", edgecolor="darkred", alpha=0.6, zorder=3) for r in radii]
    for c in circles:
        ax.add_patch(c)
    title = ax.set_title("")
    ax.legend(loc="upper right", fontsize=7)
    has_plans = ep.plans.ndim == 3 and ep.plans.shape[-1] > 0

    def draw(k: int):
        trail.set_data(ep.robot[0, : k + 1], ep.robot[1, : k + 1])
        robot.center = tuple(ep.robot[:, k])
        if ep.headings is not None:
            tip = ep.robot[:, k] + ep.robot_radius * np.array([np.cos(ep.headings[k]), np.sin(ep.headings[k])])
            nose.set_data([ep.robot[0, k], tip[0]], [ep.robot[1, k], tip[1]])
        for p, c in enumerate(circles):
            pos = people[p, :, k]
            visible = bool(np.all(np.isfinite(pos)))
            c.set_visible(visible)
            if visible:
                c.center = tuple(pos)
        r = int(np.searchsorted(ep.replan_ticks, k, side="right")) - 1
        if has_plans and r >= 0:
            plan_line.set_data(ep.plans[r, 0], ep.plans[r, 1])
        if ep.predictions is not None and 0 <= r < len(ep.predictions):
            predictions.set_segments([q.T for q in ep.predictions[r]])
        title.set_text(f"{ep.planner} · {ep.scene} · t = {k * ep.dt:4.1f} s (ends: {ep.outcome})")
        return [trail, robot, nose, plan_line, predictions, title, *circles]

    anim = animation.FuncAnimation(fig, draw, frames=frames, blit=False)
    try:
        if fmt == "mp4":
            matplotlib.rcParams["animation.ffmpeg_path"] = ffmpeg
            anim.save(str(path), writer=animation.FFMpegWriter(fps=fps), dpi=dpi)
        else:
            anim.save(str(path), writer=animation.PillowWriter(fps=fps), dpi=dpi)
    finally:
        plt.close(fig)
    return path
