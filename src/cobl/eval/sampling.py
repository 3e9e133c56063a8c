"""Sampling-quality and sampling-speed benchmarks of a diffusion planner.

* :func:`realism` — do *unguided* samples move like the people the model was trained on?
  Start/goal pairs are taken from real 8 s windows of the held-out scene(s) (never trained
  on); the planner samples with guidance off and no obstacles; the mean and 95th-percentile
  speed of the samples are compared with the training windows'.
* :func:`timing` — wall time per plan at batch 1 and per plan at a large batch, for DDPM and
  DDIM with several step counts, with the single-agent metrics of each setting so that a
  faster setting is never reported without its quality.
* :func:`timing_comparison` — the ``--suite timing`` table: the default path, the previous
  default path and an authors'-style reference (and the sampler sweep), measured in one run,
  interleaved, with speed-ups and quality.
"""

from __future__ import annotations

import dataclasses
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
from cobl.planners.cobl import DEFAULT_CHECKPOINT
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



# The shipped model the timing suite's previous-default and authors-style rows run on when the
# planner samples the default model: the 1.07 M-parameter model that was the default before.
PREVIOUS_CHECKPOINT = "cobl-1m"


# (name, what it is, options) of --suite timing: planner.variant options, and "model": the
# shipped checkpoint to run them on instead of the planner's own
def _comparison_settings(planner) -> list[tuple[str, str, dict]]:
    if not hasattr(planner, "guidance_config"):  # an unguided diffusion planner (Diffuser)
        n = planner.process.schedule.n_steps
        return [(f"{s}-{min(k or n, n)}", f"{s}, {min(k or n, n)} steps", {"sampler": s, "steps": min(k or n, n)})
                for s, k in TIMING_SETTINGS]
    g = planner.guidance_config
    n = planner.process.schedule.n_steps
    on_default = planner.shipped_checkpoint == DEFAULT_CHECKPOINT
    old = {"model": PREVIOUS_CHECKPOINT} if on_default else {}
    previous = {**old, "network": "module", "guidance": dataclasses.replace(g, gradient="autograd")}
    rows = [("default", "the default: DDIM 20, closed-form guidance gradient, traced fused network", {})]
    if on_default:
        rows.append((f"{PREVIOUS_CHECKPOINT}-model", f"the shipped {PREVIOUS_CHECKPOINT!r} model (the default before "
                     f"{DEFAULT_CHECKPOINT!r}) on the default path", dict(old)))
    return rows + [
        ("previous-default", "the previous default: DDIM 20, autograd guidance gradient, network module"
         + (f", the {PREVIOUS_CHECKPOINT!r} model" if on_default else ""), previous),
        ("authors-style", "reference: DDIM 50, 10 guidance iterations, previous path",
         {**previous, "steps": min(50, n), "guidance": dataclasses.replace(g, gradient="autograd", iterations=10)}),
        ("ddpm-100", "default path, DDPM (all steps)", {"sampler": "ddpm"}),
        ("ddim-50", "default path, DDIM 50", {"steps": min(50, n)}),
        ("ddim-10", "default path, DDIM 10", {"steps": 10}),
        ("warm-5", "a replan warm-started from the previous plan: the last 5 of the default's steps",
         {"warm_start": min(5, len(planner.sampler.timesteps) - 1)}),
        ("select-4", "cobl-select: the default drawing 4 candidates per returned plan", {"candidates": 4}),
        ("walls", "the default with two walls 3 m to either side of the scene (static geometry)", {WALLS: True}),
    ]


WALLS = "walls"  # a setting option: plan the scene with TIMING_WALLS as its static geometry
TIMING_WALLS = (((-2.0, 3.0), (12.0, 3.0)), ((-2.0, -3.0), (12.0, -3.0)))  # m, beside the single-agent scene


def _setting_scenario(scenario: Scenario, options: dict) -> Scenario:
    """``scenario``, with the walls :data:`TIMING_WALLS` where the setting asks for them."""
    if not options.get(WALLS):
        return scenario
    from cobl.geometry import StaticGeometry

    return dataclasses.replace(scenario, static=StaticGeometry.build(walls=np.asarray(TIMING_WALLS)))


def _setting_planner(planner, options: dict, others: dict):
    """``planner.variant(**options)``, on the shipped checkpoint ``options["model"]`` if given
    (loaded once into ``others`` with ``planner``'s sampler and guidance)."""
    options = dict(options)
    model = options.pop("model", None)
    if model is not None:
        if model not in others:
            others[model] = type(planner)(
                shipped_checkpoint=model, sampler=planner.sampler_name, steps=planner.steps, eta=planner.eta,
                clip_controls=planner.clip_controls, guidance=planner.guidance_config, batch_size=planner.batch_size,
                device=str(planner.device), precision=planner.precision, name=planner.name)
        planner = others[model]
    return planner.variant(name=planner.name, **options)


