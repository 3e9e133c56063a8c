"""Refining a sampled plan by sampling around it: the cross-entropy method on its controls.

Guidance nudges a sample a little at every denoising step; around walls that is not enough to
carry a plan through a door: the barrier stops it in front of the wall, and the goal reward,
satisfied by slow progress, does not move it on (the design note on walls). Among people it is
not enough to turn a plan aside from someone who closes in at the robot's own speed (the design
note on refining among people). Sampling-based
optimisation around a generative model's plans is the authors' own follow-up (CFM-MPPI). Here
a plan is the mean of a Gaussian over control sequences; for ``iterations`` rounds ``samples``
smooth perturbations of it (knots ``knot_s`` s apart, linearly interpolated, ``noise`` m/s,
shrinking by ``shrink`` per round) are rolled out and scored, and the mean of the best
``elite`` fraction becomes the next mean. The plan returned is the lowest-cost sequence seen,
the plan itself included, so refining never makes a plan worse by its cost. With
``walk_start`` the route itself, walked at ``WALK_SPEED`` (faster where it is longer than the
horizon covers at that speed, never over the speed limit) and standing at the goal, is refined
beside the plans — of the walks that first stand for each of ``WALK_DELAYS`` (a person in a
door or in the way goes first), and for a single integrator among walls where each of them runs
into someone the walk through space and time (:func:`people_walk`), the one that costs least —, and a plan whose own result costs more is replaced by the walk's: a local
search cannot unwind a sample that wanders for 8 s into one that steps 0.5 m to a goal and
stands there (every knot would have to cancel the sample's own motion), and a robot near its
goal in the closed loop then loiters instead of arriving.


    cost = route length from the final state to the goal (m, :meth:`~cobl.geometry.route.Route.distance_to_goal`)
         + PROGRESS · mean_t route length from x_t to the goal (t = 1 … T)
         + Σ_t dt · (WALL · max(0, robot radius + margin − d(x_t)) + CONTACT · max(0, robot radius − d(x_t)))
         + Σ_t dt · Σ_q (PEOPLE · max(0, r_b − g_q,t) + COLLISION · max(0, r_c + COLLISION_MARGIN − g_q,t))
         + SMOOTH · Σ_t dt · ‖u_{t+1} − u_t‖²
         + BRAKING · Σ_t max(0, |v_{t+1} − v_t| − a_max·dt)          (a unicycle's forward speed v)

with ``d`` the signed distance to the static geometry, ``g_q,t`` the centre distance to the
known person q, ``r_b`` / ``r_c`` the scenario's barrier and collision radii, ``x_t`` driven
by the scenario's robot (:class:`~cobl.types.Robot`) and every control kept within its limits. The PROGRESS term is the CLF's decrease at every step in
the refinement's terms: among plans that end equally near the goal it prefers the one that gets
there first (in receding horizon only a plan's first steps are executed, and a plan that
dawdles first and hurries later never brings the robot closer). CONTACT and COLLISION are large enough that no progress
pays for touching a wall or a person. BRAKING holds a unicycle's forward speed to its
acceleration bound along the whole plan, softly: its sampled plans may change speed at once
anywhere after the start (only their first controls are held near the robot's, by the start
ramp), and a plan that counts on stopping within a tick 0.2 m before a wall leaves the next
replan, held to a_max from the speed the robot then has, unable to stop or turn away (a hard
projection of every step, tried, was three times slower). The budget and weights were chosen on the ``-dev`` indoor
suites (see the design note on walls).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from cobl.dynamics import SingleIntegrator, planar, start_from
from cobl.errors import ConfigError
from cobl.geometry.route import Route, walk
from cobl.geometry.timed_walk import timed_walk
from cobl.types import Scenario

WALL = 100.0  # per m·s of intrusion into the wall margin
CONTACT = 1.0e6  # per m·s of intrusion into the robot's disc (a wall collision: never traded for progress)
PEOPLE = 1.0  # per m·s of intrusion into a person's barrier radius
COLLISION = 1.0e5  # per m·s of intrusion into a person's collision radius (+ COLLISION_MARGIN)
COLLISION_MARGIN = 0.05  # m
DTYPE = torch.float32
PROGRESS = 1.0  # per m of route length left, averaged over the plan's states
SMOOTH = 0.02  # per m²/s of control change
BRAKING = 10.0  # per m/s of a unicycle's speed change beyond a_max·dt in a step (its forward acceleration bound)
WALK_SPEED = 1.0  # m/s, the speed of the route walk refined beside the plans (walk_start)
WALK_DELAYS = (0.0, 1.0, 2.0, 3.0)  # s the route walks stand first; the cheapest is refined (start_walk)
NEAR_SPEED = 1.0  # m/s, the most the walk through space and time goes within NEAR_BAND of anyone's barrier
NEAR_BAND = 1.0  # m beyond the barrier radius (people_walk)
NEAR_TIME = 2.0  # s, the part of the walk that keeps to NEAR_SPEED: what the next replans execute
WALK_KEY = 2**31  # the route walk's perturbation stream (plan j's is j)


@dataclass(frozen=True)
class Refinement:
    """How plans are refined (module docstring): ``samples`` per plan and round, ``iterations``
    rounds, perturbations of ``noise`` m/s at knots ``knot_s`` s apart, shrinking by ``shrink``
    per round, the best ``elite`` fraction averaged."""

    samples: int = 256
    iterations: int = 20
    noise: float = 1.2
    knot_s: float = 1.0
    shrink: float = 0.85
    elite: float = 0.1
    walk_start: bool = True

    def __post_init__(self) -> None:
        for name in ("samples", "iterations"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"refinement {name} must be a positive integer, got {value!r}")
        for name, ok, allowed in (("noise", lambda v: v >= 0, ">= 0 m/s"), ("knot_s", lambda v: v > 0, "> 0 s"),
                                  ("shrink", lambda v: 0 < v <= 1, "in (0, 1]"), ("elite", lambda v: 0 < v <= 1, "in (0, 1]")):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (np.isfinite(value) and ok(value)):
                raise ConfigError(f"refinement {name} must be {allowed}, got {value!r}")


def plan_costs(controls: torch.Tensor, scenario: Scenario, route: Route | None, margin: float) -> torch.Tensor:
    """``controls [M, 2, T]`` m/s of ``scenario`` (world frame) -> costs ``[M]`` (module
    docstring); ``route``: the scenario's route (world frame), or ``None`` for the straight
    distance; ``margin`` m: the wall margin beyond the robot's radius."""
    dt = scenario.dt
    x = _positions(controls, scenario)  # [M, 2, T+1] m
    states = x[:, :, 1:].transpose(1, 2)  # [M, T, 2]
    if route is None:
        gx, gy = (float(g) for g in scenario.goal)
        left = ((x[:, 0, 1:] - gx).square() + (x[:, 1, 1:] - gy).square()).sqrt()  # [M, T] (torch's norm over 2 is slow)
    else:
        left = route.distance_to_goal(states)
    cost = left[:, -1] + PROGRESS * left.mean(-1)
    if scenario.static is not None:
        d = scenario.static.distance(states)  # [M, T] (a jump across a wall passes within a step of it)
        intrusion = WALL * (scenario.robot.radius + margin - d).clamp_min(0) + CONTACT * (scenario.robot.radius - d).clamp_min(0)
        cost = cost + dt * intrusion.sum(-1)
    people = torch.as_tensor(scenario.known_obstacles, dtype=x.dtype)  # [Q, 2, T+1], NaN where absent
    if people.shape[0]:
        gap = _gaps(x, people)
        intrusion = PEOPLE * (scenario.barrier_radius - gap).clamp_min(0)
        intrusion = intrusion + COLLISION * (scenario.collision_radius + COLLISION_MARGIN - gap).clamp_min(0)
        cost = cost + dt * torch.nan_to_num(intrusion, nan=0.0).sum((1, 2))
    change = controls.diff(dim=-1)
    if scenario.robot.dynamics == "unicycle":  # a speed change it cannot make: counting on it, a plan runs into walls
        cost = cost + BRAKING * (change[:, 0].abs() - scenario.robot.a_max * dt).clamp_min(0).sum(-1)
    return cost + SMOOTH * dt * change.pow(2).sum((1, 2))


