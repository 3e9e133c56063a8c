"""Rewards on hand-computed cases, masking, selection, and gradients against finite differences."""

import dataclasses

import numpy as np
import pytest
import torch

from cobl.config import GuidanceConfig
from cobl.dynamics import SingleIntegrator
from cobl.guidance import Guidance, ObstacleSet
from cobl.guidance.cbf import barrier, cbf_reward, dcbf_reward
from cobl.guidance.clf import clf_reward, dclf_reward
from cobl.guidance.distance import distance_reward

DT = 0.1
ROLL = SingleIntegrator(DT).rollout


def one_step(x0, u0, x1=None):
    """States [1, 2, 2] and controls [1, 2, 1] for a single step."""
    x0, u0 = torch.tensor(x0, dtype=torch.float64), torch.tensor(u0, dtype=torch.float64)
    x1 = x0 + DT * u0 if x1 is None else torch.tensor(x1, dtype=torch.float64)
    return torch.stack([x0, x1], -1)[None], u0[None, :, None]


def test_cbf_reward_hand_computed():
    # robot at (0,0) moving (1,0); obstacle at (3,0) moving (-1,0); r = 1, alpha = 0.5
    x, u = one_step([0.0, 0.0], [1.0, 0.0])
    xq = torch.tensor([[[[3.0, 2.9], [0.0, 0.0]]]], dtype=torch.float64)
    uq = torch.tensor([[[[-1.0], [0.0]]]], dtype=torch.float64)
    value, grad = cbf_reward(x, u, xq, uq, 1.0, 0.5)
    # h = 9 - 1 = 8; 2(x - xq)·(u - uq) = 2·(-3)·2 = -12; W = -12 + 4 = -8
    assert value.item() == pytest.approx(-8.0)
    np.testing.assert_allclose(grad[0, 0, :, 0], [-6.0, 0.0])
    assert barrier(x, xq, 1.0)[0, 0].tolist() == pytest.approx([8.0, (2.9 - 0.1) ** 2 - 1])


def test_dcbf_reward_hand_computed():
    x, u = one_step([0.0, 0.0], [1.0, 0.0])
    xq = torch.tensor([[[[3.0, 2.9], [0.0, 0.0]]]], dtype=torch.float64)
    value, grad = dcbf_reward(x, u, xq, torch.zeros(1, 1, 2, 1, dtype=torch.float64), 1.0, 0.5, DT)
    h0, h1 = 8.0, 2.8**2 - 1
    assert value.item() == pytest.approx(h1 - h0 + 0.5 * h0)
    np.testing.assert_allclose(grad[0, 0, :, 0], [2 * DT * (0.1 - 2.9), 0.0])
    with pytest.raises(ValueError, match=r"\(0, 1\]"):
        dcbf_reward(x, u, xq, torch.zeros(1, 1, 2, 1), 1.0, 1.5, DT)


def test_clf_rewards_hand_computed():
    x, u = one_step([0.0, 0.0], [1.0, 0.0])
    goal = torch.tensor([[2.0, 0.0]], dtype=torch.float64)
    value, grad = clf_reward(x, u, goal, 0.5)
    # V = 4; -2(x - g)·u = -2·(-2)·1 = 4; W = 4 - 2 = 2
    assert value.item() == pytest.approx(2.0)
    np.testing.assert_allclose(grad[0, :, 0], [4.0, 0.0])
    value, grad = dclf_reward(x, u, goal, 0.5, DT)
    assert value.item() == pytest.approx(-(1.9**2 - 4.0) - 0.5 * 4.0)
    np.testing.assert_allclose(grad[0, :, 0], [-2 * DT * (0.1 - 2.0), 0.0])


def test_distance_reward_hand_computed():
    x, u = one_step([0.0, 0.0], [1.0, 0.0])
    xq = torch.tensor([[[[0.5, 0.5], [0.0, 0.0]]]], dtype=torch.float64)
    value, grad = distance_reward(x, u, xq, None, 1.0)
    assert value.item() == pytest.approx(0.25 - 1.0)
    np.testing.assert_allclose(grad[0, 0, :, 0], [-1.0, 0.0])


def random_problem(seed=0, B=3, Q=2, T=6):
    g = torch.Generator().manual_seed(seed)
    u = torch.randn(B, 2, T, generator=g, dtype=torch.float64)
    start = torch.randn(B, 2, generator=g, dtype=torch.float64)
    xq = start[:, None, :, None] + 0.5 * torch.randn(B, Q, 2, T + 1, generator=g, dtype=torch.float64)
    uq = torch.randn(B, Q, 2, T, generator=g, dtype=torch.float64)
    goal = torch.randn(B, 2, generator=g, dtype=torch.float64) * 3
    return u, start, xq, uq, goal


