"""Schedule, V-weighted forward process, samplers, U-Net shapes, losses."""

import numpy as np
import pytest
import torch

from cobl.diffusion.forward import ForwardProcess, cobl_losses, condition_states
from cobl.diffusion.samplers import DDIMSampler, DDPMSampler, make_sampler
from cobl.diffusion.schedule import cosine_betas, make_schedule, temporal_weights
from cobl.dynamics import SingleIntegrator
from cobl.models import TemporalUnet


def test_cosine_schedule_and_posterior():
    s = make_schedule("cosine", 50)
    assert s.betas.shape == (50,) and torch.all(s.betas > 0) and torch.all(s.betas <= 0.999)
    assert torch.all(torch.diff(s.alpha_bar) < 0)
    # ᾱ_i = f(i+1)/f(0) with f(t) = cos²((t/N + s)/(1 + s)·π/2)
    f = lambda t: np.cos((t / 50 + 0.008) / 1.008 * np.pi / 2) ** 2
    assert float(s.alpha_bar[9]) == pytest.approx(f(10) / f(0), rel=1e-9)
    # posterior variance β̃_i = β_i (1 − ᾱ_{i−1}) / (1 − ᾱ_i), zero at i = 0
    assert float(s.posterior_variance[0]) == 0.0
    i = 20
    expected = float(s.betas[i] * (1 - s.alpha_bar[i - 1]) / (1 - s.alpha_bar[i]))
    assert float(s.posterior_variance[i]) == pytest.approx(expected)
    with pytest.raises(ValueError):
        cosine_betas(0)
    with pytest.raises(ValueError, match="unknown schedule"):
        make_schedule("linear", 10)


def test_temporal_weights_are_linear_from_half_to_one():
    v = temporal_weights(80, 0.5, 1.0)
    assert v[0] == 0.5 and v[-1] == 1.0 and torch.allclose(torch.diff(v), torch.full((79,), 0.5 / 79, dtype=v.dtype))
    assert torch.all(temporal_weights(80, 0.5, 1.0, enabled=False) == 1)


def test_forward_process_statistics_follow_v():
    """Var[u^i_t] = ᾱ_i·u0² ... with u0 = 0: Var = (1 − ᾱ_i)·v_t² per time step."""
    process = ForwardProcess(make_schedule("cosine", 100), temporal_weights(10, 0.5, 1.0))
    g = torch.Generator().manual_seed(0)
    n = 40000
    u0 = torch.zeros(n, 2, 10, dtype=torch.float64)
    i = torch.full((n,), 60)
    u_i = process.q_sample(u0, i, torch.randn(u0.shape, generator=g, dtype=torch.float64))
    var = u_i.var(dim=(0, 1))
    expected = (1 - process.schedule.alpha_bar[60]) * process.v**2
    np.testing.assert_allclose(var.numpy(), expected.numpy(), rtol=0.03)
    # the mean is √ᾱ_i·u0
    u0 = torch.ones(n, 2, 10, dtype=torch.float64)
    u_i = process.q_sample(u0, i, torch.randn(u0.shape, generator=g, dtype=torch.float64))
    np.testing.assert_allclose(u_i.mean(dim=(0, 1)).numpy(), float(process.schedule.alpha_bar[60].sqrt()), atol=0.01)


def test_predict_x0_inverts_q_sample():
    process = ForwardProcess(make_schedule("cosine", 20), temporal_weights(8, 0.5, 1.0))
    u0, noise = torch.randn(4, 2, 8, dtype=torch.float64), torch.randn(4, 2, 8, dtype=torch.float64)
    i = torch.tensor([0, 5, 10, 19])
    u_i = process.q_sample(u0, i, noise)
    torch.testing.assert_close(process.predict_x0(u_i, i, noise), u0)
    torch.testing.assert_close(process.predict_eps(u_i, i, u0), noise)


class OracleEps(torch.nn.Module):
    """The exact ε for a point-mass data distribution at ``target``."""

    def __init__(self, process, target):
        super().__init__()
        self.process, self.target = process, target

    def forward(self, u_i, i, states=None):
        return self.process.predict_eps(u_i, i, self.target.expand_as(u_i))


