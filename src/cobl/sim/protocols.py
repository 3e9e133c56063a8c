"""The field's own closed-loop test protocols as named scenes (``cobl simulate --scene NAME``).

A protocol fixes what a paper's test fixes: the scene generator and its seeds, the people and
their model, whether they see the robot, the robot's speed, the timeout and the episode count.
The values are read from the anchor's configuration and simulator code (cited per field);
what the simulators differ in is stated beside it.

``crowdnav`` — CrowdNav (Chen et al., ICRA 2019; github vita-epfl/CrowdNav, ``env.config`` and
``crowd_sim.py`` at commit 20d6780): circle crossing of radius 4 m, 5 ORCA humans (radius 0.3
m, v_pref 1 m/s, ORCA neighbour distance 10 m, 10 neighbours, time horizons 5 s), the robot
invisible to them, radius 0.3 m and v_pref 1 m/s from (0, −4) to (0, 4); success within the
robot's radius (0.3 m) of its goal; a collision when the robot and a human touch during a step;
500 test episodes. Test case i is drawn as CrowdNav draws it: ``np.random.seed(1000 + i)``, then
per human an angle 2π·U, a start 4·(cos, sin) + ((U − 0.5), (U − 0.5)) m and the antipode as its
goal, redrawn while the start is within 0.8 m (both radii + 0.2 m discomfort) of the robot's
start or goal or of an earlier human's start or goal. CrowdNav checks the timeout before it
advances its clock, so an episode lasts at most 24 s of its 25 s ``time_limit``; that is the
timeout here. What differs: CrowdNav steps every 0.25 s, this simulator every 0.1 s (people
react 2.5 times as often; the collision check sweeps each step in both); CrowdNav gives each
human its own ORCA solve in which the others keep their current velocities, this simulator one
ORCA simulation of everyone, which computes the same new velocities from the same current ones.

``crowdnav-20`` — CrowdNav++ (Liu et al., ICRA 2023; github Shuijing725/CrowdNav_Prediction_AttnGraph,
``crowd_nav/configs/config.py``, ``crowd_sim/envs/crowd_sim_var_num.py``, ``crowd_sim_pred.py`` and
``crowd_sim.py`` at commit 3907731, the configuration of its published GST results): a 12 m ×
12 m arena, the robot (radius 0.3 m, 1 m/s, invisible to the people) from a start to a goal
both uniform in [−6, 6]², redrawn until ≥ 8 m apart; 20 ORCA humans, each with v_pref U(0.5,
1.5) m/s and radius U(0.3, 0.5) m, starting on the 6√2 m circle at a uniform angle plus a
noise U(0, 2) m per axis (never negative: the crowd starts shifted toward +x, +y), redrawn while
closer than the two radii + 0.25 m to the robot's or an earlier human's start or goal, and
walking to the antipode of its start. Every 5 s each human takes, with probability 0.5, a new
goal on the circle (uniform angle, noise U(−v_pref/2, v_pref/2) per axis, redrawn while within
the two radii + 0.25 m of the robot's or another human's position or goal); a human within its
own radius of its goal is replaced by a new one drawn as at the start (new speed and radius).
ORCA as theirs: time horizons 5 s, every other human a neighbour (19), each radius + 0.01 +
0.15 m safety space, and one neighbour distance U(5, 10) m per episode (each human's draw
overwrites one shared setting, which their ORCA solvers read when first built: the last draw of
the reset). The robot sees people whose *surface* is within 5 m of its own; success within 0.3 m
of the goal; a collision when the surfaces touch; the timeout is 49 s (their 50 s limit, checked
as ``t ≥ limit − 1``). Test case i is drawn from ``np.random.seed(1425 + 2·(i mod 250))``: its
test.py seeds 425, the test phase adds 1000, and each of its 500 test episodes resets twice, so
they are 250 cases each run twice; cases 500 on (seed 1425 + 2·i) lie outside its test set
(development). Draws after the seed, in its order: the robot's start and goal, the human count,
then per human the neighbour distance, v_pref, radius and its placement; the goal changes and
replacements continue the same stream. What differs beyond the tick (theirs 0.25 s): their
humans are ORCA solves apiece, ours one simulation (above); their goal changes come every 20 of
their ticks, ours every 50. Its ORCA robot (``crowd_nav/policy/orca.py`` and the ORCA branch of
``crowd_sim_var_num.py``, the environment of its published ORCA test log) pads its own radius and
every human's by 0.01 + 0.15 m, counts every human a neighbour within the shared neighbour
distance, and keeps each human it no longer sees where their last seen velocity takes them
(``last_human_states``); ``orca_robot`` gives :class:`~cobl.sim.controllers.ORCAPolicy` the same.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from cobl.sim.people import ORCAParameters
from cobl.sim.scenes import CIRCLE_RADIUS, DISCOMFORT, Scene


@dataclass(frozen=True)
class ClosedLoopProtocol:
    """A named test protocol (module docstring).

    Attributes:
        name: the ``--scene`` name.
        source: where its values come from.
        episodes: the protocol's test episodes.
        humans: the people model (``orca``).
        people: humans per episode.
        invisible: whether the people ignore the robot.
        test_case: ``(index, people) -> Scene``, the protocol's test case ``index``.
        config: :class:`~cobl.sim.config.SimConfig` fields the protocol fixes.
        orca_robot: :class:`~cobl.sim.controllers.ORCAPolicy` settings of the anchor's ORCA
            robot (the ``orca`` planner on this protocol).
    """

    name: str
    source: str
    episodes: int
    humans: str
    people: int
    invisible: bool
    test_case: Callable[[int, int], Scene]
    config: dict = field(default_factory=dict)
    orca_robot: dict = field(default_factory=dict)

    def scenes(self, episodes: int, seed: int = 0) -> list[Scene]:
        """Test cases ``seed … seed + episodes − 1`` of the protocol (``seed`` 0: its own first
        ``episodes`` test cases)."""
        return [self.test_case(seed + i, self.people) for i in range(episodes)]


CROWDNAV_SEED_OFFSET = 1000  # CrowdNav seeds test case i with 1000 + i (after its 1000 validation cases)
CROWDNAV_V_PREF = 1.0  # m/s, humans' and robot's preferred speed
CROWDNAV_RADIUS = 0.3  # m, humans' and robot's radius
CROWDNAV_TIMEOUT_S = 24.0  # s: its 25 s time_limit, checked before the clock advances (module docstring)


def crowdnav_test_case(index: int, people: int = 5) -> Scene:
    """CrowdNav's circle-crossing test case ``index`` (module docstring)."""
    rng = np.random.RandomState(CROWDNAV_SEED_OFFSET + index)
    start, goal = np.array([0.0, -CIRCLE_RADIUS]), np.array([0.0, CIRCLE_RADIUS])
    spacing = 2 * CROWDNAV_RADIUS + DISCOMFORT
    occupied = [start, goal]  # starts and goals a new start must keep clear of
    starts, goals = [], []
    for _ in range(people):
        while True:
            angle = rng.random_sample() * 2 * np.pi
            noise = np.array([rng.random_sample() - 0.5, rng.random_sample() - 0.5]) * CROWDNAV_V_PREF
            p = CIRCLE_RADIUS * np.array([np.cos(angle), np.sin(angle)]) + noise
            if all(np.linalg.norm(p - o) >= spacing for o in occupied):
                break
        starts.append(p)
        goals.append(-p)
        occupied += [p, -p]
    return Scene(name=f"crowdnav#{index}", start=start, goal=goal, people_start=np.asarray(starts).reshape(-1, 2),
                 people_goal=np.asarray(goals).reshape(-1, 2), people_speed=np.full(people, CROWDNAV_V_PREF),
                 metadata={"kind": "crowdnav", "test_case": int(index), "radius": CIRCLE_RADIUS})


