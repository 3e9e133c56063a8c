"""Robot dynamics behind one protocol: ``rollout(x0, controls) -> states``."""

from cobl.dynamics.base import Dynamics
from cobl.dynamics.double_integrator import DoubleIntegrator
from cobl.dynamics.single_integrator import SingleIntegrator
from cobl.dynamics.unicycle import Unicycle

__all__ = ["DYNAMICS", "DoubleIntegrator", "Dynamics", "SingleIntegrator", "Unicycle", "get_dynamics"]

DYNAMICS = {"single-integrator": SingleIntegrator, "unicycle": Unicycle, "double-integrator": DoubleIntegrator}


def get_dynamics(name: str, dt: float) -> Dynamics:
    """Dynamics by name (``single-integrator``, ``unicycle``, ``double-integrator``), default limits."""
    if name not in DYNAMICS:
        raise ValueError(f"unknown dynamics {name!r}; known: {', '.join(DYNAMICS)}")
    return DYNAMICS[name](dt=dt)
