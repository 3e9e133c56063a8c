"""CoBL-Diffusion: the guided reverse diffusion of paper Algorithm 1, behind the planner interface.

This is the one place where the model, the sampler and the rewards meet. :func:`guided_sample`
is Algorithm 1 written out line by line for a batch in which every sample may have its own
start, goal and obstacles; :class:`CoBLPlanner` batches whole benchmark suites through it.
"""

from __future__ import annotations

import copy
import time
import warnings
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from cobl.checkpoints import ROBOT_CHECKPOINTS, is_shipped
from cobl.config import GuidanceConfig
from cobl.devices import AutocastNetwork
from cobl.diffusion.forward import ForwardProcess
from cobl.diffusion.noise import sample_noise
from cobl.dynamics import SingleIntegrator, planar, start_from
from cobl.errors import ConfigError, OptionError
from cobl.geometry.route import Route, plan_route
from cobl.guidance import Guidance, ObstacleSet, StaticField
from cobl.models.unet1d import InferenceUnet
from cobl.options import REFINE_MODES, DiffusionOptions, GuidedOptions, guidance_config
from cobl.planners.base import Progress, check_request
from cobl.planners.diffusion_common import CheckpointPlanner, check_scenario, plans_in_chunks
from cobl.planners.refine import Refinement, refine
from cobl.planners.selection import best_of
from cobl.threads import onednn_convolutions, torch_threads
from cobl.types import Plan, Scenario


# Below this many samples per network call, sampling runs on one CPU thread: the per-step
# tensors are tiny, and torch's thread pool then costs more than it saves (measured on the
# 2-core reference machine: 0.14 s per plan with one thread, several times that with two
# threads when anything else is running).
SINGLE_THREAD_BELOW = 32
# Up to this many samples per network call, CPU convolutions use ATen's im2col kernel instead
# of oneDNN: oneDNN's per-call setup dominates such small convolutions (measured on the 2-core
# reference machine, one thread: 4 samples per call 149 -> 125 ms per sampling run, 2 samples
# 121 -> 71 ms); from 16 samples on oneDNN is several times faster.
IM2COL_UP_TO = 8
# The shipped checkpoint a CoBLPlanner samples unless told otherwise (cobl.checkpoints).
DEFAULT_CHECKPOINT = "cobl"
ROUTE_CACHE = 256  # routes kept per planner (a closed loop asks for a new one at every replan)
# m: with refine="close", a plan of these robots that ends farther than this from its goal is
# refined too (the closed loop's goal tolerance). Their models (12 000 training steps, the losses
# still falling) end many plans short of the goal or past it; on crossing-dev at 4 samples,
# seed 0, the unicycle's cobl-select goal error fell from 1.76 to 0.18 m and the double
# integrator's from 0.86 to 0.05 m (2026-12-22). Not the single integrator's: its reported
# tables and closed-loop protocols were measured without it (on crossing-dev 0.19 -> 0.05 m).
REFINE_SHORT_OF_GOAL_M = {"unicycle": 0.3, "double-integrator": 0.3}

NETWORKS = ("traced", "fused", "module")  # CoBLPlanner(network=...)
# From this many samples per call the fast network computes Mish as unet1d.exp_mish (measured:
# ATen's Mish kernel is the faster one on small tensors, the plain exp form on large ones).
EXP_MISH_FROM = 32


class FastNetwork:
    """The planner's denoiser for sampling: an :class:`~cobl.models.unet1d.InferenceUnet` of the
    model, its forward pass traced with TorchScript (``torch.jit.trace``, about 0.1 s, done
    once per planner on first use for small and once for large batches, see ``EXP_MISH_FROM``;
    a traced graph holds for every batch size). Called as
    ``network(u, states, biases)`` with ``biases`` from :meth:`step_biases`. ``amp_dtype``:
    the forward pass under CUDA autocast in that dtype (untraced), the output float32."""

    def __init__(self, model, trace: bool = True, amp_dtype: torch.dtype | None = None) -> None:
        self.unet = InferenceUnet(model)
        self.step_biases = self.unet.step_biases
        self._forwards: dict[bool, object] = {}
        self._trace = trace and amp_dtype is None
        self._amp_dtype = amp_dtype

    def __call__(self, u: torch.Tensor, states: torch.Tensor, biases: list[torch.Tensor]) -> torch.Tensor:
        large = u.shape[0] >= EXP_MISH_FROM
        if large not in self._forwards:
            self._forwards[large] = self._build(u, states, biases, large)
        return self._forwards[large](u, states, *biases)

    def _build(self, u, states, biases, fast_mish: bool):
        unet = self.unet

        def forward(u_, states_, *biases_):
            return unet(u_, states_, list(biases_), fast_mish=fast_mish)

        if self._amp_dtype is not None:
            return AutocastNetwork(forward, u.device, self._amp_dtype)
        if not self._trace:
            return forward
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return torch.jit.trace(forward, (u, states, *biases), check_trace=False)


