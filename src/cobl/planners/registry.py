"""Planner registry: name -> (module, class). An explicit dict; modules import on first use."""

from __future__ import annotations

import importlib

PLANNERS: dict[str, tuple[str, str]] = {
    "straight": ("cobl.planners.straight", "StraightLinePlanner"),
    "cbf-qp": ("cobl.planners.cbf_qp", "CBFQPPlanner"),
    "vo": ("cobl.planners.velocity_obstacle", "VelocityObstaclePlanner"),
    "human": ("cobl.planners.human", "HumanReplayPlanner"),
    "cobl": ("cobl.planners.cobl", "CoBLPlanner"),
}


def make_planner(name: str, **options):
    """Instantiate the planner registered as ``name`` with keyword ``options``."""
    if name not in PLANNERS:
        raise ValueError(f"unknown planner {name!r}; known: {', '.join(sorted(PLANNERS))}")
    module, cls = PLANNERS[name]
    return getattr(importlib.import_module(module), cls)(**options)