@pytest.mark.parametrize("name", ["cbf", "dcbf", "clf", "dclf"])
def test_direct_gradients_match_finite_differences_in_u_t(name):
    """Holding the states fixed except through the own step's dependence, the closed-form
    gradient equals ∂W_t/∂u_t by central differences."""
    u, start, xq, uq, goal = random_problem()
    eps = 1e-6

    def values(u_):
        # W_t as a function of u_t alone: x_t fixed, x_{t+1} = x_t + dt·u_t
        x_fixed = ROLL(start, u)
        x = x_fixed.clone()
        x[:, :, 1:] = x_fixed[:, :, :-1] + DT * u_
        if name == "cbf":
            return cbf_reward(x, u_, xq, uq, 0.8, 0.7)
        if name == "dcbf":
            return dcbf_reward(x, u_, xq, uq, 0.8, 0.7, DT)
        if name == "clf":
            return clf_reward(x, u_, goal, 0.3)
        return dclf_reward(x, u_, goal, 0.3, DT)

    _, grad = values(u)
    for b, c, t in [(0, 0, 0), (1, 1, 3), (2, 0, 5)]:
        up, um = u.clone(), u.clone()
        up[b, c, t] += eps
        um[b, c, t] -= eps
        fd = (values(up)[0] - values(um)[0]) / (2 * eps)  # [B, (Q,) T]
        if fd.ndim == 3:
            np.testing.assert_allclose(fd[b, :, t].numpy(), grad[b, :, c, t].numpy(), rtol=1e-5, atol=1e-7)
        else:
            assert fd[b, t].item() == pytest.approx(grad[b, c, t].item(), rel=1e-5, abs=1e-7)


@pytest.mark.parametrize("safety, goal", [("cbf", "clf"), ("dcbf", "dclf"), ("dist", "none")])
def test_dynamics_gradient_matches_finite_differences_of_masked_sum(safety, goal):
    u, start, xq, uq, goal_pos = random_problem(1)
    config = GuidanceConfig(safety=safety, goal=goal, obstacles="all", gradient="dynamics", safety_coef=0.3, goal_coef=0.1, dcbf_alpha=0.5)
    guidance = Guidance(config, DT)
    present = torch.ones(xq.shape[:2] + xq.shape[-1:], dtype=torch.bool)
    obstacles = ObstacleSet(xq, uq, present, torch.full((3,), 0.8, dtype=torch.float64))
    g = guidance.gradient(ROLL, start, u, goal_pos, obstacles)

    x = ROLL(start, u)
    s_val, _, s_sel = guidance.safety_terms(x, u, obstacles)
    s_mask = s_sel * (s_val < 0)
    if goal != "none":
        g_mask = (guidance.goal_terms(x, u, goal_pos)[0] < 0).double()

    def total(u_):
        x_ = ROLL(start, u_)
        out = 0.3 * (s_mask * guidance.safety_terms(x_, u_, obstacles)[0]).sum()
        if goal != "none":
            out = out + 0.1 * (g_mask * guidance.goal_terms(x_, u_, goal_pos)[0]).sum()
        return out.item()

    eps = 1e-6
    for b, c, t in [(0, 0, 0), (1, 1, 2), (2, 0, 5)]:
        up, um = u.clone(), u.clone()
        up[b, c, t] += eps
        um[b, c, t] -= eps
        assert g[b, c, t].item() == pytest.approx((total(up) - total(um)) / (2 * eps), rel=1e-4, abs=1e-6)


def scene_obstacles(positions, radius=1.0):
    return ObstacleSet.from_arrays(np.asarray(positions, dtype=np.float64), radius, DT, dtype=torch.float64)


def test_mask_zeroes_gradient_where_the_condition_holds():
    # robot at rest at the origin; obstacle 5 m away and still: W_cbf = alpha·h > 0 -> no push
    u = torch.zeros(1, 2, 3, dtype=torch.float64)
    start = torch.zeros(1, 2, dtype=torch.float64)
    far = np.zeros((1, 1, 2, 4))
    far[0, 0, 0] = 5.0
    guidance = Guidance(GuidanceConfig(goal="none", gradient="direct"), DT)
    assert torch.count_nonzero(guidance.gradient(ROLL, start, u, start, scene_obstacles(far))) == 0
    # same obstacle 0.5 m away: h < 0 -> W < 0 -> push away from it (negative x)
    near = far.copy()
    near[0, 0, 0] = 0.5
    g = guidance.gradient(ROLL, start, u, start, scene_obstacles(near))
    np.testing.assert_allclose(g[0, 0].numpy(), 0.3 * 2 * (0 - 0.5))
    unmasked = Guidance(GuidanceConfig(goal="none", mask=False, gradient="direct"), DT)
    np.testing.assert_allclose(unmasked.gradient(ROLL, start, u, start, scene_obstacles(far))[0, 0].numpy(), 0.3 * 2 * (0 - 5.0))


