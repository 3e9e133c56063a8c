"""Double integrator: state (p, v), control a, integrated exactly over a step.

With the acceleration held over a step (zero-order hold), ``p' = p + v·dt + a·dt²/2`` and
``v' = v + a·dt``: exact, so a constant acceleration draws a parabola. Limits: ‖a‖ ≤ a_max and
‖v‖ ≤ v_max (:meth:`DoubleIntegrator.limit` keeps both: each acceleration is scaled into the
disc, then each next velocity projected onto the speed disc, which — projection onto a convex
set being non-expansive — never lengthens the acceleration again).

:meth:`DoubleIntegrator.controls_from_positions` turns a recorded track into accelerations by
differencing: velocities by second-order differences of the positions (central inside, one-sided
second-order at the ends, exact for a parabola), accelerations by differences of those.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch


@dataclass(frozen=True)
class DoubleIntegrator:
    """Planar double integrator; state = ``[x, y, vx, vy]`` (m, m/s), control = ``[ax, ay]`` m/s².

    Attributes:
        dt: s, the control period.
        a_max: m/s², the acceleration's bound.
        v_max: m/s, the speed's bound.
    """

    dt: float = 0.1
    a_max: float = 3.0
    v_max: float = 2.0
    state_dim: int = 4
    control_dim: int = 2
    initial_size: int = 2  # initial-state features beside the position: the velocity

    def __post_init__(self) -> None:
        if not (self.dt > 0 and self.a_max > 0 and self.v_max > 0):
            raise ValueError(f"double-integrator limits must be positive; got dt={self.dt}, a_max={self.a_max}, v_max={self.v_max}")

    def rollout(self, x0: torch.Tensor, controls: torch.Tensor) -> torch.Tensor:
        """``x0 [B, 4]``, ``controls [B, 2, T]`` m/s² (as given: :meth:`limit` them first) ->
        states ``[B, 4, T+1]``."""
        if controls.ndim != 3 or controls.shape[1] != 2:
            raise ValueError(f"controls must have shape [B, 2, T], got {tuple(controls.shape)}")
        if x0.shape != (controls.shape[0], 4):
            raise ValueError(f"x0 must have shape [{controls.shape[0]}, 4] to match controls, got {tuple(x0.shape)}")
        dt = self.dt
        v = torch.cat([x0[:, 2:, None], x0[:, 2:, None] + torch.cumsum(controls * dt, dim=-1)], dim=-1)  # [B, 2, T+1]
        steps = v[:, :, :-1] * dt + controls * (dt * dt / 2)
        p = torch.cat([x0[:, :2, None], x0[:, :2, None] + torch.cumsum(steps, dim=-1)], dim=-1)
        return torch.cat([p, v], dim=1)

    def position(self, states: torch.Tensor) -> torch.Tensor:
        """``states [B, 4, T+1]`` -> positions ``[B, 2, T+1]`` m."""
        return states[:, :2]

    def positions_vjp(self, x0: torch.Tensor, controls: torch.Tensor, grad: torch.Tensor) -> torch.Tensor:
        """``∂S/∂controls [B, 2, T]`` of a scalar S of the positions that ``controls`` drive,
        given ``grad = ∂S/∂positions [B, 2, T+1]``: the positions are linear in the
        accelerations, p_t = p_0 + t·dt·v_0 + dt²·Σ_{s<t} (t − s − ½)·a_s, so
        ∂S/∂a_s = dt²·Σ_{t>s} (t − s − ½)·grad_t."""
        T = controls.shape[-1]
        t = torch.arange(T + 1, dtype=grad.dtype, device=grad.device)
        tail = grad[..., 1:]  # t = 1..T
        count = tail.flip(-1).cumsum(-1).flip(-1)  # Σ_{t>s} grad_t, s = 0..T-1
        moment = (tail * t[1:]).flip(-1).cumsum(-1).flip(-1)  # Σ_{t>s} t·grad_t
        return self.dt * self.dt * (moment - (t[:-1] + 0.5) * count)

    def initial_features(self, x0: torch.Tensor) -> torch.Tensor:
        """``x0 [B, 4]`` -> ``[B, 2]``: the initial velocity, m/s."""
        return x0[:, 2:]

    def limit_state(self, x0: torch.Tensor) -> torch.Tensor:
        """``x0 [B, 4]`` with its velocity scaled into ``v_max``."""
        v = x0[:, 2:]
        return torch.cat([x0[:, :2], v * (self.v_max / v.norm(dim=1, keepdim=True).clamp_min(self.v_max))], dim=1)

    def limit(self, controls: torch.Tensor, x0: torch.Tensor) -> torch.Tensor:
        """``controls [B, 2, T]`` m/s² from state ``x0 [B, 4]`` (its speed within ``v_max``) ->
        accelerations within ``a_max`` whose velocities stay within ``v_max`` (module docstring).
        Not differentiated (nothing needs its gradient): the samples whose velocities never
        reach ``v_max`` are the scaled accelerations at once; the others run the step-by-step
        projection in NumPy (float64), a few microseconds a step where torch takes tens."""
        norm = controls.norm(dim=1, keepdim=True)
        a = controls * (self.a_max / norm.clamp_min(self.a_max))
        v = x0[:, 2:, None].to(a.dtype) + torch.cumsum(a * self.dt, dim=-1)  # [B, 2, T] without the speed bound
        over = (v.norm(dim=1) > self.v_max).any(dim=-1)
        if not bool(over.any()):
            return a
        rows = over.nonzero().flatten()
        acc = a[rows].detach().cpu().double().numpy()
        vel = x0[rows, 2:].detach().cpu().double().numpy()
        out = np.empty_like(acc)
        for t in range(acc.shape[-1]):
            nxt = vel + acc[:, :, t] * self.dt
            speed = np.sqrt(nxt[:, 0] ** 2 + nxt[:, 1] ** 2)[:, None]
            nxt = nxt * (self.v_max / np.maximum(speed, self.v_max))
            out[:, :, t] = (nxt - vel) / self.dt
            vel = nxt
        a = a.clone()
        a[rows] = torch.from_numpy(out).to(dtype=a.dtype, device=a.device)
        return a

    def within_limits(self, controls: torch.Tensor, x0: torch.Tensor, tolerance: float = 1e-6) -> torch.Tensor:
        """``controls [B, 2, T]`` from ``x0 [B, 4]`` -> ``[B]`` bool: every acceleration within
        ``a_max`` and every velocity within ``v_max``."""
        v = x0[:, 2:, None] + torch.cumsum(controls * self.dt, dim=-1)
        return (controls.norm(dim=1) <= self.a_max + tolerance).all(-1) & (v.norm(dim=1) <= self.v_max + tolerance).all(-1)

    def controls_from_positions(self, positions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """A recorded track ``positions [B, 2, T+1]`` m -> (initial state ``[B, 4]``, controls
        ``[B, 2, T]`` m/s²) by differencing (module docstring), not clamped: :meth:`limit` them
        for a robot that must keep its bounds. Needs T ≥ 2."""
        if positions.shape[-1] < 3:
            raise ValueError(f"a track needs at least 3 points to difference twice, got {positions.shape[-1]}")
        p, dt = positions, self.dt
        v = torch.empty_like(p)
        v[:, :, 1:-1] = (p[:, :, 2:] - p[:, :, :-2]) / (2 * dt)
        v[:, :, 0] = (-3 * p[:, :, 0] + 4 * p[:, :, 1] - p[:, :, 2]) / (2 * dt)
        v[:, :, -1] = (3 * p[:, :, -1] - 4 * p[:, :, -2] + p[:, :, -3]) / (2 * dt)
        return torch.cat([p[:, :, 0], v[:, :, 0]], dim=1), v.diff(dim=-1) / dt
