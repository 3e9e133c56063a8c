"""Planning problems: the suites of the benchmark and user scenario files.

Every suite is one entry of :data:`SUITE_REGISTRY` (name -> :class:`SuiteSpec`); the command
line's ``--suite`` choices, ``cobl plan --scenario NAME`` and the benchmark's default episode
counts all read it. The registered suites:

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
crowd-dev      96 dense windows × goals of the TRAINING files (zara,      training files
               students001), built by the ucy rules: where the crowd
               defaults were chosen (:mod:`cobl.scenarios.crowd_dev`)
crowd-dev-     crowd-dev at every knowledge level (full, 4s, 2s, init)    training files
knowledge
crowd-dense-   the (window, goal) pairs of the training files where at    training files
dev-knowledge  least 80 % of simple detours collide, at every knowledge
               level: where the partial-knowledge remedies were chosen
crowd-test     104 scenes of 13 other windows of the HELD-OUT students003, students003.txt
               by the crowd-dev rules; never used to choose anything
               (:mod:`cobl.scenarios.crowd_test`)
crowd-test-    crowd-test at every knowledge level                        students003.txt
knowledge
crowd-dense-   the 30 held-out (window, goal) pairs of students003 where  students003.txt
test-knowledge at least 80 % of simple detours collide, every level
============== ========================================================== ==============

A new suite is one more entry: ``SUITE_REGISTRY["name"] = SuiteSpec(factory, default_episodes,
needs_data, description)``, where ``factory(data_dir)`` returns its scenarios (named
``name/...`` so that ``cobl plan --scenario name/...`` finds one of them).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from cobl.errors import ConfigError
from cobl.scenarios.crossing import crossing_scenarios
from cobl.scenarios.crowd_dev import crowd_dev_scenarios, dense_crowd_dev_scenarios
from cobl.scenarios.crowd_test import crowd_test_scenarios, dense_crowd_test_scenarios
from cobl.scenarios.human import human_scenarios
from cobl.scenarios.indoor import GENERATORS as _INDOOR, indoor_scenarios
from cobl.scenarios.io import ScenarioFormatError, load_scenario, save_scenario, scenario_from_dict, scenario_schema
from cobl.scenarios.knowledge import LEVELS, with_knowledge
from cobl.scenarios.single_agent import single_agent_scenario
from cobl.scenarios.ucy import ucy_scenarios
from cobl.types import Scenario


@dataclass(frozen=True)
class SuiteSpec:
    """One benchmark suite.

    Attributes:
        factory: ``data_dir -> [Scenario]`` (``data_dir`` is the ``--data-dir`` option or None;
            suites that need no data ignore it).
        default_episodes: samples per scenario for stochastic planners when ``--episodes`` is
            not given.
        needs_data: whether the factory reads the ETH/UCY files.
        description: one line for ``--help``.
        by_knowledge_level: the benchmark runs the scenarios once per knowledge level
            (:data:`~cobl.scenarios.knowledge.LEVELS`) instead of once.
    """

    factory: Callable[[str | Path | None], list[Scenario]]
    default_episodes: int
    needs_data: bool
    description: str
    by_knowledge_level: bool = False


INDOOR_KINDS: tuple[str, ...] = tuple(_INDOOR)  # cobl.scenarios.indoor

SUITE_REGISTRY: dict[str, SuiteSpec] = {
    "single-agent": SuiteSpec(lambda data_dir: [single_agent_scenario()], 50, False,
                              "one head-on obstacle (paper §V-B)"),
    "ucy": SuiteSpec(ucy_scenarios, 25, True, "8 goals in the UCY students003 scene (paper §V-C)"),
    "knowledge": SuiteSpec(ucy_scenarios, 25, True, "the ucy scenarios at every knowledge level (Table II)",
                           by_knowledge_level=True),
    "human": SuiteSpec(human_scenarios, 1, True, "200 recorded pedestrians of students003 replayed"),
    "crossing": SuiteSpec(lambda data_dir: crossing_scenarios(), 10, False,
                          "40 random scenes with 1-4 walkers crossing the path"),
    "crossing-dev": SuiteSpec(lambda data_dir: crossing_scenarios(20, seed=100), 10, False,
                              "20 other crossing scenes, where the guidance defaults were chosen"),
    "crowd-dev": SuiteSpec(crowd_dev_scenarios, 4, True,
                           "dense windows of the training files, where the crowd defaults were chosen"),
    "crowd-dev-knowledge": SuiteSpec(crowd_dev_scenarios, 4, True, "crowd-dev at every knowledge level",
                                     by_knowledge_level=True),
    "crowd-dense-dev-knowledge": SuiteSpec(
        dense_crowd_dev_scenarios, 8, True,
        "training-file scenes where most detours collide, at every knowledge level (partial-knowledge defaults)",
        by_knowledge_level=True),
    "crowd-test": SuiteSpec(crowd_test_scenarios, 4, True,
                            "held-out students003 windows by the crowd-dev rules (never tuned on)"),
    "crowd-test-knowledge": SuiteSpec(crowd_test_scenarios, 4, True, "crowd-test at every knowledge level",
                                      by_knowledge_level=True),
    "crowd-dense-test-knowledge": SuiteSpec(
        dense_crowd_test_scenarios, 8, True,
        "held-out students003 scenes where most detours collide, at every knowledge level",
        by_knowledge_level=True),
    **{kind: SuiteSpec(lambda data_dir, kind=kind: indoor_scenarios(kind, 40, seed=0), 4, False,
                       f"40 {kind} scenes among walls{' and furniture' if kind == 'room' else ''} with 4-6 people")
       for kind in INDOOR_KINDS},
    **{f"{kind}-dev": SuiteSpec(lambda data_dir, kind=kind: indoor_scenarios(kind, 20, seed=100), 4, False,
                                f"20 other {kind} scenes, where the wall defaults are chosen")
       for kind in INDOOR_KINDS},
}
SUITES: tuple[str, ...] = tuple(SUITE_REGISTRY)

__all__ = [
    "LEVELS",
    "SUITES",
    "SUITE_REGISTRY",
    "ScenarioFormatError",
    "SuiteSpec",
    "get_suite",
    "knowledge_suite",
    "load_scenario",
    "resolve_scenarios",
    "save_scenario",
    "scenario_from_dict",
    "scenario_schema",
    "with_knowledge",
]


def _spec(name: str) -> SuiteSpec:
    if name not in SUITE_REGISTRY:
        raise ConfigError(f"unknown suite {name!r}; known: {', '.join(SUITE_REGISTRY)}")
    return SUITE_REGISTRY[name]


def get_suite(name: str, data_dir: str | Path | None = None, knowledge: str = "full") -> list[Scenario]:
    """The scenarios of suite ``name`` with ``known_obstacles`` at knowledge ``knowledge``.

    ``knowledge`` (one of :data:`~cobl.scenarios.knowledge.LEVELS`) applies to every suite;
    ``"knowledge"`` on its own is the ucy suite at that level (see :func:`knowledge_suite` for
    all levels at once).

    Raises:
        ConfigError: unknown suite or level.
        DataNotFoundError: the suite needs the ETH/UCY data and it is missing.
    """
    if knowledge not in LEVELS:
        raise ConfigError(f"unknown knowledge level {knowledge!r}; known: {', '.join(LEVELS)}")
    scenarios = _spec(name).factory(data_dir)
    if knowledge != "full":
        scenarios = [with_knowledge(s, knowledge) for s in scenarios]
    return scenarios


def knowledge_suite(data_dir: str | Path | None = None, suite: str = "knowledge") -> dict[str, list[Scenario]]:
    """``{level: the scenarios of ``suite`` with that knowledge}`` for every level of Table II
    (the ``knowledge`` suite: the 8 ucy scenarios)."""
    base = _spec(suite).factory(data_dir)
    return {level: [with_knowledge(s, level) for s in base] for level in LEVELS}


def resolve_scenarios(name_or_path: str, data_dir: str | Path | None = None) -> list[Scenario]:
    """Scenarios for ``cobl plan --scenario NAME|FILE``.

    ``NAME`` is a suite (all its scenarios, at full knowledge) or one scenario of a suite by its
    name (``ucy/goal3``, ``human/ped12``); anything else is read as a scenario JSON file.

    Raises:
        ConfigError: neither a known name nor an existing file.
        ScenarioFormatError: the file is invalid.
    """
    if name_or_path in SUITE_REGISTRY:
        return get_suite(name_or_path, data_dir)
    suite = name_or_path.split("/", 1)[0]
    if suite not in SUITE_REGISTRY and f"{suite}-knowledge" in SUITE_REGISTRY:
        suite = f"{suite}-knowledge"  # crowd-dense-dev/... scenes live only in a knowledge suite
    if suite in SUITE_REGISTRY and not Path(name_or_path).exists():
        matches = [s for s in get_suite(suite, data_dir) if s.name == name_or_path]
        if not matches:
            raise ConfigError(f"--scenario: no scenario named {name_or_path!r} in suite {suite!r}")
        return matches
    path = Path(name_or_path)
    if not path.is_file():
        raise ConfigError(
            f"--scenario {name_or_path!r} is neither a suite ({', '.join(SUITE_REGISTRY)}), a scenario "
            "name such as ucy/goal3, nor an existing scenario JSON file"
        )
    return [load_scenario(path)]
