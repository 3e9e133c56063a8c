"""Controllers × episodes -> results (``results.json``, ``table.md``, ``episodes.npz``).

Every controller runs the same scenes with the same seeds (see :mod:`cobl.sim.episode`).
``episodes.npz`` holds, for controller ``NAME`` and episode ``i``: ``NAME/i/robot [2, N+1]`` m,
``NAME/i/controls [2, N]`` m/s, ``NAME/i/people [P, 2, N+1]`` m (NaN where absent),
``NAME/i/start [2]``, ``NAME/i/goal [2]``, ``NAME/i/plans [R, 2, T+1]`` m (planned states of
every replan; ``[R, 2, 0]`` for per-tick policies), ``NAME/i/replan_ticks [R]`` and, for a
unicycle robot, ``NAME/i/heading [N+1]`` rad (``controls`` are then (v m/s, ω rad/s); a double
integrator's are accelerations m/s²).
"""

from __future__ import annotations

import csv
import io
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from cobl.output import strict_json_data, write_json, write_npz, write_text
from cobl.sim.config import SimConfig
from cobl.sim.episode import run_episode
from cobl.sim.metrics import episode_metrics, summarize
from cobl.sim.records import Episode

RESULT_FILES = ("results.json", "table.md", "episodes.npz", "episodes.csv")


@dataclass
class SimulationResult:
    scene: str
    humans: str
    seed: int
    config: SimConfig
    episodes: dict[str, list[Episode]] = field(default_factory=dict)
    settings: dict = field(default_factory=dict)
    walls: bool = False  # some scene has static geometry (the table then shows wall collisions)


def run_simulation(scene_label: str, scenes: list, controllers: list, humans: str, config: SimConfig,
                   seed: int = 0, progress: bool | None = None, record_first: bool = False) -> SimulationResult:
    """Run every controller on every scene (episode i = scene i).

    Args:
        progress: tqdm bar (None: only on a terminal, False: never).
        record_first: keep the predictions of each controller's first episode (for animations).
    """
    from tqdm import tqdm

    result = SimulationResult(scene_label, humans, seed, config, walls=any(s.static is not None for s in scenes))
    bar = tqdm(total=len(controllers) * len(scenes), desc="simulate", unit="episode",
               disable=None if progress is None else not progress)
    try:
        for controller in controllers:
            episodes = []
            for i, scene in enumerate(scenes):
                c = config.replace(record_predictions=True) if record_first and i == 0 else config
                bar.set_postfix_str(f"{controller.name} {scene.name}")
                episodes.append(run_episode(scene, controller, humans, c, seed=seed, index=i))
                bar.update()
            result.episodes[controller.name] = episodes
    finally:
        bar.close()
    return result


def results_json(result: SimulationResult) -> dict:
    from cobl.eval.benchmark import hardware_string

    return strict_json_data({
        "scene": result.scene,
        "humans": result.humans,
        "seed": result.seed,
        "hardware": hardware_string(),
        "config": asdict(result.config),
        "settings": result.settings,
        "walls": result.walls,
        "planners": {name: summarize(eps) for name, eps in result.episodes.items()},
    })


def _cell(stats: dict | None, digits: int = 2) -> str:
    if not stats or stats.get("mean") is None:
        return "–"
    if stats.get("std") is None:
        return f"{stats['mean']:.{digits}f}"
    return f"{stats['mean']:.{digits}f} ± {stats['std']:.{digits}f}"


TABLE_KEY = (
    "Key: rates in % of episodes (collision: with a person; wall collision: the robot's disc touched a wall, "
    "furniture or an occupied map cell; failure: a replan raised or returned NaN); time to goal and path of successful "
    "episodes; min dist: closest centre distance to anyone; intrusion: % of time within 1.2 m of someone; jerk: "
    "mean of the executed velocities' jerk; backtrack: the most the distance to the goal grew again after first "
    "coming within 1 m; replan: wall time per replan, median / 95th percentile; RTF: simulated / wall time.")