@pytest.mark.parametrize("name, steps", [("ddpm", None), ("ddim", 5), ("ddim", 20)])
def test_samplers_recover_a_point_mass(name, steps):
    process = ForwardProcess(make_schedule("cosine", 20), temporal_weights(8, 0.5, 1.0))
    target = torch.linspace(-1, 1, 16).reshape(1, 2, 8)
    model = OracleEps(process, target)
    sampler = make_sampler(process, name, steps or 20)
    g = torch.Generator().manual_seed(0)
    u = torch.randn(3, 2, 8, generator=g) * process.v.float()
    for k, i in enumerate(sampler.timesteps):
        result = sampler.step(model(u, torch.full((3,), i)), k, u, g)
        u = result.prev
    torch.testing.assert_close(u, target.expand(3, 2, 8), atol=1e-4, rtol=1e-4)
    assert sampler.timesteps[0] == 19 and sampler.timesteps[-1] == 0
    assert len(sampler.timesteps) == (steps or 20)


def test_ddim_step_follows_song_et_al_eq_12():
    """u_prev = √ᾱ_prev·x0 + √(1−ᾱ_prev−σ²)·v⊙ε̂ + σ·v⊙z, σ = η·√((1−ᾱ_prev)/(1−ᾱ)·(1−ᾱ/ᾱ_prev)),
    x0 = (u − √(1−ᾱ)·v⊙ε̂)/√ᾱ, checked in float64 on hand-picked numbers."""
    process = ForwardProcess(make_schedule("cosine", 10), torch.tensor([0.5, 1.0], dtype=torch.float64))
    sampler = DDIMSampler(process, 3, eta=0.5)
    assert sampler.timesteps == [9, 4, 0]
    u = torch.tensor([[[1.0, -2.0], [0.5, 3.0]]], dtype=torch.float64)
    eps = torch.tensor([[[0.2, 0.1], [-0.3, 0.4]]], dtype=torch.float64)
    z = torch.tensor([[[1.0, 0.0], [0.0, -1.0]]], dtype=torch.float64)
    ab, ab_prev = float(process.schedule.alpha_bar[4]), float(process.schedule.alpha_bar[0])
    v = torch.tensor([0.5, 1.0], dtype=torch.float64)
    x0 = (u - (1 - ab) ** 0.5 * v * eps) / ab**0.5
    sigma = 0.5 * ((1 - ab_prev) / (1 - ab) * (1 - ab / ab_prev)) ** 0.5
    expected = ab_prev**0.5 * x0 + (1 - ab_prev - sigma**2) ** 0.5 * v * eps + sigma * v * z
    result = sampler.step(eps, 1, u, noise=z)
    torch.testing.assert_close(result.pred_x0, x0)
    torch.testing.assert_close(result.prev, expected)
    # the last step returns the clean estimate (ᾱ_prev = 1, σ = 0)
    torch.testing.assert_close(sampler.step(eps, 2, u, noise=z).prev, sampler.step(eps, 2, u, noise=z).pred_x0)


def test_ddim_rejects_bad_step_counts_and_clips():
    process = ForwardProcess(make_schedule("cosine", 10), torch.ones(4, dtype=torch.float64))
    with pytest.raises(ValueError, match="DDIM steps"):
        DDIMSampler(process, 11)
    sampler = DDPMSampler(process, clip_x0=0.5)
    result = sampler.step(torch.zeros(1, 2, 4), 0, torch.full((1, 2, 4), 100.0))
    assert result.pred_x0.abs().max() == 0.5


def test_a_projected_step_moves_toward_the_projected_clean_estimate():
    """``project`` replaces the clean estimate, and ε̂ is recomputed from it: prev =
    √ᾱ_prev·P(x0) + √(1 − ᾱ_prev − σ²)·v⊙ε̂' + σ·v⊙z with ε̂' = (u − √ᾱ·P(x0)) / (√(1 − ᾱ)·v)."""
    process = ForwardProcess(make_schedule("cosine", 10), torch.tensor([0.5, 1.0], dtype=torch.float64))
    sampler = DDIMSampler(process, 3, eta=0.5)
    u = torch.tensor([[[1.0, -2.0], [0.5, 3.0]]], dtype=torch.float64)
    eps = torch.tensor([[[0.2, 0.1], [-0.3, 0.4]]], dtype=torch.float64)
    z = torch.tensor([[[1.0, 0.0], [0.0, -1.0]]], dtype=torch.float64)
    halve = lambda x: 0.5 * x  # noqa: E731
    ab, ab_prev = float(process.schedule.alpha_bar[4]), float(process.schedule.alpha_bar[0])
    v = torch.tensor([0.5, 1.0], dtype=torch.float64)
    x0 = 0.5 * (u - (1 - ab) ** 0.5 * v * eps) / ab**0.5
    eps2 = (u - ab**0.5 * x0) / ((1 - ab) ** 0.5 * v)
    sigma = 0.5 * ((1 - ab_prev) / (1 - ab) * (1 - ab / ab_prev)) ** 0.5
    result = sampler.step(eps, 1, u, noise=z, project=halve)
    torch.testing.assert_close(result.pred_x0, x0)
    torch.testing.assert_close(result.prev, ab_prev**0.5 * x0 + (1 - ab_prev - sigma**2) ** 0.5 * v * eps2 + sigma * v * z)
    same = sampler.step(eps, 1, u, noise=z, project=lambda x: x)  # the identity changes nothing
    torch.testing.assert_close(same.prev, sampler.step(eps, 1, u, noise=z).prev)


