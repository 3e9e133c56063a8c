"""Where torch runs: ``--device auto|cpu|cuda[:N]`` and ``--precision fp32|bf16|fp16``.

One resolver for training and planning. ``auto`` picks CUDA when present, else the CPU.
Reduced precision is autocast on CUDA only (the CPU always computes in float32): training
autocasts the forward pass and the losses, planning the denoiser's forward pass (rewards,
gradients and the sampler's arithmetic stay float32). Noise is always drawn on the CPU
(:mod:`cobl.diffusion.noise`, :mod:`cobl.diffusion.train`) and moved to the device, so a CPU and
a CUDA run draw the same numbers and differ only by floating-point rounding.
"""

from __future__ import annotations

import contextlib

import torch

from cobl.errors import ConfigError

DEVICE_CHOICES: tuple[str, ...] = ("auto", "cpu", "cuda")  # the CLI's --device (cuda:N is accepted too)
PRECISIONS: dict[str, torch.dtype | None] = {"fp32": None, "bf16": torch.bfloat16, "fp16": torch.float16}


def resolve_device(name: str | torch.device, what: str = "--device") -> torch.device:
    """``name`` as a torch device (``auto``: CUDA when present, else the CPU).

    Raises:
        ConfigError: not a device name, or CUDA asked for where there is none (``what`` names
            the setting in the message).
    """
    if isinstance(name, torch.device):
        name = str(name)
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except (RuntimeError, TypeError):
        raise ConfigError(f"{what}: expected 'auto', 'cpu' or 'cuda[:N]', got {name!r}") from None
    if device.type not in ("cpu", "cuda"):
        raise ConfigError(f"{what}: expected 'auto', 'cpu' or 'cuda[:N]', got {name!r}")
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"{what}: {name!r}, but CUDA is not available here (use 'auto' or 'cpu')")
    return device


def autocast_dtype(precision: str, device: torch.device, what: str = "--precision") -> torch.dtype | None:
    """The autocast dtype of ``precision`` on ``device`` (``None``: float32).

    Raises:
        ConfigError: an unknown precision, or bf16/fp16 asked for on the CPU.
    """
    if precision not in PRECISIONS:
        raise ConfigError(f"{what}: expected one of {', '.join(PRECISIONS)}, got {precision!r}")
    dtype = PRECISIONS[precision]
    if dtype is not None and device.type != "cuda":
        raise ConfigError(f"{what} {precision} applies on CUDA only; {device} computes in fp32 (use --precision fp32)")
    return dtype


def autocast(device: torch.device, dtype: torch.dtype | None):
    """``torch.autocast`` on ``device`` with ``dtype``, or a no-op context for float32."""
    if dtype is None:
        return contextlib.nullcontext()
    return torch.autocast(device_type=device.type, dtype=dtype)


class AutocastNetwork:
    """``network(*args)`` under :func:`autocast`, its output cast back to the first argument's
    dtype (the sampler's arithmetic stays float32)."""

    def __init__(self, network, device: torch.device, dtype: torch.dtype) -> None:
        self.network, self.device, self.dtype = network, device, dtype

    def __call__(self, *args):
        with autocast(self.device, self.dtype):
            out = self.network(*args)
        return out.to(args[0].dtype)
