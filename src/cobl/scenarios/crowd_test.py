"""Crowd test scenes: the crowd-dev rules applied to the HELD-OUT ``students003.txt``.

Nothing was ever chosen on these scenes. Both suites take the windows of students003 that the
rules of :mod:`cobl.scenarios.crowd_dev` accept (eight fully present pedestrians nearest the
scene centre, the clearest start, eight goals 3–8 m away, start and goal clearance), except
those overlapping the window of the paper's UCY scene (:mod:`cobl.scenarios.ucy`), which Tables
I and II already report and whose failures were examined while the defaults were developed. So they say how the
planners do on crowd scenes new to every choice made in this project:

* ``crowd-test`` (:func:`crowd_test_scenarios`): like crowd-dev, every non-overlapping window
  with at least :data:`~cobl.scenarios.crowd_dev.MIN_STRAIGHT_COLLISIONS` colliding straight
  lines, 13 windows × 8 goals = 104 scenes (55 % of the simple detours collide);
* ``crowd-dense-test`` (:func:`dense_crowd_test_scenarios`): like crowd-dense-dev, the
  (window, goal) pairs where at least :data:`~cobl.scenarios.crowd_dev.DENSE_FRACTION` of them
  collide, 30 scenes of 18 windows.

Names are ``crowd-test/students003@COLUMN/goalK`` and ``crowd-dense-test/…``.
"""

from __future__ import annotations

from pathlib import Path

from cobl.data.deviations import HOLDOUT
from cobl.scenarios.crowd_dev import crowd_dev_scenarios, dense_crowd_dev_scenarios
from cobl.scenarios.ucy import load_scene_choice
from cobl.types import HORIZON, Scenario

SUITE = "crowd-test"
DENSE_SUITE = "crowd-dense-test"


def _apart_from_the_ucy_scene(scenes: list[Scenario]) -> list[Scenario]:
    column = load_scene_choice().start_column
    return [s for s in scenes if abs(s.metadata["column"] - column) >= HORIZON]


def crowd_test_scenarios(data_dir: str | Path | None = None) -> list[Scenario]:
    """The ``crowd-test`` scenes (module docstring), obstacles ``[8, 2, 81]`` m, start at the origin.

    Raises:
        DataNotFoundError: the data folder or ``students003.txt`` is missing.
    """
    return _apart_from_the_ucy_scene(crowd_dev_scenarios(data_dir, windows=10**6, suite=SUITE, files=HOLDOUT))


def dense_crowd_test_scenarios(data_dir: str | Path | None = None) -> list[Scenario]:
    """The ``crowd-dense-test`` scenes (module docstring).

    Raises:
        DataNotFoundError: the data folder or ``students003.txt`` is missing.
    """
    return _apart_from_the_ucy_scene(dense_crowd_dev_scenarios(data_dir, suite=DENSE_SUITE, files=HOLDOUT))