def _positions(controls: torch.Tensor, scenario: Scenario) -> torch.Tensor:
    """``controls [M, 2, T]`` of the scenario's robot from its start -> positions ``[M, 2, T+1]`` m."""
    start = torch.as_tensor(scenario.start, dtype=controls.dtype).expand(len(controls), 2)
    return _robot(scenario, len(controls), controls.dtype).rollout(start, controls)


def _gaps(x: torch.Tensor, people: torch.Tensor) -> torch.Tensor:
    """Positions ``x [M, 2, T+1]`` and ``people [Q, 2, T+1]`` m -> centre distances ``[M, Q, T]``
    m at t = 1 … T (NaN where a person is absent)."""
    dx = x[:, None, 0, 1:] - people[None, :, 0, 1:]
    dy = x[:, None, 1, 1:] - people[None, :, 1, 1:]
    return (dx * dx + dy * dy).sqrt()  # torch's norm over 2 is slow


def _robot(scenario: Scenario, n: int, dtype):
    """The scenario's robot from its start, for ``n`` control sequences, as positions
    (:func:`~cobl.dynamics.planar`)."""
    robot = scenario.robot.model(scenario.dt)
    if isinstance(robot, SingleIntegrator):
        return robot
    x0 = torch.as_tensor(scenario.robot.initial_state(scenario.start, scenario.goal), dtype=dtype).expand(n, -1)
    return planar(robot, x0)


