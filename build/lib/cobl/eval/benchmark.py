"""Planners × scenarios -> metrics, tables, arrays and figures.

:func:`run_benchmark` calls each planner's ``plan_many`` ONCE on the whole suite (batched
planners rely on that), scores every plan with :func:`cobl.eval.metrics.episode_metrics`
against the TRUE obstacles, concatenates and aggregates. Deterministic planners plan one
sample per scenario; stochastic ones ``episodes`` samples per scenario (default
:data:`DEFAULT_EPISODES` of the suite: 50 single-agent, 25 per goal for ucy/knowledge,
1 for human).

:func:`save_benchmark` writes into ``out_dir``:

* ``results.json`` — ``{"suite", "seed", "hardware", "planners": {NAME: aggregate},
  "settings": {"episodes_per_scenario": {NAME: n}, "scenarios": [names], "wall_time_s": {NAME: s}}}``
  (plus ``"knowledge": LEVEL`` when the scenarios carry a knowledge level);
* ``table.md`` — the Table I layout (ours, with the paper's value in brackets when known);
* ``plans.npz`` — per planner ``NAME/controls [n, 2, T]``, ``NAME/states [n, 2, T+1]``,
  ``NAME/obstacles [n, Q, 2, T+1]`` (the true obstacles of each episode, NaN-padded to the
  largest Q of the suite), ``NAME/goals [n, 2]``, ``NAME/starts [n, 2]`` and
  ``NAME/scenario_index [n]``, episodes ordered scenario by scenario;
* figures: ``trajectories.png`` (Fig. 3 style, every planner on the first scenario) and, for
  suites whose scenarios share their obstacles (ucy, knowledge), ``scene_NAME.png``
  (Fig. 4 style, every goal) and ``scene.png`` (the scene alone).
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
from tqdm.auto import tqdm

from cobl.eval.metrics import aggregate, concat_metrics, episode_metrics
from cobl.eval.report import format_knowledge_table, format_table, paper_rows, PAPER_TABLE2
from cobl.planners.registry import make_planner
from cobl.types import Plan, Scenario

DEFAULT_EPISODES: dict[str, int] = {"single-agent": 50, "ucy": 25, "knowledge": 25, "human": 1, "crossing": 10, "crossing-dev": 10}
FALLBACK_EPISODES = 25  # suites not in DEFAULT_EPISODES (e.g. a user file)


@dataclass
class PlannerResult:
    """One planner's run: ``plans[i]`` is for ``scenarios[i]``; ``metrics`` are ``{key: [n]}``
    over every episode in scenario order; ``aggregate`` is their summary."""

    name: str
    n_samples: int
    plans: list[Plan]
    metrics: dict[str, np.ndarray]
    aggregate: dict
    wall_time_s: float


@dataclass
class BenchmarkResult:
    suite: str
    seed: int
    scenarios: list[Scenario]
    planners: dict[str, PlannerResult] = field(default_factory=dict)
    hardware: str = ""
    knowledge: str | None = None  # the knowledge level of the scenarios, when one was applied

    @property
    def aggregates(self) -> dict[str, dict]:
        return {name: r.aggregate for name, r in self.planners.items()}


def hardware_string() -> str:
    """``platform, CPU (cores)[, torch device]`` for results.json."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as handle:
            for line in handle:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    text = f"{platform.platform()}; {cpu}; {os.cpu_count()} cores; Python {platform.python_version()}"
    torch = sys.modules.get("torch")
    if torch is not None:
        text += f"; torch {torch.__version__}"
        if torch.cuda.is_available():
            text += f"; CUDA {torch.cuda.get_device_name(0)}"
    return text


def default_episodes(suite_name: str) -> int:
    return DEFAULT_EPISODES.get(suite_name, FALLBACK_EPISODES)


def _as_planner(planner):
    return make_planner(planner) if isinstance(planner, str) else planner


