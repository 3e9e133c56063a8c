"""Planners × scenarios -> metrics, tables, arrays and figures.

:func:`run_benchmark` calls each planner's ``plan_many`` ONCE on the whole suite (batched
planners rely on that; :func:`run_planner` is one such call), scores every plan with
:func:`cobl.eval.metrics.episode_metrics` against the TRUE obstacles, concatenates and
aggregates. Deterministic planners plan one sample per scenario; stochastic ones ``episodes``
samples per scenario (default: the suite's ``default_episodes`` in
:data:`cobl.scenarios.SUITE_REGISTRY`). A planner that returns invalid plans (NaN / inf) gets a
warning on the ``cobl`` logger; those episodes count as collisions (see
:mod:`cobl.eval.metrics`). :func:`run_benchmark_seeds` repeats the stochastic planners for
several seeds (deterministic ones run once and are reused).

:func:`save_benchmark` writes into ``out_dir``:

* ``results.json`` — ``{"suite", "seed", "hardware", "planners": {NAME: aggregate + counts},
  "settings": {"episodes_per_scenario": {NAME: n}, "scenarios": [names], "wall_time_s": {NAME: s}}}``
  (plus ``"knowledge": LEVEL`` when the scenarios carry a knowledge level), where counts are
  the planner's ``Plan.info`` totals (e.g. ``qp_infeasible_steps`` for the CBF-QP);
* ``table.md`` — the Table I layout plus the Invalid, path-ratio and turning columns (ours,
  with the paper's value in brackets when known);
* ``plans.npz`` — :func:`write_plans`;
* figures: ``trajectories.png`` (Fig. 3 style, every planner on the first scenario) and, for
  suites whose scenarios share their obstacles (ucy, knowledge), ``scene_NAME.png``
  (Fig. 4 style, every goal) and ``scene.png`` (the scene alone).

:func:`save_seed_runs` writes a run over several seeds: one such folder per seed
(``seed-S/``) and a combined ``results.json`` / ``table.md`` whose cells are mean ± std across
seeds (:func:`cobl.eval.metrics.across_seeds`).
"""

from __future__ import annotations

import logging
import os
import platform
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
from tqdm.auto import tqdm

from cobl.errors import ConfigError
from cobl.eval.metrics import across_seeds, aggregate, concat_metrics, episode_metrics
from cobl.output import write_json, write_npz, write_text
from cobl.eval.report import PAPER_TABLE2, format_knowledge_table, format_table, paper_rows
from cobl.planners.base import plan_many_with_progress
from cobl.planners.registry import make_planner
from cobl.scenarios import SUITE_REGISTRY
from cobl.types import Plan, Scenario

FALLBACK_EPISODES = 25  # suites that are not registered (e.g. a user's list of scenarios)

log = logging.getLogger(__name__)


@dataclass
class PlannerResult:
    """One planner's run: ``plans[i]`` is for ``scenarios[i]``; ``metrics`` are ``{key: [n]}``
    over every episode in scenario order; ``aggregate`` is their summary; ``counts`` the sums
    of the plans' ``info``."""

    name: str
    n_samples: int
    plans: list[Plan]
    metrics: dict[str, np.ndarray]
    aggregate: dict
    wall_time_s: float
    counts: dict[str, int] = field(default_factory=dict)

    def split_metrics(self) -> list[dict[str, np.ndarray]]:
        """Per scenario, the ``{key: [n]}`` metrics of its plan."""
        edges = np.cumsum([0] + [p.n_samples for p in self.plans])
        return [{k: v[a:b] for k, v in self.metrics.items()} for a, b in zip(edges[:-1], edges[1:])]

    def collided(self) -> list[np.ndarray]:
        """Per scenario, the ``[n]`` collision flags of its plan (for the figures)."""
        return [m["collision"] for m in self.split_metrics()]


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


def progress_bar(iterable=None, *, progress: bool | None, **options):
    """A tqdm bar on stderr: ``progress`` True shows it, False hides it, None shows it only
    when stderr is a terminal."""
    return tqdm(iterable, disable=None if progress is None else not progress, file=sys.stderr, **options)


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
    spec = SUITE_REGISTRY.get(suite_name)
    return FALLBACK_EPISODES if spec is None else spec.default_episodes


def _as_planner(planner):
    return make_planner(planner) if isinstance(planner, str) else planner


