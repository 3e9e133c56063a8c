"""Planning problems: the paper's suites and user scenario files.

Suites (:data:`SUITES`):

============== ========================================================== ==============
suite          scenarios                                                  data needed
============== ========================================================== ==============
single-agent   one head-on obstacle (§V-B, Table I left)                  no
ucy            8 goals in one UCY students003 scene, 8 pedestrians (§V-C) students003.txt
knowledge      the ucy scenarios under each knowledge level (Table II)    students003.txt
human          200 real pedestrians of students003 replayed (Table I)     students003.txt
crossing       40 random scenes, 1–4 walkers crossing the path (ours)     no
crossing-dev   20 other random crossing scenes (seed 100): the set on     no
               which the guidance defaults were chosen
============== ========================================================== ==============
"""

from __future__ import annotations

from pathlib import Path

from cobl.scenarios.crossing import crossing_scenarios
from cobl.scenarios.human import human_scenarios
from cobl.scenarios.io import ScenarioFormatError, load_scenario, save_scenario
from cobl.scenarios.knowledge import LEVELS, with_knowledge
from cobl.scenarios.single_agent import single_agent_scenario
from cobl.scenarios.ucy import ucy_scenarios
from cobl.types import Scenario

SUITES: tuple[str, ...] = ("single-agent", "ucy", "knowledge", "human", "crossing", "crossing-dev")

__all__ = [
    "LEVELS",
    "SUITES",
    "ScenarioFormatError",
    "get_suite",
    "knowledge_suite",
    "load_scenario",
    "resolve_scenarios",
    "save_scenario",
]


def get_suite(name: str, data_dir: str | Path | None = None, knowledge: str = "full") -> list[Scenario]:
    """The scenarios of suite ``name`` with ``known_obstacles`` at knowledge ``knowledge``.

    ``knowledge`` (one of :data:`~cobl.scenarios.knowledge.LEVELS`) applies to every suite;
    ``"knowledge"`` on its own is the ucy suite at that level (see :func:`knowledge_suite` for
    all levels at once).

    Raises:
        ValueError: unknown suite or level.
        DataNotFoundError: the suite needs the ETH/UCY data and it is missing.
    """
    if knowledge not in LEVELS:
        raise ValueError(f"unknown knowledge level {knowledge!r}; known: {', '.join(LEVELS)}")
    if name == "single-agent":
        scenarios = [single_agent_scenario()]
    elif name in ("ucy", "knowledge"):
        scenarios = ucy_scenarios(data_dir)
    elif name == "human":
        scenarios = human_scenarios(data_dir)
    elif name == "crossing":
        scenarios = crossing_scenarios()
    elif name == "crossing-dev":
        scenarios = crossing_scenarios(20, seed=100)
    else:
        raise ValueError(f"unknown suite {name!r}; known: {', '.join(SUITES)}")
    if knowledge != "full":
        scenarios = [with_knowledge(s, knowledge) for s in scenarios]
    return scenarios


def knowledge_suite(data_dir: str | Path | None = None) -> dict[str, list[Scenario]]:
    """``{level: the 8 ucy scenarios with that knowledge}`` for every level of Table II."""
    base = ucy_scenarios(data_dir)
    return {level: [with_knowledge(s, level) for s in base] for level in LEVELS}


def resolve_scenarios(name_or_path: str, data_dir: str | Path | None = None) -> list[Scenario]:
    """Scenarios for ``cobl plan --scenario NAME|FILE``.

    ``NAME`` is a suite (all its scenarios, at full knowledge) or one scenario of a suite by its
    name (``ucy/goal3``, ``human/ped12``); anything else is read as a scenario JSON file.

    Raises:
        ValueError: neither a known name nor an existing file.
        ScenarioFormatError: the file is invalid.
    """
    if name_or_path in SUITES:
        return get_suite(name_or_path, data_dir)
    suite = name_or_path.split("/", 1)[0]
    if suite in ("ucy", "human", "crossing") and not Path(name_or_path).exists():
        matches = [s for s in get_suite(suite, data_dir) if s.name == name_or_path]
        if not matches:
            raise ValueError(f"no scenario named {name_or_path!r} in suite {suite!r}")
        return matches
    path = Path(name_or_path)
    if not path.is_file():
        raise ValueError(
            f"--scenario {name_or_path!r} is neither a suite ({', '.join(SUITES)}), a scenario "
            "name such as ucy/goal3, nor an existing scenario JSON file"
        )
    return [load_scenario(path)]
