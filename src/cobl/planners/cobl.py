"""CoBL-Diffusion: the guided reverse diffusion of paper Algorithm 1, behind the planner interface.

This is the one place where the model, the sampler and the rewards meet. :func:`guided_sample`
is Algorithm 1 written out line by line for a batch in which every sample may have its own
start, goal and obstacles; :class:`CoBLPlanner` batches whole benchmark suites through it.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import time
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from cobl.checkpoints import shipped
from cobl.config import GuidanceConfig
from cobl.diffusion.checkpoint import CheckpointError, load_checkpoint
from cobl.diffusion.forward import ForwardProcess
from cobl.diffusion.samplers import make_sampler
from cobl.dynamics import SingleIntegrator
from cobl.errors import ConfigError
from cobl.guidance import Guidance, ObstacleSet
from cobl.planners.base import BasePlanner, rollout_np
from cobl.types import Plan, Scenario


# Below this many samples per network call, sampling runs on one CPU thread: the per-step
# tensors are tiny, and torch's thread pool then costs more than it saves (measured on the
# 2-core reference machine: 0.14 s per plan with one thread, several times that with two
# threads when anything else is running).
SINGLE_THREAD_BELOW = 32

# Paper §V-B / §V-C coefficients: the single-agent scene uses CLF 0.1, the crowd 0.01 (safety
# weighted more as obstacles multiply). A scenario with more than one obstacle gets the
# multi-agent preset unless the goal coefficient is given explicitly.
SINGLE_AGENT_GOAL_COEF = 0.1
MULTI_AGENT_GOAL_COEF = 0.01


@torch.no_grad()
def guided_sample(
    model,
    process: ForwardProcess,
    sampler,
    dynamics: SingleIntegrator,
    guidance: Guidance | None,
    start: torch.Tensor,
    goal: torch.Tensor,
    obstacles: ObstacleSet | None,
    generator: torch.Generator,
    initial_states: torch.Tensor | None = None,
) -> torch.Tensor:
    """Algorithm 1 for a batch. Returns controls ``[B, 2, T]`` m/s.

    Args:
        start, goal: ``[B, 2]`` m (the planner's frame; the model was trained on windows that
            start at the origin).
        obstacles: per-sample obstacles (``None`` or ``guidance=None``: unguided).
        initial_states: ``[B, 2, T+1]`` m prior trajectory x^N; default the straight line.
    """
    B, T = start.shape[0], process.v.shape[0]
    dtype = start.dtype
    v = process.weights(start.new_zeros(1))
    # 1. observe start x_s and goal x_g (arguments)
    # 2. u^N ~ N(0, V)
    u = v * torch.randn((B, 2, T), generator=generator, dtype=dtype).to(start.device)
    # 3. x^N: a prior trajectory, else the straight line from x_s to x_g
    if initial_states is None:
        s = torch.linspace(0.0, 1.0, T + 1, dtype=dtype, device=start.device)
        initial_states = start[:, :, None] + (goal - start)[:, :, None] * s
    x_hat = initial_states
    pred_x0 = u
    for k, i in enumerate(sampler.timesteps):
        if k > 0:
            u_hat = u
            if guidance is not None and guidance.active:
                c = guidance.config
                # u^i = √ᾱ_i·u^0 + noise: a push of g on the clean controls is √ᾱ_i·g on u^i
                # (noise_scaling "signal"); the paper adds g unscaled ("none").
                ab = float(process.schedule.alpha_bar[i])
                scale = {"signal": ab**0.5, "uncertainty": (ab * (1 - ab)) ** 0.5, "none": 1.0}[c.noise_scaling]
                # the paper evaluates the rewards on the noisy u^i ("sample"); "prediction"
                # evaluates them on the previous step's predicted clean controls instead
                probe = u_hat if c.evaluate_on == "sample" else pred_x0
                for _ in range(c.iterations):
                    # 6.–9. x^i from x_s, u^i; rewards; gradient masked where W_k >= 0
                    g = guidance.gradient(dynamics.rollout, start, probe, goal, obstacles)
                    # 11. û^i = u^i + g
                    u_hat = u_hat + scale * g
                    probe = probe + (scale * g if c.evaluate_on == "sample" else g)
            # 12. x̂^i from x_s, û^i;  14. pin x̂_0, x̂_T to x_s, x_g
            x_hat = dynamics.rollout(start, u_hat)
            x_hat = torch.cat([start[:, :, None], x_hat[:, :, 1:-1], goal[:, :, None]], dim=-1)
            u = u_hat
        # 4./16. u^{i-1} ~ N(μ_θ(û^i, x̂^i), V Σ^i)
        steps = torch.full((B,), i, dtype=torch.long, device=start.device)
        eps = model(u, steps, x_hat)
        result = sampler.step(eps, k, u, generator)
        u, pred_x0 = result.prev, result.pred_x0
    return u


@contextlib.contextmanager
def _cpu_threads(n: int | None):
    """Temporarily use ``n`` torch CPU threads (``None``: leave the setting alone)."""
    previous = torch.get_num_threads()
    if n is not None:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


class CoBLPlanner(BasePlanner):
    """Guided diffusion planner (CoBL and, through ``guidance``, its reward ablations).

    Args:
        checkpoint: folder written by ``cobl train``; default: the shipped checkpoint named
            ``shipped_checkpoint`` (``cobl``; the ``cobl-minus`` preset uses ``cobl-minus``).
        sampler: ``"ddim"`` (default) or ``"ddpm"`` (ancestral, all N steps, as in the paper).
        steps: DDIM steps.
        eta: DDIM stochasticity: 1 (default) draws fresh noise like DDPM on the strided
            schedule, 0 is deterministic given the initial noise.
        clip_controls: m/s, clamp the predicted clean controls each step (``None`` = off).
            ᾱ at the noisiest step is 2.4e-7, so the first x0 estimate divides the ε error by
            5e-4; 3 m/s is twice a brisk walk.
        guidance: a :class:`GuidanceConfig` or a dict of its fields; ``goal_coef`` left unset
            follows the paper's single-/multi-agent presets.
        batch_size: samples per network call when planning many scenarios at once.
        name: registry name reported in results.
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
        device: str = "cpu",
        name: str = "cobl",
        shipped_checkpoint: str = "cobl",
    ) -> None:
        self.name = name
        self.device = torch.device(device)
        folder = checkpoint or shipped(shipped_checkpoint)
        self.model, self.process, self.train_config, self.meta = load_checkpoint(folder, device=device)
        if self.train_config.model.kind != self.model_kind:
            raise CheckpointError(f"checkpoint {folder} holds a {self.train_config.model.kind!r} model; {name} needs {self.model_kind!r}")
        self.batch_size = batch_size
        self._configure(sampler, steps, eta, clip_controls, guidance)

    def _configure(self, sampler: str, steps: int, eta: float, clip_controls: float | None, guidance) -> None:
        self.sampler_name, self.steps, self.eta, self.clip_controls = sampler, steps, eta, clip_controls
        self.sampler = make_sampler(self.process, sampler, steps, eta, clip_controls)
        if isinstance(guidance, dict):
            self._goal_coef_given = "goal_coef" in guidance
            guidance = dataclasses.replace(GuidanceConfig(), **guidance)
        else:
            self._goal_coef_given = guidance is not None
        self.guidance_config = guidance or GuidanceConfig()

    def variant(self, name: str | None = None, **options) -> "CoBLPlanner":
        """A planner sharing this one's network with some of ``sampler``, ``steps``, ``eta``,
        ``clip_controls``, ``guidance`` changed (no checkpoint reload)."""
        unknown = set(options) - {"sampler", "steps", "eta", "clip_controls", "guidance"}
        if unknown:
            raise ValueError(f"unknown CoBL planner options {sorted(unknown)}")
        other = copy.copy(self)
        other.name = name or self.name
        current = {"sampler": self.sampler_name, "steps": self.steps, "eta": self.eta,
                   "clip_controls": self.clip_controls, "guidance": self.guidance_config if self._goal_coef_given else None}
        other._configure(**{**current, **options})
        return other

    def _guidance_for(self, scenario: Scenario) -> Guidance:
        config = self.guidance_config
        if not self._goal_coef_given:
            coef = SINGLE_AGENT_GOAL_COEF if scenario.num_obstacles <= 1 else MULTI_AGENT_GOAL_COEF
            config = dataclasses.replace(config, goal_coef=coef)
        return Guidance(config, scenario.dt)

    def _check(self, scenario: Scenario) -> None:
        d = self.train_config.data
        if scenario.horizon != d.horizon or abs(scenario.dt - d.dt) > 1e-9:
            raise ConfigError(
                f"scenario {scenario.name!r} has horizon {scenario.horizon} and dt {scenario.dt}, but the model was "
                f"trained for horizon {d.horizon} and dt {d.dt}"
            )

    def plan(self, scenario: Scenario, n_samples: int = 1, seed: int = 0) -> Plan:
        return self.plan_many([scenario], n_samples, seed)[0]

    def plan_many(self, scenarios: Sequence[Scenario], n_samples: int = 1, seed: int = 0) -> list[Plan]:
        """All ``n_samples × len(scenarios)`` plans, in chunks of ``batch_size`` that share one
        network call per step; scenarios sharing a guidance config are batched together."""
        if n_samples < 1:
            raise ValueError(f"n_samples must be >= 1, got {n_samples}")
        for s in scenarios:
            self._check(s)
        generator = torch.Generator().manual_seed(seed)
        controls: list[np.ndarray | None] = [None] * len(scenarios)
        times = np.zeros(len(scenarios))
        groups: dict[GuidanceConfig, list[int]] = {}
        for j, s in enumerate(scenarios):
            groups.setdefault(self._guidance_for(s).config, []).append(j)
        for config, members in groups.items():
            guidance = Guidance(config, scenarios[members[0]].dt)
            owners = np.repeat(np.asarray(members), n_samples)
            out = np.zeros((len(owners), 2, scenarios[members[0]].horizon))
            for lo in range(0, len(owners), self.batch_size):
                chunk = owners[lo : lo + self.batch_size]
                t0 = time.perf_counter()
                out[lo : lo + len(chunk)] = self._sample([scenarios[j] for j in chunk], guidance, generator)
                elapsed = time.perf_counter() - t0
                np.add.at(times, chunk, elapsed / len(chunk))
            for j in members:
                controls[j] = out[owners == j]
        plans = []
        for j, s in enumerate(scenarios):
            states = rollout_np(s.start, controls[j], s.dt)
            plans.append(Plan(self.name, controls[j], states, np.full(n_samples, times[j] / n_samples)))
        return plans

    def _sample(self, scenarios: list[Scenario], guidance: Guidance, generator: torch.Generator) -> np.ndarray:
        """One batch; every sample in the frame of its own start (start at the origin)."""
        starts = np.stack([s.start for s in scenarios])  # [B, 2]
        goals = np.stack([s.goal for s in scenarios]) - starts
        q = max(s.num_obstacles for s in scenarios)
        T1 = scenarios[0].horizon + 1
        positions = np.full((len(scenarios), q, 2, T1), np.nan)
        for b, s in enumerate(scenarios):
            positions[b, : s.num_obstacles] = s.known_obstacles - starts[b][None, :, None]
        obstacles = ObstacleSet.from_arrays(positions, [s.barrier_radius for s in scenarios], scenarios[0].dt).to(self.device)
        small = self.device.type == "cpu" and len(scenarios) < SINGLE_THREAD_BELOW
        with _cpu_threads(1 if small else None):
            u = guided_sample(
                self.model,
                self.process,
                self.sampler,
                SingleIntegrator(scenarios[0].dt),
                guidance,
                torch.zeros((len(scenarios), 2), device=self.device),
                torch.as_tensor(goals, dtype=torch.float32, device=self.device),
                obstacles,
                generator,
            )
        return u.double().cpu().numpy()