def run_planner(planner, scenarios: Sequence[Scenario], n_samples: int, seed: int = 0,
                progress: bool | None = None) -> PlannerResult:
    """One ``plan_many(scenarios, n_samples, seed)`` call, scored (see the module docstring),
    with a progress bar over its samples."""
    scenarios = list(scenarios)
    log.info("%s: %d scenario(s) x %d sample(s), seed %d", planner.name, len(scenarios), n_samples, seed)
    with progress_bar(total=n_samples * len(scenarios), desc=planner.name, unit="plan", leave=False,
                      progress=progress) as bar:
        t0 = time.perf_counter()
        plans = plan_many_with_progress(planner, scenarios, n_samples, seed, bar.update)
        wall = time.perf_counter() - t0
    if len(plans) != len(scenarios):
        raise RuntimeError(f"{planner.name}.plan_many returned {len(plans)} plans for {len(scenarios)} scenarios")
    metrics = concat_metrics([episode_metrics(plan, scenario) for plan, scenario in zip(plans, scenarios)])
    counts: dict[str, int] = {}
    for plan in plans:
        for key, value in plan.info.items():
            counts[key] = counts.get(key, 0) + int(value)
    summary = aggregate(metrics)
    if summary["invalid"]:
        log.warning("%s: %d of %d plans are invalid (NaN or inf controls or states); they count as collisions",
                    planner.name, summary["invalid"], summary["episodes"])
    return PlannerResult(name=planner.name, n_samples=n_samples, plans=list(plans), metrics=metrics,
                         aggregate=summary, wall_time_s=wall, counts=counts)


def run_benchmark(
    suite_name: str,
    scenarios: Sequence[Scenario],
    planners: Sequence,
    episodes: int | None = None,
    seed: int = 0,
    progress: bool | None = None,
    reuse: Mapping[str, PlannerResult] | None = None,
) -> BenchmarkResult:
    """Run every planner on every scenario (see the module docstring).

    Args:
        suite_name: names the defaults and the paper rows (``single-agent``, ``ucy`` …).
        scenarios: the suite's scenarios.
        planners: registry names or planner objects.
        episodes: samples per scenario for stochastic planners (None: the suite default).
        seed: passed to ``plan_many``.
        progress: tqdm bars on stderr (True / False; None: only on a terminal).
        reuse: ``{name: PlannerResult}`` of planners not to run again (taken as they are).

    Raises:
        ConfigError: no scenarios, ``episodes`` < 1, or two planners with one name.
    """
    scenarios = list(scenarios)
    if not scenarios:
        raise ConfigError(f"suite {suite_name!r} has no scenarios")
    if episodes is not None and episodes < 1:
        raise ConfigError(f"episodes must be >= 1, got {episodes}")
    stochastic_n = default_episodes(suite_name) if episodes is None else int(episodes)
    objects = [_as_planner(p) for p in planners]
    names = [p.name for p in objects]
    if len(set(names)) != len(names):
        raise ConfigError(f"planner names must be unique, got {names}")
    result = BenchmarkResult(
        suite=suite_name, seed=int(seed), scenarios=scenarios, knowledge=scenarios[0].metadata.get("knowledge"),
    )
    reuse = reuse or {}
    for planner in progress_bar(objects, desc=suite_name, unit="planner", leave=False, progress=progress):
        if planner.name in reuse:
            result.planners[planner.name] = reuse[planner.name]
            continue
        n = 1 if planner.deterministic else stochastic_n
        result.planners[planner.name] = run_planner(planner, scenarios, n, seed, progress)
    result.hardware = hardware_string()
    return result


def run_benchmark_seeds(suite_name: str, scenarios: Sequence[Scenario], planners: Sequence, episodes: int | None,
                        seeds: Sequence[int], progress: bool | None = None) -> dict[int, BenchmarkResult]:
    """:func:`run_benchmark` once per seed; deterministic planners run for the first seed only
    and their result is reused for the others."""
    objects = [_as_planner(p) for p in planners]
    deterministic = {p.name for p in objects if p.deterministic}
    results: dict[int, BenchmarkResult] = {}
    for seed in seeds:
        first = next(iter(results.values()), None)
        reuse = {} if first is None else {n: r for n, r in first.planners.items() if n in deterministic}
        results[int(seed)] = run_benchmark(suite_name, scenarios, objects, episodes, seed, progress, reuse)
    return results


def planner_entries(result: BenchmarkResult) -> dict[str, dict]:
    """``{NAME: aggregate + counts}`` as written into ``results.json``."""
    return {name: {**r.aggregate, **r.counts} for name, r in result.planners.items()}


def results_dict(result: BenchmarkResult) -> dict:
    """The ``results.json`` content."""
    out = {
        "suite": result.suite,
        "seed": result.seed,
        "hardware": result.hardware or hardware_string(),
        "planners": planner_entries(result),
        "settings": {
            "episodes_per_scenario": {n: r.n_samples for n, r in result.planners.items()},
            "scenarios": [s.name for s in result.scenarios],
            "wall_time_s": {n: r.wall_time_s for n, r in result.planners.items()},
        },
    }
    if result.knowledge is not None:
        out["knowledge"] = result.knowledge
    return out