def _limit(controls: torch.Tensor, scenario: Scenario) -> torch.Tensor:
    """``controls [M, 2, T]`` within the scenario's robot's limits (its speed disc for the
    single integrator) and leaving its known motion as the planner's plans do
    (:func:`~cobl.dynamics.start_from`), so that what is refined is what will be executed."""
    robot = scenario.robot.model(scenario.dt)
    if isinstance(robot, SingleIntegrator):
        max_speed = scenario.robot.max_speed
        speed = controls.square().sum(dim=1, keepdim=True).sqrt()  # torch's norm over 2 is slow
        limited = controls * (max_speed / speed.clamp_min(max_speed))
    else:
        x0 = torch.as_tensor(scenario.robot.initial_state(scenario.start, scenario.goal), dtype=controls.dtype)
        limited = robot.limit(controls, x0.expand(len(controls), -1))
    if scenario.robot.start_ramp(scenario.dt) is None:
        return limited
    return torch.as_tensor(start_from(limited.numpy(), scenario.robot, scenario.dt), dtype=controls.dtype)


def route_walk(scenario: Scenario, route: Route | None, delay: float = 0.0) -> np.ndarray:
    """``[2, T]`` m/s: ``route`` (``None``: the straight line to the goal) walked after standing
    ``delay`` s, at ``WALK_SPEED`` or at the speed that covers it in the rest of the horizon
    where that is faster, within the robot's speed limit; standing at the goal."""
    return route_walks(scenario, route, (delay,))[0]


