"""Single integrator x_{t+1} = x_t + dt·u_t (the paper's robot model, ẋ = u)."""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class SingleIntegrator:
    """Planar single integrator; state = position ``[2]`` m, control = velocity ``[2]`` m/s."""

    dt: float = 0.1
    state_dim: int = 2
    control_dim: int = 2
    initial_size: int = 0  # initial-state features beside the position (none)

    def rollout(self, x0: torch.Tensor, controls: torch.Tensor) -> torch.Tensor:
        """``x0 [B, 2]`` m, ``controls [B, 2, T]`` m/s -> states ``[B, 2, T+1]`` m."""
        if controls.ndim != 3 or controls.shape[1] != 2:
            raise ValueError(f"controls must have shape [B, 2, T], got {tuple(controls.shape)}")
        if x0.shape != (controls.shape[0], 2):
            raise ValueError(
                f"x0 must have shape [{controls.shape[0]}, 2] to match controls, got {tuple(x0.shape)}"
            )
        steps = torch.cumsum(controls * self.dt, dim=-1)
        return torch.cat([x0[:, :, None], x0[:, :, None] + steps], dim=-1)

    def controls_from_positions(self, positions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Inverse of :meth:`rollout`: ``positions [B, 2, T+1]`` m -> (initial state ``[B, 2]``,
        controls ``[B, 2, T]`` m/s)."""
        return positions[:, :, 0], torch.diff(positions, dim=-1) / self.dt

    def initial_features(self, x0: torch.Tensor) -> torch.Tensor:
        """``x0 [B, 2]`` -> ``[B, 0]``: a single integrator starts from its position alone."""
        return x0[:, :0]

    def position(self, states: torch.Tensor) -> torch.Tensor:
        return states