def _guide(guidance: Guidance, process: ForwardProcess, dynamics, i: int, u, probe, start, goal, obstacles, final: bool = False,
           pushes=None):
    """Algorithm 1 lines 6–11 at diffusion step ``i``: ``iterations`` reward-gradient pushes on
    ``u [B, 2, T]``; the rewards are evaluated on ``probe`` (``u`` itself, or the predicted
    clean controls), which moves as the clean controls do. ``final``: ``u`` is the finished,
    noise-free plan (after the last step); it and the probe are pushed by ``g`` unscaled.
    ``pushes``: :meth:`Guidance.fused_pushes` where it applies. Returns the pushed ``u``."""
    c = guidance.config
    # u^i = √ᾱ_i·u^0 + noise: a push p on u^i moves the clean controls by p/√ᾱ_i.
    # noise_scaling: "none" pushes g (the paper), "signal" √ᾱ_i·g, "uncertainty" √ᾱ_i·√(1−ᾱ_i)·g.
    ab = float(process.schedule.alpha_bar[i])
    scale = {"signal": ab**0.5, "uncertainty": (ab * (1 - ab)) ** 0.5, "none": 1.0}[c.noise_scaling]
    clean_push = scale / ab**0.5
    if final:
        scale, clean_push, probe = 1.0, 1.0, u
    probe_shift = scale if c.evaluate_on == "sample" else clean_push
    if obstacles is not None and obstacles.static is not None:  # the geometry once per step
        obstacles = obstacles.with_static(obstacles.static.at_step(dynamics.rollout(start, probe), goal))
    if pushes is not None:  # the same loop, compiled (Guidance.fused_pushes)
        return pushes(u, probe, start, goal, scale, probe_shift, None if obstacles is None else obstacles.static)
    for _ in range(c.iterations):
        # 6.–9. x^i from x_s and the probe; rewards; gradient masked where W_k >= 0
        g = guidance.gradient(dynamics.rollout, start, probe, goal, obstacles)
        # 11. û^i = u^i + g (scaled)
        u = u + scale * g
        probe = probe + probe_shift * g
    return u


@torch.no_grad()
def guided_sample(
    model,
    process: ForwardProcess,
    sampler,
    dynamics,
    guidance: Guidance | None,
    start: torch.Tensor,
    goal: torch.Tensor,
    obstacles: ObstacleSet | None,
    noise: torch.Tensor,
    initial_states: torch.Tensor | None = None,
    warm: torch.Tensor | None = None,
    warm_steps: int = 0,
    initial: torch.Tensor | None = None,
    project=None,
) -> torch.Tensor:
    """Algorithm 1 for a batch. Returns controls ``[B, 2, T]`` (the robot's; m/s for the
    single integrator).

    Args:
        dynamics: the robot as positions, ``dynamics.rollout(start [B, 2], u) -> [B, 2, T+1]``
            m: a :class:`~cobl.dynamics.SingleIntegrator` or :func:`~cobl.dynamics.planar`'s
            view of another robot from its initial states.
        model: a :class:`~cobl.models.unet1d.TemporalUnet`, or a :class:`FastNetwork` of it
            (the same numbers up to float32 rounding, less overhead per call).
        start, goal: ``[B, 2]`` m (the planner's frame; the model was trained on windows that
            start at the origin).
        obstacles: per-sample obstacles (``None`` or ``guidance=None``: unguided).
        noise: ``[B, K + 1, 2, T]`` standard normal draws, K = ``len(sampler.timesteps)``: row
            0 is u^N, row k + 1 the noise of step k (see :mod:`cobl.diffusion.noise`).
        initial_states: ``[B, 2, T+1]`` m prior trajectory x^N; default the straight line.
        warm, warm_steps: a warm start (receding-horizon replanning): ``warm [B, 2, T]`` m/s
            clean controls (the previous plan, shifted) are noised to the visited step
            ``warm_steps`` from the end, u^i = √ᾱ_i·warm + √(1−ᾱ_i)·v⊙(noise row 0), and only
            the last ``warm_steps`` steps run, the first of them guided with ``warm`` as its
            clean estimate. ``warm_steps`` = 0 or ``warm=None``: the full reverse process.
        initial: ``[B, k]`` the initial-state features the model is told (a model trained for
            a unicycle or a double integrator); ``None`` for the single integrator.
        project: ``None``, or a map of controls ``[B, 2, T]`` into the robot's limits applied
            to the clean estimate of every step (``GuidanceConfig.limit_steps``): the state
            condition, the guidance's probe and the update then see plans the robot can drive.
    """
    B, T = start.shape[0], process.v.shape[0]
    dtype = start.dtype
    K = len(sampler.timesteps)
    first_step = 0  # position in sampler.timesteps where sampling starts
    if warm is not None and warm_steps > 0:
        if not 1 <= warm_steps < K:
            raise ConfigError(f"warm-start steps must be in [1, {K - 1}] for a {K}-step sampler, got {warm_steps}")
        first_step = K - warm_steps
    fast = isinstance(model, FastNetwork)
    if fast:
        # the step embeddings of every visited step at once (the condition's x_T − x_0 is the
        # goal from step 1 on; step 0 sees the prior trajectory's)
        visited = sampler.timesteps[first_step:]
        steps_all = torch.tensor(visited, dtype=torch.long, device=start.device).repeat_interleave(B)
        to_goal = goal - start
        if first_step == 0:
            prior = (initial_states[:, :, -1] - initial_states[:, :, 0]) if initial_states is not None else to_goal
            disp = torch.cat([prior, to_goal.repeat(K - 1, 1)])
        else:
            disp = to_goal.repeat(len(visited), 1)
        told = None if initial is None else initial.repeat(len(visited), 1)
        biases = [b.reshape(len(visited), B, *b.shape[1:]) for b in model.step_biases(steps_all, disp, told)]
    v = process.weights(start.new_zeros(1))
    guided = guidance is not None and guidance.active
    pushes = guidance.fused_pushes(dynamics.rollout, obstacles) if guided else None
    # 1. observe start x_s and goal x_g (arguments)
    # 2. u^N ~ N(0, V)
    noise = noise.to(dtype=dtype, device=start.device)
    u = v * noise[:, 0]
    # 3. x^N: a prior trajectory, else the straight line from x_s to x_g
    if initial_states is None:
        s = torch.linspace(0.0, 1.0, T + 1, dtype=dtype, device=start.device)
        initial_states = start[:, :, None] + (goal - start)[:, :, None] * s
    x_hat = initial_states
    pred_x0 = u
    if first_step:  # warm start: the previous plan noised to the first visited step
        ab = float(process.schedule.alpha_bar[sampler.timesteps[first_step]])
        pred_x0 = warm.to(dtype=dtype, device=start.device)
        u = ab**0.5 * pred_x0 + (1 - ab) ** 0.5 * v * noise[:, 0]
    for k in range(first_step, K):
        i = sampler.timesteps[k]
        if k > 0:
            if guided:
                probe = u if guidance.config.evaluate_on == "sample" else pred_x0
                u = _guide(guidance, process, dynamics, i, u, probe, start, goal, obstacles, pushes=pushes)
            # 12. x̂^i from x_s, û^i;  14. pin x̂_0, x̂_T to x_s, x_g
            x_hat = dynamics.rollout(start, u)
            x_hat = torch.cat([start[:, :, None], x_hat[:, :, 1:-1], goal[:, :, None]], dim=-1)
        # 4./16. u^{i-1} ~ N(μ_θ(û^i, x̂^i), V Σ^i)
        if fast:
            eps = model(u, x_hat, [b[k - first_step] for b in biases])
        else:
            steps = torch.full((B,), i, dtype=torch.long, device=start.device)
            eps = model(u, steps, x_hat) if initial is None else model(u, steps, x_hat, initial)
        result = sampler.step(eps, k, u, noise=noise[:, k + 1], project=project)
        u, pred_x0 = result.prev, result.pred_x0
    if guided and guidance.config.final_guidance:
        # the authors guide the output of the last step too, so the returned plan is the guided one
        u = _guide(guidance, process, dynamics, 0, u, u, start, goal, obstacles, final=True, pushes=pushes)
    if guided and obstacles is not None and obstacles.static is not None and guidance.config.safety != "none":
        u = guidance.hold_off(dynamics.rollout, start, u, obstacles.static)
    return u


