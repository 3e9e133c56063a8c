"""Training a model for a unicycle or double-integrator robot: the recorded windows become that
robot's controls and the positions they drive, the model is told the initial heading or
velocity, and a few steps lower the loss; configs that cannot work are refused."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch

from cobl.config import RobotConfig, check_ranges
from cobl.diffusion.checkpoint import build_model
from cobl.diffusion.train import Trainer, load_training_data, robot_targets
from cobl.dynamics import DoubleIntegrator, SingleIntegrator, Unicycle, planar, robot_dynamics
from cobl.errors import ConfigError

from test_training import TINY

DT = 0.1


def _track(fn, steps: int = 16) -> torch.Tensor:
    t = torch.arange(steps + 1, dtype=torch.float64) * DT
    return torch.stack(fn(t))[None]  # [1, 2, T+1]


def test_a_walk_north_at_1_m_s_is_a_unicycle_heading_north_at_v_1():
    track = _track(lambda t: (torch.zeros_like(t), t))
    x0, u, driven = robot_targets(Unicycle(DT), track)
    torch.testing.assert_close(x0, torch.tensor([[0.0, 0.0, math.pi / 2]], dtype=torch.float64))
    torch.testing.assert_close(u[0, 0], torch.ones(16, dtype=torch.float64))
    torch.testing.assert_close(u[0, 1], torch.zeros(16, dtype=torch.float64), atol=1e-9, rtol=0)
    torch.testing.assert_close(driven, track, atol=1e-9, rtol=0)


def test_a_parabola_is_a_double_integrator_at_constant_acceleration():
    # x = 0.5 t, y = 0.5 t²: v0 = (0.5, 0), a = (0, 1) m/s², inside a_max = 3; at 1.6 s the
    # speed is |(0.5, 1.6)| = 1.68 m/s, inside v_max = 2
    track = _track(lambda t: (0.5 * t, 0.5 * t * t))
    x0, u, driven = robot_targets(DoubleIntegrator(DT), track)
    torch.testing.assert_close(x0, torch.tensor([[0.0, 0.0, 0.5, 0.0]], dtype=torch.float64), atol=1e-9, rtol=0)
    torch.testing.assert_close(u[0], torch.tensor([[0.0], [1.0]], dtype=torch.float64).expand(2, 16), atol=1e-9, rtol=0)
    torch.testing.assert_close(driven, track, atol=1e-9, rtol=0)


def test_targets_beyond_the_limits_are_clamped_and_driven():
    # 3 m/s along x: the unicycle's v_max is 2, so its controls say 2 and the driven track is shorter
    track = _track(lambda t: (3.0 * t, torch.zeros_like(t)))
    _, u, driven = robot_targets(Unicycle(DT), track)
    assert u[0, 0].max().item() == pytest.approx(2.0)
    assert driven[0, 0, -1].item() == pytest.approx(2.0 * 16 * DT)
    _, u, driven = robot_targets(DoubleIntegrator(DT), track)
    assert torch.linalg.vector_norm(driven.diff(dim=-1), dim=1).max().item() / DT <= 2.0 + 1e-6


def test_the_single_integrator_targets_are_the_windows_themselves():
    track = _track(lambda t: (torch.sin(t), t * t))
    si = SingleIntegrator(DT)
    x0, u, driven = robot_targets(si, track)
    assert driven is track
    torch.testing.assert_close(u, track.diff(dim=-1) / DT)
    assert planar(si, x0) is si


def test_the_position_rollout_starts_from_the_initial_heading():
    x0 = torch.tensor([[0.0, 0.0, math.pi / 2]], dtype=torch.float64)
    u = torch.tensor([[1.0], [0.0]], dtype=torch.float64).expand(1, 2, 10).clone()
    positions = planar(Unicycle(DT), x0).rollout(torch.tensor([[1.0, 2.0]], dtype=torch.float64), u)
    torch.testing.assert_close(positions[0, :, -1], torch.tensor([1.0, 3.0], dtype=torch.float64))  # 1 m north


@pytest.mark.parametrize("dynamics", ["unicycle", "double-integrator"])
def test_a_few_steps_lower_the_loss_and_the_model_is_told_the_initial_state(dynamics, tmp_path):
    config = dataclasses.replace(TINY, robot=RobotConfig(dynamics=dynamics))
    trainer = Trainer(config, load_training_data(config), tmp_path)
    assert trainer.model.goal_mlp[0].in_features == 4  # goal displacement and 2 initial-state features
    before = trainer.validate()["loss"]
    for _ in range(60):
        trainer.train_step()
    trainer.ema.load_state_dict(trainer.model.state_dict())
    assert trainer.validate()["loss"] < 0.8 * before
    model = trainer.model.eval()
    x = torch.randn(2, 2, 16, generator=torch.Generator().manual_seed(0))
    states = torch.cumsum(torch.ones(2, 2, 17), dim=-1) * 0.1
    steps = torch.tensor([5, 5])
    a = model(x, steps, states, torch.tensor([[1.0, 0.0], [1.0, 0.0]]))
    b = model(x, steps, states, torch.tensor([[0.0, 1.0], [0.0, 1.0]]))
    assert (a - b).abs().max().item() > 1e-4
    with pytest.raises(ValueError, match="initial must have shape"):
        model(x, steps, states)


def test_the_robot_config_is_checked():
    for robot, field in ((RobotConfig(dynamics="tank"), "robot.dynamics"), (RobotConfig(v_max=0.0), "robot.v_max"),
                         (RobotConfig(v_min=3.0), "robot.v_min"), (RobotConfig(omega_max=-1.0), "robot.omega_max"),
                         (RobotConfig(a_max=float("inf")), "robot.a_max")):
        with pytest.raises(ConfigError, match=field):
            check_ranges(dataclasses.replace(TINY, robot=robot))
    diffuser = dataclasses.replace(TINY, robot=RobotConfig(dynamics="unicycle"),
                                   model=dataclasses.replace(TINY.model, kind="diffuser"))
    with pytest.raises(ConfigError, match="model.kind"):
        check_ranges(diffuser)


def test_the_robot_limits_reach_the_dynamics():
    unicycle = robot_dynamics(RobotConfig(dynamics="unicycle", v_min=-0.5, v_max=1.2, omega_max=3.0), DT)
    assert (unicycle.v_min, unicycle.v_max, unicycle.omega_max, unicycle.dt) == (-0.5, 1.2, 3.0, DT)
    di = robot_dynamics(RobotConfig(dynamics="double-integrator", v_max=1.5, a_max=2.0), DT)
    assert (di.v_max, di.a_max) == (1.5, 2.0)
    assert build_model(TINY).goal_mlp[0].in_features == 2  # the single integrator: the goal alone
