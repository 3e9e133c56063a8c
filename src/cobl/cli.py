"""The ``cobl`` command line.

Subcommands (each an ``_add_X_parser(sub)`` / ``_run_X(args)`` pair, listed in
:data:`SUBCOMMANDS`):

* ``demo`` — the single-agent scene with :data:`DEMO_PLANNERS`; prints the table, writes
  results, plans and a figure (``out/demo`` by default).
* ``plan --scenario NAME|FILE --planner NAME`` — plan one scenario (a suite name, a scenario
  name such as ``ucy/goal3``, or a scenario JSON file) and write plans, metrics and a figure.
* ``benchmark --suite SUITE --planners a,b,c`` — Table I / II rows (suites:
  :data:`cobl.scenarios.SUITE_REGISTRY`); ``--suite timing|realism`` for sampling.
* ``train --config FILE`` — train a diffusion model (checkpoints every N steps, ``--resume``).
* ``reproduce`` — the paper's Table I / Table II and Figs. 3–4 in one run.
* ``data check`` — validate the ETH/UCY files of the data folder.

Exit status: 0 done; 2 a user error (a :class:`~cobl.errors.CoblError`: bad arguments,
invalid scenario or data files, a checkpoint that does not fit, an output folder that cannot
be written), printed as one ``cobl: error: ...`` line without a traceback; 130 interrupted
(Ctrl-C), printed as ``cobl: interrupted``; 1 anything else, which is a bug in cobl and keeps
its traceback (``data check`` also returns 1 for a malformed data file). Output folders are
checked before any work starts and written atomically (:mod:`cobl.output`), so an error
or an interruption leaves no partial output. Global options, before or after the subcommand:
``-q/--quiet`` hides the progress bars; ``-v/--verbose`` shows diagnostics (``-vv`` debug).
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from pathlib import Path
from typing import Callable

import numpy as np

from cobl import __version__
from cobl.allocator import keep_freed_memory
from cobl.argtypes import add_device_options, positive_int as _positive_int, seed as _seed
from cobl.errors import CoblError, ConfigError, OptionError
from cobl.options import add_planner_options, planner_options
from cobl.planners.registry import DIFFUSION_PLANNERS, GUIDED_PLANNERS, MAIN_MODEL_PLANNERS
from cobl.sim import command as simulate_command

# Planners the demo runs when --planners is not given.
DEMO_PLANNERS: tuple[str, ...] = ("straight", "cbf-qp", "vo", "cobl")
# Benchmarks of a diffusion planner's sampling rather than of a scenario suite.
SAMPLING_SUITES: tuple[str, ...] = ("timing", "realism")
DEFAULT_OUT = Path("out")


class _Parser(argparse.ArgumentParser):
    """argparse with usage errors in the one-line format of every other user error."""

    def error(self, message: str):
        self.exit(2, f"cobl: error: {message} (see {self.prog} --help)\n")


def _planner_list(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise argparse.ArgumentTypeError("needs at least one planner name")
    from cobl.planners.registry import PLANNERS

    unknown = [n for n in names if n not in PLANNERS]
    if unknown:
        raise argparse.ArgumentTypeError(f"unknown planner(s) {', '.join(unknown)}; known: {', '.join(sorted(PLANNERS))}")
    if len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(f"planner names must be unique, got {text!r}")
    return names


def _planner_name(text: str) -> str:
    names = _planner_list(text)
    if len(names) != 1:
        raise argparse.ArgumentTypeError(f"expected one planner name, got {text!r}")
    return names[0]


def _seed_list(text: str) -> list[int]:
    items = [t.strip() for t in text.split(",") if t.strip()]
    try:
        seeds = [_seed(t) for t in items]
    except argparse.ArgumentTypeError:
        seeds = []
    if not seeds or len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"expected distinct integers in [0, 2**32) separated by commas, got {text!r}")
    return seeds


def _add_seed_options(parser: argparse.ArgumentParser, several: bool = False) -> None:
    """``--seed S`` (and, with ``several``, ``--seeds A,B,C``, mutually exclusive)."""
    group = parser.add_mutually_exclusive_group() if several else parser
    group.add_argument("--seed", type=_seed, default=0, help="random seed, 0 <= S < 2**32 (default 0)")
    if several:
        group.add_argument("--seeds", type=_seed_list, default=None, metavar="A,B,C",
                           help="run the stochastic planners once per seed and report mean ± std across seeds")


def _seeds(args) -> list[int]:
    return getattr(args, "seeds", None) or [args.seed]


def _progress(args) -> bool | None:
    """Progress bars: off under -q/--quiet or --no-progress, else only on a terminal."""
    return False if getattr(args, "quiet", False) or getattr(args, "no_progress", False) else None


def _add_data_dir(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--data-dir", default=None,
        help="folder with the raw ETH/UCY files (default: $COBL_DATA_DIR, else the user cache)",
    )


def _wrote(out: Path) -> str:
    from cobl.output import MARKER

    names = sorted(p.name + ("/" if p.is_dir() else "") for p in out.iterdir() if p.name != MARKER)
    return f"wrote {out} ({', '.join(names)})"


# ---------------------------------------------------------------------------- demo
def _add_demo_parser(sub) -> None:
    p = sub.add_parser("demo", help="single-agent scene with the baseline planners (no data needed)")
    p.add_argument("--planners", type=_planner_list, default=None,
                   help=f"comma-separated planner names (default: those of {','.join(DEMO_PLANNERS)} that plan for the "
                        "robot)")
    p.add_argument("--episodes", type=_positive_int, default=None, help="samples per stochastic planner")
    _add_seed_options(p)
    p.add_argument("--out", type=Path, default=DEFAULT_OUT / "demo", help="output folder (default: out/demo)")
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")
    _add_robot_option(p)
    add_planner_options(p)


def _run_demo(args) -> int:
    from cobl.eval.benchmark import run_benchmark, save_benchmark
    from cobl.output import staged_output
    from cobl.planners.registry import make_planner
    from cobl.scenarios import get_suite

    suite = "single-agent"
    names = list(DEMO_PLANNERS) if args.planners is None else args.planners
    options = planner_options(names, args)
    with staged_output(args.out, "demo") as tmp:
        planners = [make_planner(n, **options[n]) for n in names]
        if args.planners is None and args.robot is not None:
            planners = [p for p in planners if args.robot in p.robots]
        result = run_benchmark(suite, with_robot(get_suite(suite), args.robot), planners, episodes=args.episodes, seed=args.seed,
                               progress=_progress(args))
        save_benchmark(result, tmp)
    print((args.out / "table.md").read_text())
    print(_wrote(args.out))
    return 0


# ---------------------------------------------------------------------------- plan
def _add_plan_parser(sub) -> None:
    from cobl.scenarios.knowledge import LEVELS

    p = sub.add_parser("plan", help="plan one scenario (a name or a JSON file)")
    p.add_argument("--scenario", required=True, help="single-agent | ucy | ucy/goalK | human/pedN | FILE.json")
    p.add_argument("--planner", required=True, type=_planner_name, metavar="NAME",
                   help="registry name (straight, cbf-qp, vo, ...)")
    p.add_argument("--samples", type=_positive_int, default=1, help="samples per scenario (default 1)")
    _add_seed_options(p)
    p.add_argument("--knowledge", choices=LEVELS, default="full", help="knowledge level of the obstacles (default full)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT / "plan", help="output folder (default: out/plan)")
    _add_robot_option(p)
    _add_data_dir(p)
    add_planner_options(p)


def _run_plan(args) -> int:
    """Writes ``metrics.json`` (per scenario and overall), ``plans.npz``
    (:func:`cobl.eval.benchmark.write_plans`) and ``trajectories.png``."""
    from cobl.eval.benchmark import BenchmarkResult, run_planner, write_plans
    from cobl.eval.metrics import aggregate
    from cobl.output import staged_output, write_json
    from cobl.planners.registry import make_planner
    from cobl.scenarios import resolve_scenarios
    from cobl.scenarios.knowledge import with_knowledge
    from cobl.viz import plot_trajectories, save_figure

    name = args.planner
    options = planner_options([name], args)
    with staged_output(args.out, "plan") as tmp:
        scenarios = with_robot(resolve_scenarios(args.scenario, args.data_dir), args.robot)
        if args.knowledge != "full":
            scenarios = [with_knowledge(s, args.knowledge) for s in scenarios]
        planner = make_planner(name, **options[name])
        run = run_planner(planner, scenarios, args.samples, args.seed, _progress(args))
        per_scenario = {}
        for scenario, plan, metrics in zip(scenarios, run.plans, run.split_metrics()):
            c = per_scenario[scenario.name] = aggregate(metrics)
            goal, smooth = c["goal_error"]["mean"], c["smoothness"]["mean"]
            print(f"{scenario.name}: {plan.n_samples} sample(s), collision {c['collision_rate']:.1f}%"
                  + (f", {c['invalid']} invalid" if c["invalid"] else "")
                  + ("" if goal is None else f", goal error {goal:.3f} m, smoothness {smooth:.3f} m/s"))
        write_json(tmp / "metrics.json", {
            "planner": planner.name,
            "scenario": args.scenario,
            "knowledge": args.knowledge,
            "seed": args.seed,
            "samples": args.samples,
            "scenarios": per_scenario,
            "overall": {**run.aggregate, **run.counts},
        })
        write_plans(tmp / "plans.npz", BenchmarkResult(args.scenario, args.seed, scenarios, {planner.name: run}))
        save_figure(plot_trajectories({planner.name: run.plans[0]}, scenarios[0], collided=run.collided()[:1],
                                      title=scenarios[0].name), tmp / "trajectories.png")
    print(_wrote(args.out))
    return 0


# ---------------------------------------------------------------------------- benchmark
def _suite_help() -> str:
    from cobl.scenarios import SUITE_REGISTRY

    suites = "; ".join(f"{name}: {spec.description}{' (ETH/UCY data)' if spec.needs_data else ''}"
                       for name, spec in SUITE_REGISTRY.items())
    return f"a scenario suite ({suites}), or 'timing' / 'realism' for a diffusion planner's sampling"


def _add_benchmark_parser(sub) -> None:
    from cobl.scenarios import SUITE_REGISTRY

    p = sub.add_parser("benchmark", help="planners x a suite -> Table I / II rows; sampling speed and realism")
    p.add_argument("--suite", required=True, choices=tuple(SUITE_REGISTRY) + SAMPLING_SUITES, help=_suite_help())
    p.add_argument("--planners", type=_planner_list, default=None,
                   help="comma-separated planner names (default: cobl for timing/realism)")
    p.add_argument("--samples", type=_positive_int, default=500, help="realism: start/goal pairs sampled (default 500)")
    p.add_argument("--episodes", type=_positive_int, default=None,
                   help="samples per scenario for stochastic planners (default: the suite's, e.g. 50 single-agent, 25 ucy/knowledge, 1 human)")
    _add_seed_options(p, several=True)
    p.add_argument("--out", type=Path, default=None, help="output folder (default: out/benchmark/SUITE)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")
    _add_robot_option(p)
    _add_data_dir(p)
    add_planner_options(p)


def _add_robot_option(p) -> None:
    from cobl.types import ROBOT_DYNAMICS

    p.add_argument("--robot", choices=ROBOT_DYNAMICS, default=None,
                   help="the robot's dynamics in every scenario (default: each scenario's own, a single integrator "
                        "unless its file says otherwise); the CoBL planners sample that robot's shipped model")


def with_robot(scenarios, robot: str | None):
    """``scenarios`` with their robots' dynamics set to ``robot`` (``None``: as they are);
    :class:`ConfigError` for a scenario whose file names another robot."""
    import dataclasses

    if robot is None:
        return list(scenarios)
    out = []
    for s in scenarios:
        if s.robot.dynamics not in ("single-integrator", robot):
            raise ConfigError(f"--robot {robot}: scenario {s.name!r} has a {s.robot.dynamics} robot of its own")
        out.append(dataclasses.replace(s, robot=dataclasses.replace(s.robot, dynamics=robot)))
    return out


def _run_benchmark(args) -> int:
    from cobl.eval.benchmark import (
        run_benchmark, run_benchmark_seeds, save_benchmark, save_knowledge_benchmark, save_seed_runs,
    )
    from cobl.output import staged_output
    from cobl.planners.registry import make_planner
    from cobl.scenarios import SUITE_REGISTRY, get_suite, knowledge_suite

    out = args.out if args.out is not None else DEFAULT_OUT / "benchmark" / args.suite
    if args.suite in SAMPLING_SUITES:
        return _sampling_benchmark(args, out)
    if args.planners is None:
        raise ConfigError("--planners is required for scenario suites")
    options = planner_options(args.planners, args)
    seeds, progress, figures = _seeds(args), _progress(args), not args.no_figures
    with staged_output(out, "benchmark") as tmp:
        if SUITE_REGISTRY[args.suite].by_knowledge_level:
            levels = {level: with_robot(s, args.robot) for level, s in knowledge_suite(args.data_dir, args.suite).items()}
        else:
            scenarios = with_robot(get_suite(args.suite, args.data_dir), args.robot)
        planners = [make_planner(n, **options[n]) for n in args.planners]
        if SUITE_REGISTRY[args.suite].by_knowledge_level:
            runs = {level: run_benchmark_seeds(args.suite, s, planners, args.episodes, seeds, progress) for level, s in levels.items()}
            if len(seeds) == 1:
                save_knowledge_benchmark({level: r[seeds[0]] for level, r in runs.items()}, tmp, figures=figures)
            else:
                save_seed_runs({seed: {level: r[seed] for level, r in runs.items()} for seed in seeds}, tmp, figures=figures)
        elif len(seeds) == 1:
            save_benchmark(run_benchmark(args.suite, scenarios, planners, args.episodes, seeds[0], progress), tmp, figures=figures)
        else:
            save_seed_runs(run_benchmark_seeds(args.suite, scenarios, planners, args.episodes, seeds, progress), tmp, figures=figures)
    print((out / "table.md").read_text())
    print(_wrote(out))
    return 0


def _sampling_benchmark(args, out: Path) -> int:
    """``--suite timing|realism`` for each diffusion planner; writes results.json and table.md."""
    from cobl.eval.benchmark import hardware_string
    from cobl.output import staged_output, write_json, write_text
    from cobl.eval.report import ours_cell
    from cobl.eval.sampling import realism, timing_comparison, timing_table
    from cobl.planners.registry import make_planner

    names = args.planners or ["cobl"]
    allowed = DIFFUSION_PLANNERS if args.suite == "timing" else GUIDED_PLANNERS
    wrong = [n for n in names if n not in allowed]
    if wrong:
        kind = "diffusion" if args.suite == "timing" else "guided diffusion"
        raise ConfigError(f"--suite {args.suite} needs {kind} planners ({', '.join(allowed)}); got {', '.join(wrong)}")
    if args.seeds:
        raise ConfigError(f"--seeds applies to scenario suites; --suite {args.suite} takes one --seed")
    options = planner_options(names, args)
    progress = _progress(args)
    import torch

    with staged_output(out, "benchmark") as tmp:
        results, lines, all_rows = {}, [], []
        for name in names:
            planner = make_planner(name, **options[name])
            if args.suite == "timing":
                rows = timing_comparison(planner, seed=args.seed, progress=progress)
                results[planner.name] = rows
                all_rows += [{"planner": planner.name, **r} for r in rows]
                lines += [f"### {planner.name}", ""] + timing_table(rows)
            else:
                r = realism(planner, args.data_dir, n=args.samples, seed=args.seed, progress=progress)
                results[planner.name] = r
                lines += [f"### {planner.name} ({r['samples']} unguided samples, {r['invalid']} invalid)", "",
                          "| Speed (m/s) | Training data | Held-out data | Unguided samples | Ratio |", "|---|---|---|---|---|"]
                for k in ("mean", "p95"):
                    lines.append(f"| {k} | {r['training_data'][k]:.3f} | {r['held_out_data'][k]:.3f} | "
                                 f"{r['unguided_samples'][k]:.3f} | {r['ratio_to_training'][k]:.3f} |")
                lines.append(f"\nUnguided goal error: {ours_cell(r, 'unguided_goal_error')} m.")
            lines.append("")
        payload = {"suite": args.suite, "seed": args.seed, "hardware": hardware_string(),
                   "torch_threads": torch.get_num_threads(), "planners": results}
        if args.suite == "timing":
            load = os.getloadavg()
            payload.update(rows=all_rows, load_average=[round(x, 2) for x in load])
            lines.append(f"Load average at the end (1, 5, 15 min): {load[0]:.2f}, {load[1]:.2f}, {load[2]:.2f}; "
                         f"{os.cpu_count()} CPUs. Speed-ups (×) are relative to previous-default, measured in the same run.")
        write_json(tmp / "results.json", payload)
        write_text(tmp / "table.md", "\n".join(lines) + "\n")
    print((out / "table.md").read_text())
    print(_wrote(out))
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
    p.add_argument("--device", choices=("auto", "cpu", "cuda"), default=None,
                   help="override train.device (auto: CUDA when present; under torchrun each process takes cuda:LOCAL_RANK)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar (always hidden when stderr is not a terminal)")
    _add_data_dir(p)


def _run_train(args) -> int:
    import dataclasses

    from cobl.config import load_config
    from cobl.diffusion.distributed import is_main_process
    from cobl.diffusion.train import train

    config = load_config(args.config)
    if args.data is not None:
        config = dataclasses.replace(config, data=dataclasses.replace(config.data, source=args.data))
    overrides = {k: v for k, v in (("steps", args.steps), ("device", args.device)) if v is not None}
    if overrides:
        config = dataclasses.replace(config, train=dataclasses.replace(config.train, **overrides))
    out = args.out if args.out is not None else Path("runs") / args.config.stem
    result = train(config, out, data_dir=args.data_dir, resume=args.resume, progress=not args.no_progress)
    if not is_main_process():  # under torchrun rank 0 reports
        return 0
    print(f"step {result['step']}: train loss {result['train']['loss']:.4f}, val loss {result['val']['loss']:.4f}")
    print(f"wrote {out}" if result["steps_run"] else f"nothing to train: {out} is already at step {result['step']}")
    return 0


# ---------------------------------------------------------------------------- reproduce
def _add_reproduce_parser(sub) -> None:
    p = sub.add_parser("reproduce", help="the paper's Table I and Table II and Figs. 3-4, beside the paper")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT / "reproduce", help="output folder (default: out/reproduce)")
    p.add_argument("--quick", action="store_true", help="reduced episode counts (for tests)")
    _add_seed_options(p, several=True)
    p.add_argument("--planners", type=_planner_list, default=None,
                   help="only these rows (default: every planner of the paper's tables)")
    p.add_argument("--checkpoint", type=Path, default=None,
                   help=f"checkpoint folder replacing the shipped CoBL model for {', '.join(MAIN_MODEL_PLANNERS)} "
                   "(CoBL- and Diffuser keep their own)")
    add_device_options(p.add_argument_group("diffusion planners"))
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")
    _add_data_dir(p)


def _run_reproduce(args) -> int:
    from cobl.eval.reproduce import reproduce

    if args.checkpoint is not None and args.planners is not None and not set(args.planners) & set(MAIN_MODEL_PLANNERS):
        raise ConfigError(f"--checkpoint applies to {', '.join(MAIN_MODEL_PLANNERS)} in reproduce; got {', '.join(args.planners)}")
    result = reproduce(args.out, args.data_dir, quick=args.quick, seeds=_seeds(args), progress=_progress(args),
                       planners=args.planners, checkpoint=args.checkpoint,
                       device=args.device or "cpu", precision=args.precision or "fp32")
    for name in ("table1.md", "table2.md"):
        print((args.out / name).read_text())
    resumed = f"; reused {', '.join(result['resumed'])} from an earlier run" if result["resumed"] else ""
    print(f"{_wrote(args.out)} in {result['wall_time_s']:.0f} s{resumed}")
    return 0


# ---------------------------------------------------------------------------- data
def _add_data_parser(sub) -> None:
    p = sub.add_parser("data", help="ETH/UCY data utilities")
    data_sub = p.add_subparsers(dest="data_command", metavar="{check,fit-deviations,fit-predictor}", required=True)
    check = data_sub.add_parser("check", help="validate every recognised ETH/UCY file in the data folder")
    _add_data_dir(check)
    fit = data_sub.add_parser(
        "fit-deviations",
        help="fit how pedestrians depart from constant velocity (the model the planners score "
             "partial-knowledge plans with; shipped in cobl/checkpoints/deviations)")
    _add_data_dir(fit)
    fit.add_argument("--out", required=True, help="output folder (deviations.json, deviations.npz, held-out/FILE-STEM/)")
    fit.add_argument("--calibrate", action="store_true",
                     help="also check, leaving each training file out in turn, how well the model predicts "
                          "which simple paths through the crowd-dev scenes collide (calibration.md, .json)")
    fit.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    predictor = data_sub.add_parser(
        "fit-predictor",
        help="fit the linear pedestrian-motion model of simulate --predictor linear on the training files and "
             "score it against constant velocity on the held-out file (shipped in cobl/checkpoints/predictor)")
    _add_data_dir(predictor)
    predictor.add_argument("--out", required=True, help="output folder (linear_motion.npz, linear_motion.json, evaluation.md)")


def _run_data(args) -> int:
    if args.data_command == "check":
        return _data_check(args.data_dir)
    if args.data_command == "fit-deviations":
        return _fit_deviations(args.data_dir, args.out, args.calibrate, _progress(args))
    if args.data_command == "fit-predictor":
        from cobl.data.prediction import fit_linear_motion, report_markdown
        from cobl.output import staged_output

        with staged_output(args.out, "data fit-predictor") as staging:
            model, report = fit_linear_motion(args.data_dir)
            model.save(staging)
            (staging / "evaluation.md").write_text(report_markdown(report), encoding="utf-8")
        print(report_markdown(report), end="")
        print(_wrote(Path(args.out)))
        return 0
    raise ConfigError(f"unknown data command {args.data_command!r}")


def _fit_deviations(data_dir, out, calibrate: bool = False, progress: bool | None = None) -> int:
    """Fit, print the bands, optionally calibrate; everything lands in ``out`` at once (a
    staged folder renamed into place, like every other command's output)."""
    from cobl.output import staged_output

    with staged_output(out, "data fit-deviations") as staging:  # --out is checked before the fit
        _fit_into(staging, data_dir, calibrate, progress)
    print(f"wrote {Path(out)}")
    return 0


def _fit_into(folder: Path, data_dir, calibrate: bool, progress: bool | None) -> None:
    from cobl.data.deviations import HELD_OUT_DIR, fit_with_held_out
    from cobl.output import write_json, write_text

    model, held_out = fit_with_held_out(data_dir)  # every file read once, for the fits and the calibration
    model.save(folder)
    print(f"fitted on {model.metadata['samples']} track windows of {', '.join(model.metadata['files'])}")
    for name, without in held_out.items():
        without.save(folder / HELD_OUT_DIR / Path(name).stem)
    print(f"and once without each of them ({HELD_OUT_DIR}/FILE-STEM/, for scoring scenes cut from that file)")
    edges = [0.0, *model.speed_edges.tolist(), float("inf")]
    print(f"{'initial speed m/s':<18} {'windows':>8} {'mean at 8 s (along, across) m':>30} {'sd at 8 s m':>12}")
    for b, count in enumerate(model.counts):
        sd = np.sqrt(np.sum(model.components[b, :, :, -1] ** 2, axis=0))  # [2] along, across
        band = f"{edges[b]:.1f}-{edges[b + 1]:.1f}"
        mean = f"({model.mean[b, 0, -1]:+.2f}, {model.mean[b, 1, -1]:+.2f})"
        print(f"{band:<18} {count:>8} {mean:>30} {f'{sd[0]:.2f}, {sd[1]:.2f}':>12}")
    if calibrate:
        from cobl.eval.calibration import calibration_table, deviation_calibration

        results = deviation_calibration(data_dir, progress=progress, held_out=held_out)
        table = calibration_table(results)
        write_text(folder / "calibration.md", "\n".join(table) + "\n")
        write_json(folder / "calibration.json", results)
        print("\n".join(table))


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


# ---------------------------------------------------------------------------- ros2
def _add_ros2_parser(sub) -> None:
    from cobl.types import ROBOT_DYNAMICS

    p = sub.add_parser("ros2", help="a planning node beside ROS 2 robots, on the DDS wire (the [ros2] extra)")
    ros_sub = p.add_subparsers(dest="ros2_command", metavar="{run,latency}", required=True)
    run = ros_sub.add_parser("run", help="plan from /odom, /people, /goal_pose (and /map); publish /cmd_vel, "
                                         "/cobl/plan, /cobl/markers")
    run.add_argument("--params", type=Path, default=None,
                     help="YAML parameters (flat, or a ROS 2 parameter file NODE: {ros__parameters: ...})")
    run.add_argument("--planner", type=_planner_name, default=None, help="registry planner (default cobl-select)")
    run.add_argument("--robot", choices=ROBOT_DYNAMICS, default=None, help="the robot's dynamics (default single-integrator)")
    run.add_argument("--domain-id", type=int, default=None, help="ROS domain id (default: $ROS_DOMAIN_ID, else 0)")
    run.add_argument("--interface", default=None, help="the one network interface to use, multicast off (e.g. lo)")
    run.add_argument("--duration", type=float, default=None, help="s to run (default: until interrupted)")
    latency = ros_sub.add_parser("latency", help="people message -> cmd_vel latency on loopback, beside the plan time")
    latency.add_argument("--planner", type=_planner_name, default="cobl", help="registry planner (default cobl)")
    latency.add_argument("--seconds", type=float, default=30.0, help="s of driving (default 30)")
    latency.add_argument("--seed", type=_seed, default=0, help="picks the random domain id (default 0)")
    latency.add_argument("--out", type=Path, default=DEFAULT_OUT / "ros2-latency", help="output folder (default: out/ros2-latency)")


def _run_ros2(args) -> int:
    from cobl.extras import check_installed

    check_installed("cyclonedds")
    if args.ros2_command == "run":
        from cobl.ros2.dds import Participant
        from cobl.ros2.node import NodeConfig, PlanningNode

        config = NodeConfig.load(args.params, planner=args.planner, robot=args.robot)
        participant = Participant(args.domain_id, args.interface)
        node = PlanningNode(config, participant)
        logging.getLogger("cobl.ros2").setLevel(logging.INFO)
        print(f"cobl ros2 node: {config.planner} for a {config.robot} on ROS domain {participant.domain_id}; "
              f"{config.odom_topic} {config.people_topic} {config.goal_topic} -> {config.cmd_vel_topic}", flush=True)
        try:
            node.run(args.duration)
        except KeyboardInterrupt:
            pass
        finally:
            node.close()
        return 0
    from cobl.output import staged_output, write_json
    from cobl.ros2.bench import latency_benchmark, report

    with staged_output(args.out, "ros2 latency") as tmp:
        result = latency_benchmark(args.planner, args.seconds, args.seed)
        write_json(tmp / "results.json", result)
        (tmp / "table.md").write_text(report(result), encoding="utf-8")
    print((args.out / "table.md").read_text(encoding="utf-8"), end="")
    print(_wrote(args.out))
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
    "ros2": (_add_ros2_parser, _run_ros2),
}


