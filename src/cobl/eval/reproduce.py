"""``cobl reproduce``: every row and column of the paper's Table I and Table II, beside the paper.

Runs (episodes per stochastic planner; deterministic planners plan once per scenario):

* Table I, single-agent: CoBL, CoB, dCoBL, DCoL, CBF-QP, VO, Diffuser (50 samples; CoBL⁻ is
  "--" in the paper and not run there), and ours beyond the paper: ``cobl-select``, CoBL
  returning the safest (then least deviating: goal error + extra path length) of 4 samples;
* Table I, multi-agent (``ucy``, full knowledge, 8 goals × 25 = 200): the same plus CoBL⁻, and the
  Human row from the ``human`` suite (200 recorded pedestrians);
* Table II: CoBL and ``cobl-select`` under the four knowledge levels (200 episodes each).

Output folder ``out_dir``:

* one benchmark folder per suite (``single-agent``, ``ucy``, ``human``, ``knowledge/LEVEL``:
  :func:`cobl.eval.benchmark.save_benchmark`, or :func:`~cobl.eval.benchmark.save_seed_runs`
  for several seeds), each written atomically as soon as the suite is done, with a
  ``settings.json`` (``{"seeds", "quick", "planners", "checkpoint", "episodes", "device",
  "precision"}``);
* at the end ``table1.md``, ``table2.md`` (cells "ours (paper)", mean ± std across seeds for
  several seeds), ``fig3.png`` (single-agent, one panel per planner), ``fig4.png`` (the UCY
  scene with CoBL's trajectories to all eight goals) and ``results.json`` (``{"quick", "seed"
  or "seeds", "hardware", "wall_time_s", "suites": {NAME: <the suite's results.json>},
  "not_run", "resumed", "settings"}``), written last.

Resuming: a suite whose folder is complete and whose ``settings.json`` equals the current
settings is not run again (it is listed under ``resumed``), so an interrupted run continues
where it stopped; a suite with other settings is recomputed and replaced. The summary files
are removed at the start and rewritten at the end, so they never describe a mixture.

The paper's guided planners (CoBL and its ablations, CoBL⁻, the 1.07 M model) run with their plans
not held to the robot's speed limit (:data:`PAPER_LIMITS`), as the paper's Algorithm 1 runs;
``cobl-select`` keeps the library's defaults, which hold every plan to the limit.

``quick`` runs 4 single-agent samples and 2 per goal, for tests. ``planners`` restricts the
rows; ``checkpoint`` replaces the shipped CoBL model for the planners that sample from it
(:data:`~cobl.planners.registry.MAIN_MODEL_PLANNERS`: cobl, cob, dcobl, dcol); CoBL⁻ and
Diffuser keep their own models. A diffusion planner whose checkpoint is not shipped is listed
under ``not_run`` (and below the table) with the command that trains it.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from cobl.data.paths import resolve_data_dir
from cobl.errors import ConfigError
from cobl.eval.benchmark import (
    hardware_string, progress_bar, read_plans, run_benchmark, run_benchmark_seeds, save_benchmark, save_seed_runs,
)
from cobl.eval.metrics import episode_metrics
from cobl.output import MARKER, output_folder, staged_output, write_json, write_text
from cobl.eval.report import PAPER_TABLE1, PAPER_TABLE2, PAPER_KEYS, display_name, format_knowledge_table, ours_cell, paper_cell
from cobl.devices import autocast_dtype, resolve_device
from cobl.planners.registry import DIFFUSION_PLANNERS, GUIDED_PLANNERS, MAIN_MODEL_PLANNERS, PLANNERS, make_planner
from cobl.scenarios import LEVELS, get_suite
from cobl.types import Scenario

SINGLE_AGENT_PLANNERS = ("cobl", "cob", "dcobl", "dcol", "cbf-qp", "vo", "diffuser", "cobl-select")
MULTI_AGENT_PLANNERS = ("cobl", "cob", "dcobl", "dcol", "cobl-1m", "cobl-minus", "cbf-qp", "vo", "diffuser", "cobl-select")
# The paper's planners run as the paper runs them, their plans not held to the robot's speed limit
# (its Algorithm 1 has none); ours (cobl-select) keeps the library's default, the limit held.
PAPER_LIMITS = {"speed_limit": False, "limit_steps": False}
PAPER_GUIDED_PLANNERS = tuple(n for n in GUIDED_PLANNERS if n != "cobl-select")
TABLE2_PLANNERS = ("cobl", "cobl-select")  # the paper's row, then ours choosing among 4 samples
FIGURE4_PLANNER = "cobl"
REPRODUCE_PLANNERS = tuple(dict.fromkeys(MULTI_AGENT_PLANNERS + SINGLE_AGENT_PLANNERS + ("human",)))
FULL_EPISODES = {"single-agent": 50, "ucy": 25}
QUICK_EPISODES = {"single-agent": 4, "ucy": 2}
KEYS = ("collision_rate", "invalid_rate", "goal_error", "smoothness")
SUMMARY_FILES = ("results.json", "table1.md", "table2.md", "fig3.png", "fig4.png")
SETTINGS = "settings.json"


@dataclass(frozen=True)
class _Suite:
    name: str  # folder under out_dir
    suite: str  # benchmark suite name
    planners: tuple[str, ...]
    episodes_key: str | None  # key into FULL/QUICK_EPISODES; None: 1 episode
    knowledge: str = "full"
    needs_data: bool = True


SUITES_RUN: tuple[_Suite, ...] = (
    _Suite("single-agent", "single-agent", SINGLE_AGENT_PLANNERS, "single-agent", needs_data=False),
    _Suite("ucy", "ucy", MULTI_AGENT_PLANNERS, "ucy"),
    _Suite("human", "human", ("human",), None),
) + tuple(_Suite(f"knowledge/{level}", "knowledge", TABLE2_PLANNERS, "ucy", knowledge=level) for level in LEVELS)


def table1_markdown(single: dict, multi: dict) -> str:
    """Table I layout: Method | single-agent (Coll., Invalid, Goal, Smooth) | multi-agent (...)."""
    names = list(dict.fromkeys([*single, *multi]))
    headers = ("Collision (%)", "Invalid (%)", "Goal error (m)", "Smoothness")
    lines = [
        "| Method | " + " | ".join(f"{group}: {h}" for group in ("Single", "Multi") for h in headers) + " |",
        "|---" * (1 + 2 * len(headers)) + "|",
    ]
    for name in names:
        cells = [display_name(name)]
        for results, paper in ((single, PAPER_TABLE1["single-agent"]), (multi, PAPER_TABLE1["ucy"])):
            for key in KEYS:
                ours = ours_cell(results[name], key) if name in results else "–"
                cells.append(f"{ours} ({paper_cell(paper.get(name), key)})" if key in PAPER_KEYS else ours)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _complete(folder: Path, settings: dict) -> bool:
    """The suite folder was written completely (marker) with these settings."""
    path = folder / SETTINGS
    if not ((folder / MARKER).is_file() and path.is_file() and (folder / "results.json").is_file()):
        return False
    try:
        return json.loads(path.read_text()) == settings
    except ValueError:
        return False


def _suite_plans(folder: Path, seeds: Sequence[int], scenarios: list[Scenario]) -> dict:
    """The plans of a suite folder (the first seed's for several seeds)."""
    base = folder if len(seeds) == 1 else folder / f"seed-{seeds[0]}"
    return read_plans(base / "plans.npz", len(scenarios))


def _figures(out: Path, single: dict | None, single_scenarios, multi: dict | None, multi_scenarios) -> None:
    from cobl.viz import plot_scene, plot_trajectories, save_figure

    if single:
        first = single_scenarios[0]
        plans = {name: p[0] for name, p in single.items()}
        collided = [episode_metrics(p, first)["collision"] for p in plans.values()]
        save_figure(plot_trajectories(plans, first, collided=collided, title="single-agent"), out / "fig3.png")
    if multi:
        name = FIGURE4_PLANNER if FIGURE4_PLANNER in multi else next(iter(multi))
        plans = multi[name]
        collided = [episode_metrics(p, s)["collision"] for p, s in zip(plans, multi_scenarios)]
        save_figure(plot_scene(multi_scenarios, plans, collided=collided), out / "fig4.png")


def reproduce(out_dir: str | Path, data_dir=None, quick: bool = False, seeds: Sequence[int] = (0,),
              progress: bool | None = None, planners: Sequence[str] | None = None,
              checkpoint: str | Path | None = None, device: str = "cpu", precision: str = "fp32") -> dict:
    """Run everything (module docstring) into ``out_dir``; returns the ``results.json`` content.

    Raises:
        OutputError: ``out_dir`` cannot be written, or is a folder cobl did not write.
        ConfigError: a name in ``planners`` that reproduce does not run.
        DataNotFoundError: the ETH/UCY data is missing (checked before any work).
    """
    seeds = [int(s) for s in seeds]
    selected = list(REPRODUCE_PLANNERS if planners is None else planners)
    unknown = [n for n in selected if n not in REPRODUCE_PLANNERS]
    if unknown:
        raise ConfigError(f"--planners: reproduce runs {', '.join(REPRODUCE_PLANNERS)}; got {', '.join(unknown)}")
    autocast_dtype(precision, resolve_device(device))  # a bad device or precision fails before any work
    runs = [s for s in SUITES_RUN if any(n in selected for n in s.planners)]
    with output_folder(out_dir, "reproduce") as out:
        if any(s.needs_data for s in runs):
            resolve_data_dir(data_dir)
        return _reproduce_into(out, runs, selected, data_dir, quick, seeds, progress, checkpoint, device, precision)


def _reproduce_into(out: Path, runs: list, selected: list[str], data_dir, quick: bool, seeds: list[int], progress,
                    checkpoint, device: str, precision: str) -> dict:
    """:func:`reproduce` in the opened folder ``out``."""
    for name in SUMMARY_FILES:
        (out / name).unlink(missing_ok=True)
    episodes = QUICK_EPISODES if quick else FULL_EPISODES
    options = {n: {"checkpoint": checkpoint} for n in MAIN_MODEL_PLANNERS} if checkpoint is not None else {}
    for n in PAPER_GUIDED_PLANNERS:  # the paper's algorithm: plans not held to a speed limit
        options.setdefault(n, {})["guidance"] = {**PLANNERS[n][2].get("guidance", {}), **PAPER_LIMITS}
    if (device, precision) != ("cpu", "fp32"):
        for n in DIFFUSION_PLANNERS:
            options.setdefault(n, {}).update(device=device, precision=precision)
    built: dict[str, object] = {}
    missing: dict[str, str] = {}

    def build(names) -> list:
        """The planners of ``names`` that can be built; a diffusion planner whose checkpoint is
        not shipped (and not given) is recorded in ``missing`` with the reason, not run."""
        for n in names:
            if n not in built and n not in missing:
                try:
                    built[n] = make_planner(n, **options.get(n, {}))
                except FileNotFoundError as error:
                    missing[n] = str(error)
        return [built[n] for n in names if n in built]

    t0 = time.perf_counter()
    suites: dict[str, dict] = {}
    scenarios: dict[str, list[Scenario]] = {}
    resumed = []
    for spec in progress_bar(runs, desc="reproduce", unit="suite", progress=progress):
        objects = build([n for n in spec.planners if n in selected])
        if not objects:
            continue
        n = 1 if spec.episodes_key is None else episodes[spec.episodes_key]
        settings = {"seeds": seeds, "quick": quick, "planners": [p.name for p in objects],
                    "checkpoint": None if checkpoint is None else str(Path(checkpoint).absolute()), "episodes": n,
                    "device": device, "precision": precision}
        folder = out / spec.name
        scenarios[spec.name] = get_suite(spec.suite, data_dir, knowledge=spec.knowledge)
        if _complete(folder, settings):
            resumed.append(spec.name)
        else:
            with staged_output(folder, "reproduce", final=False) as tmp:
                if len(seeds) == 1:
                    result = run_benchmark(spec.suite, scenarios[spec.name], objects, n, seeds[0], progress)
                    save_benchmark(result, tmp, figures=False)
                else:
                    by_seed = run_benchmark_seeds(spec.suite, scenarios[spec.name], objects, n, seeds, progress)
                    save_seed_runs(by_seed, tmp, figures=False)
                write_json(tmp / SETTINGS, settings)
        suites[spec.name] = json.loads((folder / "results.json").read_text())
    wall = time.perf_counter() - t0

    label = (f"seed {seeds[0]}" if len(seeds) == 1 else f"seeds {','.join(map(str, seeds))}, mean ± std across seeds") + (", quick" if quick else "")
    rows = {name: r["planners"] for name, r in suites.items()}
    multi_rows = {**rows.get("ucy", {}), **rows.get("human", {})}
    not_run = "".join(f"\nNot run: {n}: {reason}\n" for n, reason in missing.items())
    write_text(out / "table1.md",
               f"# Table I ({label})\n\n" + table1_markdown(rows.get("single-agent", {}), multi_rows)
               + "\nCells: ours (paper). Multi-agent = the ucy suite at full knowledge; Human = the human suite. "
               "Invalid plans (NaN / inf) count as collisions.\n" + not_run)
    levels = {level: rows[f"knowledge/{level}"] for level in LEVELS if f"knowledge/{level}" in rows}
    write_text(out / "table2.md", f"# Table II ({label})\n\n" + format_knowledge_table(levels, PAPER_TABLE2) + "\nCells: ours (paper).\n")
    plans = {name: _suite_plans(out / name, seeds, scenarios[name]) for name in ("single-agent", "ucy") if name in suites}
    _figures(out, plans.get("single-agent"), scenarios.get("single-agent"), plans.get("ucy"), scenarios.get("ucy"))
    results = {
        "quick": quick, **({"seed": seeds[0]} if len(seeds) == 1 else {"seeds": seeds}),
        "hardware": hardware_string(), "wall_time_s": wall, "suites": suites, "not_run": missing,
        "resumed": resumed, "settings": {"planners": selected, "checkpoint": None if checkpoint is None else str(checkpoint)},
    }
    write_json(out / "results.json", results)
    return results
