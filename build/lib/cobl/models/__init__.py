"""Denoising networks (no diffusion logic here)."""

from cobl.models.unet1d import TemporalUnet

__all__ = ["TemporalUnet"]
