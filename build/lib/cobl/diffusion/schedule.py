"""Noise schedules and the temporal covariance weighting (pure functions)."""

from __future__ import annotations

from dataclasses import dataclass

import torch


def cosine_betas(n_steps: int, s: float = 0.008, max_beta: float = 0.999) -> torch.Tensor:
    """Nichol & Dhariwal (2021) cosine schedule: ``[N]`` betas, float64."""
    if n_steps < 1:
        raise ValueError(f"n_steps must be >= 1, got {n_steps}")
    t = torch.linspace(0, n_steps, n_steps + 1, dtype=torch.float64)
    f = torch.cos(((t / n_steps) + s) / (1 + s) * torch.pi / 2) ** 2
    alpha_bar = f / f[0]
    return (1 - alpha_bar[1:] / alpha_bar[:-1]).clamp(0, max_beta)


def temporal_weights(horizon: int, v_start: float, v_end: float, enabled: bool = True) -> torch.Tensor:
    """``[T]`` standard-deviation weights v_t (paper Eq. 19: V = diag(v_t^2)); ones when disabled."""
    if not enabled:
        return torch.ones(horizon, dtype=torch.float64)
    if not (0 < v_start and 0 < v_end):
        raise ValueError(f"temporal weights must be positive, got {v_start}, {v_end}")
    return torch.linspace(v_start, v_end, horizon, dtype=torch.float64)


@dataclass(frozen=True)
class Schedule:
    """Precomputed per-step quantities, all ``[N]`` float64, index i = 0 … N-1 (i = 0 least noisy)."""

    betas: torch.Tensor
    alphas: torch.Tensor
    alpha_bar: torch.Tensor
    alpha_bar_prev: torch.Tensor
    posterior_variance: torch.Tensor  # beta_tilde_i
    posterior_coef_x0: torch.Tensor
    posterior_coef_xt: torch.Tensor

    @property
    def n_steps(self) -> int:
        return int(self.betas.shape[0])

    @classmethod
    def from_betas(cls, betas: torch.Tensor) -> "Schedule":
        alphas = 1 - betas
        alpha_bar = torch.cumprod(alphas, 0)
        alpha_bar_prev = torch.cat([torch.ones(1, dtype=betas.dtype), alpha_bar[:-1]])
        posterior_variance = betas * (1 - alpha_bar_prev) / (1 - alpha_bar)
        return cls(
            betas=betas,
            alphas=alphas,
            alpha_bar=alpha_bar,
            alpha_bar_prev=alpha_bar_prev,
            posterior_variance=posterior_variance,
            posterior_coef_x0=betas * alpha_bar_prev.sqrt() / (1 - alpha_bar),
            posterior_coef_xt=(1 - alpha_bar_prev) * alphas.sqrt() / (1 - alpha_bar),
        )


def make_schedule(name: str, n_steps: int) -> Schedule:
    if name != "cosine":
        raise ValueError(f"unknown schedule {name!r}; known: cosine")
    return Schedule.from_betas(cosine_betas(n_steps))
