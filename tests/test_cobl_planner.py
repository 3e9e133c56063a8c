"""Algorithm 1 and the CoBL planner with a tiny model trained for a few steps."""

import dataclasses
import json
import types

import numpy as np
import pytest
import torch

from cobl.config import GuidanceConfig
from cobl.diffusion.forward import ForwardProcess
from cobl.diffusion.samplers import make_sampler
from cobl.diffusion.schedule import make_schedule, temporal_weights
from cobl.diffusion.train import train
from cobl.dynamics import SingleIntegrator
from cobl.errors import ConfigError
from cobl.guidance import Guidance, ObstacleSet
from cobl.planners.cobl import CoBLPlanner, guided_sample
from cobl.planners.registry import make_planner
from cobl.types import Scenario
from test_training import TINY

T = 16


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    folder = tmp_path_factory.mktemp("ckpt")
    train(dataclasses.replace(TINY, train=dataclasses.replace(TINY.train, steps=10)), folder, progress=False)
    return folder


def scenario(goal=(1.6, 0.0), obstacle_y=0.0, name="tiny"):
    obstacle = np.stack([np.linspace(1.6, 0.0, T + 1), np.full(T + 1, obstacle_y)])[None]
    return Scenario(name, np.array([0.5, -0.5]), np.asarray(goal), obstacle, horizon=T, barrier_radius=0.3, collision_radius=0.3)


class Spy(torch.nn.Module):
    """Predicts ε = 0 and records the state conditions it is given."""

    def __init__(self):
        super().__init__()
        self.conditions = []

    def forward(self, u, i, states):
        self.conditions.append(states.clone())
        return torch.zeros_like(u)


@pytest.mark.parametrize("sampler_name", ["ddpm", "ddim"])
def test_algorithm1_pins_start_and_goal_per_sample(sampler_name):
    process = ForwardProcess(make_schedule("cosine", 10), temporal_weights(T, 0.5, 1.0))
    sampler = make_sampler(process, sampler_name, 4)
    start = torch.tensor([[0.0, 0.0], [1.0, 2.0]])
    goal = torch.tensor([[3.0, 0.0], [-1.0, 5.0]])
    obstacles = ObstacleSet.from_arrays(np.full((2, 1, 2, T + 1), 0.5), 0.3, 0.1)
    spy = Spy()
    u = guided_sample(spy, process, sampler, SingleIntegrator(0.1), Guidance(GuidanceConfig(), 0.1), start, goal, obstacles,
                      torch.randn((2, len(sampler.timesteps) + 1, 2, T), generator=torch.Generator().manual_seed(0)))
    assert u.shape == (2, 2, T)
    assert len(spy.conditions) == len(sampler.timesteps)
    # the first denoising step is conditioned on the straight line x^N
    line = start[:, :, None] + (goal - start)[:, :, None] * torch.linspace(0, 1, T + 1)
    torch.testing.assert_close(spy.conditions[0], line)
    for cond in spy.conditions:
        torch.testing.assert_close(cond[:, :, 0], start)
        torch.testing.assert_close(cond[:, :, -1], goal)
    # after the first step the condition is the rollout of the (noisy, guided) controls
    assert not torch.allclose(spy.conditions[1], line)


def test_plans_are_dynamically_consistent_and_seeded(tiny_checkpoint):
    planner = CoBLPlanner(tiny_checkpoint, steps=5, clip_controls=3.0)
    sc = scenario()
    plan = planner.plan(sc, n_samples=4, seed=3)
    assert plan.controls.shape == (4, 2, T) and plan.states.shape == (4, 2, T + 1)
    np.testing.assert_allclose(plan.states[:, :, 0], np.broadcast_to(sc.start, (4, 2)))
    np.testing.assert_allclose(plan.states, SingleIntegrator(0.1).rollout(torch.as_tensor(plan.states[:, :, 0]), torch.as_tensor(plan.controls)).numpy(), atol=1e-12)
    assert np.all(plan.plan_time_s > 0)
    again = planner.plan(sc, n_samples=4, seed=3)
    np.testing.assert_array_equal(plan.controls, again.controls)
    assert not np.array_equal(plan.controls[0], plan.controls[1])


