"""Whole episodes: determinism for a seed, the ORCA robot policy, recorded scenes."""

import numpy as np
import pytest

from cobl.sim import SimConfig, make_controller, make_scenes, run_episode
from cobl.sim.metrics import approach_backtrack, summarize


def _same(a, b):
    np.testing.assert_array_equal(a.robot, b.robot)
    np.testing.assert_array_equal(a.people, b.people)
    assert a.outcome == b.outcome


@pytest.mark.parametrize("planner, humans", [("vo", "orca"), ("orca", "sf"), ("cbf-qp", "orca")])
def test_the_same_seed_gives_the_same_episode(planner, humans):
    scene = make_scenes("circle", 1, seed=3, people=4)[0]
    config = SimConfig(position_noise=0.05, timeout_s=3.0)
    a = run_episode(scene, make_controller(planner), humans, config, seed=3, index=0)
    b = run_episode(scene, make_controller(planner), humans, config, seed=3, index=0)
    _same(a, b)
    c = run_episode(scene, make_controller(planner), humans, config, seed=4, index=0)  # other noise
    assert not np.array_equal(a.robot, c.robot)


def test_cobl_is_deterministic_for_a_seed():
    scene = make_scenes("circle", 1, seed=0, people=2)[0]
    config = SimConfig(timeout_s=1.2)
    a = run_episode(scene, make_controller("cobl", {"steps": 5}), "orca", config, seed=0)
    b = run_episode(scene, make_controller("cobl", {"steps": 5}), "orca", config, seed=0)
    _same(a, b)
    assert a.replan_ticks.tolist() == [0, 4, 8]


def test_orca_robot_and_planners_reach_the_goal_without_oscillating():
    scene = make_scenes("circle", 1, seed=0, people=0)[0]
    for name in ("orca", "vo", "straight"):
        ep = run_episode(scene, make_controller(name), "orca", SimConfig())
        assert ep.outcome == "success", name
        assert approach_backtrack(ep) == pytest.approx(0.0, abs=1e-9)
        # cruising at the preferred 1 m/s, not slowing toward the goal: 8 m in about 8 s
        assert ep.duration_s <= 8.5, (name, ep.duration_s)


def test_goal_mode_goal_crawls_as_8_s_plans_to_the_goal_do():
    # replanning an 8 s plan that ends at the goal every 0.4 s closes 5 % of the distance per
    # replan: d(t) ≈ 8 m · exp(−t / 8 s), still ≈ 0.66 m away at the 20 s timeout
    scene = make_scenes("circle", 1, seed=0, people=0)[0]
    goal = run_episode(scene, make_controller("straight"), "orca", SimConfig(goal_mode="goal"))
    assert goal.outcome == "timeout"
    assert 0.5 < np.linalg.norm(goal.robot[:, -1] - goal.goal) < 0.8


def test_the_full_predictor_needs_replay_people():
    from cobl.errors import ConfigError

    scene = make_scenes("circle", 1, seed=0, people=1)[0]
    with pytest.raises(ConfigError):
        run_episode(scene, make_controller("straight"), "orca", SimConfig(predictor="full", timeout_s=0.5))


@pytest.mark.data
def test_replay_episode_with_the_oracle(data_dir):
    scene = make_scenes("replay", 1, seed=0, data_dir=data_dir)[0]
    ep = run_episode(scene, make_controller("cbf-qp"), "replay", SimConfig(predictor="full", timeout_s=3.0), seed=0)
    assert ep.outcome in ("success", "collision", "timeout")
    assert ep.people.shape[0] == scene.tracks.shape[0]
    r = summarize([ep])
    assert r["episodes"] == 1
