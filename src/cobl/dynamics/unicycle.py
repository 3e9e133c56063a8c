"""Unicycle (differential drive): state (x, y, θ), control (v, ω), integrated exactly over a step.

A differential-drive robot holds its wheel speeds over a control period, so over a step of
``dt`` it drives an arc of constant forward speed v and turn rate ω. :meth:`Unicycle.rollout`
integrates that arc exactly (zero-order hold) instead of with forward Euler: at a pedestrian's
2 rad/s and dt = 0.1 s Euler's chord error would be about v·dt·(ω·dt)²/6 per step, small, but
the exact arc costs the same and leaves no gap between a plan and what the wheels drive. With
a = ω·dt and the turning chord functions S(a) = sin a / a, C(a) = (1 − cos a) / a (their Taylor
series near a = 0, so the rollout stays smooth and differentiable through ω = 0):

    x' = x + v·dt·(cos θ·S(a) − sin θ·C(a))
    y' = y + v·dt·(sin θ·S(a) + cos θ·C(a))
    θ' = θ + a

Limits: v ∈ [v_min, v_max] m/s, |ω| ≤ omega_max rad/s (:meth:`Unicycle.limit`).

:meth:`Unicycle.controls_from_positions` turns a recorded track into controls: the heading at
each recorded point is the direction of its velocity (central differences), ω the change of
heading from the state the controls so far have reached to the next point's, and v the arc
speed whose chord, along the arc's direction, reaches the next point's projection on it (so
position errors do not add up over the track). Where the pedestrian is slower than
``still_speed`` (standing or shuffling, their direction of motion is noise) the heading is held
from the last point that moved (the first one that moves, before it; 0 for a track that never
moves), and the unicycle, which cannot step sideways, turns toward the next point only once it
has fallen ``CATCH_UP`` behind it: on the ETH/UCY training windows (``configs/cobl-unicycle.yaml``)
this cut the windows the converted track leaves by more than 0.1 m somewhere from 23 % to 9 %
(by more than 0.3 m from 6.4 % to 1.5 %; turning toward every next point jitters the heading,
holding it always lets a shuffle drift away); walking windows stay within 1 cm at the median.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

SERIES_BELOW = 0.1  # |a| (rad per step) below which S, C and their derivatives use Taylor series
# (their closed forms cancel in float32 near 0: sin a / a's derivative cos a / a − sin a / a² loses
# a third of its digits at a = 1e-3; the series to a⁷ are exact to 1e-13 below 0.1)
STILL_SPEED = 0.2  # m/s, recorded steps slower than this keep the heading
CATCH_UP = 0.05  # m, a slow point this far ahead of the unicycle turns it toward the point


def _chord_parts(a: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """(mask of |a| below ``SERIES_BELOW``, a with those set to 1, a², sin, cos of the latter,
    S(a), C(a)): what the chord factors and their slopes share."""
    small = a.abs() < SERIES_BELOW
    safe = torch.where(small, torch.ones_like(a), a)
    sin, cos = torch.sin(safe), torch.cos(safe)
    a2 = a * a
    s = torch.where(small, 1 - a2 / 6 * (1 - a2 / 20 * (1 - a2 / 42)), sin / safe)
    c = torch.where(small, a / 2 * (1 - a2 / 12 * (1 - a2 / 30 * (1 - a2 / 56))), (1 - cos) / safe)
    return small, safe, a2, sin, cos, s, c


def _chord_factors(a: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """S(a) = sin a / a and C(a) = (1 − cos a) / a (module docstring), elementwise."""
    return _chord_parts(a)[-2:]


def _chord_factor_slopes(a: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """S(a), C(a), S'(a) and C'(a), elementwise (Taylor series below ``SERIES_BELOW``)."""
    small, safe, a2, sin, cos, s, c = _chord_parts(a)
    ds = torch.where(small, -a / 3 * (1 - a2 / 10 * (1 - a2 / 28)), (cos - s) / safe)
    dc = torch.where(small, 0.5 - a2 / 8 * (1 - a2 / 18 * (1 - a2 / 40)), (sin - c) / safe)
    return s, c, ds, dc


def arcs_np(start: np.ndarray, heading: np.ndarray, controls: np.ndarray, dt: float) -> tuple[np.ndarray, tuple]:
    """:meth:`Unicycle.rollout`'s positions in NumPy, for the guidance's fused pushes on small
    batches (:func:`cobl.guidance.compose._cbf_clf_pushes_np`): ``start [B, 2]`` m, ``heading
    [B]`` rad, ``controls [B, 2, T]`` (v m/s, ω rad/s) -> (positions ``[B, 2, T+1]`` m, what
    :func:`arcs_vjp_np` needs). The same numbers as the torch rollout up to rounding."""
    v, a = controls[:, 0], controls[:, 1] * dt  # [B, T]
    theta = heading[:, None] + np.concatenate([np.zeros_like(a[:, :1]), np.cumsum(a, axis=-1)[:, :-1]], axis=-1)
    small = np.abs(a) < SERIES_BELOW
    safe = np.where(small, 1.0, a).astype(a.dtype)
    sin_a, cos_a, a2 = np.sin(safe), np.cos(safe), a * a
    s = np.where(small, 1 - a2 / 6 * (1 - a2 / 20 * (1 - a2 / 42)), sin_a / safe)
    c = np.where(small, a / 2 * (1 - a2 / 12 * (1 - a2 / 30 * (1 - a2 / 56))), (1 - cos_a) / safe)
    cos, sin = np.cos(theta), np.sin(theta)
    unit = np.stack([cos * s - sin * c, sin * s + cos * c], axis=1)  # [B, 2, T] d_t / (v_t·dt)
    steps = (v * dt)[:, None] * unit
    x = np.concatenate([start[:, :, None], start[:, :, None] + np.cumsum(steps, axis=-1)], axis=-1)
    return x, (v, a, small, safe, sin_a, cos_a, a2, s, c, cos, sin, unit)


def arcs_vjp_np(cache: tuple, grad: np.ndarray, dt: float) -> np.ndarray:
    """:meth:`Unicycle.positions_vjp` in NumPy from :func:`arcs_np`'s ``cache``: ``grad =
    ∂S/∂positions [B, 2, T+1]`` -> ``∂S/∂controls [B, 2, T]``."""
    v, a, small, safe, sin_a, cos_a, a2, s, c, cos, sin, unit = cache
    ds = np.where(small, -a / 3 * (1 - a2 / 10 * (1 - a2 / 28)), (cos_a - s) / safe)
    dc = np.where(small, 0.5 - a2 / 8 * (1 - a2 / 18 * (1 - a2 / 40)), (sin_a - c) / safe)
    ahead = np.cumsum(grad[..., :0:-1], axis=-1)[..., ::-1]  # A_t = Σ_{k>t} grad_k, [B, 2, T]
    turn = np.stack([cos * ds - sin * dc, sin * ds + cos * dc], axis=1)
    g_v = dt * (ahead * unit).sum(axis=1)
    g_theta = v * dt * (ahead[:, 1] * unit[:, 0] - ahead[:, 0] * unit[:, 1])  # A_t · d_t⊥ / (v_t·dt)·v_t·dt
    later = np.cumsum(g_theta[..., ::-1], axis=-1)[..., ::-1] - g_theta
    g_a = v * dt * (ahead * turn).sum(axis=1) + later
    return np.stack([g_v, g_a * dt], axis=1)


def wrap_angle(angle: torch.Tensor) -> torch.Tensor:
    """``angle`` rad wrapped to [−π, π)."""
    return torch.remainder(angle + math.pi, 2 * math.pi) - math.pi


@dataclass(frozen=True)
class Unicycle:
    """Planar unicycle; state = ``[x, y, θ]`` (m, m, rad), control = ``[v, ω]`` (m/s, rad/s).

    Attributes:
        dt: s, the control period.
        v_min, v_max: m/s, the forward speed's range (v_min < 0 lets it reverse).
        omega_max: rad/s, the turn rate's bound.
    """

    dt: float = 0.1
    v_min: float = 0.0
    v_max: float = 2.0
    omega_max: float = 2.0
    state_dim: int = 3
    control_dim: int = 2
    initial_size: int = 2  # initial-state features beside the position: (cos θ, sin θ)

    def __post_init__(self) -> None:
        if not (self.dt > 0 and self.v_max > 0 and self.v_min <= self.v_max and self.omega_max > 0):
            raise ValueError(f"unicycle limits must satisfy dt > 0, v_min <= v_max, v_max > 0, omega_max > 0; "
                             f"got dt={self.dt}, v=[{self.v_min}, {self.v_max}], omega_max={self.omega_max}")

    def step(self, state: torch.Tensor, control: torch.Tensor) -> torch.Tensor:
        """``state [B, 3]``, ``control [B, 2]`` -> the state one exact arc later ``[B, 3]``."""
        theta, v, omega = state[:, 2], control[:, 0], control[:, 1]
        a = omega * self.dt
        s, c = _chord_factors(a)
        cos, sin = torch.cos(theta), torch.sin(theta)
        return torch.stack([state[:, 0] + v * self.dt * (cos * s - sin * c),
                            state[:, 1] + v * self.dt * (sin * s + cos * c),
                            theta + a], dim=1)

    def rollout(self, x0: torch.Tensor, controls: torch.Tensor) -> torch.Tensor:
        """``x0 [B, 3]``, ``controls [B, 2, T]`` (as given: :meth:`limit` them first) -> states
        ``[B, 3, T+1]``. Closed form: the headings are a cumulative sum of ω·dt, so every step's
        arc follows from its heading without a Python loop over time."""
        if controls.ndim != 3 or controls.shape[1] != 2:
            raise ValueError(f"controls must have shape [B, 2, T], got {tuple(controls.shape)}")
        if x0.shape != (controls.shape[0], 3):
            raise ValueError(f"x0 must have shape [{controls.shape[0]}, 3] to match controls, got {tuple(x0.shape)}")
        v, a = controls[:, 0], controls[:, 1] * self.dt  # [B, T]
        theta = torch.cat([x0[:, 2:3], x0[:, 2:3] + torch.cumsum(a, dim=-1)], dim=-1)  # [B, T+1]
        s, c = _chord_factors(a)
        cos, sin = torch.cos(theta[:, :-1]), torch.sin(theta[:, :-1])
        dx = v * self.dt * (cos * s - sin * c)
        dy = v * self.dt * (sin * s + cos * c)
        x = torch.cat([x0[:, 0:1], x0[:, 0:1] + torch.cumsum(dx, dim=-1)], dim=-1)
        y = torch.cat([x0[:, 1:2], x0[:, 1:2] + torch.cumsum(dy, dim=-1)], dim=-1)
        return torch.stack([x, y, theta], dim=1)

    def position(self, states: torch.Tensor) -> torch.Tensor:
        """``states [B, 3, T+1]`` -> positions ``[B, 2, T+1]`` m."""
        return states[:, :2]

    def positions_vjp(self, x0: torch.Tensor, controls: torch.Tensor, grad: torch.Tensor) -> torch.Tensor:
        """``∂S/∂controls [B, 2, T]`` of a scalar S of the positions that ``controls [B, 2, T]``
        drive from ``x0 [B, 3]``, given ``grad = ∂S/∂positions [B, 2, T+1]``: the adjoint of
        :meth:`rollout` in closed form. Step t moves the robot by d_t = v_t·dt·R(θ_t)(S(a_t), C(a_t));
        with A_t = Σ_{k>t} grad_k, ∂S/∂v_t = A_t·d_t / v_t, ∂S/∂θ_t = A_t·d_t⊥, and ω_r reaches
        S through a_r = ω_r·dt directly and through every later heading θ_t, t > r."""
        v, a = controls[:, 0], controls[:, 1] * self.dt  # [B, T]
        theta = x0[:, 2:3] + torch.cat([torch.zeros_like(a[:, :1]), torch.cumsum(a, dim=-1)[:, :-1]], dim=-1)  # θ_0..θ_{T-1}
        s, c, ds, dc = _chord_factor_slopes(a)
        cos, sin = torch.cos(theta), torch.sin(theta)
        ahead = grad[..., 1:].flip(-1).cumsum(-1).flip(-1)  # A_t = Σ_{k>t} grad_k, [B, 2, T]
        unit = torch.stack([cos * s - sin * c, sin * s + cos * c], dim=1)  # d_t / (v_t·dt)
        turn = torch.stack([cos * ds - sin * dc, sin * ds + cos * dc], dim=1)  # ∂(d_t / (v_t·dt))/∂a_t
        perp = torch.stack([-unit[:, 1], unit[:, 0]], dim=1)
        g_v = self.dt * (ahead * unit).sum(dim=1)
        g_theta = v * self.dt * (ahead * perp).sum(dim=1)  # ∂S/∂θ_t
        later = g_theta.flip(-1).cumsum(-1).flip(-1) - g_theta  # Σ_{t>r} ∂S/∂θ_t
        g_a = v * self.dt * (ahead * turn).sum(dim=1) + later
        return torch.stack([g_v, g_a * self.dt], dim=1)

    def initial_features(self, x0: torch.Tensor) -> torch.Tensor:
        """``x0 [B, 3]`` -> ``[B, 2]``: the heading as (cos θ, sin θ), continuous across ±π."""
        return torch.stack([torch.cos(x0[:, 2]), torch.sin(x0[:, 2])], dim=1)

    def limit_state(self, x0: torch.Tensor) -> torch.Tensor:
        """``x0 [B, 3]`` as it is: a heading has no bound."""
        return x0

    def limit(self, controls: torch.Tensor, x0: torch.Tensor | None = None) -> torch.Tensor:
        """``controls [B, 2, T]`` (from any ``x0``: the limits do not depend on the state) clamped into the limits (v to [v_min, v_max], ω to ±omega_max)."""
        return torch.stack([controls[:, 0].clamp(self.v_min, self.v_max),
                            controls[:, 1].clamp(-self.omega_max, self.omega_max)], dim=1)

    def within_limits(self, controls: torch.Tensor, x0: torch.Tensor | None = None, tolerance: float = 1e-6) -> torch.Tensor:
        """``controls [B, 2, T]`` -> ``[B]`` bool, every control inside the limits."""
        v, omega = controls[:, 0], controls[:, 1]
        ok = (v >= self.v_min - tolerance) & (v <= self.v_max + tolerance) & (omega.abs() <= self.omega_max + tolerance)
        return ok.all(dim=-1)

    def headings(self, positions: torch.Tensor, still_speed: float = STILL_SPEED) -> torch.Tensor:
        """``positions [B, 2, T+1]`` m -> headings ``[B, T+1]`` rad: the direction of each point's
        velocity (central differences, one-sided at the ends), held through points slower than
        ``still_speed`` (module docstring)."""
        return self._headings(positions, still_speed)[0]

    def _headings(self, positions: torch.Tensor, still_speed: float) -> tuple[torch.Tensor, torch.Tensor]:
        """(:meth:`headings`, ``[B, T+1]`` bool: the points at least ``still_speed`` fast)."""
        p = positions
        velocity = torch.cat([p[:, :, 1:2] - p[:, :, 0:1], (p[:, :, 2:] - p[:, :, :-2]) / 2, p[:, :, -1:] - p[:, :, -2:-1]], dim=-1) / self.dt
        moving = velocity.norm(dim=1) >= still_speed  # [B, T+1]
        raw = torch.atan2(velocity[:, 1], velocity[:, 0])
        index = torch.arange(p.shape[-1]).expand_as(raw)
        last = torch.cummax(torch.where(moving, index, torch.full_like(index, -1)), dim=-1).values  # the last moving point so far
        first = torch.where(moving.any(-1), moving.float().argmax(-1), torch.zeros(p.shape[0], dtype=torch.long))
        source = torch.where(last >= 0, last, first[:, None].expand_as(last))
        held = torch.gather(raw, 1, source)
        return torch.where(moving.any(-1, keepdim=True), held, torch.zeros_like(held)), moving

    def controls_from_positions(self, positions: torch.Tensor, still_speed: float = STILL_SPEED) -> tuple[torch.Tensor, torch.Tensor]:
        """A recorded track ``positions [B, 2, T+1]`` m -> (initial state ``[B, 3]``, controls
        ``[B, 2, T]``) that drive it (module docstring), inside the limits."""
        N = positions.shape[-1]
        heading, moving = self._headings(positions, still_speed)  # [B, T+1]
        state = torch.cat([positions[:, :, 0], heading[:, :1]], dim=1)
        x0, controls = state.clone(), []
        for t in range(N - 1):
            chord = positions[:, :, t + 1] - state[:, :2]
            behind = ~moving[:, t + 1] & (chord.norm(dim=1) > CATCH_UP)
            target = torch.where(behind, torch.atan2(chord[:, 1], chord[:, 0]), heading[:, t + 1])
            turn = wrap_angle(target - state[:, 2])
            a = turn.clamp(-self.omega_max * self.dt, self.omega_max * self.dt)
            s, c = _chord_factors(a)
            direction = state[:, 2] + a / 2  # the arc's chord points half-way through its turn
            along = chord[:, 0] * torch.cos(direction) + chord[:, 1] * torch.sin(direction)
            v = (along / (self.dt * torch.sqrt(s * s + c * c))).clamp(self.v_min, self.v_max)
            u = torch.stack([v, a / self.dt], dim=1)
            controls.append(u)
            state = self.step(state, u)
        return x0, torch.stack(controls, dim=-1)
