"""Markdown tables in the paper's layout, with the paper's numbers beside ours.

Cells are ``mean ± std``; with ``paper`` values a cell reads ``ours (paper)``. The paper's
values are copied from Tables I and II of the .tex source (deterministic baselines report a
single number, absent rows are ``None``).
"""

from __future__ import annotations

from typing import Mapping

# Table I display names <-> registry names.
DISPLAY_NAMES: dict[str, str] = {
    "cobl": "CoBL",
    "cob": "CoB",
    "dcobl": "dCoBL",
    "dcol": "DCoL",
    "cobl-minus": "CoBL⁻",
    "cbf-qp": "CBF-QP",
    "vo": "VO",
    "diffuser": "Diffuser",
    "human": "Human",
    "straight": "Straight line",
}


def _row(collision: float | None, goal: tuple | float | None, smooth: tuple | float | None) -> dict | None:
    """A paper row: collision %, goal error (m) and smoothness as (mean, std) or (mean, None)."""
    if collision is None and goal is None and smooth is None:
        return None

    def pair(v):
        if v is None or isinstance(v, tuple):
            return v
        return (float(v), None)

    return {"collision_rate": collision, "goal_error": pair(goal), "smoothness": pair(smooth)}


# Table I: "Simulation results for the single and multi-agent environments."
PAPER_TABLE1: dict[str, dict[str, dict | None]] = {
    "single-agent": {
        "cobl": _row(0.0, (0.20, 0.10), (0.45, 0.16)),
        "cob": _row(6.0, (1.36, 0.51), (2.01, 0.19)),
        "dcobl": _row(8.0, (0.18, 0.08), (0.53, 0.15)),
        "dcol": _row(4.0, (0.13, 0.06), (0.60, 0.24)),
        "cobl-minus": None,  # "--" in the paper
        "cbf-qp": _row(0.0, 0.13, 10.78),
        "vo": _row(0.0, 0.33, 2.00),
        "diffuser": _row(0.0, (2.06, 0.49), (0.78, 0.04)),
        "human": None,
    },
    "ucy": {
        "cobl": _row(0.5, (0.41, 0.20), (0.65, 0.31)),
        "cob": _row(20.0, (3.60, 1.74), (1.66, 0.45)),
        "dcobl": _row(48.0, (0.38, 0.16), (0.45, 0.14)),
        "dcol": _row(42.5, (1.10, 1.89), (1.52, 1.90)),
        "cobl-minus": _row(8.5, (0.48, 0.34), (0.73, 0.39)),
        "cbf-qp": _row(62.5, (0.07, 0.02), (4.98, 4.20)),
        "vo": _row(0.0, (0.31, 0.54), (1.78, 0.32)),
        "diffuser": _row(29.0, (7.94, 3.22), (1.74, 0.31)),
        "human": _row(74.5, 0.0, (0.08, 0.04)),
    },
}
# The Human row of Table I (multi-agent column) is the human suite.
PAPER_TABLE1["human"] = {"human": PAPER_TABLE1["ucy"]["human"]}

# Table II: CoBL under varying knowledge of the pedestrians' future (multi-agent).
PAPER_TABLE2: dict[str, dict[str, dict | None]] = {
    "full": {"cobl": _row(1.0, (0.41, 0.20), (0.74, 0.34))},
    "4s": {"cobl": _row(0.5, (0.40, 0.20), (0.68, 0.29))},
    "2s": {"cobl": _row(4.0, (0.36, 0.20), (0.67, 0.32))},
    "init": {"cobl": _row(19.5, (0.45, 0.30), (0.67, 0.32))},
}

HEADER = ("Method", "Collision (%)", "Goal error (m)", "Smoothness")


def _fmt_pair(mean, std) -> str:
    if mean is None:
        return "–"
    return f"{mean:.2f}" if std is None else f"{mean:.2f} ± {std:.2f}"


def ours_cell(aggregate: Mapping, key: str) -> str:
    if key == "collision_rate":
        return f"{aggregate['collision_rate']:.1f}"
    value = aggregate[key]
    return _fmt_pair(value.get("mean"), value.get("std"))


def paper_cell(row: Mapping | None, key: str) -> str:
    if row is None or row.get(key) is None:
        return "–"
    if key == "collision_rate":
        return f"{row[key]:g}"
    return _fmt_pair(*row[key])


def display_name(name: str) -> str:
    return DISPLAY_NAMES.get(name, name)


def format_table(results_planners: Mapping[str, Mapping], paper: Mapping[str, Mapping | None] | None = None) -> str:
    """Markdown table ``Method | Collision (%) | Goal error (m) | Smoothness``.

    Args:
        results_planners: ``{planner name: aggregate}`` (:func:`cobl.eval.metrics.aggregate`).
        paper: optional ``{planner name: paper row}`` (e.g. ``PAPER_TABLE1["ucy"]``); each cell
            then reads ``ours (paper)``, with ``–`` where the paper has no value.
    """
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    for name, aggregate in results_planners.items():
        cells = [display_name(name)]
        for key in ("collision_rate", "goal_error", "smoothness"):
            cell = ours_cell(aggregate, key)
            if paper is not None:
                cell = f"{cell} ({paper_cell(paper.get(name), key)})"
            cells.append(cell)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def format_knowledge_table(
    results_by_level: Mapping[str, Mapping[str, Mapping]],
    paper: Mapping[str, Mapping[str, Mapping | None]] | None = None,
) -> str:
    """Table II layout: one block per planner, one row per knowledge level.

    Args:
        results_by_level: ``{level: {planner: aggregate}}``.
        paper: optional ``{level: {planner: paper row}}`` (e.g. :data:`PAPER_TABLE2`).
    """
    from cobl.scenarios.knowledge import PAPER_NAMES

    planners: list[str] = []
    for per_planner in results_by_level.values():
        planners += [p for p in per_planner if p not in planners]
    lines = ["| Planner | Scenario | Collision (%) | Goal error (m) | Smoothness |", "|---|---|---|---|---|"]
    for planner in planners:
        for level, per_planner in results_by_level.items():
            if planner not in per_planner:
                continue
            cells = [display_name(planner), PAPER_NAMES.get(level, level)]
            for key in ("collision_rate", "goal_error", "smoothness"):
                cell = ours_cell(per_planner[planner], key)
                if paper is not None:
                    cell = f"{cell} ({paper_cell(paper.get(level, {}).get(planner), key)})"
                cells.append(cell)
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def paper_rows(suite: str) -> dict | None:
    """The paper's rows for a suite name (``single-agent``, ``ucy``, ``human``), else None."""
    return PAPER_TABLE1.get(suite)
