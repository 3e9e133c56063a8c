"""Robot dynamics behind one protocol: ``rollout(x0, controls) -> states``."""

from cobl.dynamics.base import Dynamics
from cobl.dynamics.single_integrator import SingleIntegrator

__all__ = ["Dynamics", "SingleIntegrator", "get_dynamics"]


def get_dynamics(name: str, dt: float) -> Dynamics:
    """Dynamics by name (``single-integrator``)."""
    if name == "single-integrator":
        return SingleIntegrator(dt=dt)
    raise ValueError(f"unknown dynamics {name!r}; known: single-integrator")
