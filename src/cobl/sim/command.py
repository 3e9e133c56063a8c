"""``cobl simulate``: planners in the closed loop among people (see :mod:`cobl.sim`).

    cobl simulate --scene ucy|circle|square|replay|FILE --humans replay|orca|sf
                  --planners a,b --episodes N --seed S --out DIR
                  [--people N] [--replan-every K] [--predictor cv|full] [--invisible] [--animate]
                  [planner flags: --checkpoint --sampler --steps --eta --device --precision --guidance --warm-start]

Writes ``results.json``, ``table.md``, ``episodes.npz`` (and with ``--animate`` one MP4/GIF per
planner of its first episode) into ``DIR`` through a temporary folder renamed at the end.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from cobl.argtypes import names as _names, non_negative_int as _non_negative_int, positive_int as _positive_int, seed as _seed
from cobl.errors import ConfigError
from cobl.options import add_planner_options, planner_options
from cobl.sim.config import SimConfig
from cobl.sim.protocols import PROTOCOLS
from cobl.types import ROBOT_DYNAMICS

DEFAULT_PLANNERS = ("vo", "cbf-qp", "orca", "cobl", "cobl-select")
GENERATED_SCENES = ("circle", "square", "flow", "crossing-flow", "corridor", "doorway", "room", "office")  # people drawn per episode
RECORDED_SCENES = ("ucy", "replay")
PROTOCOL_SCENES = tuple(PROTOCOLS)  # the field's test protocols (cobl.sim.protocols)
DEFAULT_EPISODES = {"circle": 10, "square": 10, "flow": 10, "crossing-flow": 10, "corridor": 10, "doorway": 10, "room": 10, "office": 10,
                    "ucy": 8, "replay": 10}
DEFAULT_PEOPLE = 5


def add_parser(sub) -> None:
    p = sub.add_parser("simulate", help="closed loop: planners replanning among people who may react (CrowdNav-style)")
    p.add_argument("--scene", required=True,
                   help="circle | square | flow | crossing-flow | corridor | doorway | room | office | ucy | replay | crowdnav (CrowdNav's "
                        "test protocol: 5 ORCA humans, invisible robot at 1 m/s, 24 s, 500 episodes) | crowdnav-20 "
                        "(CrowdNav++'s: 20 ORCA humans who change goals and respawn, 5 m sensor, 49 s, 500 episodes) | "
                        "FILE.json")
    p.add_argument("--humans", choices=("replay", "orca", "sf"), default=None,
                   help="people: recorded replay (ucy, replay, FILE), ORCA or social force (default: orca for "
                        "circle/square, replay otherwise)")
    p.add_argument("--planners", type=_names, default=list(DEFAULT_PLANNERS),
                   help=f"comma-separated registry planners and/or 'orca' (default: {','.join(DEFAULT_PLANNERS)})")
    p.add_argument("--episodes", type=_positive_int, default=None,
                   help="episodes per planner (default: 10; ucy 8 = one per goal; FILE 1)")
    p.add_argument("--seed", type=_seed, default=0, help="random seed, 0 <= S < 2**32 (default 0)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: out/simulate/SCENE)")
    p.add_argument("--people", type=_non_negative_int, default=None,
                   help=f"people in the generated scenes: circle, square, corridor, doorway, room, office (default {DEFAULT_PEOPLE})")
    p.add_argument("--replan-every", type=_positive_int, default=4, help="ticks of 0.1 s between replans (default 4)")
    p.add_argument("--predictor", choices=("cv", "linear", "orca", "full"), default="cv",
                   help="people's future: constant velocity (default), the linear model fitted on the ETH/UCY training "
                        "files (cobl data fit-predictor), constant-velocity wishes resolved by ORCA among the people "
                        "(orca), or the true one (replay only)")
    p.add_argument("--invisible", action="store_true", help="reactive people ignore the robot")
    p.add_argument("--animate", action="store_true", help="an MP4 (imageio-ffmpeg) or GIF of each planner's first episode")
    p.add_argument("--record-bag", action="store_true",
                   help="write every episode as a ROS 2 bag (bags/PLANNER/episode_I: /odom, /people, /cmd_vel, /cobl/plan; "
                        "the [ros2] extra); a bag replays with --scene BAG")
    p.add_argument("--timeout", type=float, default=None, help="s (default max(20, 2 × distance / 1 m/s))")
    p.add_argument("--goal-tolerance", type=float, default=0.3, help="m (default 0.3)")
    p.add_argument("--barrier-radius", type=float, default=1.0, help="m, the distance planners keep (default 1.0)")
    p.add_argument("--goal-mode", choices=("carrot", "goal"), default="carrot",
                   help="planners aim at a point 8 s ahead toward the goal (default) or at the goal itself")
    p.add_argument("--sensing-radius", type=float, default=None, help="m, people farther away are unseen (default: all seen)")
    p.add_argument("--position-noise", type=float, default=0.0, help="m, σ of the noise on observed positions (default 0)")
    p.add_argument("--samples", type=_positive_int, default=1, help="plans per replan; the safest is executed (default 1)")
    p.add_argument("--approach-distance", type=float, default=2.0, metavar="M",
                   help="m: within this distance of the goal (the final approach) planners that refine some plans "
                        "(cobl-select) aim at the goal itself, not the carrot past it, and refine every plan "
                        "(0: never; default 2)")
    p.add_argument("--robot", choices=ROBOT_DYNAMICS, default="single-integrator",
                   help="the robot's dynamics (default single-integrator); velocity planners (orca, vo, straight and "
                        "CoBL models of the single integrator) are tracked on the others, cbf-qp plans for each")
    p.add_argument("--omega-max", type=float, default=2.0, help="rad/s, the unicycle's turn-rate bound (default 2)")
    p.add_argument("--a-max", type=float, default=3.0,
                   help="m/s², the double integrator's acceleration bound, and the start ramp's (default 3)")
    p.add_argument("--j-max", type=float, default=SimConfig.j_max,
                   help=f"m/s³, how fast a plan may leave the robot's acceleration with --start-from-velocity "
                        f"(default {SimConfig.j_max:g})")
    p.add_argument("--tell-extrapolated", action="store_true",
                   help="tell the planners that the people's futures are predictions: cobl-select then scores its "
                        "candidates by the chance of intrusion under the deviation model and hedges (16 candidates)")
    p.add_argument("--start-from-velocity", action=argparse.BooleanOptionalAction, default=SimConfig.start_from_velocity,
                   help="tell the CoBL planners the robot's velocity and acceleration: each plan leaves them at most "
                        "a_max·dt and j_max·dt a step (default: on for a unicycle, which cannot start at any speed, "
                        "off for a single integrator, whose plans may start at any velocity)")
    p.add_argument("--data-dir", default=None, help="ETH/UCY folder (default: $COBL_DATA_DIR, else the user cache)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    add_planner_options(p)


def _validate(args) -> tuple[str, str]:
    """(scene kind, humans) after the cross-option checks; ConfigError on a bad combination."""
    scene = args.scene
    if scene in PROTOCOL_SCENES:
        protocol = PROTOCOLS[scene]
        fixed = [flag for flag, given in (("--people", args.people is not None), ("--timeout", args.timeout is not None),
                                          ("--humans", args.humans not in (None, protocol.humans)),
                                          ("--goal-tolerance", args.goal_tolerance != protocol.config["goal_tolerance"]),
                                          ("--sensing-radius", args.sensing_radius is not None and "sensing_radius" in protocol.config))
                 if given]
        if fixed:
            raise ConfigError(f"--scene {scene} is a fixed protocol ({protocol.source}); it sets {', '.join(fixed)} itself")
        return scene, protocol.humans
    generated = scene in GENERATED_SCENES
    if not generated and scene not in RECORDED_SCENES:
        path = Path(scene)
        if not (path.is_file() or (path / "metadata.yaml").is_file()):
            raise ConfigError(f"--scene {scene!r}: expected one of {', '.join(GENERATED_SCENES + RECORDED_SCENES)} "
                              "or an existing scenario JSON file or ROS 2 bag folder")
    humans = args.humans or ("orca" if generated else "replay")
    if humans == "replay" and generated:
        raise ConfigError(f"--humans replay needs recorded people; --scene {scene} generates them (use --humans orca or sf)")
    if args.predictor == "full" and humans != "replay":
        raise ConfigError(f"--predictor full needs the true future, which --humans {humans} (reacting to the robot) has not")
    if args.invisible and humans == "replay":
        raise ConfigError("--invisible applies to reactive people (--humans orca or sf); replayed people never see the robot")
    if args.people is not None and not generated:
        raise ConfigError(f"--people applies to the generated scenes ({', '.join(GENERATED_SCENES)}), not {scene}")
    if len(set(args.planners)) != len(args.planners):
        raise ConfigError(f"--planners lists a planner twice: {','.join(args.planners)}")
    for name in ("timeout", "goal_tolerance", "barrier_radius", "sensing_radius", "omega_max", "a_max", "j_max"):
        value = getattr(args, name)
        if value is not None and not value > 0:
            raise ConfigError(f"--{name.replace('_', '-')} must be positive, got {value}")
    if not args.approach_distance >= 0:
        raise ConfigError(f"--approach-distance must be >= 0, got {args.approach_distance}")
    if not args.position_noise >= 0:
        raise ConfigError(f"--position-noise must be >= 0, got {args.position_noise}")
    return scene, humans


def run(args) -> int:
    from cobl.extras import check_installed
    from cobl.output import staged_output
    from cobl.sim.controllers import make_controller
    from cobl.sim.runner import run_simulation, save_simulation
    from cobl.sim.scenes import make_scenes

    scene, humans = _validate(args)
    config = SimConfig(
        replan_every=args.replan_every, predictor=args.predictor, goal_tolerance=args.goal_tolerance,
        timeout_s=args.timeout, barrier_radius=args.barrier_radius, goal_mode=args.goal_mode,
        sensing_radius=args.sensing_radius, position_noise=args.position_noise, invisible=args.invisible,
        samples=args.samples, robot_dynamics=args.robot, omega_max=args.omega_max, a_max=args.a_max,
        j_max=args.j_max, start_from_velocity=args.start_from_velocity, tell_extrapolated=args.tell_extrapolated,
        approach_distance=args.approach_distance,
    )
    protocol = PROTOCOLS.get(scene)
    if protocol is not None:
        config = config.replace(**protocol.config)
    label = scene if scene in GENERATED_SCENES + RECORDED_SCENES + PROTOCOL_SCENES else Path(scene).stem
    out = args.out if args.out is not None else Path("out") / "simulate" / label
    episodes = args.episodes or (protocol.episodes if protocol else DEFAULT_EPISODES.get(scene, 1))
    people = DEFAULT_PEOPLE if args.people is None else args.people
    options = planner_options(args.planners, args, replanning=True)  # checked before any work
    check_installed(*(["pyrvo"] if humans == "orca" or "orca" in args.planners else [])
                    + (["pysocialforce", "numba"] if humans == "sf" else [])
                    + (["rosbags"] if args.record_bag or (Path(scene) / "metadata.yaml").is_file() else []))
    with staged_output(out, "simulate") as staging:
        scenes = make_scenes(scene, episodes, seed=args.seed, people=people, data_dir=args.data_dir, config=config)
        controllers = [make_controller(name, options[name], protocol.orca_robot if protocol else None)
                       for name in args.planners]
        result = run_simulation(label, scenes, controllers, humans, config, seed=args.seed,
                                progress=False if args.no_progress or getattr(args, "quiet", False) else None,
                                record_first=args.animate)
        crowd = people if scene in GENERATED_SCENES else (protocol.people if protocol else None)
        result.settings = {"episodes": episodes, "people": crowd,
                           "planners": list(args.planners), "scene_arg": scene}
        names = save_simulation(result, staging, animate=args.animate, record_bag=args.record_bag)
    print((out / "table.md").read_text(encoding="utf-8"), end="")
    failures = {n: eps for n, eps in result.episodes.items() if any(ep.planner_failures for ep in eps)}
    for name, eps in failures.items():
        first = next(ep for ep in eps if ep.planner_failures)
        print(f"warning: {name} failed in {sum(ep.planner_failures for ep in eps)} replan(s); first: {first.failure_message}")
    print(f"wrote {out} ({', '.join(names)})")
    return 0
