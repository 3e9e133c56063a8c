"""The distance reward of the DCoL ablation (paper §V-A): ``W_dist,t = ‖x_t − x_q,t‖² − r²``.

It does not depend on ``u_t`` directly; its "direct" gradient is ``∇_{x_t} W = 2(x_t − x_q,t)``
mapped to the control through the single integrator's input matrix (``L_g = I``), i.e. the
same direction as the CBF gradient. Shapes as in :mod:`cobl.guidance.cbf`.
"""

from __future__ import annotations

from cobl.guidance.cbf import barrier


def distance_reward(x, u, xq, uq, radius):
    """Values ``[B, Q, T]`` m² and gradients ``[B, Q, 2, T]``."""
    value = barrier(x, xq, radius)[..., :-1]
    return value, 2 * (x[:, None, :, :-1] - xq[..., :-1])
