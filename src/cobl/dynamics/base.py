"""The dynamics protocol every robot model implements."""

from __future__ import annotations

from typing import Protocol

import torch


class Dynamics(Protocol):
    """Discrete-time control-affine dynamics x_{t+1} = f_d(x_t, u_t).

    ``state_dim`` is n, ``control_dim`` is m. Tensors are batched ``[B, n]`` for a state and
    ``[B, m, T]`` for a control sequence; everything is differentiable in torch. A model with
    bounds on its controls or states also has ``limit(controls, x0)`` (the controls made
    admissible from ``x0``), ``limit_state(x0)`` (the state made admissible) and
    ``within_limits(controls, x0) -> [B]`` bool.
    """

    dt: float
    state_dim: int
    control_dim: int
    initial_size: int  # k, features of an initial state beside its position (initial_features)

    def rollout(self, x0: torch.Tensor, controls: torch.Tensor) -> torch.Tensor:
        """Integrate ``controls [B, m, T]`` from ``x0 [B, n]``; returns ``[B, n, T+1]`` states."""
        ...

    def position(self, states: torch.Tensor) -> torch.Tensor:
        """The planar position ``[B, 2, T+1]`` m of ``states [B, n, T+1]``."""
        ...

    def controls_from_positions(self, positions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """A recorded track ``positions [B, 2, T+1]`` m -> (initial state ``[B, n]``, controls
        ``[B, m, T]``) that drive it."""
        ...

    def initial_features(self, x0: torch.Tensor) -> torch.Tensor:
        """``x0 [B, n]`` -> ``[B, k]``, what a model is told of the initial state beside its
        position (the unicycle's heading, the double integrator's velocity)."""
        ...