def test_nearest_all_and_absent_obstacles():
    u = torch.zeros(1, 2, 2, dtype=torch.float64)
    start = torch.zeros(1, 2, dtype=torch.float64)
    positions = np.zeros((1, 3, 2, 3))
    positions[0, 0, 0] = 0.5  # nearest, in +x
    positions[0, 1, 0] = -0.8  # second, in -x
    positions[0, 2, 0] = 0.1  # nearest of all, but absent
    positions[0, 2, :, :] = np.nan
    obstacles = scene_obstacles(positions)
    nearest = Guidance(GuidanceConfig(goal="none", obstacles="nearest", gradient="direct"), DT).gradient(ROLL, start, u, start, obstacles)
    np.testing.assert_allclose(nearest[0, 0].numpy(), 0.3 * 2 * (0 - 0.5))
    both = Guidance(GuidanceConfig(goal="none", obstacles="all", gradient="direct"), DT).gradient(ROLL, start, u, start, obstacles)
    np.testing.assert_allclose(both[0, 0].numpy(), 0.3 * 2 * ((0 - 0.5) + (0 + 0.8)))
    two = Guidance(GuidanceConfig(goal="none", obstacles="k-nearest", k_nearest=2, gradient="direct"), DT).gradient(ROLL, start, u, start, obstacles)
    np.testing.assert_allclose(two.numpy(), both.numpy())
    assert obstacles.present[0, 2].any().item() is False


def test_invalid_config_is_rejected():
    with pytest.raises(ValueError, match="guidance.safety"):
        Guidance(GuidanceConfig(safety="cbff"), DT)
    with pytest.raises(ValueError, match="k_nearest"):
        Guidance(GuidanceConfig(obstacles="k-nearest", k_nearest=0), DT)


def test_barrier_accepts_a_radius_per_step():
    from cobl.guidance.cbf import barrier

    x = torch.zeros((1, 2, 3), dtype=torch.float64)
    xq = torch.tensor([[[[2.0, 2.0, 2.0], [0.0, 0.0, 0.0]]]], dtype=torch.float64)  # 2 m away throughout
    h = barrier(x, xq, torch.tensor([[1.0, 1.5, 2.0]], dtype=torch.float64))
    torch.testing.assert_close(h, torch.tensor([[[3.0, 1.75, 0.0]]], dtype=torch.float64))


def test_worst_k_weights_the_most_violated_obstacles_k_to_1():
    config = GuidanceConfig(obstacles="worst-k", k_nearest=2, mask=False)
    guidance = Guidance(config, DT)
    value = torch.tensor([[[-1.0], [-3.0], [2.0]]])  # [B=1, Q=3, T=1]
    present = torch.ones((1, 3, 1), dtype=torch.bool)
    weights = guidance._select(torch.zeros((1, 2, 2)), None, present, value)
    torch.testing.assert_close(weights, torch.tensor([[[1.0], [2.0], [0.0]]]))


def test_per_step_normalisation_gives_each_reward_the_norm_of_the_controls():
    u = torch.tensor([[[3.0, 0.0, 1.0], [4.0, 2.0, 0.0]]])  # step norms 5, 2, 1
    config = GuidanceConfig(safety="none", goal="clf", goal_coef=0.5, normalize="per-step", gradient="direct", mask=False)
    g = Guidance(config, DT).gradient(lambda s, c: torch.cat([s[:, :, None], s[:, :, None] + DT * c.cumsum(-1)], -1),
                                      torch.zeros((1, 2)), u, torch.tensor([[10.0, 0.0]]), None)
    torch.testing.assert_close(g.norm(dim=1), 0.5 * u.norm(dim=1))


@pytest.mark.parametrize("safety", ["cbf", "dcbf", "dist", "none"])
@pytest.mark.parametrize("goal", ["clf", "dclf", "none"])
@pytest.mark.parametrize("obstacles, normalize, mask", [("all", "none", True), ("nearest", "per-step", True),
                                                        ("worst-k", "none", False)])
