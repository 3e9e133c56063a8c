"""Driving a robot along a velocity it cannot take at once: the tracking controller of the
holonomic baselines.

ORCA, VO, the CBF-QP and a CoBL model trained for the single integrator all plan velocities.
On a unicycle or double-integrator robot each tick's planned velocity ``v_d`` is tracked:

* **unicycle** (the standard heading controller): turn toward ``v_d`` as fast as the turn-rate
  bound allows, ω = clip(wrap(∠v_d − θ) / dt, ±ω_max), and drive the part of ``v_d`` along the
  heading the robot will have half-way through the turn, v = clip(‖v_d‖·cos(∠v_d − θ − ω·dt/2),
  v_min, v_max): no speed while facing away, full speed once aligned;
* **double integrator**: the acceleration that reaches ``v_d`` in one tick,
  a = (v_d − v) / dt, within ``a_max`` (and the speed bound, :meth:`~cobl.dynamics.DoubleIntegrator.limit`);
* **single integrator**: ``v_d`` itself.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from cobl.dynamics import DoubleIntegrator, SingleIntegrator, Unicycle


def track_velocity(velocity, state, dynamics) -> np.ndarray:
    """The control ``[m]`` that drives a robot in ``state [n]`` along ``velocity [2]`` m/s for
    one tick of ``dynamics`` (module docstring)."""
    velocity = np.asarray(velocity, dtype=np.float64)
    state = np.asarray(state, dtype=np.float64)
    if isinstance(dynamics, SingleIntegrator):
        return velocity.copy()
    if isinstance(dynamics, Unicycle):
        speed = float(np.hypot(*velocity))
        if speed == 0.0:
            return np.zeros(2)
        error = math.remainder(math.atan2(velocity[1], velocity[0]) - state[2], math.tau)
        omega = float(np.clip(error / dynamics.dt, -dynamics.omega_max, dynamics.omega_max))
        v = float(np.clip(speed * math.cos(error - omega * dynamics.dt / 2), dynamics.v_min, dynamics.v_max))
        return np.array([v, omega])
    if isinstance(dynamics, DoubleIntegrator):
        a = (velocity - state[2:4]) / dynamics.dt
        limited = dynamics.limit(torch.as_tensor(a)[None, :, None], torch.as_tensor(state)[None])
        return limited[0, :, 0].numpy()
    raise TypeError(f"no tracking controller for {type(dynamics).__name__}")
