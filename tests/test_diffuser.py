"""The Diffuser baseline: joint sequences, inpainting, training, CBF-QP filtered plans."""

import dataclasses

import numpy as np
import pytest
import torch

from cobl.config import ModelConfig
from cobl.diffusion.checkpoint import build_process, load_checkpoint
from cobl.diffusion.forward import diffuser_inpaint, diffuser_losses, diffuser_sequence
from cobl.diffusion.samplers import make_sampler
from cobl.diffusion.train import train
from cobl.planners.cobl import CoBLPlanner
from cobl.checkpoints import shipped
from cobl.diffusion.checkpoint import CheckpointError
from cobl.planners.diffuser import DiffuserPlanner, inpainted_sample
from cobl.planners.registry import make_planner
from test_cobl_planner import scenario
from test_training import TINY

DIFFUSER = dataclasses.replace(TINY, model=dataclasses.replace(TINY.model, kind="diffuser"))


def test_sequence_layout_and_inpainting():
    states = torch.tensor([[[0.0, 0.1, 0.3], [0.0, 0.0, -0.2]]])  # [1, 2, 3]
    seq = diffuser_sequence(states, dt=0.1, position_scale=2.0)
    torch.testing.assert_close(seq, torch.tensor([[[0.05, 0.15], [0.0, -0.1], [1.0, 2.0], [0.0, -2.0]]]))
    out = diffuser_inpaint(torch.zeros(1, 4, 2), torch.tensor([[4.0, -2.0]]), 2.0)
    assert out[0, :, -1].tolist() == [2.0, -1.0, 0.0, 0.0] and out[0, :, 0].abs().sum() == 0


def test_diffuser_uses_plain_noise_and_no_state_condition():
    process = build_process(DIFFUSER)
    assert torch.all(process.v == 1)
    zero = lambda x, i: torch.zeros_like(x)
    states = torch.cumsum(torch.ones(3, 2, 17) * 0.1, dim=-1) - 0.1
    assert diffuser_losses(zero, process, states, 0.1, 5.0)["simple"].item() > 0.5


def test_inpainted_sampling_pins_the_goal():
    process = build_process(DIFFUSER)
    sampler = make_sampler(process, "ddim", 4)
    goal = torch.tensor([[3.0, 1.0], [-2.0, 0.5]])
    noise = torch.randn((2, len(sampler.timesteps) + 1, 4, process.v.shape[0]), generator=torch.Generator().manual_seed(0))
    out = inpainted_sample(lambda x, i: torch.zeros_like(x), sampler, goal, 5.0, noise)
    torch.testing.assert_close(out[:, :2, -1], goal / 5.0)


@pytest.fixture(scope="module")
def diffuser_checkpoint(tmp_path_factory):
    folder = tmp_path_factory.mktemp("diffuser")
    train(dataclasses.replace(DIFFUSER, train=dataclasses.replace(DIFFUSER.train, steps=10)), folder, progress=False)
    return folder


def test_diffuser_plans_are_filtered_and_consistent(diffuser_checkpoint):
    _, _, config, _ = load_checkpoint(diffuser_checkpoint)
    assert config.model.kind == "diffuser"
    sc = scenario()
    safe = make_planner("diffuser", checkpoint=diffuser_checkpoint, steps=4).plan(sc, 3, seed=1)
    assert safe.planner == "diffuser" and safe.controls.shape == (3, 2, 16)
    np.testing.assert_allclose(safe.states[:, :, 1:], sc.start[None, :, None] + np.cumsum(safe.controls * 0.1, axis=-1), atol=1e-9)
    # with the obstacle far away the filter keeps the learned plan's velocities exactly
    far = scenario(obstacle_y=1000.0)
    raw = make_planner("diffuser", checkpoint=diffuser_checkpoint, steps=4, clip_controls=2.0, safety_filter=False).plan(far, 3, seed=1)
    kept = make_planner("diffuser", checkpoint=diffuser_checkpoint, steps=4, clip_controls=2.0,
                        filter_options={"max_speed": 1e3}).plan(far, 3, seed=1)
    np.testing.assert_allclose(kept.controls, raw.controls, atol=1e-9)
    # the default filter also holds the robot's 2 m/s speed limit, and counts where it did
    limited = make_planner("diffuser", checkpoint=diffuser_checkpoint, steps=4, clip_controls=2.0).plan(far, 3, seed=1)
    assert np.linalg.norm(limited.controls, axis=1).max() <= 2.0 + 1e-12
    speeding = int((np.linalg.norm(raw.controls, axis=1) > 2.0).sum())
    assert limited.info == {"qp_infeasible_steps": 0, "speed_limited_steps": speeding}
    with pytest.raises(ValueError, match="holds a 'diffuser' model"):
        CoBLPlanner(diffuser_checkpoint)
    with pytest.raises(CheckpointError, match="holds a 'cobl' model; diffuser needs 'diffuser'"):
        DiffuserPlanner(shipped("cobl"))


def test_diffuser_is_its_own_planner_without_guidance(diffuser_checkpoint):
    planner = make_planner("diffuser", checkpoint=diffuser_checkpoint, steps=2)
    assert not isinstance(planner, CoBLPlanner) and not hasattr(planner, "guidance_config")
    faster = planner.variant(steps=1)
    assert faster.model is planner.model and len(faster.sampler.timesteps) == 1
    with pytest.raises(ValueError, match="unknown Diffuser planner options"):
        planner.variant(guidance={})
    done = []
    plans = planner.plan_many([scenario(), scenario(goal=(1.0, 1.0))], 3, seed=0, progress=done.append)
    assert [p.n_samples for p in plans] == [3, 3] and sum(done) == 6
