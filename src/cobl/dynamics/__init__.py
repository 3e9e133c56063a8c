"""Robot dynamics behind one protocol: ``rollout(x0, controls) -> states``."""

from cobl.dynamics.base import Dynamics
from cobl.dynamics.double_integrator import DoubleIntegrator
from cobl.dynamics.planar import PositionRollout, planar, velocities
from cobl.dynamics.ramp import ramp_from, start_from
from cobl.dynamics.single_integrator import SingleIntegrator
from cobl.dynamics.unicycle import Unicycle

__all__ = ["DYNAMICS", "DoubleIntegrator", "Dynamics", "PositionRollout", "SingleIntegrator", "Unicycle", "get_dynamics", "planar", "ramp_from", "start_from",
           "make_dynamics", "robot_dynamics", "velocities"]

DYNAMICS = {"single-integrator": SingleIntegrator, "unicycle": Unicycle, "double-integrator": DoubleIntegrator}


def get_dynamics(name: str, dt: float) -> Dynamics:
    """Dynamics by name (``single-integrator``, ``unicycle``, ``double-integrator``), default limits."""
    if name not in DYNAMICS:
        raise ValueError(f"unknown dynamics {name!r}; known: {', '.join(DYNAMICS)}")
    return DYNAMICS[name](dt=dt)


def make_dynamics(kind: str, dt: float, v_max: float, omega_max: float, a_max: float, v_min: float = 0.0) -> Dynamics:
    """The dynamics ``kind`` at step ``dt`` s with its limits: speed ``v_max`` m/s (the
    unicycle's v within [``v_min``, ``v_max``]), turn rate ``omega_max`` rad/s (unicycle),
    acceleration ``a_max`` m/s² (double integrator); the single integrator takes none."""
    if kind == "unicycle":
        return Unicycle(dt=dt, v_min=v_min, v_max=v_max, omega_max=omega_max)
    if kind == "double-integrator":
        return DoubleIntegrator(dt=dt, a_max=a_max, v_max=v_max)
    return get_dynamics(kind, dt)


def robot_dynamics(robot, dt: float) -> Dynamics:
    """The dynamics of a :class:`~cobl.config.RobotConfig` (its kind and limits) at step ``dt`` s."""
    return make_dynamics(robot.dynamics, dt, robot.v_max, robot.omega_max, robot.a_max, robot.v_min)