CROWDNAV_PLUS_SEED = 1425  # its test seed: 1000 (the test phase's offset) + 425 (test.py's --seed)
CROWDNAV_PLUS_CASES = 250  # distinct test cases: each of its 500 test episodes resets twice
CROWDNAV_PLUS_EPISODES = 500
CROWDNAV_PLUS_ARENA = 6.0  # m, the robot's start and goal lie in [−6, 6]²
CROWDNAV_PLUS_TRAVEL = 8.0  # m, the robot's start and goal at least this far apart
CROWDNAV_PLUS_CIRCLE = 6.0 * np.sqrt(2.0)  # m, the humans' circle
CROWDNAV_PLUS_NOISE = 2.0  # m, start noise U(0, 2) per axis
CROWDNAV_PLUS_DISCOMFORT = 0.25  # m, beyond both radii when placing starts and goals
CROWDNAV_PLUS_SPEEDS = (0.5, 1.5)  # m/s, v_pref U(0.5, 1.5)
CROWDNAV_PLUS_RADII = (0.3, 0.5)  # m, radius U(0.3, 0.5)
CROWDNAV_PLUS_NEIGHBOR_DIST = (5.0, 10.0)  # m, ORCA neighbour distance U(5, 10)
CROWDNAV_PLUS_SAFETY_SPACE = 0.15  # m, added to every human's ORCA radius
CROWDNAV_PLUS_GOAL_PERIOD_S = 5.0  # s between goal changes
CROWDNAV_PLUS_GOAL_CHANCE = 0.5  # chance a human takes a new goal at each change
CROWDNAV_PLUS_SENSOR_RANGE = 5.0  # m between the robot's and a person's surfaces
CROWDNAV_PLUS_TIMEOUT_S = 49.0  # s: its 50 s limit, checked as t >= limit − 1
CROWDNAV_PLUS_PEOPLE = 20


