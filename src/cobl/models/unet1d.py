"""Temporal 1-D U-Net in the style of Diffuser (Janner et al. 2022), with state conditioning.

The network maps a noisy sequence ``[B, C, T]`` and the diffusion step ``i [B]`` to a
prediction of the noise ``[B, C, T]``. For CoBL (paper §IV-B-1) the sequence is the control
sequence (``C = 2``) and a state trajectory ``[B, 2, T+1]`` is encoded into per-control features
``[x_t, x_{t+1}]`` (4 channels at the T control steps), average-pooled alongside the U-Net's
features and injected into **every** residual block at every resolution. Optionally the goal
displacement ``x_T − x_0`` is embedded and added to the step embedding (our addition: the pinned
last state is otherwise only one column of the condition).

Positions are divided by ``position_scale`` (m) before they enter the network so that the
condition is of unit order, like the controls.
"""

from __future__ import annotations

import copy
import math

import torch
from torch import nn


def sinusoidal_embedding(steps: torch.Tensor, dim: int) -> torch.Tensor:
    """``steps [B]`` (diffusion step index) -> ``[B, dim]`` sin/cos features (Vaswani et al.)."""
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=steps.device, dtype=torch.float32) / max(half - 1, 1))
    angles = steps.float()[:, None] * freqs[None, :]
    return torch.cat([angles.sin(), angles.cos()], dim=-1)


def exp_mish(x: torch.Tensor) -> torch.Tensor:
    """Mish ``x·tanh(softplus(x))`` written as ``x·n/(n + 2)`` with ``n = eˣ(eˣ + 2)`` (the same
    function; within 1e-6 of ``torch.nn.functional.mish`` in float32; ``x`` is clamped at 20
    inside the exponential, where ``n/(n + 2)`` is 1 in float32). A few simple element-wise
    kernels, which on this CPU beat ATen's Mish kernel on large tensors."""
    e = torch.exp(x.clamp(max=20.0))
    n = e * (e + 2)
    return x * n / (n + 2)