def summarise_seeds(by_seed: Mapping[int, BenchmarkResult]) -> dict[str, dict]:
    """``{NAME: {"seeds": [...], **across_seeds(...), **summed counts}}`` for the planners of a
    run over several seeds; a planner reused across seeds (deterministic) counts once."""
    out: dict[str, dict] = {}
    names = list(dict.fromkeys(n for r in by_seed.values() for n in r.planners))
    for name in names:
        runs: dict[int, PlannerResult] = {}
        for seed, result in by_seed.items():
            run = result.planners.get(name)
            if run is not None and all(run is not other for other in runs.values()):
                runs[seed] = run
        counts: dict[str, int] = {}
        for run in runs.values():
            for key, value in run.counts.items():
                counts[key] = counts.get(key, 0) + value
        out[name] = {"seeds": list(runs), **across_seeds([r.aggregate for r in runs.values()]), **counts}
    return out


def write_plans(path: str | Path, result: BenchmarkResult) -> Path:
    """``plans.npz``, per planner: ``NAME/controls [n, 2, T]`` m/s, ``NAME/states [n, 2, T+1]`` m,
    ``NAME/obstacles [n, Q, 2, T+1]`` m (the true obstacles of each episode, NaN-padded to the
    largest Q of the suite), ``NAME/goals [n, 2]``, ``NAME/starts [n, 2]`` m,
    ``NAME/scenario_index [n]`` (into the suite's scenarios) and ``NAME/plan_time_s [n]`` s;
    episodes ordered scenario by scenario."""
    return write_npz(path, plan_arrays(result))


def plan_arrays(result: BenchmarkResult) -> dict[str, np.ndarray]:
    """The arrays of :func:`write_plans`."""
    q_max = max(s.num_obstacles for s in result.scenarios)
    arrays: dict[str, np.ndarray] = {}
    for name, run in result.planners.items():
        parts: dict[str, list[np.ndarray]] = {k: [] for k in ("controls", "states", "obstacles", "goals", "starts", "scenario_index", "plan_time_s")}
        for i, (plan, scenario) in enumerate(zip(run.plans, result.scenarios)):
            n = plan.n_samples
            padded = np.full((q_max, 2, scenario.horizon + 1), np.nan)
            padded[: scenario.num_obstacles] = scenario.obstacles
            parts["controls"].append(plan.controls)
            parts["states"].append(plan.states)
            parts["obstacles"].append(np.broadcast_to(padded, (n,) + padded.shape))
            parts["goals"].append(np.broadcast_to(scenario.goal, (n, 2)))
            parts["starts"].append(np.broadcast_to(scenario.start, (n, 2)))
            parts["scenario_index"].append(np.full(n, i))
            parts["plan_time_s"].append(plan.plan_time_s)
        for key, values in parts.items():
            arrays[f"{name}/{key}"] = np.concatenate(values)
    return arrays


def read_plans(path: str | Path, n_scenarios: int) -> dict[str, list[Plan]]:
    """The plans written by :func:`write_plans`: ``{NAME: [Plan of scenario i]}`` (``info`` is
    not stored)."""
    with np.load(path) as data:
        arrays = {key: data[key] for key in data.files}
    names = list(dict.fromkeys(key.rsplit("/", 1)[0] for key in arrays))
    plans = {}
    for name in names:
        index = arrays[f"{name}/scenario_index"]
        plans[name] = [
            Plan(name, arrays[f"{name}/controls"][index == i], arrays[f"{name}/states"][index == i],
                 arrays[f"{name}/plan_time_s"][index == i])
            for i in range(n_scenarios)
        ]
    return plans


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
    if result.planners:
        plans = {name: run.plans[0] for name, run in result.planners.items()}
        collided = [run.collided()[0] for run in result.planners.values()]
        fig = plot_trajectories(plans, first, collided=collided, title=first.name)
        paths.append(save_figure(fig, out_dir / "trajectories.png"))
    if _shared_obstacles(result.scenarios):
        paths.append(save_figure(plot_scene(result.scenarios), out_dir / "scene.png"))
        for name, run in result.planners.items():
            fig = plot_scene(result.scenarios, run.plans, collided=run.collided())
            paths.append(save_figure(fig, out_dir / f"scene_{name}.png"))
    return paths


_TABLE_NOTE = ("Collision and Invalid in % of episodes (invalid plans count as collisions); goal error in m; "
               "smoothness in m/s; path ratio = path length / start-goal distance; turning = total heading change.")


def table_markdown(result: BenchmarkResult) -> str:
    paper = paper_rows(result.suite)
    level = f", knowledge {result.knowledge}" if result.knowledge else ""
    header = f"# {result.suite} (seed {result.seed}{level})\n\n"
    note = "Cells: ours (paper Table I)." if paper else "Cells: ours."
    return header + format_table(result.aggregates, paper) + f"\n{note} {_TABLE_NOTE}\n"