def crowdnav_plus_seed(index: int) -> int:
    """``np.random.seed`` of CrowdNav++'s test case ``index`` (module docstring)."""
    if index < CROWDNAV_PLUS_EPISODES:
        return CROWDNAV_PLUS_SEED + 2 * (index % CROWDNAV_PLUS_CASES)
    return CROWDNAV_PLUS_SEED + 2 * index  # outside its test set


def _circle_human(rng: np.random.RandomState, agents: list[tuple[np.ndarray, np.ndarray, float]]):
    """One human drawn as CrowdNav++ draws one (``generate_circle_crossing_human``): (start,
    goal, v_pref, radius, neighbour distance), clear of ``agents`` ``[(position, goal, radius)]``."""
    neighbor_dist = rng.uniform(*CROWDNAV_PLUS_NEIGHBOR_DIST)
    speed = rng.uniform(*CROWDNAV_PLUS_SPEEDS)
    radius = rng.uniform(*CROWDNAV_PLUS_RADII)
    while True:
        angle = rng.random_sample() * np.pi * 2
        noise = np.array([rng.uniform(0, 1), rng.uniform(0, 1)]) * CROWDNAV_PLUS_NOISE
        p = CROWDNAV_PLUS_CIRCLE * np.array([np.cos(angle), np.sin(angle)]) + noise
        if all(np.linalg.norm(p - q) >= radius + r + CROWDNAV_PLUS_DISCOMFORT
               and np.linalg.norm(p - g) >= radius + r + CROWDNAV_PLUS_DISCOMFORT for q, g, r in agents):
            return p, -p, speed, radius, neighbor_dist


class CrowdNavPlusRules:
    """CrowdNav++'s people rules after each tick (module docstring): goal changes every 5 s and
    the replacement of people at their goals, drawn from ``rng`` (the test case's stream)."""

    def __init__(self, rng: np.random.RandomState, dt: float = 0.1) -> None:
        self.rng = rng
        self.period = int(round(CROWDNAV_PLUS_GOAL_PERIOD_S / dt))
        self.dt = dt

    def _agents(self, people, robot, skip: int | None = None) -> list[tuple[np.ndarray, np.ndarray, float]]:
        rows = [(robot.position, robot.goal, robot.radius)]
        return rows + [(people.positions[q], people.goals[q], people.radii[q]) for q in range(len(people.radii)) if q != skip]

    def after_step(self, people, time_s: float, robot) -> None:
        tick = int(round(time_s / self.dt))
        if tick % self.period == 0:
            for p in range(len(people.radii)):
                if people.speeds[p] == 0 or self.rng.random_sample() > CROWDNAV_PLUS_GOAL_CHANCE:
                    continue
                others = self._agents(people, robot, skip=p)
                while True:
                    angle = self.rng.random_sample() * np.pi * 2
                    noise = (np.array([self.rng.random_sample(), self.rng.random_sample()]) - 0.5) * people.speeds[p]
                    g = CROWDNAV_PLUS_CIRCLE * np.array([np.cos(angle), np.sin(angle)]) + noise
                    limit = people.radii[p] + CROWDNAV_PLUS_DISCOMFORT
                    if all(np.linalg.norm(g - q) >= limit + r and np.linalg.norm(g - h) >= limit + r for q, h, r in others):
                        break
                people.set_goal(p, g)
        for p in range(len(people.radii)):
            if np.linalg.norm(people.goals[p] - people.positions[p]) < people.radii[p]:
                start, goal, speed, radius, _ = _circle_human(self.rng, self._agents(people, robot))
                people.replace(p, start, goal, speed, radius)