def test_samples_depend_only_on_seed_scenario_and_index(tiny_checkpoint):
    """Sample j of a scenario is the same alone, with more samples, or in a suite."""
    planner = CoBLPlanner(tiny_checkpoint, steps=5, clip_controls=3.0)
    a, b = scenario(name="a"), scenario(goal=(1.0, 1.0), name="b")
    four = planner.plan(a, n_samples=4, seed=3).controls
    eight = planner.plan(a, n_samples=8, seed=3).controls
    np.testing.assert_allclose(eight[:4], four, atol=1e-5)
    in_suite = planner.plan_many([b, a], n_samples=4, seed=3)[1].controls
    np.testing.assert_allclose(in_suite, four, atol=1e-5)
    planner.batch_size = 3  # chunking changes nothing either
    np.testing.assert_allclose(planner.plan_many([b, a], n_samples=4, seed=3)[1].controls, four, atol=1e-5)
    assert not np.allclose(planner.plan(a, n_samples=4, seed=4).controls, four, atol=1e-3)


def test_plan_many_keeps_each_scenario_apart(tiny_checkpoint):
    planner = make_planner("cobl", checkpoint=tiny_checkpoint, steps=5, batch_size=3)
    scenarios = [scenario(goal=(1.6, 0.0)), scenario(goal=(-1.0, 1.0), obstacle_y=5.0, name="b")]
    plans = planner.plan_many(scenarios, n_samples=2, seed=0)
    assert [p.n_samples for p in plans] == [2, 2]
    for sc, p in zip(scenarios, plans):
        np.testing.assert_allclose(p.states[:, :, 0], np.broadcast_to(sc.start, (2, 2)))


def test_goal_coefficient_is_the_same_for_every_scene(tiny_checkpoint):
    planner = CoBLPlanner(tiny_checkpoint, steps=2)
    crowd = dataclasses.replace(scenario(), obstacles=np.repeat(scenario().obstacles, 3, axis=0), known_obstacles=None)
    assert planner._guidance_for(scenario()).config.goal_coef == 0.1
    assert planner._guidance_for(crowd).config.goal_coef == 0.1
    paper_crowd = CoBLPlanner(tiny_checkpoint, steps=2, guidance={"goal_coef": 0.01})
    assert paper_crowd._guidance_for(crowd).config.goal_coef == 0.01
    assert paper_crowd.variant(steps=3)._guidance_for(crowd).config.goal_coef == 0.01


def test_wrong_horizon_is_rejected(tiny_checkpoint):
    planner = CoBLPlanner(tiny_checkpoint, steps=2)
    long = Scenario("long", np.zeros(2), np.ones(2), np.zeros((0, 2, 81)))
    with pytest.raises(ValueError, match="trained for horizon 16"):
        planner.plan(long)


def test_train_and_plan_through_the_cli(tmp_path):
    from cobl.cli import main
    from cobl.config import save_config
    from cobl.scenarios.io import save_scenario

    config = tmp_path / "tiny.yaml"
    save_config(dataclasses.replace(TINY, data=dataclasses.replace(TINY.data, source="eth_ucy")), config)
    ckpt = tmp_path / "ckpt"
    assert main(["train", "--config", str(config), "--data", "synthetic", "--steps", "4", "--out", str(ckpt), "--no-progress"]) == 0
    assert (ckpt / "weights.safetensors").is_file()
    scenario_file = tmp_path / "scene.json"
    save_scenario(scenario(), scenario_file)
    out = tmp_path / "plan"
    rc = main(["plan", "--scenario", str(scenario_file), "--planner", "cobl", "--checkpoint", str(ckpt),
               "--steps", "3", "--samples", "3", "--out", str(out)])
    assert rc == 0

    summary = json.loads((out / "metrics.json").read_text())
    assert summary["planner"] == "cobl" and summary["overall"]["episodes"] == 3
    assert (out / "trajectories.png").stat().st_size > 0
    assert main(["plan", "--scenario", str(scenario_file), "--planner", "cobl", "--checkpoint", str(tmp_path / "none")]) == 2