def save_benchmark(result: BenchmarkResult, out_dir: str | Path, figures: bool = True) -> dict[str, Path]:
    """Write results.json, table.md, plans.npz and the figures into ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {
        "results": write_json(out_dir / "results.json", results_dict(result)),
        "table": write_text(out_dir / "table.md", table_markdown(result)),
        "plans": write_plans(out_dir / "plans.npz", result),
    }
    if figures:
        for path in save_figures(result, out_dir):
            paths[path.stem] = path
    return paths


def save_knowledge_benchmark(results: dict[str, BenchmarkResult], out_dir: str | Path, figures: bool = True) -> dict[str, Path]:
    """The knowledge suite: one :func:`save_benchmark` folder per level under ``out_dir`` and a
    combined ``results.json`` (``{"suite": "knowledge", "seed", "hardware", "levels": {LEVEL:
    {"planners": {NAME: aggregate + counts}}}}``) and ``table.md`` (Table II layout)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    for level, result in results.items():
        save_benchmark(result, out_dir / level, figures=figures)
    any_result = next(iter(results.values()))
    combined = {
        "suite": "knowledge",
        "seed": any_result.seed,
        "hardware": any_result.hardware or hardware_string(),
        "levels": {level: {"planners": planner_entries(r)} for level, r in results.items()},
    }
    return {
        "results": write_json(out_dir / "results.json", combined),
        "table": write_text(out_dir / "table.md", knowledge_table_markdown({k: r.aggregates for k, r in results.items()},
                                                                           f"seed {any_result.seed}")),
    }


def knowledge_table_markdown(by_level: Mapping[str, Mapping[str, dict]], label: str) -> str:
    """Table II of ``{level: {planner: aggregate (or summary over seeds)}}``; ``label`` names
    the seed(s) in the title."""
    return (
        f"# knowledge ({label})\n\n"
        + format_knowledge_table(by_level, PAPER_TABLE2)
        + "\nCells: ours (paper Table II, CoBL only). FullTraj: the people's whole future is known; FourSec / TwoSec: "
        "the first 4 s / 2 s, then extrapolated at constant velocity; InitTraj: only the current position and velocity. "
        "Collision and Invalid in % of episodes; goal error in m; smoothness in m/s.\n"
    )


def save_seed_runs(by_seed: Mapping[int, BenchmarkResult | Mapping[str, BenchmarkResult]], out_dir: str | Path,
                   figures: bool = True) -> dict[str, Path]:
    """A run over several seeds (``{seed: result}``, or ``{seed: {level: result}}`` for the
    knowledge suite): each seed's folder ``out_dir/seed-S`` (as :func:`save_benchmark` /
    :func:`save_knowledge_benchmark`), and a combined ``results.json``::

        {"suite", "seeds": [...], "hardware",
         "planners": {NAME: {"seeds": [...], "episodes", "invalid",
                             KEY: {"mean", "std", "per_seed": [...]}, ..., counts}},
         "settings": {"episodes_per_scenario": {NAME: n}, "scenarios": [names]}}

    (the knowledge suite has ``"levels": {LEVEL: {"planners": ...}}`` instead of
    ``"planners"``) and ``table.md`` whose cells are mean ± std across seeds."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    seeds = list(by_seed)
    for seed, result in by_seed.items():
        if isinstance(result, BenchmarkResult):
            save_benchmark(result, out_dir / f"seed-{seed}", figures=figures)
        else:
            save_knowledge_benchmark(dict(result), out_dir / f"seed-{seed}", figures=figures)
    first = by_seed[seeds[0]]
    label = ",".join(str(s) for s in seeds)
    if isinstance(first, BenchmarkResult):
        planners = summarise_seeds(by_seed)
        combined = {"suite": first.suite, "seeds": seeds, "hardware": first.hardware or hardware_string(),
                    "planners": planners,
                    "settings": {"episodes_per_scenario": {n: r.n_samples for n, r in first.planners.items()},
                                 "scenarios": [s.name for s in first.scenarios]}}
        paper = paper_rows(first.suite)
        note = "Cells: ours, mean ± std across seeds" + (" (paper Table I)." if paper else ".")
        table = f"# {first.suite} (seeds {label})\n\n" + format_table(planners, paper) + f"\n{note} {_TABLE_NOTE}\n"
    else:
        levels = {level: summarise_seeds({s: by_seed[s][level] for s in seeds}) for level in first}
        combined = {"suite": "knowledge", "seeds": seeds, "hardware": next(iter(first.values())).hardware or hardware_string(),
                    "levels": {level: {"planners": p} for level, p in levels.items()}}
        table = knowledge_table_markdown(levels, f"seeds {label}; mean ± std across seeds")
    return {"results": write_json(out_dir / "results.json", combined), "table": write_text(out_dir / "table.md", table)}