def route_walks(scenario: Scenario, route: Route | None, delays) -> np.ndarray:
    """``[len(delays), 2, T]`` m/s: the :func:`route_walk` after each of ``delays`` s, turned
    into the robot's controls in one batch."""
    vertices = np.stack([scenario.start, scenario.goal]) if route is None else route.vertices
    length = float(np.linalg.norm(np.diff(vertices, axis=0), axis=1).sum())
    velocities = []
    for delay in delays:
        wait = min(int(round(delay / scenario.dt)), scenario.horizon - 1)
        speed = min(max(WALK_SPEED, length / ((scenario.horizon - wait) * scenario.dt)), scenario.robot.max_speed)
        velocities.append(np.concatenate([np.zeros((2, wait)), walk(vertices, scenario.horizon - wait, scenario.dt, speed)], axis=1))
    return _walk_controls(scenario, np.stack(velocities))


def people_walk(scenario: Scenario, route: Route, margin: float) -> np.ndarray | None:
    """``[2, T]`` m/s: the fastest walk among the known people and the static geometry
    (:func:`~cobl.geometry.timed_walk.timed_walk` at the robot's speed limit, keeping the
    barrier radius from everyone, else the collision radius + ``COLLISION_MARGIN``, and the
    robot's radius + ``margin`` from the geometry; at most ``NEAR_SPEED`` within ``NEAR_BAND``
    beyond that clearance of anyone in its first ``NEAR_TIME``), or ``None`` where none keeps
    them. The robot executes a plan's first steps only: a swerving person can surprise it there,
    while the rest of the plan is made again with what it sees then."""
    points = timed_walk(scenario.start, scenario.goal, scenario.known_obstacles, scenario.dt, scenario.robot.max_speed,
                        (scenario.barrier_radius, scenario.collision_radius + COLLISION_MARGIN), scenario.static,
                        scenario.robot.radius + margin, route.vertices,
                        None if route.to_goal is None else route.distance_to_goal, NEAR_SPEED, NEAR_BAND, NEAR_TIME)
    return None if points is None else _walk_controls(scenario, (np.diff(points, axis=1) / scenario.dt)[None])[0]


def _walk_controls(scenario: Scenario, velocities: np.ndarray) -> np.ndarray:
    """``velocities [K, 2, T]`` m/s from the start -> the scenario's robot's controls ``[K, 2, T]``
    that track them: the velocities themselves for the single integrator, else the controls
    of the walks' positions (``controls_from_positions``, all K in one pass over time) within
    its limits, from where it starts."""
    robot = scenario.robot.model(scenario.dt)
    if isinstance(robot, SingleIntegrator):
        return velocities
    start = np.broadcast_to(np.asarray(scenario.start, np.float64)[None, :, None], (len(velocities), 2, 1))
    points = np.concatenate([start, start + np.cumsum(velocities, axis=-1) * scenario.dt], axis=-1)
    _, controls = robot.controls_from_positions(torch.as_tensor(points))
    return _limit(controls, scenario).numpy()


def start_walk(scenario: Scenario, route: Route | None, margin: float) -> np.ndarray:
    """``[2, T]`` m/s: the walk the refinement starts from beside the plans. The cheapest
    (:func:`plan_costs`) of the :func:`route_walk` s after each of :data:`WALK_DELAYS` (a person
    in a door or in the way: the walk that lets them pass first); among static geometry, where
    every one of them comes within a person's collision radius (+ ``COLLISION_MARGIN``), the
    :func:`people_walk` where it is cheaper (people who cross the door one after another: a
    walk that steps aside, waits and goes). That walk only for a single integrator, whose
    controls are its velocities: it turns and stops on the spot, which a unicycle's or a double
    integrator's controls cannot follow."""
    walks = route_walks(scenario, route, WALK_DELAYS)
    with torch.no_grad():
        limited = _limit(torch.as_tensor(walks, dtype=DTYPE), scenario)
        costs = plan_costs(limited, scenario, route, margin)
        best = walks[int(costs.argmin())]
        holonomic = scenario.robot.dynamics == "single-integrator"
        if route is None or not scenario.num_obstacles or not holonomic:
            return best
        people = torch.as_tensor(scenario.known_obstacles, dtype=DTYPE)
        gap = torch.nan_to_num(_gaps(_positions(limited, scenario), people), nan=float("inf"))
        if bool((gap.amin((1, 2)) >= scenario.collision_radius + COLLISION_MARGIN).any()):
            return best
        timed = people_walk(scenario, route, margin)
        if timed is None:
            return best
        cost = plan_costs(_limit(torch.as_tensor(timed[None], dtype=DTYPE), scenario), scenario, route, margin)
    return timed if float(cost[0]) < float(costs.min()) else best