def test_sampling_benchmarks_through_the_cli(tmp_path, tiny_checkpoint):
    from cobl.cli import main
    from cobl.eval.sampling import speed_statistics, timing

    controls = np.zeros((2, 2, 4))
    controls[:, 0] = [[1, 1, 1, 1], [2, 2, 2, 2]]
    assert speed_statistics(controls) == {"mean": 1.5, "p95": 2.0}
    out = tmp_path / "realism"
    assert main(["benchmark", "--suite", "realism", "--checkpoint", str(tiny_checkpoint), "--steps", "3",
                 "--samples", "6", "--out", str(out)]) == 0
    result = json.loads((out / "results.json").read_text())["planners"]["cobl"]
    assert result["samples"] == 6 and result["training_data"]["mean"] > 0.5
    rows = timing(CoBLPlanner(tiny_checkpoint, steps=3), batch_sizes=(1, 4), repeats=1, scenario=scenario(),
                  settings=(("ddim", 3), ("ddim", 50)))
    assert [(r["sampler"], r["steps"]) for r in rows] == [("ddim", 3), ("ddim", 20)]
    assert all(r["per_plan_s"]["1"] > 0 and r["per_plan_s"]["4"] > 0 for r in rows)
    assert main(["benchmark", "--suite", "timing", "--planners", "vo"]) == 2
    from cobl.eval.sampling import timing_comparison, timing_table

    rows = timing_comparison(CoBLPlanner(tiny_checkpoint, steps=3), batch_sizes=(1, 3), repeats=1, scenario=scenario(),
                             names=("default", "previous-default", "authors-style"))
    assert [(r["name"], r["steps"], r["guidance_iterations"]) for r in rows] == [
        ("default", 3, 3), ("previous-default", 3, 3), ("authors-style", 20, 10)]
    assert rows[1]["speedup_batch1"] == 1.0 and all(r["batch1_s"] > 0 and r["batch3_s"] > 0 for r in rows)
    assert len(timing_table(rows, (1, 3))) == 5
    warm = timing_comparison(CoBLPlanner(tiny_checkpoint, steps=3), batch_sizes=(1, 2), repeats=1, scenario=scenario(),
                             names=("warm-5", "select-4"))
    assert [(r["name"], r["steps"]) for r in warm] == [("warm-5", 2), ("select-4", 3)]
    assert all(r["batch1_s"] > 0 for r in warm)
    walls = timing_comparison(CoBLPlanner(tiny_checkpoint, steps=3), batch_sizes=(1, 2), repeats=1, scenario=scenario(),
                              names=("default", "walls"))
    assert [r["name"] for r in walls] == ["default", "walls"] and walls[1]["batch1_s"] > 0


def test_timing_rows_can_run_on_another_shipped_model(tiny_checkpoint):
    """The timing suite's rows of the previous default run on the shipped model named by
    ``"model"``, loaded once, with the planner's sampler settings."""
    from cobl.eval.sampling import _setting_planner
    from cobl.checkpoints import shipped

    planner = CoBLPlanner(tiny_checkpoint, steps=3, guidance={"iterations": 2})
    others: dict = {}
    a = _setting_planner(planner, {"model": "cobl-1m", "network": "module"}, others)
    b = _setting_planner(planner, {"model": "cobl-1m", "steps": 4}, others)
    own = _setting_planner(planner, {"steps": 4}, others)
    shipped_size = json.loads((shipped("cobl-1m") / "checkpoint.json").read_text())["parameters"]
    assert sum(p.numel() for p in a.model.parameters()) == shipped_size
    assert a.model is b.model and list(others) == ["cobl-1m"] and own.model is planner.model
    assert (a.steps, a.network, a.guidance_config.iterations, b.steps, b.network) == (3, "module", 2, 4, "traced")
    assert a.shipped_checkpoint == "cobl-1m" and planner.shipped_checkpoint is None