def _add_global_options(parser: argparse.ArgumentParser, default) -> None:
    parser.add_argument("-q", "--quiet", action="store_true", default=default, help="no progress bars")
    parser.add_argument("-v", "--verbose", action="count", default=default,
                        help="diagnostics on stderr (-vv: debug)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="cobl", description="CoBL-Diffusion: safe robot navigation among moving people.")
    parser.add_argument("--version", action="version", version=f"cobl {__version__}")
    _add_global_options(parser, default=None)
    sub = parser.add_subparsers(dest="command", metavar="{" + ",".join(SUBCOMMANDS) + "}", required=True)
    for add_parser, _ in SUBCOMMANDS.values():
        add_parser(sub)
    for subparser in sub.choices.values():  # also accepted after the subcommand
        _add_global_options(subparser, default=argparse.SUPPRESS)
    return parser


class _StderrHandler(logging.StreamHandler):
    """Writes to whatever ``sys.stderr`` is at the time of the record (tests swap it)."""

    def __init__(self) -> None:
        super().__init__(sys.stderr)

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:
        pass


class _Formatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        return f"cobl: {record.levelname.lower()}: {record.getMessage()}"


def _configure_logging(verbose: int) -> None:
    """The ``cobl`` loggers print ``cobl: warning: ...`` lines on stderr; ``-v`` adds info and
    ``-vv`` debug records."""
    logger = logging.getLogger("cobl")
    for handler in [h for h in logger.handlers if isinstance(h, _StderrHandler)]:
        logger.removeHandler(handler)
    handler = _StderrHandler()
    handler.setFormatter(_Formatter())
    logger.addHandler(handler)
    logger.setLevel({0: logging.WARNING, 1: logging.INFO}.get(verbose, logging.DEBUG))
    logger.propagate = False


def main(argv: list[str] | None = None) -> int:
    keep_freed_memory()  # a replan's few-MB tensors reused, not paged in afresh (cobl.allocator)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exit_:  # --help, --version, usage errors (printed by the parser)
        return int(exit_.code or 0) if not isinstance(exit_.code, str) else 2
    _configure_logging(args.verbose or 0)
    if args.quiet and hasattr(args, "no_progress"):
        args.no_progress = True  # -q implies each subcommand's own --no-progress (train's too)
    _, run = SUBCOMMANDS[args.command]
    try:
        return int(run(args) or 0)
    except CoblError as err:
        message = err.flag_message() if isinstance(err, OptionError) else str(err)  # planner options by their flag
        print("cobl: error: " + " ".join(message.splitlines()), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("cobl: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