def test_closed_form_dynamics_gradient_equals_autograd(safety, goal, obstacles, normalize, mask):
    """gradient="dynamics" on the single integrator (closed form, reverse cumulative sum) gives
    autograd's numbers (gradient="autograd") for every reward, selection and normalisation."""
    u, start, xq, uq, goal_pos = random_problem(1)
    present = torch.rand(xq.shape[:2] + xq.shape[-1:], generator=torch.Generator().manual_seed(3)) > 0.2
    obstacles_ = ObstacleSet(xq, uq, present, torch.full((3,), 0.8, dtype=torch.float64))
    config = GuidanceConfig(safety=safety, goal=goal, obstacles=obstacles, normalize=normalize, mask=mask)
    closed = Guidance(config, DT).gradient(ROLL, start, u, goal_pos, obstacles_)
    auto = Guidance(dataclasses.replace(config, gradient="autograd"), DT).gradient(ROLL, start, u, goal_pos, obstacles_)
    np.testing.assert_allclose(closed.numpy(), auto.numpy(), rtol=1e-10, atol=1e-10)


def test_closed_form_gradient_is_the_reverse_cumulative_sum():
    """closed_form_gradient: ∂S/∂u_s = direct_s + dt·Σ_{t>s} ∂S/∂x_t, checked against finite
    differences of S = Σ_t a_t·x_t + Σ_t b_t·u_t through the rollout."""
    from cobl.guidance.compose import closed_form_gradient

    gen = torch.Generator().manual_seed(0)
    a, b = torch.randn(2, 2, 7, generator=gen, dtype=torch.float64), torch.randn(2, 2, 6, generator=gen, dtype=torch.float64)
    start, u = torch.randn(2, 2, dtype=torch.float64, generator=gen), torch.randn(2, 2, 6, dtype=torch.float64, generator=gen)

    def total(u_):
        return ((a * ROLL(start, u_)).sum() + (b * u_).sum()).item()

    g = closed_form_gradient(a, b, DT)
    eps = 1e-6
    for idx in [(0, 0, 0), (1, 1, 3), (0, 1, 5)]:
        up, um = u.clone(), u.clone()
        up[idx] += eps
        um[idx] -= eps
        assert g[idx].item() == pytest.approx((total(up) - total(um)) / (2 * eps), rel=1e-6, abs=1e-8)


@pytest.mark.parametrize("config", [GuidanceConfig(), GuidanceConfig(goal="none"), GuidanceConfig(safety="none"),
                                    GuidanceConfig(mask=False, iterations=2)])
@pytest.mark.parametrize("numpy_up_to", [8, 0])
def test_fused_pushes_equal_the_gradient_loop(config, numpy_up_to, monkeypatch):
    """Guidance.fused_pushes (the loop used for the default shape of config, in NumPy for small
    batches and TorchScript otherwise) gives the numbers of ``iterations`` calls of
    Guidance.gradient."""
    import cobl.guidance.compose as compose

    monkeypatch.setattr(compose, "NUMPY_PUSHES_UP_TO", numpy_up_to)
    u, start, xq, uq, goal_pos = random_problem(2)
    present = torch.rand(xq.shape[:2] + xq.shape[-1:], generator=torch.Generator().manual_seed(4)) > 0.2
    obstacles = ObstacleSet(xq, uq, present, 0.5 + torch.rand(3, 7, dtype=torch.float64, generator=torch.Generator().manual_seed(5)))
    guidance = Guidance(config, DT)
    pushes = guidance.fused_pushes(ROLL, obstacles)
    probe = 0.7 * u
    fused = pushes(u, probe, start, goal_pos, 0.3, 0.5)
    for _ in range(config.iterations):
        g = guidance.gradient(ROLL, start, probe, goal_pos, obstacles)
        u, probe = u + 0.3 * g, probe + 0.5 * g
    np.testing.assert_allclose(fused.numpy(), u.numpy(), rtol=1e-12, atol=1e-12)
    assert Guidance(dataclasses.replace(config, gradient="autograd"), DT).fused_pushes(ROLL, obstacles) is None
    assert Guidance(dataclasses.replace(config, obstacles="nearest"), DT).fused_pushes(ROLL, obstacles) is None


@pytest.mark.parametrize("field,value", [("iterations", -1), ("safety_coef", -0.3), ("alpha", float("nan")), ("radius_growth", -1.0)])
def test_guidance_rejects_out_of_range_values(field, value):
    with pytest.raises(ValueError, match=f"guidance.{field} must be >="):
        Guidance(GuidanceConfig(**{field: value}), DT)
