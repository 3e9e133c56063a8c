"""CBF-QP baseline (paper §V-B): a per-step CBF safety filter on a straight-line nominal.

At every step t, with robot position ``x_t``:

* nominal: ``u_nom = (goal − x_t) / ((T − t)·dt)`` m/s, the constant velocity that would reach
  the goal exactly at ``t = T`` from where the robot is now (at t = 0 it is the straight-line
  planner's velocity; it re-plans from the current position at every step);
* for each considered obstacle q, joint single-integrator CBF (robot ẋ = u, obstacle ẋ_q = u_q)
  with ``h = ‖x − x_q‖² − r²`` (r = ``scenario.barrier_radius``), ``∇h = 2(x − x_q)``,
  ``ḣ = ∇h·(u − u_q)``, and the constraint ``∇h·(u − u_q) + α·h ≥ 0`` (linear class-K α·h);
* QP ``min ‖u − u_nom‖²`` subject to those constraints and ``|u_i| ≤ max_speed`` (box
  constraints on each component), solved with :func:`qpsolvers.solve_qp` (OSQP by default);
* speed limit: the solution is scaled down to norm ``max_speed`` (the robot's speed limit,
  default :data:`~cobl.planners.base.MAX_SPEED` = 2 m/s) when it is faster (the box holds
  ``‖u‖ ≤ √2·max_speed`` only). Such a step may then violate the CBF constraint: the robot
  cannot move fast enough to keep it.

Static geometry (``scenario.static``: walls, polygons, maps): one more row at every step, the
half-plane of the distance gradient, ``n·u ≥ −α·(d(x) − r_robot − wall_margin)`` with ``d`` the
signed distance and ``n = ∇d`` (a static obstacle's CBF: ``h = d − r_robot − wall_margin``,
``ḣ = n·u``), so the robot's disc keeps ``wall_margin`` from it; with the people's rows in one QP.

Other robots (``scenario.robot``): a **unicycle** is filtered at its look-ahead point
``p_l = p + l·(cos θ, sin θ)`` (``lookahead`` l m ahead of its centre), which moves as a single
integrator, ``ṗ_l = J(θ)·(v, ω)`` with ``J = [[cos θ, −l·sin θ], [sin θ, l·cos θ]]`` (invertible
for l > 0): the rows above at ``p_l`` (the people's barrier radius and the wall margin grown by
l, so that the centre keeps them) become rows in (v, ω) through ``J``, the nominal is
``J⁻¹·u_nom``, and the box is v ∈ [0, max_speed], |ω| ≤ ω_max; a position barrier has relative
degree 2 in ω at the centre, 1 at the look-ahead point. A **double integrator** is filtered on
its acceleration by second-order (high-order) CBFs: with ``d = x − x_q``, ``w = v − v_q`` (the
people's acceleration taken as 0), ``h = ‖d‖² − r²``, ``ḣ = 2d·w``, ``ḧ = 2‖w‖² + 2d·a``, the row
``ḧ + (α₁ + α₂)·ḣ + α₁α₂·h ≥ 0`` (α₁ = α₂ = ``alpha``), and for the walls ``n·a + (α₁ + α₂)·n·v
+ α₁α₂·(d − r) ≥ 0`` (the wall's curvature neglected); nominal ``(u_nom − v)/dt``, box
``|a_i| ≤ a_max``, then the robot's bounds (``DoubleIntegrator.limit``). Both are integrated
exactly through the robot's dynamics.

Considered obstacles: ``"nearest"`` (the paper's setting: the present obstacle with the smallest
centre distance at step t) or ``"all"`` present ones. Only ``scenario.known_obstacles`` are used;
NaN entries mean the obstacle is absent at that step and it is ignored. The obstacle velocity
``u_q`` at step t is ``scenario.known_obstacle_velocities[q, :, t]``; where that is NaN (the
obstacle disappears at t+1) the previous step's velocity is used, and 0 if there is none.

Infeasibility: if the hard QP has no solution (conflicting half-planes, a box that excludes them,
the robot exactly on an obstacle centre or already deep inside a barrier, or a solver failure),
the step is counted in ``last_infeasible_steps`` and the least-violating control is used
instead: the slack QP
``min ½‖u − u_nom‖² + ½ρ‖s‖²`` s.t. ``∇h_q·(u − u_q) + α·h_q + s_q ≥ 0``, ``s ≥ 0``, with the
box kept hard (ρ = ``slack_weight``, 1e6 by default, so the constraint violation is minimised in
the least-squares sense first and the distance to the nominal only breaks ties; it is solved
exactly as a bounded least-squares problem, see :meth:`CBFQPPlanner._least_violating`).
OSQP's "primal infeasible" warnings are silenced: the planner counts those steps instead, in
``Plan.info`` (``qp_infeasible_steps``, ``speed_limited_steps``: totals over the plan's
samples), which the benchmark sums into ``results.json``.

Symmetric deadlock: when the nominal relative velocity ``u_nom − u_q`` is exactly anti-parallel
to ``∇h`` (a head-on encounter) the QP solution has no lateral component, so the robot just
slows down / backs away along the line and never goes around the obstacle; this is the exact
solution of the QP, not a solver defect. ``symmetry_breaking`` (radians, default 1e-3) is a
generic, documented rule: when an active constraint's ``∇h`` is (anti-)parallel to
``u_nom − u_q`` (|sin| < 1e-9) the nominal is rotated clockwise by that angle (pass on the
right) before solving. It acts only on exact alignment, standing in for the numerical
asymmetry a real solver sees; 0 gives the exact QP, which deadlocks head-on.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import warnings

import numpy as np
import scipy.sparse as sp
from scipy.optimize import lsq_linear
from qpsolvers import solve_qp

from cobl.errors import ConfigError
from cobl.planners.base import MAX_SPEED, BasePlanner, check_speed_limit, limit_speed
from cobl.types import Plan, Scenario

_PARALLEL_TOL = 1e-9


def _osqp_polish_key() -> str:
    """OSQP renamed its ``polish`` setting to ``polishing`` in 1.0 (the old name warns)."""
    try:
        major = int(importlib.metadata.version("osqp").split(".")[0])
    except (importlib.metadata.PackageNotFoundError, ValueError):
        return "polish"
    return "polishing" if major >= 1 else "polish"


_OSQP_POLISH = _osqp_polish_key()


def project_single_constraint(u_nom: np.ndarray, a: np.ndarray, b: float) -> np.ndarray:
    """Closed-form ``argmin_u ‖u − u_nom‖² s.t. a·u ≥ b``: ``u_nom + max(0, b − a·u_nom)/‖a‖² · a``.

    ``u_nom``, ``a``: ``[d]``; ``b`` scalar. Raises ``ValueError`` if ``a = 0`` (the constraint is
    then either void or infeasible).
    """
    u_nom = np.asarray(u_nom, dtype=np.float64)
    a = np.asarray(a, dtype=np.float64)
    norm2 = float(a @ a)
    if norm2 == 0.0:
        raise ValueError("constraint normal a must be non-zero")
    return u_nom + max(0.0, float(b) - float(a @ u_nom)) / norm2 * a


def obstacles_at(known: np.ndarray, velocities: np.ndarray, t: int) -> tuple[np.ndarray, np.ndarray]:
    """Present obstacles at step t: positions ``[P, 2]`` m and velocities ``[P, 2]`` m/s.

    ``known [Q, 2, T+1]``, ``velocities [Q, 2, T]``. An obstacle is present when its position at t
    is finite. Its velocity is ``velocities[:, :, t]`` when finite, else the last finite one before
    t, else 0 (e.g. it is seen only at its last step).
    """
    if known.shape[0] == 0:
        return np.zeros((0, 2)), np.zeros((0, 2))
    pos = known[:, :, t]
    present = np.all(np.isfinite(pos), axis=1)
    vel = np.zeros_like(pos)
    T = velocities.shape[-1]
    for q in np.flatnonzero(present):
        for s in range(min(t, T - 1), -1, -1):
            v = velocities[q, :, s]
            if np.all(np.isfinite(v)):
                vel[q] = v
                break
    return pos[present], vel[present]


class CBFQPPlanner(BasePlanner):
    """CBF-QP safety filter on a re-planned straight-line nominal (see module docstring).

    Args:
        alpha: class-K gain α > 0 in ``ḣ + α·h ≥ 0`` (1/s); default 1.0. For the single
            integrator with obstacles moving at constant velocity over a step, the relative
            offset d moves by ``dt·w`` (w = u − u_q), so ``h_{t+1} = h_t + dt·ḣ + dt²‖w‖² ≥
            (1 − α·dt)·h_t``: any ``α·dt ≤ 1`` also keeps h ≥ 0 at the sample times. α = 1
            (α·dt = 0.1 at dt = 0.1 s) leaves a 0.9 margin factor and does not depend on the
            scene's scale; α·dt = 1 lets the robot ride exactly on h = 0, where rounding
            already reads as a collision (centre distance 1 − 1e-16 on the single-agent scene).
        obstacles: ``"nearest"`` (paper) or ``"all"``.
        max_speed: m/s, the robot's speed limit (default 2): box ``|u_x|, |u_y| ≤ max_speed``
            in the QP, then the solution's norm is capped at it.
        solver: qpsolvers backend name (``"osqp"``).
        slack_weight: ρ of the least-violation fallback.
        symmetry_breaking: radians (default 1e-3); 0 disables the head-on deadlock perturbation.
        wall_margin: m the robot's disc keeps from static geometry (default 0.1).
        lookahead: m, how far ahead of a unicycle's centre it is filtered (default 0.2).
        solver_options: extra keyword options for the backend (defaults make OSQP accurate
            to ~1e-9: ``eps_abs=1e-10, eps_rel=1e-10``, polishing on: the setting is
            ``polishing`` from OSQP 1.0 on, ``polish`` before).

    After :meth:`filter_sequence` (and :meth:`plan`), ``last_infeasible_steps`` lists the steps
    t where the hard QP had no solution and the fallback was used, and ``last_limited_steps``
    those whose solution was scaled down to the speed limit. Deterministic.
    """

    name = "cbf-qp"
    deterministic = True
    robots = ("single-integrator", "unicycle", "double-integrator")

    def __init__(
        self,
        alpha: float = 1.0,
        obstacles: str = "nearest",
        max_speed: float = MAX_SPEED,
        solver: str = "osqp",
        slack_weight: float = 1e6,
        symmetry_breaking: float = 1e-3,
        wall_margin: float = 0.1,
        solver_options: dict | None = None,
        lookahead: float = 0.2,
    ) -> None:
        if not (np.isfinite(alpha) and alpha > 0):
            raise ConfigError(f"alpha must be positive, got {alpha!r}")
        if obstacles not in ("nearest", "all"):
            raise ConfigError(f"obstacles must be 'nearest' or 'all', got {obstacles!r}")
        if not (np.isfinite(slack_weight) and slack_weight > 0):
            raise ConfigError(f"slack_weight must be positive, got {slack_weight!r}")
        if not (np.isfinite(symmetry_breaking) and symmetry_breaking >= 0):
            raise ConfigError(f"symmetry_breaking must be >= 0, got {symmetry_breaking!r}")
        if not (np.isfinite(wall_margin) and wall_margin >= 0):
            raise ConfigError(f"wall_margin must be >= 0 m, got {wall_margin!r}")
        if not (np.isfinite(lookahead) and lookahead > 0):
            raise ConfigError(f"lookahead must be positive, got {lookahead!r}")
        self.lookahead = float(lookahead)
        self.wall_margin = float(wall_margin)
        self.alpha = float(alpha)
        self.obstacles = obstacles
        self.max_speed = check_speed_limit(max_speed)
        self.solver = solver
        self.slack_weight = float(slack_weight)
        self.symmetry_breaking = float(symmetry_breaking)
        options = {"eps_abs": 1e-10, "eps_rel": 1e-10, _OSQP_POLISH: True, "max_iter": 20000} if solver == "osqp" else {}
        options.update(solver_options or {})
        self.solver_options = options
        self.last_infeasible_steps: list[int] = []
        self.last_limited_steps: list[int] = []

    # ------------------------------------------------------------------ constraints
    def constraints(self, x: np.ndarray, x_q: np.ndarray, u_q: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """CBF rows ``A u ≥ b`` for obstacles ``x_q [P, 2]`` m moving at ``u_q [P, 2]`` m/s:
        ``A = 2(x − x_q)``, ``b = A·u_q − α·(‖x − x_q‖² − r²)``. Returns ``A [P, 2]``, ``b [P]``."""
        diff = x[None, :] - x_q
        A = 2.0 * diff
        h = np.sum(diff**2, axis=1) - radius**2
        b = np.sum(A * u_q, axis=1) - self.alpha * h
        return A, b

    def wall_constraint(self, x: np.ndarray, scenario: Scenario, extra: float = 0.0) -> tuple[np.ndarray, float]:
        """The static geometry's row ``n·u ≥ b`` at ``x [2]`` m: ``n = ∇d(x)``,
        ``b = −α·(d(x) − robot radius − wall_margin − extra)``. Returns ``(n [1, 2], b)``."""
        n, h = self._wall(x, scenario, extra)
        return n, -self.alpha * h

    def _wall(self, x: np.ndarray, scenario: Scenario, extra: float = 0.0) -> tuple[np.ndarray, float]:
        """``(n = ∇d(x) [1, 2], h = d(x) − robot radius − wall_margin − extra)`` at ``x [2]`` m."""
        import torch

        d, n = scenario.static.distance_and_gradient(torch.as_tensor(x[None], dtype=torch.float64))
        return n.numpy(), float(d[0]) - scenario.robot.radius - self.wall_margin - extra

    def select(self, x: np.ndarray, x_q: np.ndarray, u_q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.obstacles == "all" or x_q.shape[0] <= 1:
            return x_q, u_q
        k = int(np.argmin(np.linalg.norm(x_q - x[None, :], axis=1)))
        return x_q[k : k + 1], u_q[k : k + 1]

    # ------------------------------------------------------------------ QP
    def filter(self, u_nom: np.ndarray, A: np.ndarray, b: np.ndarray, lb: np.ndarray | None = None,
               ub: np.ndarray | None = None) -> tuple[np.ndarray, bool]:
        """``argmin ‖u − u_nom‖²`` s.t. ``A u ≥ b`` and the box ``lb ≤ u ≤ ub`` (default
        ``±max_speed``); returns ``(u, feasible)``."""
        lb = np.full(2, -self.max_speed) if lb is None else np.asarray(lb, dtype=np.float64)
        ub = np.full(2, self.max_speed) if ub is None else np.asarray(ub, dtype=np.float64)
        if A.shape[0] == 0:
            return np.clip(u_nom, lb, ub), True
        if np.all(A @ u_nom >= b) and np.all((u_nom >= lb) & (u_nom <= ub)):
            # The nominal is feasible, hence the exact optimum: skip the solver (faster, and
            # OSQP >= 1.0 prints a "Polishing not needed" line for every inactive-set solve).
            return u_nom.copy(), True
        with warnings.catch_warnings():  # "primal infeasible": counted by the caller instead
            warnings.simplefilter("ignore", UserWarning)
            u = solve_qp(
                sp.csc_matrix(np.eye(2)), -u_nom, sp.csc_matrix(-A), -b, lb=lb, ub=ub,
                solver=self.solver, **self.solver_options,
            )
        if u is not None and np.all(np.isfinite(u)) and np.all(A @ u - b >= -1e-6 * (1.0 + np.abs(b))):
            return np.asarray(u, dtype=np.float64), True
        return self._least_violating(u_nom, A, b, lb, ub), False

    def _least_violating(self, u_nom, A, b, lb, ub) -> np.ndarray:
        """The slack QP of the module docstring, solved exactly as a bounded least-squares
        problem (OSQP does not converge on it: ρ = 1e6 makes it too ill-conditioned).

        With the surplus ``w = A u + s − b ≥ 0``, the optimal slack is ``s = b − A u + w`` and
        ``½‖u − u_nom‖² + ½ρ‖s‖²`` becomes ``½‖M z − r‖²`` over ``z = (u, w)``:
        ``M = [[I, 0], [√ρ A, −√ρ I]]``, ``r = (u_nom, √ρ b)``, with ``u`` in the box and
        ``w ≥ 0``; :func:`scipy.optimize.lsq_linear` (BVLS, an active-set method) solves it.
        """
        m = A.shape[0]
        root = np.sqrt(self.slack_weight)
        M = np.block([[np.eye(2), np.zeros((2, m))], [root * A, -root * np.eye(m)]])
        r = np.concatenate([u_nom, root * b])
        lo = np.concatenate([lb, np.zeros(m)])
        hi = np.concatenate([ub, np.full(m, np.inf)])
        res = lsq_linear(M, r, bounds=(lo, hi), method="bvls", tol=1e-12)
        z = np.asarray(res.x, dtype=np.float64)
        if not np.all(np.isfinite(z[:2])):
            return np.clip(u_nom, lb, ub)
        return np.clip(z[:2], lb, ub)

    def _break_symmetry(self, u_nom: np.ndarray, A: np.ndarray, b: np.ndarray, u_q: np.ndarray) -> np.ndarray:
        if self.symmetry_breaking == 0.0:
            return u_nom
        for a, bb, uq in zip(A, b, u_q):
            rel = u_nom - uq
            na, nr = np.linalg.norm(a), np.linalg.norm(rel)
            if na == 0 or nr == 0 or a @ u_nom >= bb:
                continue
            if abs(a[0] * rel[1] - a[1] * rel[0]) / (na * nr) < _PARALLEL_TOL:
                c, s = np.cos(-self.symmetry_breaking), np.sin(-self.symmetry_breaking)
                return np.array([c * u_nom[0] - s * u_nom[1], s * u_nom[0] + c * u_nom[1]])
        return u_nom

    # ------------------------------------------------------------------ planning
    def plan(self, scenario: Scenario, n_samples: int = 1, seed: int = 0) -> Plan:
        plan = super().plan(scenario, n_samples, seed)
        info = {"qp_infeasible_steps": n_samples * len(self.last_infeasible_steps),
                "speed_limited_steps": n_samples * len(self.last_limited_steps)}
        return dataclasses.replace(plan, info=info)

    def _plan(self, scenario: Scenario, n_samples: int, rng: np.random.Generator) -> np.ndarray:
        controls = self.filter_sequence(scenario)
        return np.broadcast_to(controls, (n_samples, 2, scenario.horizon)).copy()

    def filter_sequence(self, scenario: Scenario, nominal: np.ndarray | None = None) -> np.ndarray:
        """Run the filter along the horizon: ``[2, T]`` m/s safe controls.

        ``nominal [2, T]`` m/s is the control to track at each step (e.g. a learned plan's
        velocities, as for the Diffuser baseline); ``None`` re-plans the straight line to the
        goal from the current position at every step (the CBF-QP baseline). Every control
        respects the speed limit ``max_speed``; a nominal with a NaN or inf is returned as it
        is (the plan is then invalid, not silently repaired).
        """
        T, dt = scenario.horizon, scenario.dt
        if nominal is not None and np.shape(nominal) != (2, T):
            raise ValueError(f"nominal controls must have shape [2, {T}], got {np.shape(nominal)}")
        if nominal is not None and not np.all(np.isfinite(nominal)):
            self.last_infeasible_steps, self.last_limited_steps = [], []
            return np.array(nominal, dtype=np.float64)
        self.last_infeasible_steps = []
        self.last_limited_steps = []
        if scenario.robot.dynamics == "unicycle":
            return self._unicycle_sequence(scenario, nominal)
        if scenario.robot.dynamics == "double-integrator":
            return self._double_integrator_sequence(scenario, nominal)
        known = scenario.known_obstacles
        velocities = scenario.known_obstacle_velocities
        x = scenario.start.copy()
        controls = np.zeros((2, T))
        for t in range(T):
            u_nom = (scenario.goal - x) / ((T - t) * dt) if nominal is None else np.asarray(nominal[:, t], dtype=np.float64)
            x_q, u_q = self.select(x, *obstacles_at(known, velocities, t))
            A, b = self.constraints(x, x_q, u_q, scenario.barrier_radius)
            if scenario.static is not None:
                row, bound = self.wall_constraint(x, scenario)
                A, b, u_q = np.vstack([A, row]), np.append(b, bound), np.vstack([u_q, np.zeros((1, 2))])
            u_nom = self._break_symmetry(u_nom, A, b, u_q)
            u, feasible = self.filter(u_nom, A, b)
            if not feasible:
                self.last_infeasible_steps.append(t)
            u, limited = limit_speed(u, self.max_speed)
            if limited:
                self.last_limited_steps.append(t)
            controls[:, t] = u
            x = x + dt * u
        return controls

    def _unicycle_sequence(self, scenario: Scenario, nominal: np.ndarray | None) -> np.ndarray:
        """:meth:`filter_sequence` for a unicycle: the filter at its look-ahead point (module
        docstring) -> ``[2, T]`` (v m/s, ω rad/s)."""
        import torch

        T, dt, l = scenario.horizon, scenario.dt, self.lookahead
        robot = scenario.robot
        model = robot.model(dt)
        known, velocities = scenario.known_obstacles, scenario.known_obstacle_velocities
        state = robot.initial_state(scenario.start, scenario.goal)
        lb, ub = np.array([model.v_min, -model.omega_max]), np.array([model.v_max, model.omega_max])
        controls = np.zeros((2, T))
        for t in range(T):
            cos, sin = np.cos(state[2]), np.sin(state[2])
            point = state[:2] + l * np.array([cos, sin])
            w_nom = (scenario.goal - point) / ((T - t) * dt) if nominal is None else np.asarray(nominal[:, t], dtype=np.float64)
            x_q, u_q = self.select(point, *obstacles_at(known, velocities, t))
            A, b = self.constraints(point, x_q, u_q, scenario.barrier_radius + l)
            if scenario.static is not None:
                row, bound = self.wall_constraint(point, scenario, extra=l)
                A, b, u_q = np.vstack([A, row]), np.append(b, bound), np.vstack([u_q, np.zeros((1, 2))])
            w_nom = self._break_symmetry(w_nom, A, b, u_q)
            J = np.array([[cos, -l * sin], [sin, l * cos]])
            u, feasible = self.filter(np.linalg.solve(J, w_nom), A @ J, b, lb, ub)
            if not feasible:
                self.last_infeasible_steps.append(t)
            controls[:, t] = u
            state = model.step(torch.as_tensor(state)[None], torch.as_tensor(u)[None])[0].numpy()
        return controls

    def _double_integrator_sequence(self, scenario: Scenario, nominal: np.ndarray | None) -> np.ndarray:
        """:meth:`filter_sequence` for a double integrator: second-order CBFs on its
        acceleration (module docstring) -> ``[2, T]`` m/s²."""
        import torch

        T, dt, k1, k2 = scenario.horizon, scenario.dt, self.alpha, self.alpha
        robot = scenario.robot
        model = robot.model(dt)
        known, velocities = scenario.known_obstacles, scenario.known_obstacle_velocities
        state = robot.initial_state(scenario.start, scenario.goal)
        bound = np.full(2, model.a_max)
        controls = np.zeros((2, T))
        for t in range(T):
            p, v = state[:2], state[2:]
            v_nom = (scenario.goal - p) / ((T - t) * dt) if nominal is None else np.asarray(nominal[:, t], dtype=np.float64)
            x_q, u_q = self.select(p, *obstacles_at(known, velocities, t))
            d, w = p[None] - x_q, v[None] - u_q  # [P, 2]
            h = np.sum(d * d, axis=1) - scenario.barrier_radius**2
            A = 2.0 * d
            b = -2.0 * np.sum(w * w, axis=1) - (k1 + k2) * 2.0 * np.sum(d * w, axis=1) - k1 * k2 * h
            if scenario.static is not None:
                n, hw = self._wall(p, scenario)
                A, b = np.vstack([A, n]), np.append(b, -(k1 + k2) * float(n[0] @ v) - k1 * k2 * hw)
            a, feasible = self.filter((v_nom - v) / dt, A, b, -bound, bound)
            if not feasible:
                self.last_infeasible_steps.append(t)
            x0 = torch.as_tensor(state)[None]
            a = model.limit(torch.as_tensor(a)[None, :, None], x0)
            controls[:, t] = a[0, :, 0].numpy()
            state = model.rollout(x0, a)[0, :, -1].numpy()
        return controls
