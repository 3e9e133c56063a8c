"""The V-weighted forward process and the training losses (paper Eq. 3, 17–19).

Forward process on a sequence ``u0 [B, C, L]`` with per-time-step standard deviation weights
``v [L]`` (paper Eq. 19, ``V = diag(v_t²)``):

    u^i = √ᾱ_i · u0 + √(1 − ᾱ_i) · v ⊙ ε,   ε ~ N(0, I)

so the covariance is ``(1 − ᾱ_i)·V``. With ``v ≡ 1`` it is the standard DDPM (CoBL⁻, Diffuser).
The network predicts ε (``L_simple``); ``L_traj`` compares the ground-truth states with the
integration of the denoised controls û0 = (u^i − √(1−ᾱ_i)·v⊙ε̂)/√ᾱ_i.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from cobl.diffusion.schedule import Schedule


def _gather(values: torch.Tensor, i: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """``values [N]`` at ``i [B]`` reshaped to broadcast against ``like [B, ...]``."""
    out = values.to(like.device)[i].to(like.dtype)
    return out.reshape(-1, *([1] * (like.ndim - 1)))


@dataclass(frozen=True)
class ForwardProcess:
    """Noising and ε ↔ x0 conversions for one schedule and temporal weighting ``v [L]``."""

    schedule: Schedule
    v: torch.Tensor  # [L] standard-deviation weights (ones for the unweighted process)
    _cast: dict = field(default_factory=dict, init=False, repr=False, compare=False)  # (device, dtype) -> v

    def weights(self, like: torch.Tensor) -> torch.Tensor:
        """``v [L]`` on ``like``'s device and dtype (converted once per pair; do not modify it)."""
        key = (like.device, like.dtype)
        if key not in self._cast:
            self._cast[key] = self.v.to(device=like.device, dtype=like.dtype)
        return self._cast[key]

    def q_sample(self, u0: torch.Tensor, i: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """``u0 [B, C, L]``, ``i [B]`` step indices, ``noise [B, C, L]`` -> ``u^i [B, C, L]``."""
        ab = _gather(self.schedule.alpha_bar, i, u0)
        return ab.sqrt() * u0 + (1 - ab).sqrt() * self.weights(u0) * noise

    def predict_x0(self, u_i: torch.Tensor, i: torch.Tensor, eps: torch.Tensor) -> torch.Tensor:
        """Invert :meth:`q_sample` given the (predicted) noise."""
        ab = _gather(self.schedule.alpha_bar, i, u_i)
        return (u_i - (1 - ab).sqrt() * self.weights(u_i) * eps) / ab.sqrt()

    def predict_eps(self, u_i: torch.Tensor, i: torch.Tensor, x0: torch.Tensor) -> torch.Tensor:
        ab = _gather(self.schedule.alpha_bar, i, u_i)
        return (u_i - ab.sqrt() * x0) / ((1 - ab).sqrt() * self.weights(u_i))


def condition_states(rollout, start: torch.Tensor, controls: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
    """The state condition of paper §IV-B-1: integrate ``controls [B, 2, T]`` from ``start [B, 2]``
    and pin the last state to ``goal [B, 2]`` (the first is the start by construction)."""
    states = rollout(start, controls)
    return torch.cat([states[:, :, :-1], goal[:, :, None]], dim=-1)


def cobl_losses(
    model,
    process: ForwardProcess,
    rollout,
    controls: torch.Tensor,
    states: torch.Tensor,
    generator: torch.Generator | None = None,
    traj_weight: float = 1.0,
    snr_weighting: bool = True,
    i: torch.Tensor | None = None,
    noise: torch.Tensor | None = None,
    initial: torch.Tensor | None = None,
) -> dict[str, torch.Tensor]:
    """CoBL training losses on a batch.

    Args:
        model: ``model(u_i, i, states_cond[, initial]) -> ε̂`` (``[B, 2, T]``).
        controls: ``[B, 2, T]`` ground-truth controls (the robot's: m/s, or (m/s, rad/s), or
            m/s²); ``states``: ``[B, 2, T+1]`` m the positions they drive.
        rollout: ``rollout(x0 [B, 2], u [B, 2, T]) -> [B, 2, T+1]`` m (the robot dynamics from
            a start position; :func:`~cobl.dynamics.planar`).
        traj_weight: weight of L_traj.
        snr_weighting: scale each sample's L_traj by ᾱ_i, which keeps it bounded at high noise
            where û0 divides by √ᾱ_i → 0 (our choice; the paper does not say).
        i, noise: the diffusion steps ``[B]`` and noise ``[B, 2, T]`` to use; drawn from
            ``generator`` on the CPU (steps first, then noise) when not given. The trainer passes
            its slice of a global batch's draws here (distributed training).
        initial: ``[B, k]`` features of the robot's initial state beside its position, passed to
            the model (``None`` for the single integrator).

    Returns:
        ``{"loss", "simple", "traj"}`` scalars.
    """
    B = controls.shape[0]
    n = process.schedule.n_steps
    if i is None:
        i = torch.randint(0, n, (B,), generator=generator, device="cpu")
    if noise is None:
        noise = torch.randn(controls.shape, generator=generator, device="cpu", dtype=controls.dtype)
    i, noise = i.to(controls.device), noise.to(controls.device)
    u_i = process.q_sample(controls, i, noise)
    start, goal = states[:, :, 0], states[:, :, -1]
    cond = condition_states(rollout, start, u_i, goal)
    eps = model(u_i, i, cond) if initial is None else model(u_i, i, cond, initial)
    simple = (eps - noise).pow(2).mean()
    denoised = rollout(start, process.predict_x0(u_i, i, eps))
    per_sample = (denoised - states).pow(2).mean(dim=(1, 2))
    if snr_weighting:
        per_sample = per_sample * process.schedule.alpha_bar.to(controls.device)[i].to(controls.dtype)
    traj = per_sample.mean()
    return {"loss": simple + traj_weight * traj, "simple": simple, "traj": traj}


# ----------------------------------------------------------------------------- Diffuser baseline
def diffuser_sequence(states: torch.Tensor, dt: float, position_scale: float) -> torch.Tensor:
    """Diffuser's joint sequence ``[B, 4, T]``: column t is ``(x_{t+1} / scale, u_t)`` for
    ``states [B, 2, T+1]`` m starting at the origin (so x_0 is implicit and the last column
    holds the goal state). Our layout pairs each control with the state it leads to, which
    keeps the length T (the U-Net halves it) where the paper's ``[B, 4, T+1]`` does not."""
    controls = torch.diff(states, dim=-1) / dt
    return torch.cat([states[:, :, 1:] / position_scale, controls], dim=1)


def diffuser_inpaint(sequence: torch.Tensor, goal: torch.Tensor, position_scale: float) -> torch.Tensor:
    """Replace the last state of ``sequence [B, 4, T]`` by ``goal [B, 2]`` m (conditioning by
    inpainting; the start is the origin of the frame)."""
    out = sequence.clone()
    out[:, :2, -1] = goal / position_scale
    return out


def diffuser_losses(model, process: ForwardProcess, states: torch.Tensor, dt: float, position_scale: float,
                    generator: torch.Generator | None = None, i: torch.Tensor | None = None,
                    noise: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """Diffuser's ``L_simple`` with the goal inpainted into the noisy sequence (Janner et al.):
    ``states [B, 2, T+1]`` m -> ``{"loss", "simple"}``; ``i [B]``, ``noise [B, 4, T]`` as in
    :func:`cobl_losses`."""
    x0 = diffuser_sequence(states, dt, position_scale)
    B = x0.shape[0]
    if i is None:
        i = torch.randint(0, process.schedule.n_steps, (B,), generator=generator)
    if noise is None:
        noise = torch.randn(x0.shape, generator=generator, dtype=x0.dtype)
    i, noise = i.to(x0.device), noise.to(x0.device)
    x_i = diffuser_inpaint(process.q_sample(x0, i, noise), states[:, :, -1], position_scale)
    eps = model(x_i, i)
    mask = torch.ones_like(noise)
    mask[:, :2, -1] = 0.0  # the inpainted entries carry no noise to predict
    simple = ((eps - noise).pow(2) * mask).sum() / mask.sum()
    return {"loss": simple, "simple": simple}
