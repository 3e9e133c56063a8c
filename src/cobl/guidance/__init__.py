"""Guidance rewards W_k (values per time step and their gradients w.r.t. the controls) and their
composition into the guidance step of Algorithm 1. Nothing here imports a model."""

from cobl.guidance.compose import Guidance, ObstacleSet, StaticField

__all__ = ["Guidance", "ObstacleSet", "StaticField"]
