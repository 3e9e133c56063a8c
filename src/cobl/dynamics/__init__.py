"""Robot dynamics behind one protocol: ``rollout(x0, controls) -> states``."""

from cobl.dynamics.base import Dynamics
from cobl.dynamics.double_integrator import DoubleIntegrator
from cobl.dynamics.planar import PositionRollout, planar, velocities
from cobl.dynamics.single_integrator import SingleIntegrator
from cobl.dynamics.unicycle import Unicycle

__all__ = ["DYNAMICS", "DoubleIntegrator", "Dynamics", "PositionRollout", "SingleIntegrator", "Unicycle", "get_dynamics", "planar",
           "robot_dynamics", "velocities"]

DYNAMICS = {"single-integrator": SingleIntegrator, "unicycle": Unicycle, "double-integrator": DoubleIntegrator}


def get_dynamics(name: str, dt: float) -> Dynamics:
    """Dynamics by name (``single-integrator``, ``unicycle``, ``double-integrator``), default limits."""
    if name not in DYNAMICS:
        raise ValueError(f"unknown dynamics {name!r}; known: {', '.join(DYNAMICS)}")
    return DYNAMICS[name](dt=dt)


def robot_dynamics(robot, dt: float) -> Dynamics:
    """The dynamics of a :class:`~cobl.config.RobotConfig` (its kind and limits) at step ``dt`` s."""
    if robot.dynamics == "unicycle":
        return Unicycle(dt=dt, v_min=robot.v_min, v_max=robot.v_max, omega_max=robot.omega_max)
    if robot.dynamics == "double-integrator":
        return DoubleIntegrator(dt=dt, a_max=robot.a_max, v_max=robot.v_max)
    return get_dynamics(robot.dynamics, dt)
