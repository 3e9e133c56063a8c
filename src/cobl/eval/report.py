"""Markdown tables in the paper's layout, with the paper's numbers beside ours.

Cells are ``mean ± std`` over episodes (rates in %, the path ratio as its median), or
``mean ± std`` across seeds for a run over several seeds; with ``paper`` values the paper's
columns (collision, goal error, smoothness) read ``ours (paper)``. The paper's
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
    "cobl-1m": "CoBL, 1.07 M model",
    "cobl-minus": "CoBL⁻",
    "cobl-select": "CoBL, best of 4 / 16 (ours)",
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

# Table columns: (header, aggregate key). The paper reports the first, third and fourth.
COLUMNS: tuple[tuple[str, str], ...] = (
    ("Collision (%)", "collision_rate"),
    ("Invalid (%)", "invalid_rate"),
    ("Out of limits (%)", "out_of_limits_rate"),
    ("Goal error (m)", "goal_error"),
    ("Smoothness", "smoothness"),
    ("Path ratio (median)", "path_length_ratio"),
    ("Turning (rad)", "turning"),
)
# Added after Collision (%) where a suite has static geometry (walls, polygons, maps).
WALL_COLUMNS: tuple[tuple[str, str], ...] = (("Wall collision (%)", "wall_collision_rate"),
                                             ("Wall clearance (m)", "wall_clearance"))
PAPER_KEYS: tuple[str, ...] = ("collision_rate", "goal_error", "smoothness")
HEADER = ("Method",) + tuple(header for header, _ in COLUMNS)
_RATES = ("collision_rate", "invalid_rate", "wall_collision_rate", "out_of_limits_rate")


def _has_walls(aggregate: Mapping) -> bool:
    clearance = aggregate.get("wall_clearance")
    return isinstance(clearance, Mapping) and clearance.get("mean") is not None


def _fmt(mean, std, digits: int = 2) -> str:
    if mean is None:
        return "–"
    return f"{mean:.{digits}f}" if std is None else f"{mean:.{digits}f} ± {std:.{digits}f}"


def ours_cell(aggregate: Mapping, key: str) -> str:
    """Our cell for ``key`` of an aggregate (:func:`cobl.eval.metrics.aggregate`: rates as
    ``12.5``, metrics as ``mean ± std``, the path ratio as its median) or of a summary over
    seeds (:func:`cobl.eval.metrics.across_seeds`: ``mean ± std`` across seeds); ``–`` when
    the key is absent or has no value."""
    digits = 1 if key in _RATES else 2
    value = aggregate.get(key)
    if value is None:
        return "–"
    if not isinstance(value, Mapping):
        return _fmt(value, None, digits)
    if "per_seed" in value:
        return _fmt(value["mean"], value["std"], digits)
    if key == "path_length_ratio":
        return _fmt(value.get("median"), None, digits)
    return _fmt(value.get("mean"), value.get("std"), digits)


def paper_cell(row: Mapping | None, key: str) -> str:
    if row is None or row.get(key) is None:
        return "–"
    if key == "collision_rate":
        return f"{row[key]:g}"
    return _fmt(*row[key])


def display_name(name: str) -> str:
    return DISPLAY_NAMES.get(name, name)


def _cells(aggregate: Mapping, paper_row: Mapping | None, with_paper: bool, keys) -> list[str]:
    cells = []
    for key in keys:
        cell = ours_cell(aggregate, key)
        if with_paper and key in PAPER_KEYS:
            cell = f"{cell} ({paper_cell(paper_row, key)})"
        cells.append(cell)
    return cells


def format_table(results_planners: Mapping[str, Mapping], paper: Mapping[str, Mapping | None] | None = None) -> str:
    """Markdown table ``Method | Collision (%) | Invalid (%) | Out of limits (%) | Goal error (m) |
    Smoothness | Path ratio (median) | Turning (rad)`` (out of limits: plans with a control
    outside the robot's bounds).

    Args:
        results_planners: ``{planner name: aggregate}`` (:func:`cobl.eval.metrics.aggregate`,
            or :func:`cobl.eval.metrics.across_seeds` for several seeds).
        paper: optional ``{planner name: paper row}`` (e.g. ``PAPER_TABLE1["ucy"]``); the
            paper's columns then read ``ours (paper)``, with ``–`` where the paper has no value.
    """
    columns = list(COLUMNS)
    if any(_has_walls(a) for a in results_planners.values()):
        columns[1:1] = WALL_COLUMNS
    keys = [key for _, key in columns]
    header = ("Method",) + tuple(h for h, _ in columns)
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for name, aggregate in results_planners.items():
        row = paper.get(name) if paper is not None else None
        cells = [display_name(name)] + _cells(aggregate, row, paper is not None, keys)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def format_knowledge_table(
    results_by_level: Mapping[str, Mapping[str, Mapping]],
    paper: Mapping[str, Mapping[str, Mapping | None]] | None = None,
) -> str:
    """Table II layout: one block per planner, one row per knowledge level
    (``Planner | Scenario | Collision (%) | Invalid (%) | Goal error (m) | Smoothness``).

    Args:
        results_by_level: ``{level: {planner: aggregate}}`` (or summaries over seeds).
        paper: optional ``{level: {planner: paper row}}`` (e.g. :data:`PAPER_TABLE2`).
    """
    from cobl.scenarios.knowledge import PAPER_NAMES

    keys = ("collision_rate", "invalid_rate", "goal_error", "smoothness")
    planners: list[str] = []
    for per_planner in results_by_level.values():
        planners += [p for p in per_planner if p not in planners]
    lines = ["| Planner | Scenario | Collision (%) | Invalid (%) | Goal error (m) | Smoothness |", "|---|---|---|---|---|---|"]
    for planner in planners:
        for level, per_planner in results_by_level.items():
            if planner not in per_planner:
                continue
            row = (paper or {}).get(level, {}).get(planner)
            cells = [display_name(planner), PAPER_NAMES.get(level, level)]
            cells += _cells(per_planner[planner], row, paper is not None, keys)
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def paper_rows(suite: str) -> dict | None:
    """The paper's rows for a suite name (``single-agent``, ``ucy``, ``human``), else None."""
    return PAPER_TABLE1.get(suite)
