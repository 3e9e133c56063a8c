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


@dataclass(frozen=True)
class _StepCoefficients:
    """Python floats of one visited step (computed once per sampler, in float64): the step's
    ``x0 = (u − c_eps·v⊙ε̂) / c_x0``, then ``prev = a·x0 + b·u + d·v⊙ε̂ + σ·v⊙z``."""

    sqrt_ab: float  # √ᾱ_i
    sqrt_one_minus_ab: float  # √(1 − ᾱ_i)
    x0_coef: float  # a
    sample_coef: float  # b
    eps_coef: float  # d
    sigma: float  # σ of the fresh noise z


class _Sampler:
    """Shared step of both samplers: the x0 prediction, optional clipping, the update."""

    process: ForwardProcess
    clip_x0: float | None
    timesteps: list[int]
    _coefficients: list[_StepCoefficients]

    def step(
        self, eps: torch.Tensor, k: int, sample: torch.Tensor, generator: torch.Generator | None = None,
        noise: torch.Tensor | None = None, project=None,
    ) -> StepResult:
        """``k``: position in :attr:`timesteps`; ``eps``, ``sample``: ``[B, C, L]``; ``noise``:
        the standard normal draw ``[B, C, L]`` of this step (default: drawn from ``generator``);
        ``project``: a map of the clean estimate ``[B, C, L]`` into a feasible set (a robot's
        limits), applied after ``clip_x0``. Either one recomputes ε̂ from the changed estimate,
        so the update moves toward it."""
        c = self._coefficients[k]
        v = self.process.weights(sample)
        x0 = (sample - c.sqrt_one_minus_ab * v * eps) / c.sqrt_ab
        if self.clip_x0 is not None or project is not None:
            if self.clip_x0 is not None:
                x0 = x0.clamp(-self.clip_x0, self.clip_x0)
            if project is not None:
                x0 = project(x0)
            eps = (sample - c.sqrt_ab * x0) / (c.sqrt_one_minus_ab * v)
        prev = c.x0_coef * x0
        if c.sample_coef:
            prev = prev + c.sample_coef * sample
        if c.eps_coef:
            prev = prev + (c.eps_coef * v) * eps
        if c.sigma > 0:
            if noise is None:
                noise = torch.randn(sample.shape, generator=generator, dtype=sample.dtype).to(sample.device)
            prev = prev + (c.sigma * v) * noise
        return StepResult(prev, x0)


class DDPMSampler(_Sampler):
    """Ancestral sampling through all N steps: u^{i-1} ~ N(μ(u^i, û0), β̃_i·V)."""

    def __init__(self, process: ForwardProcess, clip_x0: float | None = None) -> None:
        self.process = process
        self.clip_x0 = clip_x0
        self.timesteps = list(range(process.schedule.n_steps - 1, -1, -1))
        s = process.schedule
        self._coefficients = [
            _StepCoefficients(
                sqrt_ab=float(s.alpha_bar[i]) ** 0.5, sqrt_one_minus_ab=(1 - float(s.alpha_bar[i])) ** 0.5,
                x0_coef=float(s.posterior_coef_x0[i]), sample_coef=float(s.posterior_coef_xt[i]), eps_coef=0.0,
                sigma=float(s.posterior_variance[i]) ** 0.5 if i > 0 else 0.0)
            for i in self.timesteps
        ]


class DDIMSampler(_Sampler):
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
        ab = process.schedule.alpha_bar
        self._coefficients = []
        for k, i in enumerate(self.timesteps):
            ab_i = float(ab[i])
            ab_prev = float(ab[self.timesteps[k + 1]]) if k + 1 < len(self.timesteps) else 1.0
            sigma = eta * ((1 - ab_prev) / (1 - ab_i) * (1 - ab_i / ab_prev)) ** 0.5
            self._coefficients.append(_StepCoefficients(
                sqrt_ab=ab_i**0.5, sqrt_one_minus_ab=(1 - ab_i) ** 0.5, x0_coef=ab_prev**0.5, sample_coef=0.0,
                eps_coef=max(1 - ab_prev - sigma**2, 0.0) ** 0.5, sigma=sigma))


def make_sampler(process: ForwardProcess, name: str = "ddim", steps: int = 20, eta: float = 0.0, clip_x0: float | None = None):
    """``"ddpm"`` (all N steps) or ``"ddim"`` with ``steps`` steps."""
    if name == "ddpm":
        return DDPMSampler(process, clip_x0)
    if name == "ddim":
        return DDIMSampler(process, steps, eta, clip_x0)
    raise ValueError(f"unknown sampler {name!r}; known: ddpm, ddim")