class ConvBlock(nn.Sequential):
    """Conv1d -> GroupNorm -> Mish, length preserving."""

    def __init__(self, c_in: int, c_out: int, kernel_size: int, groups: int) -> None:
        super().__init__(
            nn.Conv1d(c_in, c_out, kernel_size, padding=kernel_size // 2),
            nn.GroupNorm(groups, c_out),
            nn.Mish(),
        )


class ResidualBlock(nn.Module):
    """Two conv blocks; the step embedding and the pooled state condition are added after the
    first. ``x [B, c_in, L]``, ``emb [B, E]``, ``cond [B, S, L]`` -> ``[B, c_out, L]``."""

    def __init__(self, c_in: int, c_out: int, embed_dim: int, cond_channels: int, kernel_size: int, groups: int) -> None:
        super().__init__()
        self.block1 = ConvBlock(c_in, c_out, kernel_size, groups)
        self.block2 = ConvBlock(c_out, c_out, kernel_size, groups)
        self.embed = nn.Sequential(nn.Mish(), nn.Linear(embed_dim, c_out))
        self.cond = nn.Conv1d(cond_channels, c_out, 1) if cond_channels else None
        self.skip = nn.Conv1d(c_in, c_out, 1) if c_in != c_out else nn.Identity()

    def forward(self, x: torch.Tensor, emb: torch.Tensor, cond: torch.Tensor | None) -> torch.Tensor:
        h = self.block1(x) + self.embed(emb)[:, :, None]
        if self.cond is not None:
            h = h + self.cond(cond)
        return self.block2(h) + self.skip(x)


class TemporalUnet(nn.Module):
    """U-Net over time with ``len(channel_mults)`` resolutions (T, T/2, T/4, …).

    Args:
        channels: C, channels of the denoised sequence (2 for controls, 4 for Diffuser's [x, u]).
        base_channels, channel_mults: widths per resolution.
        kernel_size, embed_dim, groups: conv width, step-embedding width, group-norm groups.
        state_condition: encode a state trajectory ``[B, 2, T+1]`` and inject it at every level.
        goal_embedding: add an embedding of the state condition's ``x_T − x_0`` to the step embedding.
        position_scale: m, positions are divided by it before entering the network.
        initial_size: k, features of the robot's initial state beside its position (its heading,
            its velocity: :meth:`~cobl.dynamics.Unicycle.initial_features`) embedded with the
            goal's displacement; 0 for the single integrator, which starts from its position alone.
    """

    def __init__(
        self,
        channels: int = 2,
        base_channels: int = 32,
        channel_mults: tuple[int, ...] = (1, 2, 4),
        kernel_size: int = 5,
        embed_dim: int = 64,
        groups: int = 8,
        state_condition: bool = True,
        goal_embedding: bool = True,
        position_scale: float = 5.0,
        initial_size: int = 0,
    ) -> None:
        super().__init__()
        if goal_embedding and not state_condition:
            raise ValueError("goal_embedding needs state_condition")
        if initial_size and not goal_embedding:
            raise ValueError("an initial-state condition (initial_size > 0) needs goal_embedding")
        self.initial_size = initial_size
        self.channels = channels
        self.levels = len(channel_mults)
        self.state_condition = state_condition
        self.position_scale = position_scale
        cond_ch = 4 if state_condition else 0
        self.step_mlp = nn.Sequential(nn.Linear(embed_dim, 2 * embed_dim), nn.Mish(), nn.Linear(2 * embed_dim, embed_dim))
        self.goal_mlp = (
            nn.Sequential(nn.Linear(2 + initial_size, embed_dim), nn.Mish(), nn.Linear(embed_dim, embed_dim))
            if goal_embedding else None
        )
        self.embed_dim = embed_dim
        widths = [base_channels * m for m in channel_mults]
        self.inp = ConvBlock(channels, widths[0], kernel_size, groups)
        self.down = nn.ModuleList()
        c_prev = widths[0]
        for level, width in enumerate(widths):
            self.down.append(
                nn.ModuleList(
                    [
                        ResidualBlock(c_prev, width, embed_dim, cond_ch, kernel_size, groups),
                        ResidualBlock(width, width, embed_dim, cond_ch, kernel_size, groups),
                        nn.Conv1d(width, width, 3, stride=2, padding=1) if level < self.levels - 1 else nn.Identity(),
                    ]
                )
            )
            c_prev = width
        self.mid = nn.ModuleList(
            [ResidualBlock(c_prev, c_prev, embed_dim, cond_ch, kernel_size, groups) for _ in range(2)]
        )
        self.up = nn.ModuleList()
        for level in reversed(range(self.levels - 1)):
            width = widths[level]
            self.up.append(
                nn.ModuleList(
                    [
                        nn.ConvTranspose1d(c_prev, c_prev, 4, stride=2, padding=1),
                        ResidualBlock(c_prev + widths[level], width, embed_dim, cond_ch, kernel_size, groups),
                        ResidualBlock(width, width, embed_dim, cond_ch, kernel_size, groups),
                    ]
                )
            )
            c_prev = width
        self.out = nn.Conv1d(c_prev, channels, 1)

    def encode_states(self, states: torch.Tensor) -> list[torch.Tensor]:
        """``states [B, 2, T+1]`` m -> per-level features ``[B, 4, T / 2^level]``."""
        scaled = states / self.position_scale
        feats = torch.cat([scaled[:, :, :-1], scaled[:, :, 1:]], dim=1)  # [B, 4, T]
        pyramid = [feats]
        for _ in range(self.levels - 1):
            pyramid.append(nn.functional.avg_pool1d(pyramid[-1], 2))
        return pyramid

    def task(self, goal_displacement: torch.Tensor, initial: torch.Tensor | None = None) -> torch.Tensor:
        """The goal embedding's input ``[B, 2 + k]``: ``x_T − x_0 [B, 2]`` m scaled, then the
        initial-state features ``initial [B, k]`` (required when ``initial_size`` k > 0)."""
        scaled = goal_displacement / self.position_scale
        if not self.initial_size:
            return scaled
        if initial is None or initial.shape != (scaled.shape[0], self.initial_size):
            got = None if initial is None else tuple(initial.shape)
            raise ValueError(f"initial must have shape [{scaled.shape[0]}, {self.initial_size}], got {got}")
        return torch.cat([scaled, initial.to(scaled.dtype)], dim=1)

    def forward(self, x: torch.Tensor, steps: torch.Tensor, states: torch.Tensor | None = None,
                initial: torch.Tensor | None = None) -> torch.Tensor:
        """``x [B, C, T]``, ``steps [B]`` int, ``states [B, 2, T+1]`` m (when conditioned),
        ``initial [B, k]`` the initial-state features (when ``initial_size`` k > 0)."""
        T = x.shape[-1]
        if T % (2 ** (self.levels - 1)):
            raise ValueError(f"sequence length {T} must be divisible by {2 ** (self.levels - 1)}")
        if self.state_condition:
            if states is None or states.shape != (x.shape[0], 2, T + 1):
                got = None if states is None else tuple(states.shape)
                raise ValueError(f"states must have shape [{x.shape[0]}, 2, {T + 1}], got {got}")
            cond = self.encode_states(states)
        else:
            cond = [None] * self.levels
        emb = self.step_mlp(sinusoidal_embedding(steps, self.embed_dim))
        if self.goal_mlp is not None:
            emb = emb + self.goal_mlp(self.task(states[:, :, -1] - states[:, :, 0], initial))
        h = self.inp(x)
        skips = []
        for level, (res1, res2, down) in enumerate(self.down):
            h = res2(res1(h, emb, cond[level]), emb, cond[level])
            skips.append(h)
            h = down(h)
        for block in self.mid:
            h = block(h, emb, cond[-1])
        for i, (upsample, res1, res2) in enumerate(self.up):
            level = self.levels - 2 - i
            h = torch.cat([upsample(h), skips[level]], dim=1)
            h = res2(res1(h, emb, cond[level]), emb, cond[level])
        return self.out(h)


class InferenceUnet:
    """Inference-only view of a :class:`TemporalUnet` (same weights, same numbers up to float32
    rounding) with less per-call work, for the sampler's fixed steps:

    * the step (and goal) embedding and every residual block's projection of it are computed
      once per sampling run for all visited steps (:meth:`step_biases`), as one matrix product;
    * the state condition's 1×1 convolutions of all blocks at a resolution are one convolution;
    * the forward pass calls the functional ops directly (no module dispatch).

    ``InferenceUnet(model)(x, states, biases)`` equals ``model(x, steps, states)`` when
    ``biases = step_biases(steps, goal_displacement)``. Build it after the weights are final
    (the fused matrices are copies).
    """

    def __init__(self, model: TemporalUnet) -> None:
        if not model.state_condition:
            raise ValueError("InferenceUnet needs a state-conditioned TemporalUnet")
        model = copy.deepcopy(model).eval().requires_grad_(False)
        self.model = model
        self.levels = model.levels
        self.position_scale = model.position_scale
        self.embed_dim = model.embed_dim
        blocks: list[tuple[ResidualBlock, int]] = []  # in call order, with the level of their condition
        for level, (res1, res2, _) in enumerate(model.down):
            blocks += [(res1, level), (res2, level)]
        blocks += [(b, self.levels - 1) for b in model.mid]
        for i, (_, res1, res2) in enumerate(model.up):
            level = self.levels - 2 - i
            blocks += [(res1, level), (res2, level)]
        self.blocks = blocks
        with torch.no_grad():
            self.embed_weight = torch.cat([b.embed[1].weight for b, _ in blocks]).detach().clone()
            self.embed_bias = torch.cat([b.embed[1].bias for b, _ in blocks]).detach().clone()
            self.embed_sizes = [b.embed[1].out_features for b, _ in blocks]
            self.cond_weight, self.cond_bias, self.cond_sizes = [], [], []
            for level in range(self.levels):
                members = [b for b, lv in blocks if lv == level]
                self.cond_weight.append(torch.cat([b.cond.weight for b in members]).detach().clone())
                self.cond_bias.append(torch.cat([b.cond.bias for b in members]).detach().clone())
                self.cond_sizes.append([b.cond.out_channels for b in members])

    def step_biases(self, steps: torch.Tensor, goal_displacement: torch.Tensor,
                    initial: torch.Tensor | None = None) -> list[torch.Tensor]:
        """Per residual block, in call order, the step-embedding term ``[B, c_out, 1]`` for steps
        ``[B]``, the state condition's ``x_T − x_0`` ``[B, 2]`` m and the initial-state features
        ``initial [B, k]`` (:meth:`TemporalUnet.task`)."""
        m = self.model
        with torch.no_grad():
            emb = m.step_mlp(sinusoidal_embedding(steps, self.embed_dim))
            if m.goal_mlp is not None:
                emb = emb + m.goal_mlp(m.task(goal_displacement, initial))
            proj = nn.functional.linear(nn.functional.mish(emb), self.embed_weight, self.embed_bias)
        return [p[:, :, None] for p in proj.split(self.embed_sizes, dim=1)]

    @staticmethod
    def _conv_block(block: ConvBlock, x: torch.Tensor, mish=nn.functional.mish) -> torch.Tensor:
        conv, norm = block[0], block[1]
        h = nn.functional.conv1d(x, conv.weight, conv.bias, padding=conv.padding)
        return mish(nn.functional.group_norm(h, norm.num_groups, norm.weight, norm.bias, norm.eps))

    def __call__(self, x: torch.Tensor, states: torch.Tensor, biases: list[torch.Tensor], fast_mish: bool = False) -> torch.Tensor:
        """``x [B, C, T]``, ``states [B, 2, T+1]`` m, ``biases`` from :meth:`step_biases`.
        ``fast_mish``: Mish as :func:`exp_mish` (faster on large batches, slower on small ones)."""
        F = nn.functional
        m = self.model
        act = exp_mish if fast_mish else F.mish

        def conv(block, h):
            return self._conv_block(block, h, act)

        scaled = states / self.position_scale
        feats = torch.cat([scaled[:, :, :-1], scaled[:, :, 1:]], dim=1)
        terms: list[torch.Tensor] = []  # per block: condition + step embedding, [B, c_out, L]
        pooled = feats
        per_level = []
        for level in range(self.levels):
            if level:
                pooled = F.avg_pool1d(pooled, 2)
            per_level.append(F.conv1d(pooled, self.cond_weight[level], self.cond_bias[level]).split(self.cond_sizes[level], dim=1))
        used = [0] * self.levels
        for n, (_, level) in enumerate(self.blocks):
            terms.append(per_level[level][used[level]] + biases[n])
            used[level] += 1
        n = 0

        def res(h: torch.Tensor) -> torch.Tensor:
            nonlocal n
            block = self.blocks[n][0]
            out = conv(block.block1, h) + terms[n]
            skip = block.skip
            s = h if isinstance(skip, nn.Identity) else F.conv1d(h, skip.weight, skip.bias)
            n += 1
            return conv(block.block2, out) + s

        h = conv(m.inp, x)
        skips = []
        for level, (_, _, down) in enumerate(m.down):
            h = res(res(h))
            skips.append(h)
            if not isinstance(down, nn.Identity):
                h = F.conv1d(h, down.weight, down.bias, stride=down.stride, padding=down.padding)
        for _ in m.mid:
            h = res(h)
        for i, (upsample, _, _) in enumerate(m.up):
            level = self.levels - 2 - i
            up = F.conv_transpose1d(h, upsample.weight, upsample.bias, stride=upsample.stride, padding=upsample.padding)
            h = res(res(torch.cat([up, skips[level]], dim=1)))
        return F.conv1d(h, m.out.weight, m.out.bias)
