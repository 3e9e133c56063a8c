"""Diffusion over control sequences: schedules, V-weighted forward process, samplers, training."""