def test_network_paths_and_gradient_modes_give_the_same_plans(tiny_checkpoint):
    """network="traced" / "fused" / "module" and gradient="dynamics" (closed form) / "autograd"
    are the same computation: plans agree within float32 rounding."""
    planner = CoBLPlanner(tiny_checkpoint, steps=4)
    s = scenario(obstacle_y=0.1)
    reference = planner.variant(network="module", guidance={"gradient": "autograd"}).plan(s, 3, seed=1).controls
    for network in ("traced", "fused", "module"):
        for gradient in ("dynamics", "autograd"):
            plan = planner.variant(network=network, guidance={"gradient": gradient}).plan(s, 3, seed=1)
            np.testing.assert_allclose(plan.controls, reference, atol=1e-4, rtol=1e-4)
    with pytest.raises(ConfigError):
        planner.variant(network="onnx")


@pytest.mark.parametrize("name, safety, goal", [("cobl", "cbf", "clf"), ("cob", "cbf", "none"), ("dcobl", "dcbf", "dclf"), ("dcol", "dist", "clf")])
def test_reward_ablations_are_presets(tiny_checkpoint, name, safety, goal):
    planner = make_planner(name, checkpoint=tiny_checkpoint, steps=2)
    config = planner._guidance_for(scenario()).config
    assert (planner.name, config.safety, config.goal, config.goal_coef) == (name, safety, goal, 0.1)
    assert planner.plan(scenario(), 2).planner == name


class RecordingGuidance(Guidance):
    """Records the controls the rewards are evaluated on and pushes by a constant."""

    def __init__(self, config):
        super().__init__(config, 0.1)
        self.probes = []

    def gradient(self, rollout, start, u, goal, obstacles):
        self.probes.append(u.clone())
        return torch.ones_like(u)


@pytest.mark.parametrize("evaluate_on", ["sample", "prediction"])
@pytest.mark.parametrize("noise_scaling", ["none", "signal", "uncertainty"])
def test_guidance_is_evaluated_where_configured_and_scaled_by_noise_level(evaluate_on, noise_scaling):
    process = ForwardProcess(make_schedule("cosine", 10), temporal_weights(T, 0.5, 1.0))
    sampler = make_sampler(process, "ddim", 3, eta=0.0)
    guidance = RecordingGuidance(GuidanceConfig(evaluate_on=evaluate_on, noise_scaling=noise_scaling, iterations=2))
    start, goal = torch.zeros(1, 2), torch.tensor([[1.0, 0.0]])
    noise = torch.randn((1, len(sampler.timesteps) + 1, 2, T), generator=torch.Generator().manual_seed(0))
    zero = lambda u, i, s: torch.zeros_like(u)
    guided_sample(zero, process, sampler, SingleIntegrator(0.1), guidance, start, goal, None, noise)
    # replay the first (unguided) step to know u^i and the predicted clean controls at step 1
    u_N = process.v.float() * noise[:, 0]
    first = sampler.step(torch.zeros_like(u_N), 0, u_N, noise=noise[:, 1])
    i = sampler.timesteps[1]
    ab = float(process.schedule.alpha_bar[i])
    scale = {"none": 1.0, "signal": ab**0.5, "uncertainty": (ab * (1 - ab)) ** 0.5}[noise_scaling]
    expected = first.prev if evaluate_on == "sample" else first.pred_x0
    torch.testing.assert_close(guidance.probes[0], expected)
    # the second iteration sees the first push: scale·g on the sample, which moves the clean
    # estimate by scale·g/√ᾱ_i (u^i = √ᾱ_i·u^0 + noise)
    step = scale if evaluate_on == "sample" else scale / ab**0.5
    torch.testing.assert_close(guidance.probes[1], expected + step)
    assert len(guidance.probes) == 2 * (len(sampler.timesteps) - 1)