def table_markdown(results: dict) -> str:
    """One row per planner with the headline metrics of ``results`` (:func:`results_json`)."""
    walls = results.get("walls", False)
    header = ("| Planner | Success (%) | Collision (%) | " + ("Wall collision (%) | " if walls else "")
              + "Timeout (%) | Failure (%) | Time to goal (s) | Path (m) "
              "| Min dist (m) | Intrusion (%) | Jerk (m/s³) | Backtrack (m) | Replan p50 / p95 (s) | RTF |")
    lines = [header, "|" + "---|" * (14 if walls else 13)]
    for name, r in results["planners"].items():
        replan = r["replan_time_s"]
        timing = "–" if replan["p50"] is None else f"{replan['p50']:.4f} / {replan['p95']:.4f}"
        rtf = "–" if r["realtime_factor"] is None else f"{r['realtime_factor']:.1f}"
        backtrack = r["approach_backtrack"]["max"]
        wall = f"{r['wall_collision_rate']:.1f} | " if walls else ""
        lines.append(
            f"| {name} | {r['success_rate']:.1f} | {r['collision_rate']:.1f} | {wall}{r['timeout_rate']:.1f} "
            f"| {r['planner_failure_rate']:.1f} | {_cell(r['time_to_goal'], 1)} | {_cell(r['path_length'], 1)} "
            f"| {_cell(r['min_distance'])} | {_cell(r['intrusion'], 1)} | {_cell(r['jerk'], 1)} "
            f"| {'–' if backtrack is None else f'{backtrack:.3f}'} | {timing} | {rtf} |"
        )
    lines += ["", TABLE_KEY]
    overlaps = {name: r.get("appearance_overlaps", 0) for name, r in results["planners"].items()}
    if any(overlaps.values()):
        lines.append("")
        lines.append("Recorded people who appeared inside the collision distance (not counted as collisions): "
                     + ", ".join(f"{name} {n}" for name, n in overlaps.items()) + ".")
    return "\n".join(lines)


def episode_arrays(result: SimulationResult) -> dict[str, np.ndarray]:
    arrays = {}
    for name, episodes in result.episodes.items():
        for ep in episodes:
            key = f"{name}/{ep.index}"
            arrays[f"{key}/robot"] = ep.robot
            arrays[f"{key}/controls"] = ep.controls
            arrays[f"{key}/people"] = ep.people
            arrays[f"{key}/start"] = ep.start
            arrays[f"{key}/goal"] = ep.goal
            arrays[f"{key}/plans"] = ep.plans
            arrays[f"{key}/replan_ticks"] = ep.replan_ticks
            if ep.headings is not None:
                arrays[f"{key}/heading"] = ep.headings
            if ep.people_radii is not None:
                arrays[f"{key}/people_radii"] = ep.people_radii
    return arrays


def episodes_csv(result: SimulationResult) -> str:
    """One row per episode: ``planner`` and :func:`cobl.sim.metrics.episode_metrics` (floats
    to 6 significant digits, empty cells where a value is undefined)."""
    buffer = io.StringIO()
    writer = None
    for name, episodes in result.episodes.items():
        for ep in episodes:
            row = {"planner": name, **episode_metrics(ep)}
            if writer is None:
                writer = csv.DictWriter(buffer, fieldnames=list(row), lineterminator="\n")
                writer.writeheader()
            writer.writerow({k: "" if v is None else f"{v:.6g}" if isinstance(v, float) else v for k, v in row.items()})
    return buffer.getvalue()


def save_simulation(result: SimulationResult, folder: str | Path, animate: bool = False, record_bag: bool = False) -> list[str]:
    """Write the outputs into ``folder`` (a staging folder of :func:`cobl.output.staged_output`):
    ``results.json``, ``table.md``, ``episodes.npz``, ``episodes.csv``, a PNG of each planner's
    first episode, with ``animate`` its animation, and with ``record_bag`` every episode as a
    ROS 2 bag in ``bags/PLANNER/episode_I`` (:func:`cobl.ros2.bag.write_episode_bag`); returns
    the names written."""
    from cobl.viz import plot_episode, save_figure

    folder = Path(folder)
    results = results_json(result)
    write_json(folder / "results.json", results)
    write_text(folder / "table.md", table_markdown(results) + "\n")
    write_npz(folder / "episodes.npz", episode_arrays(result))
    write_text(folder / "episodes.csv", episodes_csv(result))
    names = list(RESULT_FILES)
    for planner, episodes in result.episodes.items():
        ep = episodes[0]
        title = f"{planner}, {ep.scene}: {ep.outcome.replace('_', ' ')} after {ep.duration_s:.1f} s"
        radii = ep.human_radius if ep.people_radii is None else ep.people_radii
        figure = plot_episode(ep.robot, ep.people, ep.start, ep.goal, ep.dt, person_radius=radii, title=title,
                              static=ep.static)
        names.append(save_figure(figure, folder / f"episode_{planner}.png").name)
    if animate:
        from cobl.sim.animate import animate_episode

        for planner, episodes in result.episodes.items():
            names.append(animate_episode(episodes[0], folder / f"episode_{planner}").name)
    if record_bag:
        from cobl.ros2.bag import write_episode_bag

        for planner, episodes in result.episodes.items():
            for ep in episodes:
                write_episode_bag(ep, folder / "bags" / planner / f"episode_{ep.index}")
        names.append("bags/")
    return names
