"""Single-integrator dynamics: hand-computed rollouts, shape errors, the inverse map."""

import numpy as np
import pytest
import torch

from cobl.dynamics import SingleIntegrator, get_dynamics
from cobl.planners.base import rollout_np


def test_rollout_matches_hand_computation():
    dyn = SingleIntegrator(dt=0.5)
    x0 = torch.tensor([[1.0, 2.0]], dtype=torch.float64)
    u = torch.tensor([[[1.0, 0.0, -2.0], [0.0, 3.0, 1.0]]], dtype=torch.float64)  # [1, 2, 3] m/s
    states = dyn.rollout(x0, u)
    expected = torch.tensor([[[1.0, 1.5, 1.5, 0.5], [2.0, 2.0, 3.5, 4.0]]], dtype=torch.float64)
    assert states.shape == (1, 2, 4)
    torch.testing.assert_close(states, expected, rtol=0, atol=1e-12)


def test_rollout_is_batched_per_sample():
    dyn = SingleIntegrator(dt=0.1)
    x0 = torch.tensor([[0.0, 0.0], [5.0, -1.0]], dtype=torch.float64)
    u = torch.zeros(2, 2, 4, dtype=torch.float64)
    u[1, 1] = 10.0  # second sample moves +1 m in y per step
    states = dyn.rollout(x0, u)
    torch.testing.assert_close(states[0], torch.zeros(2, 5, dtype=torch.float64))
    torch.testing.assert_close(states[1, 0], torch.full((5,), 5.0, dtype=torch.float64))
    torch.testing.assert_close(states[1, 1], torch.tensor([-1.0, 0.0, 1.0, 2.0, 3.0], dtype=torch.float64))


@pytest.mark.parametrize(
    "x0_shape, u_shape",
    [((1, 2), (2, 5)), ((1, 2), (1, 3, 5)), ((2, 2), (1, 2, 5)), ((1, 3), (1, 2, 5)), ((2,), (1, 2, 5))],
)
def test_rollout_rejects_bad_shapes(x0_shape, u_shape):
    with pytest.raises(ValueError):
        SingleIntegrator().rollout(torch.zeros(x0_shape), torch.zeros(u_shape))


def test_controls_from_positions_inverts_rollout():
    gen = torch.Generator().manual_seed(0)
    dyn = SingleIntegrator(dt=0.1)
    u = torch.randn(3, 2, 7, generator=gen, dtype=torch.float64)
    x0 = torch.randn(3, 2, generator=gen, dtype=torch.float64)
    torch.testing.assert_close(dyn.controls_from_positions(dyn.rollout(x0, u))[1], u, rtol=0, atol=1e-12)
    states = torch.randn(3, 2, 8, generator=gen, dtype=torch.float64)
    back = dyn.rollout(*dyn.controls_from_positions(states))
    torch.testing.assert_close(back, states, rtol=0, atol=1e-12)


def test_rollout_is_differentiable():
    dyn = SingleIntegrator(dt=0.25)
    u = torch.zeros(1, 2, 4, dtype=torch.float64, requires_grad=True)
    dyn.rollout(torch.zeros(1, 2, dtype=torch.float64), u)[0, 0, -1].backward()
    # x_T = x_0 + dt·Σ u_t: every x-control contributes dt, y-controls nothing.
    expected = torch.zeros(1, 2, 4, dtype=torch.float64)
    expected[0, 0] = 0.25
    torch.testing.assert_close(u.grad, expected)


def test_rollout_np_broadcasts_start_and_matches_torch():
    u = np.array([[[1.0, 2.0], [0.0, -1.0]], [[0.0, 0.0], [3.0, 3.0]]])  # [2, 2, 2]
    states = rollout_np(np.array([1.0, 1.0]), u, 0.5)
    assert states.shape == (2, 2, 3) and states.dtype == np.float64
    np.testing.assert_allclose(states[0], [[1.0, 1.5, 2.5], [1.0, 1.0, 0.5]], atol=1e-12)
    np.testing.assert_allclose(states[1], [[1.0, 1.0, 1.0], [1.0, 2.5, 4.0]], atol=1e-12)


def test_get_dynamics():
    dyn = get_dynamics("single-integrator", dt=0.2)
    assert isinstance(dyn, SingleIntegrator) and dyn.dt == 0.2
    with pytest.raises(ValueError, match="unknown dynamics"):
        get_dynamics("unicycle-9000", dt=0.1)
