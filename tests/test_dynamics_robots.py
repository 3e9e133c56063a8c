"""Unicycle and double integrator: known answers, gradients, limits, conversions of tracks."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from cobl.dynamics import DoubleIntegrator, Unicycle, get_dynamics

T = 80
DT = 0.1


def _constant(values, T=T):
    return torch.tensor(values, dtype=torch.float64)[None, :, None].repeat(1, 1, T)


def test_constant_speed_and_turn_rate_drive_a_circular_arc_of_radius_v_over_omega():
    v, omega = 1.2, 0.8
    uni = Unicycle(dt=DT)
    x = uni.rollout(torch.tensor([[0.0, 0.0, 0.0]], dtype=torch.float64), _constant([v, omega]))[0]
    r = v / omega  # the circle's centre is (0, r) for a start at the origin heading along +x
    radius = torch.hypot(x[0], x[1] - r)
    np.testing.assert_allclose(radius.numpy(), r, atol=1e-12)
    np.testing.assert_allclose(x[2].numpy(), omega * DT * np.arange(T + 1), atol=1e-12)
    t = DT * np.arange(T + 1)  # exactly on the arc at every step, not just near it (no Euler drift)
    np.testing.assert_allclose(x[0].numpy(), r * np.sin(omega * t), atol=1e-12)
    np.testing.assert_allclose(x[1].numpy(), r * (1 - np.cos(omega * t)), atol=1e-12)


def test_no_turn_is_a_straight_line_and_the_series_joins_the_closed_form():
    uni = Unicycle(dt=DT)
    x = uni.rollout(torch.tensor([[1.0, 2.0, math.pi / 2]], dtype=torch.float64), _constant([1.5, 0.0]))[0]
    np.testing.assert_allclose(x[0].numpy(), 1.0, atol=1e-12)
    np.testing.assert_allclose(x[1].numpy(), 2.0 + 1.5 * DT * np.arange(T + 1), atol=1e-12)
    # just below and just above the series threshold the step is the same to rounding
    state = torch.tensor([[0.0, 0.0, 0.3]], dtype=torch.float64)
    below = uni.step(state, torch.tensor([[1.0, 0.999e-3 / DT]], dtype=torch.float64))
    above = uni.step(state, torch.tensor([[1.0, 1.001e-3 / DT]], dtype=torch.float64))
    assert torch.allclose(below, above, atol=1e-9)


def test_the_step_and_the_vectorised_rollout_agree():
    torch.manual_seed(0)
    uni = Unicycle(dt=DT)
    x0 = torch.randn(5, 3, dtype=torch.float64)
    u = torch.randn(5, 2, 12, dtype=torch.float64)
    states = uni.rollout(x0, u)
    s = x0
    for t in range(12):
        s = uni.step(s, u[:, :, t])
        assert torch.allclose(states[:, :, t + 1], s, atol=1e-12)


@pytest.mark.parametrize("model", [Unicycle(dt=DT), DoubleIntegrator(dt=DT)], ids=["unicycle", "double-integrator"])
def test_rollout_gradients_match_finite_differences(model):
    torch.manual_seed(1)
    x0 = torch.randn(2, model.state_dim, dtype=torch.float64)
    u = (0.5 * torch.randn(2, 2, 6, dtype=torch.float64)).requires_grad_()
    assert torch.autograd.gradcheck(lambda c: model.position(model.rollout(x0, c)), (u,), eps=1e-6, atol=1e-7)
    # through ω = 0 too (the series branch)
    zero = torch.zeros(1, 2, 4, dtype=torch.float64)
    zero[:, 0] = 1.0
    zero.requires_grad_()
    assert torch.autograd.gradcheck(lambda c: model.position(model.rollout(x0[:1], c)), (zero,), eps=1e-6, atol=1e-7)


def test_constant_acceleration_draws_a_parabola():
    di = DoubleIntegrator(dt=DT)
    a, v0 = np.array([0.5, -0.2]), np.array([1.0, 0.3])
    x = di.rollout(torch.tensor([[0.0, 0.0, *v0]], dtype=torch.float64), _constant(a))[0].numpy()
    t = DT * np.arange(T + 1)
    np.testing.assert_allclose(x[:2], v0[:, None] * t + 0.5 * a[:, None] * t**2, atol=1e-12)
    np.testing.assert_allclose(x[2:], v0[:, None] + a[:, None] * t, atol=1e-12)


def test_unicycle_limits_clamp_speed_and_turn_rate():
    uni = Unicycle(dt=DT, v_min=-0.5, v_max=1.0, omega_max=1.5)
    u = torch.tensor([[[2.0, -3.0, 0.5], [4.0, -0.2, -9.0]]])
    limited = uni.limit(u)
    np.testing.assert_allclose(limited[0].numpy(), [[1.0, -0.5, 0.5], [1.5, -0.2, -1.5]])
    assert not uni.within_limits(u)[0] and uni.within_limits(limited)[0]
    with pytest.raises(ValueError, match="v_min <= v_max"):
        Unicycle(v_min=2.0, v_max=1.0)


def test_double_integrator_limits_keep_acceleration_and_speed_bounds():
    di = DoubleIntegrator(dt=DT, a_max=2.0, v_max=1.0)
    v0 = torch.tensor([[0.0, 0.0, 0.9, 0.0]])  # at 0.9 m/s along x
    u = torch.tensor([[[5.0, 5.0, 0.0, -30.0], [0.0, 0.0, 3.0, 0.0]]])  # pushes past 1 m/s, then brakes hard
    limited = di.limit(u, v0)
    assert not di.within_limits(u, v0)[0] and di.within_limits(limited, v0)[0]
    np.testing.assert_allclose(limited[0, :, 0].numpy(), [1.0, 0.0], atol=1e-6)  # 0.9 → 1.0 m/s: 1 m/s² of the 2 allowed
    np.testing.assert_allclose(limited[0, :, 1].numpy(), [0.0, 0.0], atol=1e-6)  # already at the speed limit
    assert limited[0, :, 3].norm() == pytest.approx(2.0)  # the hard brake scaled to a_max


def test_a_hand_made_pedestrian_track_to_unicycle_controls_and_back():
    """A walk: 1 m/s along +x for 2 s, a left turn of 90° over 1 s, 1.2 m/s along +y, then
    standing for 2 s with 1 cm of noise (whose direction must not turn the robot)."""
    uni = Unicycle(dt=DT)
    t1 = np.arange(0, 2.0, DT)
    leg1 = np.stack([t1, np.zeros_like(t1)])
    angle = np.linspace(0, math.pi / 2, 11)[1:]
    r = 1.0 / (math.pi / 2)  # 1 m/s round a quarter circle in 1 s
    turn = np.stack([2.0 + r * np.sin(angle), r * (1 - np.cos(angle))])
    t3 = np.arange(1, 21) * DT
    leg3 = np.stack([np.full_like(t3, turn[0, -1]), turn[1, -1] + 1.2 * t3])
    rng = np.random.default_rng(0)
    stand = leg3[:, -1:] + rng.normal(0, 0.01, (2, 20))
    track = torch.tensor(np.concatenate([leg1, turn, leg3, stand], axis=1)[None], dtype=torch.float64)
    x0, u = uni.controls_from_positions(track)
    assert x0[0, 2].item() == pytest.approx(0.0)
    assert uni.within_limits(u)[0]
    back = uni.position(uni.rollout(x0, u))
    assert (back - track).norm(dim=1)[0, :50].max() < 0.01  # within 1 cm while walking
    np.testing.assert_allclose(back[0, :, :19].numpy(), track[0, :, :19].numpy(), atol=1e-9)  # the straight leg exactly
    assert u[0, 1, :18].abs().max() < 1e-9  # no turn on the straight leg
    assert u[0, 1, 18:32].sum().item() * DT == pytest.approx(math.pi / 2, abs=0.05)  # the quarter turn
    assert u[0, 1, 51:].abs().max() == 0.0  # the noise while standing turns nothing
    assert (back - track).norm(dim=1)[0, 50:].max() < 0.05  # standing: within the noise


def test_a_slow_sideways_shuffle_is_followed_by_turning_toward_it():
    """1 s east at 1 m/s, then 4 s drifting north at 0.1 m/s (slower than
    STILL_SPEED, so the recorded heading stays east). Holding the heading would leave the
    unicycle 0.4 m south of the track; it turns toward the drift once CATCH_UP behind and stays
    within 0.1 m, every control inside the limits."""
    from cobl.dynamics.unicycle import CATCH_UP, STILL_SPEED

    dt = 0.1
    walk = torch.stack([torch.arange(11, dtype=torch.float64) * 0.1, torch.zeros(11, dtype=torch.float64)])
    drift = torch.stack([torch.ones(40, dtype=torch.float64), torch.arange(1, 41, dtype=torch.float64) * 0.01])
    track = torch.cat([walk, drift], dim=1)[None]  # [1, 2, 51]
    assert 0.1 < STILL_SPEED and CATCH_UP < 0.1
    uni = Unicycle(dt)
    x0, u = uni.controls_from_positions(track)
    driven = uni.position(uni.rollout(x0, u))
    assert (driven - track).norm(dim=1).max().item() < 0.1
    assert bool(uni.within_limits(u).all())


def test_a_parabola_to_double_integrator_controls_and_back_is_exact():
    di = DoubleIntegrator(dt=DT)
    t = DT * np.arange(T + 1)
    track = np.stack([0.3 + 1.1 * t + 0.25 * t**2, -0.4 * t - 0.1 * t**2])
    x0, u = di.controls_from_positions(torch.tensor(track[None], dtype=torch.float64))
    np.testing.assert_allclose(x0[0].numpy(), [0.3, 0.0, 1.1, -0.4], atol=1e-9)
    np.testing.assert_allclose(u[0].numpy(), np.array([[0.5], [-0.2]]).repeat(T, axis=1), atol=1e-9)
    np.testing.assert_allclose(di.position(di.rollout(x0, u))[0].numpy(), track, atol=1e-9)


def test_get_dynamics_knows_the_three_robots():
    assert isinstance(get_dynamics("unicycle", 0.1), Unicycle)
    assert isinstance(get_dynamics("double-integrator", 0.2), DoubleIntegrator)
    assert get_dynamics("double-integrator", 0.2).dt == 0.2


@pytest.mark.parametrize("model", ["unicycle", "double-integrator"])
def test_the_closed_form_adjoint_of_the_rollout_equals_autograd(model):
    gen = torch.Generator().manual_seed(3)
    robot = Unicycle(0.1) if model == "unicycle" else DoubleIntegrator(0.1)
    n = robot.state_dim
    x0 = torch.randn(4, n, generator=gen, dtype=torch.float64)
    u = torch.randn(4, 2, 12, generator=gen, dtype=torch.float64)
    if model == "unicycle":
        u[0, 1] = 1e-4 * torch.randn(12, generator=gen, dtype=torch.float64)  # turns inside the series
        u[1, 1] = 0.0
    grad = torch.randn(4, 2, 13, generator=gen, dtype=torch.float64)
    v = u.clone().requires_grad_(True)
    (reference,) = torch.autograd.grad((robot.position(robot.rollout(x0, v)) * grad).sum(), v)
    torch.testing.assert_close(robot.positions_vjp(x0, u, grad), reference, rtol=1e-9, atol=1e-12)


def test_the_chord_factors_are_smooth_across_the_series_in_float32():
    from cobl.dynamics.unicycle import SERIES_BELOW, _chord_factor_slopes, _chord_factors

    a = torch.tensor([SERIES_BELOW * (1 - 1e-6), SERIES_BELOW * (1 + 1e-6), 1e-3, 0.5], dtype=torch.float64)
    s, c = _chord_factors(a)
    torch.testing.assert_close(s, torch.sin(a) / a, rtol=1e-12, atol=0)
    torch.testing.assert_close(c, (1 - torch.cos(a)) / a, rtol=1e-9, atol=0)
    _, _, ds, dc = _chord_factor_slopes(a)
    torch.testing.assert_close(ds, (a * torch.cos(a) - torch.sin(a)) / a**2, rtol=1e-6, atol=0)
    torch.testing.assert_close(dc, (a * torch.sin(a) - 1 + torch.cos(a)) / a**2, rtol=1e-6, atol=0)
    # in float32 the series keeps S'(1e-3) = −3.33e-4 to 6 digits
    _, _, ds32, _ = _chord_factor_slopes(torch.tensor([1e-3], dtype=torch.float32))
    assert ds32.item() == pytest.approx(-1e-3 / 3, rel=1e-6)


@pytest.mark.parametrize("scale", [0.3, 3.0])  # no velocity reaching v_max, and many
def test_double_integrator_limit_equals_the_step_by_step_projection(scale):
    di = DoubleIntegrator(dt=0.1, a_max=3.0, v_max=2.0)
    g = torch.Generator().manual_seed(0)
    u = torch.randn(6, 2, 80, generator=g, dtype=torch.float64) * scale
    x0 = torch.cat([torch.zeros(6, 2, dtype=torch.float64), 0.5 * torch.randn(6, 2, generator=g, dtype=torch.float64)], 1)
    expected = np.empty((6, 2, 80))
    for b in range(6):
        v = x0[b, 2:].numpy().copy()
        for t in range(80):
            a = u[b, :, t].numpy() * min(1.0, 3.0 / np.linalg.norm(u[b, :, t].numpy()))
            nxt = v + 0.1 * a
            nxt = nxt * min(1.0, 2.0 / np.linalg.norm(nxt))
            expected[b, :, t] = (nxt - v) / 0.1
            v = nxt
    np.testing.assert_allclose(di.limit(u, x0).numpy(), expected, atol=1e-9)
