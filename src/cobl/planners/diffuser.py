"""The Diffuser baseline (Janner et al. 2022) as the paper runs it (§V-A).

A diffusion model over joint state–control sequences ``[B, 4, T]`` (column t = ``(x_{t+1}, u_t)``,
see :func:`cobl.diffusion.forward.diffuser_sequence`), conditioned on the start (the frame's
origin) and the goal by inpainting the last state at every denoising step, with no reward
guidance. Its planned velocities ``u_t`` are then tracked by the CBF-QP safety filter
(:meth:`cobl.planners.cbf_qp.CBFQPPlanner.filter_sequence`) to avoid collisions; the filtered
controls are the plan, and the states their exact rollout.
"""

from __future__ import annotations

import numpy as np
import torch

from cobl.diffusion.forward import diffuser_inpaint
from cobl.diffusion.noise import sample_noise
from cobl.planners.cbf_qp import CBFQPPlanner
from cobl.planners.cobl import CoBLPlanner
from cobl.types import Scenario


@torch.no_grad()
def inpainted_sample(model, sampler, goal: torch.Tensor, position_scale: float, noise: torch.Tensor) -> torch.Tensor:
    """Reverse diffusion of ``[B, 4, T]`` sequences with the goal ``[B, 2]`` m inpainted into
    the last state before every network call and after the last step; ``noise``
    ``[B, K + 1, 4, T]`` standard normal (row 0 the initial sample, row k + 1 step k's)."""
    B = goal.shape[0]
    x = noise[:, 0].to(dtype=goal.dtype, device=goal.device)
    for k, i in enumerate(sampler.timesteps):
        x = diffuser_inpaint(x, goal, position_scale)
        eps = model(x, torch.full((B,), i, dtype=torch.long, device=goal.device))
        x = sampler.step(eps, k, x, noise=noise[:, k + 1].to(dtype=goal.dtype, device=goal.device)).prev
    return diffuser_inpaint(x, goal, position_scale)


class DiffuserPlanner(CoBLPlanner):
    """Diffuser + CBF-QP filter. Options as :class:`CoBLPlanner` (guidance is not used), plus
    ``safety_filter`` (``True``: track the plan through the CBF-QP, the paper's setting) and
    ``filter_options`` for :class:`CBFQPPlanner`."""

    model_kind = "diffuser"

    def __init__(self, checkpoint=None, safety_filter: bool = True, filter_options: dict | None = None,
                 name: str = "diffuser", **options) -> None:
        options.setdefault("shipped_checkpoint", "diffuser")
        super().__init__(checkpoint, name=name, **options)
        self.safety_filter = CBFQPPlanner(**(filter_options or {})) if safety_filter else None

    def _sample(self, scenarios: list[Scenario], indices: np.ndarray, guidance, seed: int) -> np.ndarray:
        starts = np.stack([s.start for s in scenarios])
        goals = torch.as_tensor(np.stack([s.goal for s in scenarios]) - starts, dtype=torch.float32, device=self.device)
        T = scenarios[0].horizon
        noise = sample_noise(seed, [s.name for s in scenarios], indices, (len(self.sampler.timesteps) + 1, 4, T))
        sequence = inpainted_sample(self.model, self.sampler, goals, self.train_config.model.position_scale, noise)
        nominal = sequence[:, 2:].double().cpu().numpy()  # [B, 2, T] m/s planned velocities
        if self.safety_filter is None:
            return nominal
        return np.stack([self.safety_filter.filter_sequence(s, u) for s, u in zip(scenarios, nominal)])