def run_benchmark(
    suite_name: str,
    scenarios: Sequence[Scenario],
    planners: Sequence,
    episodes: int | None = None,
    seed: int = 0,
    progress: bool = True,
) -> BenchmarkResult:
    """Run every planner on every scenario (see the module docstring).

    Args:
        suite_name: names the defaults and the paper rows (``single-agent``, ``ucy`` …).
        scenarios: the suite's scenarios.
        planners: registry names or planner objects.
        episodes: samples per scenario for stochastic planners (None: the suite default).
        seed: passed to ``plan_many``.
        progress: tqdm bars on stderr.
    """
    scenarios = list(scenarios)
    if not scenarios:
        raise ValueError(f"suite {suite_name!r} has no scenarios")
    if episodes is not None and episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    stochastic_n = default_episodes(suite_name) if episodes is None else int(episodes)
    objects = [_as_planner(p) for p in planners]
    names = [p.name for p in objects]
    if len(set(names)) != len(names):
        raise ValueError(f"planner names must be unique, got {names}")
    result = BenchmarkResult(
        suite=suite_name, seed=int(seed), scenarios=scenarios, knowledge=scenarios[0].metadata.get("knowledge"),
    )
    bar = tqdm(objects, desc=f"{suite_name}", unit="planner", disable=not progress, file=sys.stderr)
    for planner in bar:
        bar.set_postfix_str(planner.name)
        n = 1 if planner.deterministic else stochastic_n
        t0 = time.perf_counter()
        plans = planner.plan_many(scenarios, n, seed)
        wall = time.perf_counter() - t0
        if len(plans) != len(scenarios):
            raise RuntimeError(f"{planner.name}.plan_many returned {len(plans)} plans for {len(scenarios)} scenarios")
        per_scenario = [
            episode_metrics(plan, scenario)
            for plan, scenario in tqdm(
                list(zip(plans, scenarios)), desc=f"  metrics {planner.name}", unit="scenario",
                disable=not progress, leave=False, file=sys.stderr,
            )
        ]
        metrics = concat_metrics(per_scenario)
        result.planners[planner.name] = PlannerResult(
            name=planner.name, n_samples=n, plans=list(plans), metrics=metrics,
            aggregate=aggregate(metrics), wall_time_s=wall,
        )
    result.hardware = hardware_string()
    return result


def results_dict(result: BenchmarkResult) -> dict:
    """The ``results.json`` content."""
    out = {
        "suite": result.suite,
        "seed": result.seed,
        "hardware": result.hardware or hardware_string(),
        "planners": result.aggregates,
        "settings": {
            "episodes_per_scenario": {n: r.n_samples for n, r in result.planners.items()},
            "scenarios": [s.name for s in result.scenarios],
            "wall_time_s": {n: r.wall_time_s for n, r in result.planners.items()},
        },
    }
    if result.knowledge is not None:
        out["knowledge"] = result.knowledge
    return out


def plan_arrays(result: BenchmarkResult) -> dict[str, np.ndarray]:
    """The ``plans.npz`` arrays (see the module docstring)."""
    q_max = max(s.num_obstacles for s in result.scenarios)
    arrays: dict[str, np.ndarray] = {}
    for name, run in result.planners.items():
        controls, states, obstacles, goals, starts, index = [], [], [], [], [], []
        for i, (plan, scenario) in enumerate(zip(run.plans, result.scenarios)):
            n = plan.n_samples
            padded = np.full((q_max, 2, scenario.horizon + 1), np.nan)
            padded[: scenario.num_obstacles] = scenario.obstacles
            controls.append(plan.controls)
            states.append(plan.states)
            obstacles.append(np.broadcast_to(padded, (n,) + padded.shape))
            goals.append(np.broadcast_to(scenario.goal, (n, 2)))
            starts.append(np.broadcast_to(scenario.start, (n, 2)))
            index.append(np.full(n, i))
        arrays[f"{name}/controls"] = np.concatenate(controls)
        arrays[f"{name}/states"] = np.concatenate(states)
        arrays[f"{name}/obstacles"] = np.concatenate(obstacles)
        arrays[f"{name}/goals"] = np.concatenate(goals)
        arrays[f"{name}/starts"] = np.concatenate(starts)
        arrays[f"{name}/scenario_index"] = np.concatenate(index)
    return arrays


