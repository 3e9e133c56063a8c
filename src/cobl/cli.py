"""The ``cobl`` command line.

Subcommands (each an ``_add_X_parser(sub)`` / ``_run_X(args)`` pair, listed in
:data:`SUBCOMMANDS`):

* ``demo`` — the single-agent scene with :data:`DEMO_PLANNERS`; prints the table, writes
  results, plans and a figure (``out/demo`` by default).
* ``plan --scenario NAME|FILE --planner NAME`` — plan one scenario (a suite name, a scenario
  name such as ``ucy/goal3``, or a scenario JSON file) and write plans, metrics and a figure.
* ``benchmark --suite single-agent|ucy|knowledge|human --planners a,b,c`` — Table I / II rows.
* ``train --config FILE`` — train a diffusion model (checkpoints every N steps, ``--resume``).
* ``reproduce`` — the paper's Table I / Table II and Figs. 3–4 in one run.
* ``data check`` — validate the ETH/UCY files of the data folder.

User errors (bad arguments, invalid scenario files, missing or malformed data) print one
``cobl: error: ...`` line on stderr and return 2, without a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Callable

import numpy as np

from cobl import __version__
from cobl.data.paths import DataNotFoundError
from cobl.planners.registry import DIFFUSION_PLANNERS
from cobl.sim import command as simulate_command

# Planners the demo runs when --planners is not given.
DEMO_PLANNERS: tuple[str, ...] = ("straight", "cbf-qp", "vo", "cobl")
# Benchmarks of a diffusion planner's sampling rather than of a scenario suite.
SAMPLING_SUITES: tuple[str, ...] = ("timing", "realism")
DEFAULT_OUT = Path("out")


def _planner_list(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise argparse.ArgumentTypeError("needs at least one planner name")
    from cobl.planners.registry import PLANNERS

    unknown = [n for n in names if n not in PLANNERS]
    if unknown:
        raise argparse.ArgumentTypeError(f"unknown planner(s) {', '.join(unknown)}; known: {', '.join(sorted(PLANNERS))}")
    return names


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def _add_planner_options(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("diffusion planners (" + ", ".join(DIFFUSION_PLANNERS) + ")")
    g.add_argument("--checkpoint", type=Path, default=None, help="checkpoint folder (default: the shipped model)")
    g.add_argument("--sampler", choices=("ddim", "ddpm"), default=None, help="reverse process (default: ddim)")
    g.add_argument("--steps", type=_positive_int, default=None, help="DDIM steps (default: the planner's)")
    g.add_argument("--eta", type=float, default=None, help="DDIM stochasticity (default 1: fresh noise each step)")
    g.add_argument("--guidance", action="append", default=[], metavar="KEY=VALUE",
                   help="override a guidance setting (cobl.config.GuidanceConfig), e.g. --guidance gradient=direct; repeatable")


def _guidance_overrides(items: list[str]) -> dict:
    """``["alpha=3", "gradient=direct"]`` -> typed GuidanceConfig fields."""
    import dataclasses

    from cobl.config import GuidanceConfig

    fields = {f.name: type(f.default) for f in dataclasses.fields(GuidanceConfig)}
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or key not in fields:
            raise ValueError(f"--guidance {item!r}: expected KEY=VALUE with KEY one of {', '.join(fields)}")
        kind = fields[key]
        if kind is bool:
            if value.lower() not in ("true", "false", "1", "0"):
                raise ValueError(f"--guidance {key}: expected true or false, got {value!r}")
            out[key] = value.lower() in ("true", "1")
        else:
            try:
                out[key] = kind(value)
            except ValueError:
                raise ValueError(f"--guidance {key}: expected a {kind.__name__}, got {value!r}") from None
    return out


def _make_planners(names: list[str], args) -> list:
    """Planner objects for ``names``; the diffusion ones get --checkpoint/--sampler/--steps/--guidance."""
    from cobl.planners.registry import PLANNERS, make_planner

    options = {k: getattr(args, k, None) for k in ("checkpoint", "sampler", "steps", "eta")}
    options = {k: v for k, v in options.items() if v is not None}
    overrides = _guidance_overrides(getattr(args, "guidance", []) or [])
    planners = []
    for n in names:
        if n not in DIFFUSION_PLANNERS:
            planners.append(make_planner(n))
            continue
        extra = dict(options)
        if overrides:
            extra["guidance"] = {**PLANNERS[n][2].get("guidance", {}), **overrides}
        planners.append(make_planner(n, **extra))
    return planners


def _add_data_dir(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--data-dir", default=None,
        help="folder with the raw ETH/UCY files (default: $COBL_DATA_DIR, else the user cache)",
    )


# ---------------------------------------------------------------------------- demo
def _add_demo_parser(sub) -> None:
    p = sub.add_parser("demo", help="single-agent scene with the baseline planners (no data needed)")
    p.add_argument("--planners", type=_planner_list, default=list(DEMO_PLANNERS),
                   help=f"comma-separated planner names (default: {','.join(DEMO_PLANNERS)})")
    p.add_argument("--episodes", type=_positive_int, default=None, help="samples per stochastic planner")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=DEFAULT_OUT / "demo", help="output folder (default: out/demo)")
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")
    _add_planner_options(p)


def _run_demo(args) -> int:
    from cobl.eval.benchmark import run_benchmark, save_benchmark, table_markdown
    from cobl.scenarios import get_suite

    suite = "single-agent"
    result = run_benchmark(suite, get_suite(suite), _make_planners(args.planners, args), episodes=args.episodes, seed=args.seed,
                           progress=not args.no_progress)
    paths = save_benchmark(result, args.out)
    print(table_markdown(result))
    print(f"wrote {', '.join(str(p) for p in paths.values())}")
    return 0


# ---------------------------------------------------------------------------- plan
def _add_plan_parser(sub) -> None:
    p = sub.add_parser("plan", help="plan one scenario (a name or a JSON file)")
    p.add_argument("--scenario", required=True, help="single-agent | ucy | ucy/goalK | human/pedN | FILE.json")
    p.add_argument("--planner", required=True, help="registry name (straight, cbf-qp, vo, ...)")
    p.add_argument("--samples", type=_positive_int, default=1, help="samples per scenario (default 1)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--knowledge", default="full", help="knowledge level of the obstacles (full, 4s, 2s, init)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT / "plan", help="output folder (default: out/plan)")
    _add_data_dir(p)
    _add_planner_options(p)


def _run_plan(args) -> int:
    from cobl.eval.metrics import aggregate, concat_metrics, episode_metrics
    from cobl.scenarios import resolve_scenarios
    from cobl.scenarios.knowledge import with_knowledge
    from cobl.viz import plot_trajectories, save_figure

    (planner,) = _make_planners([args.planner], args)
    scenarios = resolve_scenarios(args.scenario, args.data_dir)
    if args.knowledge != "full":
        scenarios = [with_knowledge(s, args.knowledge) for s in scenarios]
    plans = planner.plan_many(scenarios, args.samples, args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    per_scenario = {}
    metrics = []
    arrays = {}
    for i, (scenario, plan) in enumerate(zip(scenarios, plans)):
        m = episode_metrics(plan, scenario)
        metrics.append(m)
        per_scenario[scenario.name] = aggregate(m)
        arrays[f"{i}/controls"], arrays[f"{i}/states"] = plan.controls, plan.states
        arrays[f"{i}/obstacles"], arrays[f"{i}/goal"] = scenario.obstacles, scenario.goal
        arrays[f"{i}/start"] = scenario.start
        c = per_scenario[scenario.name]
        print(f"{scenario.name}: {plan.n_samples} sample(s), collision {c['collision_rate']:.1f}%, "
              f"goal error {c['goal_error']['mean']:.3f} m, smoothness {c['smoothness']['mean']:.3f} m/s")
    summary = {
        "planner": planner.name,
        "scenario": args.scenario,
        "seed": args.seed,
        "samples": args.samples,
        "scenarios": per_scenario,
        "overall": aggregate(concat_metrics(metrics)),
    }
    (args.out / "metrics.json").write_text(json.dumps(summary, indent=2) + "\n")
    np.savez_compressed(args.out / "plan.npz", **arrays)
    save_figure(plot_trajectories({planner.name: plans[0]}, scenarios[0], title=scenarios[0].name),
                args.out / "trajectories.png")
    print(f"wrote {args.out / 'metrics.json'}, {args.out / 'plan.npz'}, {args.out / 'trajectories.png'}")
    return 0


# ---------------------------------------------------------------------------- benchmark
def _add_benchmark_parser(sub) -> None:
    from cobl.scenarios import SUITES

    p = sub.add_parser("benchmark", help="planners x a suite -> Table I / II rows; sampling speed and realism")
    p.add_argument("--suite", required=True, choices=SUITES + SAMPLING_SUITES,
                   help="a scenario suite, or 'timing' / 'realism' for a diffusion planner's sampling")
    p.add_argument("--planners", type=_planner_list, default=None,
                   help="comma-separated planner names (default: cobl for timing/realism)")
    p.add_argument("--samples", type=_positive_int, default=500, help="realism: start/goal pairs sampled (default 500)")
    p.add_argument("--episodes", type=_positive_int, default=None,
                   help="samples per scenario for stochastic planners (default: 50 single-agent, 25 ucy/knowledge, 1 human)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None, help="output folder (default: out/benchmark/SUITE)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")
    _add_data_dir(p)
    _add_planner_options(p)


def _run_benchmark(args) -> int:
    from cobl.eval.benchmark import (
        knowledge_table_markdown, run_benchmark, save_benchmark, save_knowledge_benchmark, table_markdown,
    )
    from cobl.scenarios import get_suite, knowledge_suite

    out = args.out if args.out is not None else DEFAULT_OUT / "benchmark" / args.suite
    progress = not args.no_progress
    if args.suite in SAMPLING_SUITES:
        return _sampling_benchmark(args, out)
    if args.planners is None:
        raise ValueError("--planners is required for scenario suites")
    planners = _make_planners(args.planners, args)
    if args.suite == "knowledge":
        results = {
            level: run_benchmark("knowledge", scenarios, planners, args.episodes, args.seed, progress)
            for level, scenarios in knowledge_suite(args.data_dir).items()
        }
        paths = save_knowledge_benchmark(results, out, figures=not args.no_figures)
        print(knowledge_table_markdown(results))
    else:
        result = run_benchmark(args.suite, get_suite(args.suite, args.data_dir), planners,
                               args.episodes, args.seed, progress)
        paths = save_benchmark(result, out, figures=not args.no_figures)
        print(table_markdown(result))
    print(f"wrote {out} ({', '.join(p.name for p in paths.values())})")
    return 0


def _sampling_benchmark(args, out: Path) -> int:
    """``--suite timing|realism`` for each diffusion planner; writes results.json and table.md."""
    from cobl.eval.benchmark import hardware_string
    from cobl.eval.sampling import realism, timing

    names = args.planners or ["cobl"]
    wrong = [n for n in names if n not in DIFFUSION_PLANNERS]
    if wrong:
        raise ValueError(f"--suite {args.suite} needs diffusion planners ({', '.join(DIFFUSION_PLANNERS)}), got {', '.join(wrong)}")
    import torch

    results, lines = {}, []
    for planner in _make_planners(names, args):
        if args.suite == "timing":
            rows = timing(planner, seed=args.seed)
            results[planner.name] = rows
            lines += [f"### {planner.name}", "", "| Sampler | Steps | s/plan, batch 1 | s/plan, batch 200 | Collision (%) | Goal error (m) | Smoothness |",
                      "|---|---|---|---|---|---|---|"]
            for r in rows:
                q = r["quality"]
                lines.append(f"| {r['sampler']} | {r['steps']} | {r['per_plan_s']['1']:.4f} | {r['per_plan_s']['200']:.4f} | "
                             f"{q['collision_rate']:.1f} | {q['goal_error']['mean']:.2f} ± {q['goal_error']['std']:.2f} | "
                             f"{q['smoothness']['mean']:.2f} ± {q['smoothness']['std']:.2f} |")
        else:
            r = realism(planner, args.data_dir, n=args.samples, seed=args.seed)
            results[planner.name] = r
            lines += [f"### {planner.name} ({r['samples']} unguided samples)", "", "| Speed (m/s) | Training data | Held-out data | Unguided samples | Ratio |",
                      "|---|---|---|---|---|"]
            for k in ("mean", "p95"):
                lines.append(f"| {k} | {r['training_data'][k]:.3f} | {r['held_out_data'][k]:.3f} | "
                             f"{r['unguided_samples'][k]:.3f} | {r['ratio_to_training'][k]:.3f} |")
            g = r["unguided_goal_error"]
            lines.append(f"\nUnguided goal error: {g['mean']:.2f} ± {g['std']:.2f} m.")
        lines.append("")
    out.mkdir(parents=True, exist_ok=True)
    payload = {"suite": args.suite, "seed": args.seed, "hardware": hardware_string(), "torch_threads": torch.get_num_threads(), "planners": results}
    (out / "results.json").write_text(json.dumps(payload, indent=2) + "\n")
    table = "\n".join(lines)
    (out / "table.md").write_text(table + "\n")
    print(table)
    print(f"wrote {out} (results.json, table.md)")
    return 0


# ---------------------------------------------------------------------------- train
def _add_train_parser(sub) -> None:
    p = sub.add_parser("train", help="train a diffusion model from a config file")
    p.add_argument("--config", type=Path, required=True, help="YAML or JSON training config (see configs/)")
    p.add_argument("--out", type=Path, default=None,
                   help="new or empty checkpoint folder (default: runs/CONFIG-NAME); a folder holding a run needs --resume")
    p.add_argument("--resume", action="store_true",
                   help="continue the run saved in --out up to train.steps (the config may differ from the saved one "
                        "only in train.steps/device/num_threads); a run already at that step trains nothing and "
                        "reports its saved losses")
    p.add_argument("--data", choices=("eth_ucy", "synthetic"), default=None,
                   help="override the config's data.source (synthetic needs no data files)")
    p.add_argument("--steps", type=_positive_int, default=None, help="override train.steps")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar (always hidden when stderr is not a terminal)")
    _add_data_dir(p)


def _run_train(args) -> int:
    import dataclasses

    from cobl.config import load_config
    from cobl.diffusion.train import train

    config = load_config(args.config)
    if args.data is not None:
        config = dataclasses.replace(config, data=dataclasses.replace(config.data, source=args.data))
    if args.steps is not None:
        config = dataclasses.replace(config, train=dataclasses.replace(config.train, steps=args.steps))
    out = args.out if args.out is not None else Path("runs") / args.config.stem
    result = train(config, out, data_dir=args.data_dir, resume=args.resume, progress=not args.no_progress)
    print(f"step {result['step']}: train loss {result['train']['loss']:.4f}, val loss {result['val']['loss']:.4f}")
    print(f"wrote {out}" if result["steps_run"] else f"nothing to train: {out} is already at step {result['step']}")
    return 0


# ---------------------------------------------------------------------------- reproduce
def _add_reproduce_parser(sub) -> None:
    p = sub.add_parser("reproduce", help="the paper's Table I and Table II and Figs. 3-4, beside the paper")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT / "reproduce", help="output folder (default: out/reproduce)")
    p.add_argument("--quick", action="store_true", help="reduced episode counts (for tests)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")
    _add_data_dir(p)


def _run_reproduce(args) -> int:
    from cobl.eval.reproduce import reproduce

    result = reproduce(args.out, args.data_dir, quick=args.quick, seed=args.seed, progress=not args.no_progress)
    for name in ("table1.md", "table2.md"):
        print((args.out / name).read_text())
    print(f"wrote {args.out} in {result['wall_time_s']:.0f} s (table1.md, table2.md, results.json, fig3.png, fig4.png)")
    return 0


# ---------------------------------------------------------------------------- data
def _add_data_parser(sub) -> None:
    p = sub.add_parser("data", help="ETH/UCY data utilities")
    data_sub = p.add_subparsers(dest="data_command", metavar="{check}", required=True)
    check = data_sub.add_parser("check", help="validate every recognised ETH/UCY file in the data folder")
    _add_data_dir(check)


def _run_data(args) -> int:
    if args.data_command == "check":
        return _data_check(args.data_dir)
    raise ValueError(f"unknown data command {args.data_command!r}")


def _data_check(data_dir) -> int:
    """Per-file report; 1 when a file is malformed (``file:line: problem``, an empty file
    included) or unreadable, 2 (via DataNotFoundError) when none exist."""
    from cobl.data.eth_ucy import DataFormatError, load_scene, scene_velocities
    from cobl.data.paths import KNOWN_FILES, DataUnreadableError, resolve_data_dir
    from cobl.data.windows import make_windows

    folder = resolve_data_dir(data_dir)
    print(f"data folder: {folder}")
    bad = 0
    print(f"{'file':<20} {'pedestrians':>11} {'tracks':>7} {'windows':>8} {'speed m/s':>10}")
    for name in KNOWN_FILES:
        path = folder / name
        if not path.is_file():
            print(f"{name:<20} {'(absent)':>11}")
            continue
        try:
            scene = load_scene(path)
        except (DataFormatError, DataUnreadableError) as err:
            bad += 1
            print(f"{name:<20} {'MALFORMED' if isinstance(err, DataFormatError) else 'UNREADABLE'}")
            print(f"error: {err}", file=sys.stderr)
            continue
        speeds = np.linalg.norm(scene_velocities(scene), axis=1)
        mean_speed = float(np.nanmean(speeds)) if np.isfinite(speeds).any() else float("nan")
        windows = len(make_windows(scene, horizon=80, stride=5))
        pedestrians = len(np.unique(scene.ped_ids))
        print(f"{name:<20} {pedestrians:>11} {scene.num_rows:>7} {windows:>8} {mean_speed:>10.2f}")
    if bad:
        print(f"{bad} malformed or unreadable file(s)", file=sys.stderr)
        return 1
    print("all present files are valid")
    return 0


# ---------------------------------------------------------------------------- main
# (add_parser, run) per subcommand.
SUBCOMMANDS: dict[str, tuple[Callable, Callable]] = {
    "demo": (_add_demo_parser, _run_demo),
    "plan": (_add_plan_parser, _run_plan),
    "benchmark": (_add_benchmark_parser, _run_benchmark),
    "train": (_add_train_parser, _run_train),
    "reproduce": (_add_reproduce_parser, _run_reproduce),
    "data": (_add_data_parser, _run_data),
    "simulate": (simulate_command.add_parser, simulate_command.run),
}

# ScenarioFormatError, DataFormatError and CheckpointError are ValueErrors.
USER_ERRORS = (ValueError, DataNotFoundError, FileNotFoundError)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cobl", description="CoBL-Diffusion: safe robot navigation among moving people.",
    )
    parser.add_argument("--version", action="version", version=f"cobl {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="{" + ",".join(SUBCOMMANDS) + "}", required=True)
    for add_parser, _ in SUBCOMMANDS.values():
        add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exit_:  # --help, --version, usage errors (argparse prints them)
        return int(exit_.code or 0) if not isinstance(exit_.code, str) else 2
    _, run = SUBCOMMANDS[args.command]
    try:
        return int(run(args) or 0)
    except USER_ERRORS as err:
        print(f"cobl: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