def test_final_guidance_pushes_the_returned_plan():
    process = ForwardProcess(make_schedule("cosine", 10), temporal_weights(T, 0.5, 1.0))
    sampler = make_sampler(process, "ddim", 3, eta=0.0)
    start, goal = torch.zeros(1, 2), torch.tensor([[1.0, 0.0]])
    noise = torch.randn((1, len(sampler.timesteps) + 1, 2, T), generator=torch.Generator().manual_seed(0))
    zero = lambda u, i, s: torch.zeros_like(u)
    plain = RecordingGuidance(GuidanceConfig(noise_scaling="none", iterations=1))
    final = RecordingGuidance(GuidanceConfig(noise_scaling="none", iterations=1, final_guidance=True))
    u_plain = guided_sample(zero, process, sampler, SingleIntegrator(0.1), plain, start, goal, None, noise)
    u_final = guided_sample(zero, process, sampler, SingleIntegrator(0.1), final, start, goal, None, noise)
    assert len(final.probes) == len(plain.probes) + 1
    torch.testing.assert_close(final.probes[-1], u_plain)  # the last push is evaluated on the plan itself
    # RecordingGuidance pushes g = 1 everywhere; after the last step the plan is clean: pushed by g
    torch.testing.assert_close(u_final, u_plain + 1.0)


def test_guidance_overrides_from_the_command_line(tiny_checkpoint):
    import argparse

    from cobl.options import parse_guidance, planner_options

    assert parse_guidance(["alpha=2.5", "gradient=direct", "mask=false", "iterations=2"]) == {
        "alpha": 2.5, "gradient": "direct", "mask": False, "iterations": 2}
    with pytest.raises(ValueError, match="KEY=VALUE"):
        parse_guidance(["alhpa=2"])
    with pytest.raises(ValueError, match="expected a float"):
        parse_guidance(["alpha=fast"])
    args = argparse.Namespace(checkpoint=tiny_checkpoint, sampler=None, steps=2, guidance=["gradient=direct"])
    dcol = make_planner("dcol", **planner_options(["dcol"], args)["dcol"])
    config = dcol._guidance_for(scenario()).config
    assert (config.safety, config.gradient, config.goal_coef) == ("dist", "direct", 0.1)


def test_shipped_checkpoint_lookup():
    from cobl.checkpoints import shipped

    folder = shipped("cobl")
    assert (folder / "weights.safetensors").is_file() and (folder / "config.yaml").is_file()
    with pytest.raises(FileNotFoundError, match=r"no shipped checkpoint 'nope' \(available: .*cobl.*configs/nope.yaml"):
        shipped("nope")


