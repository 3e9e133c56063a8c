"""The Diffuser baseline (Janner et al. 2022) as the paper runs it (§V-A).

A diffusion model over joint state–control sequences ``[B, 4, T]`` (column t = ``(x_{t+1}, u_t)``,
see :func:`cobl.diffusion.forward.diffuser_sequence`), conditioned on the start (the frame's
origin) and the goal by inpainting the last state at every denoising step, with no reward
guidance. Its planned velocities ``u_t`` are then tracked by the CBF-QP safety filter
(:meth:`cobl.planners.cbf_qp.CBFQPPlanner.filter_sequence`, with its speed limit) to avoid
collisions; the filtered controls are the plan, and the states their exact rollout.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from cobl.diffusion.forward import diffuser_inpaint
from cobl.diffusion.noise import sample_noise
from cobl.errors import ConfigError
from cobl.options import DiffusionOptions
from cobl.planners.base import Progress, check_request
from cobl.planners.cbf_qp import CBFQPPlanner
from cobl.planners.diffusion_common import CheckpointPlanner, check_scenario, plans_in_chunks
from cobl.types import Plan, Scenario


@torch.no_grad()
def inpainted_sample(model, sampler, goal: torch.Tensor, position_scale: float, noise: torch.Tensor) -> torch.Tensor:
    """Reverse diffusion of ``[B, 4, T]`` sequences with the goal ``[B, 2]`` m inpainted into
    the last state before every network call and after the last step; ``noise``
    ``[B, K + 1, 4, T]`` standard normal (row 0 the initial sample, row k + 1 step k's)."""
    B = goal.shape[0]
    noise = noise.to(dtype=goal.dtype, device=goal.device)
    x = noise[:, 0]
    for k, i in enumerate(sampler.timesteps):
        x = diffuser_inpaint(x, goal, position_scale)
        eps = model(x, torch.full((B,), i, dtype=torch.long, device=goal.device))
        x = sampler.step(eps, k, x, noise=noise[:, k + 1]).prev
    return diffuser_inpaint(x, goal, position_scale)


class DiffuserPlanner(CheckpointPlanner):
    """Diffuser + CBF-QP filter.

    Args:
        checkpoint: folder written by ``cobl train`` with a ``diffuser`` model; default: the
            shipped ``diffuser`` checkpoint.
        sampler, steps, eta, clip_controls: the reverse process, as for
            :class:`~cobl.planners.cobl.CoBLPlanner` (``"ddim"``, 20 steps, η = 1, 3 m/s).
        safety_filter: ``True`` (the paper's setting) tracks the plan through the CBF-QP.
        filter_options: keyword options of :class:`CBFQPPlanner` (e.g. ``max_speed``).
        batch_size: samples per network call.
        device: ``"cpu"`` (default), ``"cuda[:N]"`` or ``"auto"`` (:func:`cobl.devices.resolve_device`).
        precision: ``"fp32"`` (default), or ``"bf16"`` / ``"fp16"``: the network's forward pass
            under CUDA autocast (CUDA only; :mod:`cobl.devices`).
        name: registry name reported in results.

    ``Plan.info`` sums the filter's ``qp_infeasible_steps`` and ``speed_limited_steps`` over the
    plan's samples.

    Raises:
        OptionError: ``sampler``, ``steps`` or ``eta`` out of range (:class:`cobl.options.DiffusionOptions`).
    """

    deterministic = False
    model_kind = "diffuser"

    def __init__(
        self,
        checkpoint: str | Path | None = None,
        sampler: str = "ddim",
        steps: int = 20,
        eta: float = 1.0,
        clip_controls: float | None = 3.0,
        safety_filter: bool = True,
        filter_options: dict | None = None,
        batch_size: int = 1024,
        device: str = "cpu",
        precision: str = "fp32",
        name: str = "diffuser",
        shipped_checkpoint: str = "diffuser",
    ) -> None:
        self._load(checkpoint, shipped_checkpoint, name, device, precision)
        self.batch_size = batch_size
        self.safety_filter = CBFQPPlanner(**(filter_options or {})) if safety_filter else None
        self._configure(sampler, steps, eta, clip_controls)

    def _configure(self, sampler: str, steps: int, eta: float, clip_controls: float | None) -> None:
        self.sampler = DiffusionOptions(sampler=sampler, steps=steps, eta=eta).sampler_for(self.process, clip_controls)
        self.sampler_name, self.steps, self.eta, self.clip_controls = sampler, steps, eta, clip_controls

    def variant(self, name: str | None = None, **options) -> "DiffuserPlanner":
        """A planner sharing this one's network with some of ``sampler``, ``steps``, ``eta``,
        ``clip_controls`` changed (no checkpoint reload)."""
        unknown = set(options) - {"sampler", "steps", "eta", "clip_controls"}
        if unknown:
            raise ConfigError(f"unknown Diffuser planner options {sorted(unknown)}")
        other = copy.copy(self)
        other.name = name or self.name
        current = {"sampler": self.sampler_name, "steps": self.steps, "eta": self.eta, "clip_controls": self.clip_controls}
        other._configure(**{**current, **options})
        return other

    def plan(self, scenario: Scenario, n_samples: int = 1, seed: int = 0) -> Plan:
        return self.plan_many([scenario], n_samples, seed)[0]

    def plan_many(self, scenarios: Sequence[Scenario], n_samples: int = 1, seed: int = 0,
                  progress: Progress | None = None) -> list[Plan]:
        """All ``n_samples × len(scenarios)`` plans in chunks of ``batch_size`` samples."""
        n_samples, seed = check_request(n_samples, seed)
        for s in scenarios:
            check_scenario(self.train_config, s)
        return plans_in_chunks(self.name, scenarios, n_samples, self.batch_size,
                               lambda batch, indices: self._sample(batch, indices, seed), progress)

    def _sample(self, scenarios: list[Scenario], indices: np.ndarray, seed: int) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """One batch (every sample in the frame of its own start, with its own noise, see
        :mod:`cobl.diffusion.noise`): filtered controls ``[B, 2, T]`` m/s and the filter's
        per-sample step counts."""
        starts = np.stack([s.start for s in scenarios])
        goals = torch.as_tensor(np.stack([s.goal for s in scenarios]) - starts, dtype=torch.float32, device=self.device)
        T = scenarios[0].horizon
        noise = sample_noise(seed, [s.name for s in scenarios], indices, (len(self.sampler.timesteps) + 1, 4, T))
        sequence = inpainted_sample(self._autocast(self.model), self.sampler, goals, self.train_config.model.position_scale, noise)
        nominal = sequence[:, 2:].double().cpu().numpy()  # [B, 2, T] m/s planned velocities
        if self.safety_filter is None:
            return nominal, {}
        controls, infeasible, limited = [], [], []
        for s, u in zip(scenarios, nominal):
            controls.append(self.safety_filter.filter_sequence(s, u))
            infeasible.append(len(self.safety_filter.last_infeasible_steps))
            limited.append(len(self.safety_filter.last_limited_steps))
        return np.stack(controls), {"qp_infeasible_steps": np.asarray(infeasible), "speed_limited_steps": np.asarray(limited)}