def timing_comparison(planner, batch_sizes: tuple[int, int] = (1, 200), repeats: int = 10, seed: int = 0,
                      scenario: Scenario | None = None, names: tuple[str, ...] | None = None,
                      large_repeats: int = 3, progress: bool | None = None) -> list[dict]:
    """Rows ``{"name", "description", "sampler", "parameters", "steps", "batch1_s", "batch200_s",
    "collision_rate", "invalid_rate", "goal_error", "smoothness", "speedup_batch1",
    "speedup_batch200"}`` (the batch keys follow ``batch_sizes``; speed-ups relative to
    ``previous-default`` where present, else to the first row).

    Every setting is warmed up once at each batch size; then batch 1 is timed ``repeats``
    rounds, each round timing one plan of every setting in turn (so load changes hit all
    settings alike), and the median is reported; the large batch likewise in
    ``large_repeats`` rounds (same seed: the same plans each round). Quality (single-agent
    metrics) is taken from the large batch. ``names``
    keeps only those settings (default: all). Warm-started settings are given, as their
    ``previous_plan``, one plan of the default setting for the same scenario (a replan that
    refines the previous plan; in the closed loop it is shifted by the ticks executed since).
    """
    scenario = scenario or single_agent_scenario()
    small, large = batch_sizes
    settings = [s for s in _comparison_settings(planner) if names is None or s[0] in names]
    others: dict = {}
    variants = [(name, text, _setting_planner(planner, {k: v for k, v in options.items() if k != WALLS}, others))
                for name, text, options in settings]
    scenes = {name: _setting_scenario(scenario, options) for name, _, options in settings}
    times: dict[str, list[float]] = {name: [] for name, _, _ in variants}
    plans = {}
    previous = planner.plan(scenario, 1, seed)
    extra = {name: ({"previous_plan": previous} if getattr(v, "warm_start", 0) else {}) for name, _, v in variants}
    with progress_bar(total=len(variants) * (1 + repeats + large_repeats), desc=f"{planner.name} timing", unit="run", leave=False,
                      progress=progress) as bar:
        for name, _, v in variants:
            v.plan(scenes[name], small, seed, **extra[name])  # warm-up (and the traced network's first call)
            v.plan(scenes[name], large, seed, **extra[name])
            bar.update(1)
        for r in range(repeats):
            for name, _, v in variants:
                t0 = time.perf_counter()
                v.plan(scenes[name], small, seed + r, **extra[name])
                times[name].append((time.perf_counter() - t0) / small)
                bar.update(1)
        large_times = {name: [] for name, _, _ in variants}
        for r in range(large_repeats):
            for name, _, v in variants:
                t0 = time.perf_counter()
                plans[name] = v.plan(scenes[name], large, seed, **extra[name])
                large_times[name].append((time.perf_counter() - t0) / large)
                bar.update(1)
    rows = []
    for name, text, v in variants:
        metrics = aggregate(episode_metrics(plans[name], scenes[name]))
        rows.append({"name": name, "description": text, "sampler": v.sampler_name,
                     "parameters": sum(p.numel() for p in v.model.parameters()),
                     "steps": getattr(v, "warm_start", 0) or len(v.sampler.timesteps),  # steps run
                     "guidance_iterations": getattr(getattr(v, "guidance_config", None), "iterations", None),
                     f"batch{small}_s": float(np.median(times[name])), f"batch{large}_s": float(np.median(large_times[name])),
                     **{k: metrics[k] for k in ("collision_rate", "invalid_rate", "goal_error", "smoothness")}})
    base = next((r for r in rows if r["name"] == "previous-default"), rows[0])
    for r in rows:
        for b in (small, large):
            r[f"speedup_batch{b}"] = base[f"batch{b}_s"] / r[f"batch{b}_s"]
    return rows


def timing_table(rows: list[dict], batch_sizes: tuple[int, int] = (1, 200)) -> list[str]:
    """Markdown lines of :func:`timing_comparison`'s rows (ms per plan, speed-up vs the previous default)."""
    from cobl.eval.report import ours_cell

    small, large = batch_sizes
    lines = [f"| Setting | Parameters (M) | Sampler | Steps | Guidance iterations | ms/plan, batch {small} | × vs previous | "
             f"ms/plan, batch {large} | × vs previous | Collision (%) | Invalid (%) | Goal error (m) | Smoothness |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        cells = [ours_cell(r, k) for k in ("collision_rate", "invalid_rate", "goal_error", "smoothness")]
        it = "–" if r["guidance_iterations"] is None else str(r["guidance_iterations"])
        lines.append(f"| {r['name']} | {r['parameters'] / 1e6:.2f} | {r['sampler']} | {r['steps']} | {it} | {1e3 * r[f'batch{small}_s']:.1f} | "
                     f"{r[f'speedup_batch{small}']:.2f} | {1e3 * r[f'batch{large}_s']:.2f} | {r[f'speedup_batch{large}']:.2f} | "
                     + " | ".join(cells) + " |")
    return lines