def _limiter(robot, x0: torch.Tensor, scenarios: Sequence[Scenario], config):
    """``controls [B, 2, T] -> [B, 2, T]`` into the limits of ``robot`` (the batch's dynamics)
    from the initial states ``x0 [B, n]``: a unicycle's and a double integrator's always; a
    single integrator's speed (‖u_t‖ ≤ the scenario's ``max_speed``, direction kept) only with
    ``config.speed_limit`` (the paper's planner has none); then, for the scenarios whose robot's
    motion is known, leaving it as the returned plan will (:func:`~cobl.dynamics.start_from`),
    so that the steps are guided towards a plan the robot executes. ``None`` when nothing is
    limited."""
    ramped = any(s.robot.start_ramp(s.dt) is not None for s in scenarios)
    single = isinstance(robot, SingleIntegrator)
    if single and not config.speed_limit and not ramped:
        return None
    top = torch.as_tensor([s.robot.max_speed for s in scenarios], dtype=x0.dtype, device=x0.device)[:, None, None]

    def held(u: torch.Tensor) -> torch.Tensor:
        if not single:
            u = robot.limit(u, x0.to(u.dtype))
        elif config.speed_limit:
            u = u * torch.clamp(top.to(u.dtype) / u.norm(dim=1, keepdim=True).clamp_min(1e-12), max=1.0)
        if not ramped:
            return u
        return torch.as_tensor(_started(u.double().cpu().numpy(), scenarios), dtype=u.dtype, device=u.device)

    return held


def _started(controls: np.ndarray, scenarios: Sequence[Scenario]) -> np.ndarray:
    """``controls [B, 2, T]`` float64, row b leaving scenario b's robot's known motion
    (:func:`~cobl.dynamics.start_from`; unchanged where it is unknown), in place; the rows of one
    scenario (a batch's samples of it) in one call."""
    rows: dict[int, list[int]] = {}
    for b, s in enumerate(scenarios):
        rows.setdefault(id(s), []).append(b)
    for group in rows.values():
        s = scenarios[group[0]]
        controls[group] = start_from(controls[group], s.robot, s.dt)
    return controls


