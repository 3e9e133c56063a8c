"""Reverse-process steps: ancestral DDPM (Ho et al. 2020) and DDIM (Song et al. 2021).

Both work on the V-weighted process of :mod:`cobl.diffusion.forward`: the noise added at a
step is scaled by ``v [L]`` so the reverse covariance is ``V·Σ^i`` (paper Eq. 19). Each sampler
exposes the step indices it visits (``timesteps``, descending) and one :meth:`step`, which turns
the current sample and the network's ε̂ into a :class:`StepResult`. Guidance hooks in between
steps (see :mod:`cobl.planners.cobl`), the network is called by the caller.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from cobl.diffusion.forward import ForwardProcess


@dataclass(frozen=True)
class StepResult:
    prev: torch.Tensor  # [B, C, L] the sample at the next (less noisy) visited step
    pred_x0: torch.Tensor  # [B, C, L] the predicted clean sample


class DDPMSampler:
    """Ancestral sampling through all N steps: u^{i-1} ~ N(μ(u^i, û0), β̃_i·V)."""

    def __init__(self, process: ForwardProcess, clip_x0: float | None = None) -> None:
        self.process = process
        self.clip_x0 = clip_x0
        self.timesteps = list(range(process.schedule.n_steps - 1, -1, -1))

    def step(
        self, eps: torch.Tensor, k: int, sample: torch.Tensor, generator: torch.Generator | None = None,
        noise: torch.Tensor | None = None,
    ) -> StepResult:
        """``k``: position in :attr:`timesteps`; ``eps``, ``sample``: ``[B, C, L]``; ``noise``:
        the standard normal draw ``[B, C, L]`` of this step (default: drawn from ``generator``)."""
        i = self.timesteps[k]
        s = self.process.schedule
        idx = torch.full((sample.shape[0],), i, dtype=torch.long, device=sample.device)
        x0 = self.process.predict_x0(sample, idx, eps)
        if self.clip_x0 is not None:
            x0 = x0.clamp(-self.clip_x0, self.clip_x0)
        mean = float(s.posterior_coef_x0[i]) * x0 + float(s.posterior_coef_xt[i]) * sample
        if i == 0:
            return StepResult(mean, x0)
        if noise is None:
            noise = torch.randn(sample.shape, generator=generator, dtype=sample.dtype).to(sample.device)
        std = float(s.posterior_variance[i]) ** 0.5
        return StepResult(mean + std * self.process.weights(sample) * noise, x0)


class DDIMSampler:
    """DDIM over ``n_steps`` evenly spaced steps of the trained schedule; ``eta`` = 0 is
    deterministic given u^N, ``eta`` = 1 matches DDPM's variance."""

    def __init__(self, process: ForwardProcess, n_steps: int, eta: float = 0.0, clip_x0: float | None = None) -> None:
        N = process.schedule.n_steps
        if not 1 <= n_steps <= N:
            raise ValueError(f"DDIM steps must be in [1, {N}], got {n_steps}")
        self.process = process
        self.eta = eta
        self.clip_x0 = clip_x0
        spaced = torch.linspace(N - 1, 0, n_steps).round().long().tolist()
        self.timesteps = list(dict.fromkeys(spaced))

    def step(
        self, eps: torch.Tensor, k: int, sample: torch.Tensor, generator: torch.Generator | None = None,
        noise: torch.Tensor | None = None,
    ) -> StepResult:
        """As :meth:`DDPMSampler.step`."""
        i = self.timesteps[k]
        ab = self.process.schedule.alpha_bar
        ab_i = float(ab[i])
        ab_prev = float(ab[self.timesteps[k + 1]]) if k + 1 < len(self.timesteps) else 1.0
        idx = torch.full((sample.shape[0],), i, dtype=torch.long, device=sample.device)
        x0 = self.process.predict_x0(sample, idx, eps)
        if self.clip_x0 is not None:
            x0 = x0.clamp(-self.clip_x0, self.clip_x0)
            eps = self.process.predict_eps(sample, idx, x0)
        sigma = self.eta * ((1 - ab_prev) / (1 - ab_i) * (1 - ab_i / ab_prev)) ** 0.5
        v = self.process.weights(sample)
        prev = ab_prev**0.5 * x0 + max(1 - ab_prev - sigma**2, 0.0) ** 0.5 * v * eps
        if sigma > 0:
            if noise is None:
                noise = torch.randn(sample.shape, generator=generator, dtype=sample.dtype).to(sample.device)
            prev = prev + sigma * v * noise
        return StepResult(prev, x0)


def make_sampler(process: ForwardProcess, name: str = "ddim", steps: int = 20, eta: float = 0.0, clip_x0: float | None = None):
    """``"ddpm"`` (all N steps) or ``"ddim"`` with ``steps`` steps."""
    if name == "ddpm":
        return DDPMSampler(process, clip_x0)
    if name == "ddim":
        return DDIMSampler(process, steps, eta, clip_x0)
    raise ValueError(f"unknown sampler {name!r}; known: ddpm, ddim")
