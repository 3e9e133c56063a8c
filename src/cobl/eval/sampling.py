"""Sampling-quality and sampling-speed benchmarks of a diffusion planner.

* :func:`realism` — do *unguided* samples move like the people the model was trained on?
  Start/goal pairs are taken from real 8 s windows of the held-out scene(s) (never trained
  on); the planner samples with guidance off and no obstacles; the mean and 95th-percentile
  speed of the samples are compared with the training windows'.
* :func:`timing` — wall time per plan at batch 1 and per plan at a large batch, for DDPM and
  DDIM with several step counts, with the single-agent metrics of each setting so that a
  faster setting is never reported without its quality.
"""

from __future__ import annotations

import time

import numpy as np

from cobl.config import GuidanceConfig
from cobl.data.cache import cached_windows
from cobl.data.paths import KNOWN_FILES, DataNotFoundError, resolve_data_dir
from cobl.data.synthetic import synthetic_states
from cobl.diffusion.train import load_training_data
from cobl.eval.benchmark import progress_bar
from cobl.eval.metrics import aggregate, episode_metrics
from cobl.planners.base import plan_many_with_progress
from cobl.scenarios.single_agent import single_agent_scenario
from cobl.types import Scenario

TIMING_SETTINGS: tuple[tuple[str, int | None], ...] = (("ddpm", None), ("ddim", 50), ("ddim", 20), ("ddim", 10))


def speed_statistics(controls: np.ndarray) -> dict[str, float]:
    """Mean and 95th percentile of ``‖u_t‖`` over all controls ``[N, 2, T]`` m/s."""
    speed = np.linalg.norm(np.asarray(controls), axis=1).ravel()
    return {"mean": float(speed.mean()), "p95": float(np.percentile(speed, 95))}


def _evaluation_windows(planner, data_dir, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(training windows, evaluation windows) ``[N, 2, T+1]`` m for the planner's model."""
    config = planner.train_config
    d = config.data
    if d.source == "synthetic":
        train = load_training_data(config).train
        held_out = synthetic_states(n, d.horizon, d.dt, seed=seed + 1)
        return train, held_out
    folder = resolve_data_dir(data_dir)
    train = load_training_data(config, folder).train
    files = tuple(f for f in d.holdout if f in KNOWN_FILES and (folder / f).is_file())
    if not files:
        raise DataNotFoundError(f"none of the model's held-out files {list(d.holdout)} is in {folder}")
    held_out = cached_windows(folder, files, d.horizon, d.stride, d.dt, d.interpolation)[0]
    rng = np.random.default_rng(seed)
    return train, held_out[rng.choice(len(held_out), size=min(n, len(held_out)), replace=False)]


def realism(planner, data_dir=None, n: int = 500, seed: int = 0, progress: bool | None = None) -> dict:
    """Speed statistics of unguided samples vs the training data (see the module docstring).
    Invalid samples (NaN / inf) are counted (``invalid``) and left out of the statistics."""
    train, evaluation = _evaluation_windows(planner, data_dir, n, seed)
    d = planner.train_config.data
    scenarios = [
        Scenario(f"window/{k}", np.zeros(2), w[:, -1], np.zeros((0, 2, d.horizon + 1)), dt=d.dt, horizon=d.horizon)
        for k, w in enumerate(evaluation)
    ]
    unguided = planner.variant(guidance=GuidanceConfig(safety="none", goal="none"))
    with progress_bar(total=len(scenarios), desc=f"{planner.name} unguided", unit="plan", leave=False, progress=progress) as bar:
        plans = plan_many_with_progress(unguided, scenarios, 1, seed, bar.update)
    controls = np.concatenate([p.controls for p in plans])
    states = np.concatenate([p.states for p in plans])
    valid = np.isfinite(controls).all(axis=(1, 2)) & np.isfinite(states).all(axis=(1, 2))
    goals = np.stack([s.goal for s in scenarios])
    goal_error = np.linalg.norm(states[valid, :, -1] - goals[valid], axis=1)
    controls = controls[valid]
    data = speed_statistics(np.diff(train, axis=-1) / d.dt)
    held = speed_statistics(np.diff(evaluation, axis=-1) / d.dt)
    samples = speed_statistics(controls) if len(controls) else {"mean": float("nan"), "p95": float("nan")}
    return {
        "samples": len(scenarios),
        "invalid": int((~valid).sum()),
        "training_data": data,
        "held_out_data": held,
        "unguided_samples": samples,
        "ratio_to_training": {k: samples[k] / data[k] for k in samples},
        "unguided_goal_error": {"mean": float(goal_error.mean()) if goal_error.size else None,
                                "std": float(goal_error.std()) if goal_error.size else None},
    }


def timing(planner, batch_sizes: tuple[int, ...] = (1, 200), repeats: int = 10, seed: int = 0,
           settings: tuple[tuple[str, int | None], ...] = TIMING_SETTINGS, scenario: Scenario | None = None,
           progress: bool | None = None) -> list[dict]:
    """Per-plan wall time for every ``(sampler, steps)`` of ``settings`` and batch size.

    Batch 1 is timed ``repeats`` times (after one warm-up call) and the median reported; large
    batches once. Quality (single-agent metrics) is taken from the largest batch. DDIM step
    counts above the model's N are clamped to N. Quality includes ``invalid_rate`` (% of
    NaN / inf samples, counted as collisions).
    """
    scenario = scenario or single_agent_scenario()
    n_train = planner.process.schedule.n_steps
    rows = []
    unique = list(dict.fromkeys((s, min(k or n_train, n_train)) for s, k in settings))
    for sampler, steps in progress_bar(unique, desc=f"{planner.name} timing", unit="setting", leave=False, progress=progress):
        variant = planner.variant(sampler=sampler, steps=steps)
        row = {"sampler": sampler, "steps": len(variant.sampler.timesteps), "per_plan_s": {}}
        for batch in batch_sizes:
            runs = repeats if batch == 1 else 1
            variant.plan(scenario, batch, seed)  # warm-up
            times = []
            for r in range(runs):
                t0 = time.perf_counter()
                plan = variant.plan(scenario, batch, seed + r)
                times.append((time.perf_counter() - t0) / batch)
            row["per_plan_s"][str(batch)] = float(np.median(times))
        metrics = aggregate(episode_metrics(plan, scenario))
        row["quality"] = {k: metrics[k] for k in ("collision_rate", "invalid_rate", "goal_error", "smoothness")}
        rows.append(row)
    return rows

