"""Control-Lyapunov-function rewards (paper §IV-C-2) with ``V = ‖x − x_g‖²``.

* continuous-time: ``W_clf,t = −L_g V·u_t − λ·V_t = −2(x_t − x_g)·u_t − λ·V_t`` (``L_f V = 0`` for
  the single integrator), ``∇_{u_t} W_clf,t = −2(x_t − x_g)``;
* discrete-time: ``W_dclf,t = −(V_{t+1} − V_t) − γ·V_t``, direct ``∇_{u_t} = −2·dt·(x_{t+1} − x_g)``.

Shapes: ``x [B, 2, T+1]`` m, ``u [B, 2, T]`` m/s, ``goal [B, 2]`` m or a goal per state
``[B, 2, T+1]`` m (around static geometry: the goal along the route,
:func:`~cobl.geometry.route.route_goals`); values ``[B, T]``, gradients ``[B, 2, T]``.
"""

from __future__ import annotations

import torch


def per_state(goal: torch.Tensor) -> torch.Tensor:
    """``goal [B, 2]`` -> ``[B, 2, 1]`` (broadcast over the states); ``[B, 2, T+1]`` as it is."""
    return goal[:, :, None] if goal.dim() == 2 else goal


def lyapunov(x: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
    """``V [B, T+1]`` m²."""
    return (x - per_state(goal)).pow(2).sum(dim=1)


def clf_reward(x, u, goal, rate: float) -> tuple[torch.Tensor, torch.Tensor]:
    diff = (x - per_state(goal))[:, :, :-1]
    value = -2 * (diff * u).sum(dim=1) - rate * diff.pow(2).sum(dim=1)
    return value, -2 * diff


def dclf_reward(x, u, goal, rate: float, dt: float) -> tuple[torch.Tensor, torch.Tensor]:
    V = lyapunov(x, goal)
    value = -(V[:, 1:] - V[:, :-1]) - rate * V[:, :-1]
    return value, -2 * dt * (x - per_state(goal))[:, :, 1:]