def _person_clearance(states: np.ndarray, scenario: Scenario) -> np.ndarray:
    """``states [n, 2, T+1]`` m -> ``[n]`` m: the smallest centre distance to a present known
    person over the horizon (``inf`` where nobody is present)."""
    people = scenario.known_obstacles  # [Q, 2, T+1], NaN where absent
    if not people.shape[0]:
        return np.full(len(states), np.inf)
    gap = np.linalg.norm(states[:, None] - people[None], axis=2)  # [n, Q, T+1]
    return np.where(np.isfinite(gap), gap, np.inf).reshape(len(states), -1).min(axis=1)


def _per_candidate(progress: Progress | None, candidates: int) -> Progress | None:
    """``progress`` counting returned samples while the sampler reports candidates."""
    if progress is None or candidates == 1:
        return progress
    drawn = 0

    def report(k: int) -> None:
        nonlocal drawn
        before, drawn = drawn // candidates, drawn + k
        if drawn // candidates > before:
            progress(drawn // candidates - before)

    return report


class CoBLPlanner(CheckpointPlanner):
    """Guided diffusion planner (CoBL and, through ``guidance``, its reward ablations).

    Args:
        checkpoint: folder written by ``cobl train``; default: the shipped checkpoint named
            ``shipped_checkpoint`` (``cobl``, 0.30 M parameters; the ``cobl-1m`` and ``cobl-minus``
            presets use the 1.07 M-parameter ``cobl-1m`` and ``cobl-minus``).
        sampler: ``"ddim"`` (default) or ``"ddpm"`` (ancestral, all N steps, as in the paper).
        steps: DDIM steps, from 1 to the model's diffusion steps.
        eta: DDIM stochasticity in [0, 1]: 1 (default) draws fresh noise like DDPM on the
            strided schedule, 0 is deterministic given the initial noise.
        clip_controls: m/s, clamp the predicted clean controls each step (``None`` = off).
            ᾱ at the noisiest step is 2.4e-7, so the first x0 estimate divides the ε error by
            5e-4; 3 m/s is twice a brisk walk.
        guidance: a :class:`GuidanceConfig` or a dict of its fields (the same for every
            scenario: the paper's CLF 0.01 for crowds is ``{"goal_coef": 0.01}``; see the
            design note *Guidance defaults* in the documentation for why the default is 0.1 everywhere).
        batch_size: samples per network call when planning many scenarios at once.
        network: how the denoiser is called: ``"traced"`` (default) a :class:`FastNetwork`
            (fused step embeddings and condition convolutions, TorchScript-traced), ``"fused"``
            the same untraced, ``"module"`` the :class:`~cobl.models.unet1d.TemporalUnet` module
            itself (the previous path). All three give the same plans up to float32 rounding.
        warm_start: DDIM steps run when :meth:`plan` is given a ``previous_plan`` (receding
            horizon replanning): the previous plan, shifted, is noised to that many steps from
            the end and denoised from there (see :func:`guided_sample`). 0 (default): every
            plan starts from pure noise. Must be below ``steps``.
        candidates: samples drawn per returned sample; the safest (the largest clearance from
            the known obstacles, capped at the barrier radius; under partial knowledge the
            smallest chance of entering someone's barrier radius), then the one with the
            smallest goal error + extra path length, is returned (:mod:`cobl.planners.selection`).
            1 (default): every sample is returned, as in the paper. Costs ``candidates`` × the samples.
        extrapolated_candidates: candidates for a scenario whose obstacles are extrapolated after
            ``metadata["known_index"]`` (partial knowledge), where choosing among more draws
            pays most (see the ``cobl-select`` preset); ``None`` (default): ``candidates``.
        candidate_radius_growths: m/s, extra barrier radius growths (added to the guidance's
            :attr:`~cobl.config.GuidanceConfig.radius_growth`) that the candidates of a sample
            cycle through: candidate c is guided with ``radius_growth + growths[c mod n]``, so
            with ``(0, 0.05)`` some plans keep the told barrier and some a widening one around
            the extrapolated people, and the selection weighs them by their intrusion
            probability. Only extrapolated motion grows, so under full knowledge every candidate
            is the same kind. Empty (default): every candidate uses ``radius_growth``.
        refine: which returned plans are refined by sampling around them
            (:mod:`cobl.planners.refine`, the cross-entropy method on the controls): ``"never"``
            (default), ``"static"`` (scenarios with walls, furniture or a map), ``"close"``
            (those, and every plan that comes closer to a known person than the barrier radius:
            guidance alone does not turn a plan aside from a person who closes in at the robot's
            own speed, see the design note on refining among people; for a unicycle or double
            integrator also every plan that ends farther from its goal than
            :data:`REFINE_SHORT_OF_GOAL_M`, unless ``refine_short_of_goal`` is false), ``"always"``.
        refine_short_of_goal: whether ``refine="close"`` refines the plans of the robots of
            :data:`REFINE_SHORT_OF_GOAL_M` that end short of their goal (default true; the
            closed loop turns it off: its planning goal is a carrot that a plan at the preferred
            speed just reaches, :class:`~cobl.sim.controllers.PlannerController`).
        device: ``"cpu"`` (default), ``"cuda[:N]"`` or ``"auto"`` (:func:`cobl.devices.resolve_device`).
        precision: ``"fp32"`` (default), or ``"bf16"`` / ``"fp16"``: the network's forward pass
            under CUDA autocast (CUDA only; :mod:`cobl.devices`).
        name: registry name reported in results.

    Raises:
        ConfigError: a value out of range or of the wrong type (an :class:`~cobl.errors.OptionError`
            naming it for the options of :mod:`cobl.options`, checked as on the command line).
    """

    deterministic = False
    model_kind = "cobl"  # the checkpoint's model.kind this planner samples from

    def __init__(
        self,
        checkpoint: str | Path | None = None,
        sampler: str = "ddim",
        steps: int = 20,
        eta: float = 1.0,
        clip_controls: float | None = 3.0,
        guidance: GuidanceConfig | dict | None = None,
        batch_size: int = 1024,
        network: str = "traced",
        warm_start: int = 0,
        candidates: int = 1,
        extrapolated_candidates: int | None = None,
        candidate_radius_growths: Sequence[float] = (),
        refine: str = "never",
        refine_short_of_goal: bool = True,
        device: str = "cpu",
        precision: str = "fp32",
        name: str = "cobl",
        shipped_checkpoint: str = DEFAULT_CHECKPOINT,
    ) -> None:
        self._load(checkpoint, shipped_checkpoint, name, device, precision)
        self.batch_size = batch_size
        self._networks: dict[str, FastNetwork] = {}  # built on first use, shared with variants
        self._route_cache: dict = {}
        self._robot_planners: dict[str, CoBLPlanner] = {}  # the other robots' shipped models (_for_robot)
        self.refinement = Refinement()
        self._configure(sampler, steps, eta, clip_controls, guidance, network, warm_start, candidates,
                        extrapolated_candidates, candidate_radius_growths, refine, refine_short_of_goal)

    def _configure(self, sampler: str, steps: int, eta: float, clip_controls: float | None, guidance,
                   network: str = "traced", warm_start: int = 0, candidates: int = 1,
                   extrapolated_candidates: int | None = None, candidate_radius_growths: Sequence[float] = (),
                   refine: str = "never", refine_short_of_goal: bool = True) -> None:
        if network not in NETWORKS:
            raise ConfigError(f"network must be one of {NETWORKS}, got {network!r}")
        self.sampler = DiffusionOptions(sampler=sampler, steps=steps, eta=eta).sampler_for(self.process, clip_controls)
        self.sampler_name, self.steps, self.eta, self.clip_controls = sampler, steps, eta, clip_controls
        self.network = network
        GuidedOptions(warm_start=warm_start)  # an integer >= 0; below the sampler's steps:
        K = len(self.sampler.timesteps)
        if not warm_start < K:
            raise OptionError("warm_start", f"must be an integer number of steps in [0, {K - 1}] "
                                            f"for {sampler} with {K} steps, got {warm_start!r}")
        self.warm_start = int(warm_start)
        for name, value in (("candidates", candidates), ("extrapolated_candidates", extrapolated_candidates)):
            optional = name == "extrapolated_candidates" and value is None
            if not optional and (isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1):
                raise ConfigError(f"{name} must be a positive integer, got {value!r}")
        self.candidates = int(candidates)
        self.extrapolated_candidates = None if extrapolated_candidates is None else int(extrapolated_candidates)
        try:
            growths = tuple(float(g) for g in candidate_radius_growths)
        except (TypeError, ValueError):
            growths = (float("nan"),)
        if not all(np.isfinite(g) and g >= 0.0 for g in growths):
            raise ConfigError(f"candidate_radius_growths must be finite growths >= 0 m/s, got {candidate_radius_growths!r}")
        self.candidate_radius_growths = growths
        if refine not in REFINE_MODES:
            raise ConfigError(f"refine must be one of {REFINE_MODES}, got {refine!r}")
        self.refine = refine
        if not isinstance(refine_short_of_goal, bool):
            raise ConfigError(f"refine_short_of_goal must be true or false, got {refine_short_of_goal!r}")
        self.refine_short_of_goal = refine_short_of_goal
        self.guidance_config = guidance_config(guidance)

    def variant(self, name: str | None = None, **options) -> "CoBLPlanner":
        """A planner sharing this one's network with some of ``sampler``, ``steps``, ``eta``,
        ``clip_controls``, ``guidance``, ``network``, ``warm_start``, ``candidates``,
        ``extrapolated_candidates``, ``candidate_radius_growths``, ``refine``, ``refine_short_of_goal``
        changed (no checkpoint reload)."""
        unknown = set(options) - {"sampler", "steps", "eta", "clip_controls", "guidance", "network", "warm_start",
                                  "candidates", "extrapolated_candidates", "candidate_radius_growths", "refine",
                                  "refine_short_of_goal"}
        if unknown:
            raise ConfigError(f"unknown CoBL planner options {sorted(unknown)}")
        other = copy.copy(self)
        other.name = name or self.name
        other._configure(**{**self._settings(), **options})
        other._robot_planners = {}
        return other

    def _settings(self) -> dict:
        """The :meth:`_configure` arguments this planner was configured with."""
        return {"sampler": self.sampler_name, "steps": self.steps, "eta": self.eta, "clip_controls": self.clip_controls,
                "guidance": self.guidance_config, "network": self.network, "warm_start": self.warm_start,
                "candidates": self.candidates, "extrapolated_candidates": self.extrapolated_candidates,
                "candidate_radius_growths": self.candidate_radius_growths, "refine": self.refine,
                "refine_short_of_goal": self.refine_short_of_goal}

    @property
    def robots(self) -> tuple[str, ...]:
        """The robots it plans for: its model's; on the default shipped model, every robot with a
        shipped model (:data:`~cobl.checkpoints.ROBOT_CHECKPOINTS`), each planned with its own."""
        if self.shipped_checkpoint != DEFAULT_CHECKPOINT:
            return super().robots
        return tuple(d for d, name in ROBOT_CHECKPOINTS.items() if is_shipped(name))

    def _for_robot(self, dynamics: str) -> "CoBLPlanner":
        """The planner for a ``dynamics`` robot: itself when its model plans for it (or when it
        was given a model, which :func:`check_scenario` then holds to), else this planner's
        settings on that robot's shipped model (loaded once)."""
        if (dynamics == self.train_config.robot.dynamics or self.shipped_checkpoint != DEFAULT_CHECKPOINT
                or dynamics not in ROBOT_CHECKPOINTS or not is_shipped(ROBOT_CHECKPOINTS[dynamics])):
            return self
        other = self._robot_planners.get(dynamics)
        if other is None:
            other = copy.copy(self)
            other._load(None, ROBOT_CHECKPOINTS[dynamics], self.name, str(self.device), self.precision)
            other.shipped_checkpoint = DEFAULT_CHECKPOINT  # still the default choice: it dispatches alike
            other._networks, other._robot_planners = {}, self._robot_planners
            other._configure(**self._settings())  # the sampler is built on the new model's process
            self._robot_planners[dynamics] = other
        return other

    def _denoiser(self):
        """The network as :attr:`network` says (see the class docstring)."""
        if self.network == "module":
            return self._autocast(self.model)
        if self.network not in self._networks:
            self._networks[self.network] = FastNetwork(self.model, trace=self.network == "traced", amp_dtype=self.amp_dtype)
        return self._networks[self.network]

    def _guidance_for(self, scenario: Scenario) -> Guidance:
        return Guidance(self.guidance_config, scenario.dt)

    @staticmethod
    def _barrier_radius(scenario: Scenario, growth: float) -> np.ndarray:
        """``[T+1]`` m: the scenario's barrier radius, grown by ``growth`` m/s over the steps
        after ``metadata["known_index"]`` (the last step of true obstacle motion the planner
        was given; absent = everything is known)."""
        steps = np.arange(scenario.horizon + 1)
        known = scenario.metadata.get("known_index", scenario.horizon)
        return scenario.barrier_radius + growth * scenario.dt * np.maximum(steps - known, 0)

    def _growths(self, indices: np.ndarray, candidates: int, config: GuidanceConfig) -> np.ndarray:
        """``[B]`` m/s: the radius growth of draw ``indices[b]`` (candidate ``index mod
        candidates`` of its sample; see ``candidate_radius_growths``)."""
        indices = np.asarray(indices)
        if not self.candidate_radius_growths:
            return np.full(len(indices), config.radius_growth)
        extra = np.asarray(self.candidate_radius_growths)
        return config.radius_growth + extra[(indices % candidates) % len(extra)]

    def candidates_for(self, scenario: Scenario) -> int:
        """Draws per returned sample of ``scenario``: :attr:`extrapolated_candidates` when its
        obstacles are extrapolated after ``metadata["known_index"]``, else :attr:`candidates`."""
        extrapolated = scenario.metadata.get("known_index", scenario.horizon) < scenario.horizon
        if extrapolated and self.extrapolated_candidates is not None:
            return self.extrapolated_candidates
        return self.candidates

    def plan(self, scenario: Scenario, n_samples: int = 1, seed: int = 0, previous_plan: Plan | None = None) -> Plan:
        """``n_samples`` plans of one scenario. ``previous_plan``: with :attr:`warm_start` > 0,
        the plan to start from (controls ``[m, 2, T]`` m/s, already shifted to this scenario's
        start time; sample j starts from row j mod m); ignored when ``warm_start`` is 0."""
        n_samples, seed = check_request(n_samples, seed)
        own = self._for_robot(scenario.robot.dynamics)
        if own is not self:
            return own.plan(scenario, n_samples, seed, previous_plan)
        if previous_plan is None or not self.warm_start:
            return self.plan_many([scenario], n_samples, seed)[0]
        check_scenario(self.train_config, scenario)
        warm = np.asarray(previous_plan.controls, dtype=np.float64)
        if warm.ndim != 3 or warm.shape[1:] != (2, scenario.horizon) or warm.shape[0] < 1:
            raise ValueError(f"previous_plan controls must be [m, 2, {scenario.horizon}], got {warm.shape}")
        if not np.all(np.isfinite(warm)):
            return self.plan_many([scenario], n_samples, seed)[0]  # nothing to start from
        guidance = self._guidance_for(scenario)
        candidates = self.candidates_for(scenario)

        def sample(batch, indices):
            rows = (np.asarray(indices) // candidates) % warm.shape[0]
            start = torch.as_tensor(warm[rows], dtype=torch.float32)
            growths = self._growths(indices, candidates, guidance.config)
            return self._sample(batch, indices, guidance, seed, growths, warm=start), {}

        return self._draw([scenario], n_samples, sample, candidates, seed)[0]

    def plan_many(self, scenarios: Sequence[Scenario], n_samples: int = 1, seed: int = 0,
                  progress: Progress | None = None) -> list[Plan]:
        """All ``n_samples × len(scenarios)`` plans, in chunks of ``batch_size`` that share one
        network call per step; scenarios sharing a guidance config and a candidate count
        (:meth:`candidates_for`) are batched together. Sample j of scenario s depends only on
        (seed, s.name, j) (:mod:`cobl.diffusion.noise`; with K candidates, its candidates are the
        draws j·K … j·K + K − 1)."""
        n_samples, seed = check_request(n_samples, seed)
        owners: dict[CoBLPlanner, list[int]] = {}
        for j, s in enumerate(scenarios):
            owners.setdefault(self._for_robot(s.robot.dynamics), []).append(j)
        if set(owners) != {self}:  # another robot's model plans its scenarios (sample j depends on (seed, name, j) only)
            out: list[Plan | None] = [None] * len(scenarios)
            for planner, members in owners.items():
                for j, plan in zip(members, planner.plan_many([scenarios[j] for j in members], n_samples, seed, progress)):
                    out[j] = plan
            return out
        for s in scenarios:
            check_scenario(self.train_config, s)
        groups: dict[tuple[GuidanceConfig, int, int], list[int]] = {}
        for j, s in enumerate(scenarios):  # a batch shares its guidance, candidates, static geometry and robot model
            groups.setdefault((self._guidance_for(s).config, self.candidates_for(s), id(s.static), s.robot.model(s.dt)),
                              []).append(j)
        plans: list[Plan | None] = [None] * len(scenarios)
        for (config, candidates, _, _), members in groups.items():
            guidance = Guidance(config, scenarios[members[0]].dt)

            def sample(batch, indices, guidance=guidance, candidates=candidates):
                growths = self._growths(indices, candidates, guidance.config)
                return self._sample(batch, indices, guidance, seed, growths), {}

            drawn = self._draw([scenarios[j] for j in members], n_samples, sample, candidates, seed, progress)
            for j, plan in zip(members, drawn):
                plans[j] = plan
        return plans

    def _refined(self, plan: Plan, scenario: Scenario, seed: int) -> Plan:
        """``plan`` refined by :func:`~cobl.planners.refine.refine` where :attr:`refine` asks for
        it (``"static"``: scenarios with static geometry; ``"close"``: those, and the samples that
        come closer to a known person than the barrier radius or, for the robots of
        :data:`REFINE_SHORT_OF_GOAL_M`, end farther than it from the goal, unless the people's
        futures are said to be extrapolated, ``metadata["known_index"]``), else as it is."""
        if self.refine == "never" or (self.refine == "static" and scenario.static is None):
            return plan
        rows = np.arange(plan.n_samples)
        if self.refine == "close" and scenario.static is None:
            if scenario.metadata.get("known_index", scenario.horizon) < scenario.horizon:
                return plan  # told the futures are extrapolated: chosen by intrusion probability, which the cost knows not
            states = np.asarray(plan.states)
            chosen = _person_clearance(states, scenario) < scenario.barrier_radius
            short = REFINE_SHORT_OF_GOAL_M.get(scenario.robot.dynamics) if self.refine_short_of_goal else None
            if short is not None:
                chosen |= np.linalg.norm(states[:, :, -1] - np.asarray(scenario.goal)[None], axis=1) > short
            rows = rows[chosen]
            if not rows.size:
                return plan
        began = time.perf_counter()
        margin = self.guidance_config.static_margin
        route = None if scenario.static is None else self._route(scenario, scenario.robot.radius + margin)
        controls = np.array(plan.controls, dtype=np.float64)
        # refine keeps every sequence it tries within the robot's limits and start ramp
        controls[rows] = refine(controls[rows], scenario, route, margin, self.refinement, seed, keys=rows)
        states = scenario.robot.positions(scenario.start, scenario.goal, controls, scenario.dt)
        times = np.array(plan.plan_time_s, dtype=np.float64)
        times[rows] += (time.perf_counter() - began) / rows.size
        return Plan(plan.planner, controls, states, times, dict(plan.info))

    def _draw(self, scenarios: list[Scenario], n_samples: int, sample, candidates: int, seed: int,
              progress: Progress | None = None) -> list[Plan]:
        """``n_samples`` plans of every scenario from ``sample`` (a chunk sampler, see
        :func:`~cobl.planners.diffusion_common.plans_in_chunks`), each the chosen one of
        ``candidates`` draws (:func:`~cobl.planners.selection.best_of`), then refined where
        :attr:`refine` asks for it (:meth:`_refined`)."""
        drawn = plans_in_chunks(self.name, scenarios, n_samples * candidates, self.batch_size, sample,
                                _per_candidate(progress, candidates))
        if candidates > 1:
            drawn = [best_of(plan, s, candidates) for plan, s in zip(drawn, scenarios)]
        return [self._refined(plan, s, seed) for plan, s in zip(drawn, scenarios)]

    def _route(self, scenario: Scenario, clearance: float) -> Route:
        """The scenario's :class:`~cobl.geometry.route.Route` around its static geometry (world
        frame), searched once per start, goal and geometry."""
        key = (id(scenario.static), scenario.start.tobytes(), scenario.goal.tobytes(), clearance)
        cached = self._route_cache.get(key)
        if cached is None or cached[0] is not scenario.static:
            if len(self._route_cache) >= ROUTE_CACHE:
                self._route_cache.clear()
            cached = self._route_cache[key] = (scenario.static, plan_route(scenario.static, scenario.start, scenario.goal, clearance))
        return cached[1]

    def _routes(self, scenarios: list[Scenario], clearance: float) -> torch.Tensor | None:
        """``[B, K + 1, 2]`` m: each scenario's :meth:`_route` in its planning frame (start at
        the origin), padded with repeats of the goal; ``None`` when every route is straight."""
        found = [self._route(s, clearance).vertices - s.start for s in scenarios]
        longest = max(len(r) for r in found)
        if longest == 2:
            return None  # every goal in line of sight: the goal reward pulls straight at it, as without walls
        padded = [np.concatenate([r, np.repeat(r[-1:], longest - len(r), axis=0)]) for r in found]
        return torch.as_tensor(np.stack(padded), dtype=torch.float32)

    def _sample(self, scenarios: list[Scenario], indices: np.ndarray, guidance: Guidance, seed: int,
                growths: np.ndarray, warm: torch.Tensor | None = None) -> np.ndarray:
        """One batch; sample b is number ``indices[b]`` of ``scenarios[b]``, drawn in the frame
        of its own start (start at the origin) from its own noise (:mod:`cobl.diffusion.noise`),
        guided with the barrier radius growing at ``growths[b]`` m/s after the known index;
        ``warm [B, 2, T]``: the controls to warm-start from (:attr:`warm_start` steps)."""
        starts = np.stack([s.start for s in scenarios])  # [B, 2]
        goals = np.stack([s.goal for s in scenarios]) - starts
        q = max(s.num_obstacles for s in scenarios)
        T1 = scenarios[0].horizon + 1
        positions = np.full((len(scenarios), q, 2, T1), np.nan)
        for b, s in enumerate(scenarios):
            positions[b, : s.num_obstacles] = s.known_obstacles - starts[b][None, :, None]
        radius = np.stack([self._barrier_radius(s, g) for s, g in zip(scenarios, growths)])  # [B, T+1]
        obstacles = ObstacleSet.from_arrays(positions, radius, scenarios[0].dt)
        static = scenarios[0].static  # one per batch (plan_many groups by it)
        if static is not None:
            clearance = scenarios[0].robot.radius + guidance.config.static_margin
            route = self._routes(scenarios, clearance) if guidance.config.route else None
            obstacles = obstacles.with_static(StaticField(static, torch.as_tensor(starts, dtype=torch.float32), clearance,
                                                          route))
        obstacles = obstacles.to(self.device)
        noise = sample_noise(seed, [s.name for s in scenarios], indices, (len(self.sampler.timesteps) + 1, 2, T1 - 1))
        robot = scenarios[0].robot.model(scenarios[0].dt)  # one kind and one set of limits per batch (plan_many)
        x0 = torch.as_tensor(np.stack([s.robot.initial_state(np.zeros(2), g) for s, g in zip(scenarios, goals)]),
                             dtype=torch.float32, device=self.device)  # [B, n], planning frame
        initial = robot.initial_features(x0) if robot.initial_size else None
        small = self.device.type == "cpu" and len(scenarios) < SINGLE_THREAD_BELOW
        tiny = self.device.type == "cpu" and len(scenarios) <= IM2COL_UP_TO
        limit = _limiter(robot, x0, scenarios, guidance.config)
        with torch_threads(1 if small else None), onednn_convolutions(not tiny):
            u = guided_sample(
                self._denoiser(),
                self.process,
                self.sampler,
                planar(robot, x0),
                guidance,
                x0[:, :2],
                torch.as_tensor(goals, dtype=torch.float32, device=self.device),
                obstacles,
                noise.to(self.device),
                warm=None if warm is None else warm.to(self.device),
                warm_steps=self.warm_start if warm is not None else 0,
                initial=initial,
                project=limit if guidance.config.limit_steps else None,
            )
            if limit is not None:
                u = limit(u)
        # the limiter's ramp again in float64: its float32 result may cross the envelope by a rounding
        return _started(u.double().cpu().numpy(), scenarios)