def test_unet_shapes_and_condition_checks():
    net = TemporalUnet(channels=2, base_channels=8, channel_mults=(1, 2), embed_dim=16, groups=4)
    out = net(torch.randn(3, 2, 16), torch.tensor([0, 5, 9]), torch.randn(3, 2, 17))
    assert out.shape == (3, 2, 16)
    with pytest.raises(ValueError, match="states must have shape"):
        net(torch.randn(3, 2, 16), torch.zeros(3, dtype=torch.long), torch.randn(3, 2, 16))
    with pytest.raises(ValueError, match="divisible"):
        net(torch.randn(3, 2, 15), torch.zeros(3, dtype=torch.long), torch.randn(3, 2, 16))


@pytest.mark.parametrize("goal_embedding", [True, False])
@pytest.mark.parametrize("fast_mish", [False, True])
def test_inference_unet_gives_the_module_numbers(goal_embedding, fast_mish):
    """InferenceUnet (fused step embeddings and condition convolutions, functional ops, either
    Mish) returns the TemporalUnet's ε̂ within float32 rounding."""
    from cobl.models.unet1d import InferenceUnet, exp_mish

    torch.manual_seed(0)
    net = TemporalUnet(channels=2, base_channels=8, channel_mults=(1, 2, 4), embed_dim=16, groups=4,
                       goal_embedding=goal_embedding).eval()
    x, steps, states = torch.randn(5, 2, 16), torch.tensor([0, 3, 9, 50, 99]), 3 * torch.randn(5, 2, 17)
    fast = InferenceUnet(net)
    biases = fast.step_biases(steps, states[:, :, -1] - states[:, :, 0])
    with torch.no_grad():
        torch.testing.assert_close(fast(x, states, biases, fast_mish=fast_mish), net(x, steps, states), rtol=1e-5, atol=1e-5)
    z = torch.linspace(-60, 60, 2001)
    torch.testing.assert_close(exp_mish(z), torch.nn.functional.mish(z), rtol=1e-6, atol=1e-6)


def test_unet_uses_the_state_condition_at_every_level():
    torch.manual_seed(0)
    net = TemporalUnet(channels=2, base_channels=8, channel_mults=(1, 2, 2), embed_dim=16, groups=4, goal_embedding=False)
    x, i = torch.randn(1, 2, 16), torch.tensor([3])
    s = torch.zeros(1, 2, 17)
    s2 = s.clone()
    s2[0, 0, 8] = 1.0  # perturb one state in the middle
    assert not torch.allclose(net(x, i, s), net(x, i, s2))
    pyramid = net.encode_states(torch.randn(2, 2, 17))
    assert [p.shape[-1] for p in pyramid] == [16, 8, 4] and pyramid[0].shape[1] == 4


def test_condition_states_pin_start_and_goal():
    roll = SingleIntegrator(0.1).rollout
    u = torch.randn(2, 2, 5)
    start, goal = torch.tensor([[1.0, 2.0], [0.0, 0.0]]), torch.tensor([[9.0, 9.0], [-3.0, 1.0]])
    cond = condition_states(roll, start, u, goal)
    torch.testing.assert_close(cond[:, :, 0], start)
    torch.testing.assert_close(cond[:, :, -1], goal)
    torch.testing.assert_close(cond[:, :, :-1], roll(start, u)[:, :, :-1])


def test_losses_vanish_for_the_oracle():
    process = ForwardProcess(make_schedule("cosine", 10), temporal_weights(8, 0.5, 1.0))
    roll = SingleIntegrator(0.1).rollout
    controls = torch.randn(1, 2, 8, dtype=torch.float64)
    states = roll(torch.zeros(1, 2, dtype=torch.float64), controls)
    oracle = OracleEps(process, controls)
    losses = cobl_losses(oracle, process, roll, controls.expand(6, 2, 8), states.expand(6, 2, 9), torch.Generator().manual_seed(0))
    assert losses["simple"].item() < 1e-20 and losses["traj"].item() < 1e-20
    zero = lambda u_i, i, s: torch.zeros_like(u_i)
    assert cobl_losses(zero, process, roll, controls, states)["simple"].item() > 0.1