@dataclass(frozen=True)
class PeopleRules:
    """A scene's crowd beyond its starts and goals (:class:`~cobl.sim.scenes.Scene`.crowd): the
    people's ORCA settings and a fresh copy of its rules for each episode."""

    orca: ORCAParameters
    stream: tuple  # the RandomState state the rules start from (the test case's draws so far)

    def rules(self, dt: float) -> CrowdNavPlusRules:
        rng = np.random.RandomState()
        rng.set_state(self.stream)
        return CrowdNavPlusRules(rng, dt)


def crowdnav_plus_test_case(index: int, people: int = CROWDNAV_PLUS_PEOPLE) -> Scene:
    """CrowdNav++'s test case ``index`` (module docstring)."""
    rng = np.random.RandomState(crowdnav_plus_seed(index))
    while True:
        px, py, gx, gy = rng.uniform(-CROWDNAV_PLUS_ARENA, CROWDNAV_PLUS_ARENA, 4)
        if np.hypot(px - gx, py - gy) >= CROWDNAV_PLUS_TRAVEL:
            break
    start, goal = np.array([px, py]), np.array([gx, gy])
    rng.randint(low=people, high=people + 1)  # its human count (fixed), drawn all the same
    agents = [(start, goal, CROWDNAV_RADIUS)]
    humans = []
    for _ in range(people):
        human = _circle_human(rng, agents)
        humans.append(human)
        agents.append((human[0], human[1], human[3]))
    orca = ORCAParameters(neighbor_dist=float(humans[-1][4]) if humans else 10.0, max_neighbors=max(people - 1, 1),
                          safety_space=CROWDNAV_PLUS_SAFETY_SPACE)
    return Scene(name=f"crowdnav-20#{index}", start=start, goal=goal,
                 people_start=np.array([h[0] for h in humans]).reshape(-1, 2),
                 people_goal=np.array([h[1] for h in humans]).reshape(-1, 2),
                 people_speed=np.array([h[2] for h in humans]), people_radius=np.array([h[3] for h in humans]),
                 crowd=PeopleRules(orca, rng.get_state()),
                 metadata={"kind": "crowdnav-20", "test_case": int(index), "seed": crowdnav_plus_seed(index)})


PROTOCOLS: dict[str, ClosedLoopProtocol] = {
    "crowdnav": ClosedLoopProtocol(
        name="crowdnav", source="vita-epfl/CrowdNav env.config and crowd_sim.py (commit 20d6780)", episodes=500,
        humans="orca", people=5, invisible=True, test_case=crowdnav_test_case,
        config={"robot_radius": CROWDNAV_RADIUS, "human_radius": CROWDNAV_RADIUS, "max_speed": CROWDNAV_V_PREF,
                "preferred_speed": CROWDNAV_V_PREF, "goal_tolerance": CROWDNAV_RADIUS, "timeout_s": CROWDNAV_TIMEOUT_S,
                "invisible": True}),
    "crowdnav-20": ClosedLoopProtocol(
        name="crowdnav-20", source="Shuijing725/CrowdNav_Prediction_AttnGraph config.py and crowd_sim_*.py (commit 3907731)",
        episodes=CROWDNAV_PLUS_EPISODES, humans="orca", people=CROWDNAV_PLUS_PEOPLE, invisible=True,
        test_case=crowdnav_plus_test_case,
        config={"robot_radius": CROWDNAV_RADIUS, "human_radius": CROWDNAV_RADIUS, "max_speed": CROWDNAV_V_PREF,
                "preferred_speed": CROWDNAV_V_PREF, "goal_tolerance": CROWDNAV_RADIUS, "timeout_s": CROWDNAV_PLUS_TIMEOUT_S,
                "invisible": True, "sensing_radius": CROWDNAV_PLUS_SENSOR_RANGE, "sensing_surfaces": True},
        orca_robot={"safety_space": CROWDNAV_PLUS_SAFETY_SPACE, "people_safety_space": CROWDNAV_PLUS_SAFETY_SPACE,
                    "neighbor_dist": None, "max_neighbors": None, "remember_unseen": True}),
}
