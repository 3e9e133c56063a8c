"""Planners behind one interface; see :mod:`cobl.planners.base` and :mod:`cobl.planners.registry`."""

from cobl.planners.base import BasePlanner, Planner
from cobl.planners.registry import PLANNERS, make_planner

__all__ = ["BasePlanner", "Planner", "PLANNERS", "make_planner"]
