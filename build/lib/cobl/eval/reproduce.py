"""``cobl reproduce``: every row and column of the paper's Table I and Table II, beside the paper.

Runs (episodes per stochastic planner; deterministic planners plan once per scenario):

* Table I, single-agent: CoBL, CoB, dCoBL, DCoL, CBF-QP, VO, Diffuser (50 samples; CoBL⁻ is
  "--" in the paper and not run there);
* Table I, multi-agent (``ucy``, full knowledge, 8 goals × 25 = 200): the same plus CoBL⁻, and the
  Human row from the ``human`` suite (200 recorded pedestrians);
* Table II: CoBL under the four knowledge levels (200 episodes each).

Writes ``table1.md``, ``table2.md`` (cells "ours (paper)"), ``results.json`` (``{"suites":
{NAME: <benchmark results.json>}, "wall_time_s", "quick"}``), one benchmark folder per suite
(plans, per-suite tables), ``fig3.png`` (single-agent, one panel per planner) and ``fig4.png``
(the UCY scene with CoBL's trajectories to all eight goals). ``quick`` runs 4 single-agent
samples and 2 per goal, for tests. A diffusion planner whose checkpoint is not shipped is
listed under ``not_run`` (and below the table) with the command that trains it.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from cobl.eval.benchmark import hardware_string, results_dict, run_benchmark, save_benchmark
from cobl.eval.report import PAPER_TABLE1, PAPER_TABLE2, display_name, format_knowledge_table, ours_cell, paper_cell
from cobl.planners.registry import make_planner
from cobl.scenarios import get_suite, knowledge_suite

SINGLE_AGENT_PLANNERS = ("cobl", "cob", "dcobl", "dcol", "cbf-qp", "vo", "diffuser")
MULTI_AGENT_PLANNERS = ("cobl", "cob", "dcobl", "dcol", "cobl-minus", "cbf-qp", "vo", "diffuser")
TABLE2_PLANNER = "cobl"
FULL_EPISODES = {"single-agent": 50, "ucy": 25}
QUICK_EPISODES = {"single-agent": 4, "ucy": 2}
KEYS = ("collision_rate", "goal_error", "smoothness")


def table1_markdown(single: dict, multi: dict) -> str:
    """Table I layout: Method | single-agent (Coll., Goal, Smooth) | multi-agent (...)."""
    names = list(dict.fromkeys([*single, *multi]))
    lines = [
        "| Method | Single: Collision (%) | Single: Goal error (m) | Single: Smoothness | Multi: Collision (%) | Multi: Goal error (m) | Multi: Smoothness |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in names:
        cells = [display_name(name)]
        for results, paper in ((single, PAPER_TABLE1["single-agent"]), (multi, PAPER_TABLE1["ucy"])):
            for key in KEYS:
                ours = ours_cell(results[name], key) if name in results else "–"
                cells.append(f"{ours} ({paper_cell(paper.get(name), key)})")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def reproduce(out_dir: str | Path, data_dir=None, quick: bool = False, seed: int = 0, progress: bool = True,
              planner_options: dict | None = None) -> dict:
    """Run everything (module docstring) into ``out_dir``; returns the ``results.json`` content.

    ``planner_options``: ``{planner name: options}`` passed to :func:`make_planner` (e.g. other
    checkpoints).
    """
    from cobl.viz import plot_scene, plot_trajectories, save_figure

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    episodes = QUICK_EPISODES if quick else FULL_EPISODES
    options = planner_options or {}
    cache: dict[str, object] = {}

    missing: dict[str, str] = {}

    def planners(names):
        """The planners of ``names`` that can be built; a diffusion planner whose checkpoint is
        not shipped (and not given) is recorded in ``missing`` with the reason, not run."""
        for n in names:
            if n not in cache and n not in missing:
                try:
                    cache[n] = make_planner(n, **options.get(n, {}))
                except FileNotFoundError as error:
                    missing[n] = str(error)
        return [cache[n] for n in names if n in cache]

    t0 = time.perf_counter()
    results, suites = {}, {}
    single = run_benchmark("single-agent", get_suite("single-agent"), planners(SINGLE_AGENT_PLANNERS), episodes["single-agent"], seed, progress)
    multi = run_benchmark("ucy", get_suite("ucy", data_dir), planners(MULTI_AGENT_PLANNERS), episodes["ucy"], seed, progress)
    human = run_benchmark("human", get_suite("human", data_dir), planners(("human",)), 1, seed, progress)
    levels = {
        level: run_benchmark("knowledge", scenarios, planners((TABLE2_PLANNER,)), episodes["ucy"], seed, progress)
        for level, scenarios in knowledge_suite(data_dir).items()
    }
    wall = time.perf_counter() - t0
    for name, result in [("single-agent", single), ("ucy", multi), ("human", human)] + [(f"knowledge/{k}", r) for k, r in levels.items()]:
        save_benchmark(result, out / name, figures=False)
        suites[name] = results_dict(result)

    multi_rows = {**multi.aggregates, **human.aggregates}
    not_run = "".join(f"\nNot run: {n}: {reason}\n" for n, reason in missing.items())
    (out / "table1.md").write_text(
        f"# Table I (seed {seed}{', quick' if quick else ''})\n\n" + table1_markdown(single.aggregates, multi_rows)
        + "\nCells: ours (paper). Multi-agent = the ucy suite at full knowledge; Human = the human suite.\n" + not_run
    )
    (out / "table2.md").write_text(
        f"# Table II (seed {seed}{', quick' if quick else ''})\n\n"
        + format_knowledge_table({k: r.aggregates for k, r in levels.items()}, PAPER_TABLE2)
        + "\nCells: ours (paper).\n"
    )
    save_figure(plot_trajectories({n: r.plans[0] for n, r in single.planners.items()}, single.scenarios[0], title="single-agent"), out / "fig3.png")
    save_figure(plot_scene(multi.scenarios, multi.planners[TABLE2_PLANNER].plans), out / "fig4.png")
    results = {"quick": quick, "seed": seed, "hardware": hardware_string(), "wall_time_s": wall, "suites": suites, "not_run": missing}
    (out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    return results