def refine(controls: np.ndarray, scenario: Scenario, route: Route | None, margin: float,
           config: Refinement, seed: int, keys=None) -> np.ndarray:
    """``controls [n, 2, T]`` m/s, each refined on its own (module docstring; all ``n``, and the
    route walk where ``config.walk_start``, in one batch) -> ``[n, 2, T]``. Reproducible: plan
    j's perturbations depend only on ``seed``, j (its sample number: ``keys[j]``, default j) and
    the scenario's name, the walk's on ``seed`` and the name, so sample j of a plan is the same
    however many are drawn."""
    n = len(controls)
    starts = np.asarray(controls, dtype=np.float64)
    keys = list(range(n)) if keys is None else [int(k) for k in keys]
    if len(keys) != n:
        raise ValueError(f"{len(keys)} keys for {n} plans")
    if config.walk_start:
        starts = np.concatenate([starts, start_walk(scenario, route, margin)[None]])
        keys.append(WALK_KEY)
    best, best_cost = _search(starts, keys, scenario, route, margin, config, seed)
    if config.walk_start:
        walked = best_cost[:n] > best_cost[n]
        best = torch.where(walked[:, None, None], best[n:], best[:n])
    return best.double().numpy()


def _search(controls: np.ndarray, keys: list[int], scenario: Scenario, route: Route | None, margin: float,
            config: Refinement, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The cross-entropy method from each of ``controls [n, 2, T]`` m/s, start j drawing its
    perturbations from stream ``keys[j]`` -> the cheapest sequences seen ``[n, 2, T]`` and
    their costs ``[n]``."""
    n, _, T = controls.shape
    M = config.samples
    generators = [torch.Generator().manual_seed(int(np.random.SeedSequence([seed, key, *scenario.name.encode()]).generate_state(1)[0]))
                  for key in keys]
    knots = int(np.ceil(T * scenario.dt / config.knot_s)) + 1
    where = torch.linspace(0, knots - 1, T, dtype=DTYPE)
    low = where.floor().long().clamp(max=knots - 2)
    frac = where - low
    elite = max(1, int(round(config.elite * M)))
    with torch.no_grad():
        mean = _limit(torch.as_tensor(controls, dtype=DTYPE), scenario)  # [n, 2, T], as the trials are
        best = mean.clone()
        best_cost = plan_costs(best, scenario, route, margin)
        noise = config.noise
        for _ in range(config.iterations):
            k = torch.stack([torch.randn((M, 2, knots), generator=g, dtype=DTYPE) for g in generators]) * noise
            perturbation = k[..., low] * (1 - frac) + k[..., low + 1] * frac
            perturbation[:, 0] = 0.0  # the mean itself
            trial = _limit((mean[:, None] + perturbation).reshape(n * M, 2, T), scenario)
            cost = plan_costs(trial, scenario, route, margin).reshape(n, M)
            trial = trial.reshape(n, M, 2, T)
            order = cost.argsort(dim=1)
            rows = torch.arange(n)
            better = cost[rows, order[:, 0]] < best_cost
            best = torch.where(better[:, None, None], trial[rows, order[:, 0]], best)
            best_cost = torch.where(better, cost[rows, order[:, 0]], best_cost)
            mean = torch.gather(trial, 1, order[:, :elite, None, None].expand(n, elite, 2, T)).mean(1)
            noise *= config.shrink
    return best, best_cost