def test_warm_start_noises_the_previous_plan_and_runs_only_the_last_steps():
    """With ε̂ = 0, DDIM η = 0 and no guidance, each step maps u to √ᾱ_prev·u/√ᾱ_i, so the plan
    is the first visited sample over √ᾱ there: warm + √((1−ᾱ)/ᾱ)·v⊙z0, after warm_steps calls."""
    process = ForwardProcess(make_schedule("cosine", 10), temporal_weights(T, 0.5, 1.0))
    sampler = make_sampler(process, "ddim", 5, eta=0.0)
    start, goal = torch.zeros(2, 2), torch.tensor([[1.0, 0.0], [0.0, 2.0]])
    warm = torch.randn(2, 2, T, generator=torch.Generator().manual_seed(1))
    noise = torch.randn((2, 6, 2, T), generator=torch.Generator().manual_seed(2))
    spy = Spy()
    u = guided_sample(spy, process, sampler, SingleIntegrator(0.1), None, start, goal, None, noise, warm=warm, warm_steps=2)
    assert len(spy.conditions) == 2
    ab = float(process.schedule.alpha_bar[sampler.timesteps[3]])
    expected = warm + ((1 - ab) / ab) ** 0.5 * process.v.float() * noise[:, 0]
    torch.testing.assert_close(u, expected, atol=1e-5, rtol=1e-5)
    # the first warm step is conditioned on the rollout of the noised plan, pinned to start and goal
    rolled = SingleIntegrator(0.1).rollout(start, ab**0.5 * warm + (1 - ab) ** 0.5 * process.v.float() * noise[:, 0])
    torch.testing.assert_close(spy.conditions[0][:, :, 1:-1], rolled[:, :, 1:-1], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(spy.conditions[0][:, :, -1], goal)
    with pytest.raises(ConfigError, match="warm-start steps"):
        guided_sample(spy, process, sampler, SingleIntegrator(0.1), None, start, goal, None, noise, warm=warm, warm_steps=5)


def test_planner_warm_start_uses_the_previous_plan_only_when_enabled(tiny_checkpoint):
    sc = scenario()
    cold = CoBLPlanner(tiny_checkpoint, steps=5)
    previous = cold.plan(sc, n_samples=1, seed=0)
    again = cold.plan(sc, n_samples=2, seed=1, previous_plan=previous)  # warm_start 0: ignored
    np.testing.assert_array_equal(again.controls, cold.plan(sc, n_samples=2, seed=1).controls)
    warm = cold.variant(warm_start=2)
    assert warm.warm_start == 2 and cold.warm_start == 0
    started = warm.plan(sc, n_samples=2, seed=1, previous_plan=previous)
    assert started.controls.shape == (2, 2, T) and np.all(np.isfinite(started.controls))
    assert not np.allclose(started.controls, again.controls)
    np.testing.assert_array_equal(started.controls, warm.plan(sc, n_samples=2, seed=1, previous_plan=previous).controls)
    # a non-finite previous plan (a failed replan) falls back to a cold start
    broken = dataclasses.replace(previous, controls=np.full_like(previous.controls, np.nan))
    np.testing.assert_array_equal(warm.plan(sc, 2, 1, previous_plan=broken).controls, again.controls)
    with pytest.raises(ValueError, match="previous_plan controls"):
        warm.plan(sc, 1, 0, previous_plan=types.SimpleNamespace(controls=np.zeros((1, 2, T + 1))))
    for bad in (5, -1, 1.5, True):
        with pytest.raises(ConfigError, match="warm_start"):
            cold.variant(warm_start=bad)


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_cuda_planning_draws_the_cpu_noise(tiny_checkpoint, precision):
    """Noise is drawn on the CPU, so a CUDA plan is the CPU plan up to rounding (fp32), and an
    autocast plan is finite and consistent with its own rollout."""
    if precision == "bf16" and not torch.cuda.is_bf16_supported():
        pytest.skip("this GPU has no bf16")
    sc = scenario()
    cuda = CoBLPlanner(tiny_checkpoint, steps=5, device="cuda", precision=precision).plan(sc, 4, seed=2)
    assert np.all(np.isfinite(cuda.controls))
    if precision == "fp32":
        cpu = CoBLPlanner(tiny_checkpoint, steps=5).plan(sc, 4, seed=2)
        np.testing.assert_allclose(cuda.controls, cpu.controls, atol=5e-2)


def test_device_and_precision_are_checked(tiny_checkpoint):
    with pytest.raises(ConfigError, match="--precision bf16 applies on CUDA only"):
        CoBLPlanner(tiny_checkpoint, precision="bf16", device="cpu")
    with pytest.raises(ConfigError, match="expected one of fp32, bf16, fp16"):
        CoBLPlanner(tiny_checkpoint, precision="fp8")
    with pytest.raises(ConfigError, match="expected 'auto', 'cpu' or 'cuda"):
        CoBLPlanner(tiny_checkpoint, device="tpu")
    assert CoBLPlanner(tiny_checkpoint, device="auto").device.type == ("cuda" if torch.cuda.is_available() else "cpu")


def test_candidates_return_the_chosen_draw_of_each_sample(tiny_checkpoint):
    """With K candidates, sample j is the chosen one of the plain planner's draws jK … jK+K−1."""
    from cobl.planners.selection import select_sample

    sc = scenario()
    plain = CoBLPlanner(tiny_checkpoint, steps=5)
    draws = plain.plan(sc, n_samples=6, seed=4)
    chosen = plain.variant(candidates=3).plan(sc, n_samples=2, seed=4)
    assert chosen.n_samples == 2
    for j in range(2):
        k = 3 * j + select_sample(draws.controls[3 * j:3 * j + 3], draws.states[3 * j:3 * j + 3], sc)
        np.testing.assert_allclose(chosen.controls[j], draws.controls[k], atol=1e-5)
    with pytest.raises(ConfigError, match="candidates must be a positive integer"):
        plain.variant(candidates=0)
    assert make_planner("cobl-select", checkpoint=tiny_checkpoint).candidates == 4


def test_extrapolated_scenarios_choose_among_more_draws(tiny_checkpoint):
    """``extrapolated_candidates`` applies where the obstacles are extrapolated (``known_index``
    before the horizon), ``candidates`` elsewhere; both kinds planned in one call give what they
    give planned alone."""
    import dataclasses

    from cobl.planners.selection import select_sample
    from cobl.scenarios.knowledge import with_knowledge

    full = scenario()
    init = dataclasses.replace(with_knowledge(full, "init"), name="init-copy")
    plain = CoBLPlanner(tiny_checkpoint, steps=5)
    planner = plain.variant(candidates=2, extrapolated_candidates=3)
    assert (planner.candidates_for(full), planner.candidates_for(init)) == (2, 3)
    draws = plain.plan(init, n_samples=6, seed=4)
    both = planner.plan_many([full, init], n_samples=2, seed=4)
    for j in range(2):
        k = 3 * j + select_sample(draws.controls[3 * j:3 * j + 3], draws.states[3 * j:3 * j + 3], init)
        np.testing.assert_allclose(both[1].controls[j], draws.controls[k], atol=1e-5)
    np.testing.assert_allclose(both[0].controls, planner.plan(full, n_samples=2, seed=4).controls, atol=1e-5)
    with pytest.raises(ConfigError, match="extrapolated_candidates must be a positive integer"):
        plain.variant(extrapolated_candidates=0)
    select = make_planner("cobl-select", checkpoint=tiny_checkpoint)
    assert (select.candidates, select.extrapolated_candidates, select.candidate_radius_growths) == (4, 16, (0.0, 0.05))


def test_candidates_cycle_through_the_radius_growths(tiny_checkpoint):
    """With growths (0, 0.5) m/s candidate 0 of each sample is the plain draw and candidate 1 the
    draw of the same noise guided with the barrier widening at 0.5 m/s; the chosen one of the
    pair is returned. The growths add to the guidance's own. Under full knowledge nothing is
    extrapolated, so nothing widens."""
    import dataclasses

    from cobl.planners.selection import select_sample
    from cobl.scenarios.knowledge import with_knowledge

    init = dataclasses.replace(with_knowledge(scenario(), "init"), name="init-copy")
    plain = CoBLPlanner(tiny_checkpoint, steps=5)
    widening = plain.variant(guidance={"radius_growth": 0.5})
    hedged = plain.variant(candidates=2, candidate_radius_growths=(0.0, 0.5))
    a, b = plain.plan(init, n_samples=4, seed=3), widening.plan(init, n_samples=4, seed=3)
    assert not np.allclose(a.controls, b.controls, atol=1e-3)  # the growth changes the plans
    chosen = hedged.plan(init, n_samples=2, seed=3)
    for j in range(2):
        pair = np.stack([a.controls[2 * j], b.controls[2 * j + 1]])
        states = np.stack([a.states[2 * j], b.states[2 * j + 1]])
        np.testing.assert_allclose(chosen.controls[j], pair[select_sample(pair, states, init)], atol=1e-5)
    added = plain.variant(guidance={"radius_growth": 0.25}, candidate_radius_growths=(0.25,))  # 0.25 + 0.25
    np.testing.assert_allclose(added.plan(init, n_samples=4, seed=3).controls, b.controls, atol=1e-5)
    full = scenario()
    np.testing.assert_allclose(hedged.plan(full, n_samples=2, seed=3).controls,
                               plain.variant(candidates=2).plan(full, n_samples=2, seed=3).controls, atol=1e-5)
    for bad in ((-0.1,), (float("nan"),), 0.1, ("fast",)):
        with pytest.raises(ConfigError, match="candidate_radius_growths"):
            plain.variant(candidate_radius_growths=bad)