def _shared_obstacles(scenarios: Sequence[Scenario]) -> bool:
    first = scenarios[0].obstacles
    return len(scenarios) > 1 and all(
        s.obstacles.shape == first.shape and np.array_equal(s.obstacles, first, equal_nan=True) for s in scenarios
    )


def save_figures(result: BenchmarkResult, out_dir: str | Path) -> list[Path]:
    """Write the PNG figures of the module docstring; returns their paths."""
    from cobl.viz import plot_scene, plot_trajectories, save_figure

    out_dir = Path(out_dir)
    first = result.scenarios[0]
    paths = []
    plans = {name: run.plans[0] for name, run in result.planners.items()}
    if plans:
        fig = plot_trajectories(plans, first, title=first.name)
        paths.append(save_figure(fig, out_dir / "trajectories.png"))
    if _shared_obstacles(result.scenarios):
        paths.append(save_figure(plot_scene(result.scenarios), out_dir / "scene.png"))
        for name, run in result.planners.items():
            fig = plot_scene(result.scenarios, run.plans)
            paths.append(save_figure(fig, out_dir / f"scene_{name}.png"))
    return paths


def table_markdown(result: BenchmarkResult) -> str:
    paper = paper_rows(result.suite)
    level = f", knowledge {result.knowledge}" if result.knowledge else ""
    header = f"# {result.suite} (seed {result.seed}{level})\n\n"
    note = "Cells: ours (paper Table I)." if paper else "Cells: ours."
    return header + format_table(result.aggregates, paper) + f"\n{note} Collision in % of episodes; goal error in m; smoothness in m/s.\n"


def save_benchmark(result: BenchmarkResult, out_dir: str | Path, figures: bool = True) -> dict[str, Path]:
    """Write results.json, table.md, plans.npz and the figures into ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {"results": out_dir / "results.json", "table": out_dir / "table.md", "plans": out_dir / "plans.npz"}
    paths["results"].write_text(json.dumps(results_dict(result), indent=2) + "\n")
    paths["table"].write_text(table_markdown(result))
    np.savez_compressed(paths["plans"], **plan_arrays(result))
    if figures:
        for path in save_figures(result, out_dir):
            paths[path.stem] = path
    return paths


def save_knowledge_benchmark(results: dict[str, BenchmarkResult], out_dir: str | Path, figures: bool = True) -> dict[str, Path]:
    """The knowledge suite: one :func:`save_benchmark` folder per level under ``out_dir`` and a
    combined ``results.json`` (``{"suite": "knowledge", "seed", "hardware", "levels": {LEVEL:
    {"planners": {NAME: aggregate}}}}``) and ``table.md`` (Table II layout)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    for level, result in results.items():
        save_benchmark(result, out_dir / level, figures=figures)
    any_result = next(iter(results.values()))
    combined = {
        "suite": "knowledge",
        "seed": any_result.seed,
        "hardware": any_result.hardware or hardware_string(),
        "levels": {level: {"planners": r.aggregates} for level, r in results.items()},
    }
    paths = {"results": out_dir / "results.json", "table": out_dir / "table.md"}
    paths["results"].write_text(json.dumps(combined, indent=2) + "\n")
    paths["table"].write_text(knowledge_table_markdown(results))
    return paths


def knowledge_table_markdown(results: dict[str, BenchmarkResult]) -> str:
    by_level = {level: r.aggregates for level, r in results.items()}
    seed = next(iter(results.values())).seed
    return (
        f"# knowledge (seed {seed})\n\n"
        + format_knowledge_table(by_level, PAPER_TABLE2)
        + "\nCells: ours (paper Table II, CoBL only).\n"
    )
