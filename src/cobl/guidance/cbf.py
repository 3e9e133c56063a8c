"""Control-barrier-function rewards (paper §IV-C-1).

Barrier ``h = ‖x − x_q‖² − r²`` for the robot at ``x`` and obstacle ``q`` at ``x_q``, under the
joint single-integrator dynamics ``ẋ = u``, ``ẋ_q = u_q`` (robot and obstacle stacked):

* continuous-time: ``W_cbf,t = L_F h + L_G h·U + α·h = 2(x_t − x_q,t)·(u_t − u_q,t) + α·h_t``,
  with ``∇_{u_t} W_cbf,t = L_g h = 2(x_t − x_q,t)`` (the paper's gradient: direct dependence only);
* discrete-time: ``W_dcbf,t = h_{t+1} − h_t + α·h_t`` (α ∈ (0, 1] so that α(h) < h), whose direct
  dependence on ``u_t`` is through ``x_{t+1} = x_t + dt·u_t``: ``∇_{u_t} W_dcbf,t = 2·dt·(x_{t+1} − x_q,t+1)``.

Shapes: robot states ``x [B, 2, T+1]`` m, controls ``u [B, 2, T]`` m/s, obstacle positions
``xq [B, Q, 2, T+1]`` m, velocities ``uq [B, Q, 2, T]`` m/s. Values are ``[B, Q, T]``,
gradients ``[B, Q, 2, T]`` (one per obstacle; :mod:`cobl.guidance.compose` selects and sums).
"""

from __future__ import annotations

import torch


def barrier(x: torch.Tensor, xq: torch.Tensor, radius: torch.Tensor | float) -> torch.Tensor:
    """``h [B, Q, T+1]`` m² for ``x [B, 2, T+1]``, ``xq [B, Q, 2, T+1]``; radius scalar, ``[B]``,
    or ``[B, T+1]`` (a radius per time step, e.g. inflated where the obstacles are predicted)."""
    r = torch.as_tensor(radius, dtype=x.dtype, device=x.device)
    r = r.reshape(-1, 1, r.shape[-1]) if r.dim() == 2 else r.reshape(-1, 1, 1)
    return (x[:, None] - xq).pow(2).sum(dim=2) - r**2


def cbf_reward(x, u, xq, uq, radius, alpha: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Continuous-time CBF: values ``[B, Q, T]`` (m²/s) and ``∇_u`` ``[B, Q, 2, T]``."""
    diff = x[:, None, :, :-1] - xq[..., :-1]  # [B, Q, 2, T]
    h = barrier(x, xq, radius)[..., :-1]
    value = 2 * (diff * (u[:, None] - uq)).sum(dim=2) + alpha * h
    return value, 2 * diff


def dcbf_reward(x, u, xq, uq, radius, alpha: float, dt: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Discrete-time CBF: values ``[B, Q, T]`` (m²) and direct ``∇_u`` ``[B, Q, 2, T]``."""
    if not 0 < alpha <= 1:
        raise ValueError(f"the discrete CBF gain must lie in (0, 1], got {alpha}")
    h = barrier(x, xq, radius)
    value = h[..., 1:] - h[..., :-1] + alpha * h[..., :-1]
    return value, 2 * dt * (x[:, None, :, 1:] - xq[..., 1:])
