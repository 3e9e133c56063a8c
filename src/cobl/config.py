"""Configuration as frozen dataclasses, saved next to every checkpoint (YAML or JSON).

A training run is described by one :class:`TrainRunConfig`; guidance settings for planning
live in :class:`GuidanceConfig`. Loading checks every value against its field's type (an int
field rejects ``"32"``, ``3.0`` and ``true``; a float field takes ``1``; tuple fields check
their length and elements) and rejects unknown keys: all as :class:`~cobl.errors.ConfigError`
naming the dotted field, never ignored. A training config read from a file is also checked
against the value ranges (:func:`check_ranges`), so every error names the file.

Config files are user input: a regular file (not a FIFO or a device) of at most
:data:`MAX_CONFIG_BYTES`, whose YAML aliases expand to at most :data:`MAX_YAML_NODES` values
(an alias bomb of a few hundred bytes would otherwise expand to billions); messages quote
values shortened (:func:`~cobl.errors.quoted`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from cobl.errors import ConfigError, quoted
from cobl.files import FileLimitError, read_bounded

MAX_CONFIG_BYTES = 2**20  # 1 MiB; the shipped configs take about 2 kB
MAX_YAML_NODES = 10_000  # values of a YAML config with its aliases expanded; the shipped ones have about 70


@dataclass(frozen=True)
class ModelConfig:
    kind: str = "cobl"  # "cobl": controls [B,2,T] conditioned on the states they realise;
    # "diffuser": the Diffuser baseline, joint [x_{t+1}; u_t] sequences [B,4,T], goal by inpainting
    base_channels: int = 32  # channels at the finest resolution
    channel_mults: tuple[int, ...] = (1, 2, 4)  # one U-Net level per entry; T must divide by 2^(len-1)
    kernel_size: int = 5  # temporal convolution width
    embed_dim: int = 64  # diffusion-step embedding width
    groups: int = 8  # group-norm groups
    state_condition: bool = True  # inject the state trajectory into every resolution (paper §IV-B-1)
    goal_embedding: bool = True  # also add (x_T - x_0) to the step embedding (ours; not in the paper)
    position_scale: float = 5.0  # m; positions are divided by it inside the network / Diffuser's sequences


@dataclass(frozen=True)
class DiffusionConfig:
    n_steps: int = 100  # N, discrete diffusion steps of the trained model
    schedule: str = "cosine"  # Nichol & Dhariwal cosine schedule
    temporal_weighting: bool = True  # V = diag(v_t^2), v linear v_start..v_end (Eq. 19); False = CoBL^-
    v_start: float = 0.5  # v at the first control
    v_end: float = 1.0  # v at the last control
    traj_loss_weight: float = 1.0  # weight of L_traj beside L_simple
    traj_loss_snr_weighting: bool = True  # scale L_traj per sample by alpha_bar_i (keeps it bounded at high noise)


@dataclass(frozen=True)
class TrainConfig:
    steps: int = 20000  # optimiser steps
    batch_size: int = 256
    lr: float = 2e-5  # paper: 2e-5
    betas: tuple[float, float] = (0.9, 0.999)  # paper: Adam (0.9, 0.999)
    ema_decay: float = 0.995  # EMA of the weights used for sampling
    ema_start: int = 1000  # steps before the EMA starts tracking
    grad_clip: float = 1.0  # max global gradient norm (0 disables)
    val_fraction: float = 0.05  # fraction of windows held out for the validation loss
    val_every: int = 500  # steps between validation evaluations
    checkpoint_every: int = 1000  # steps between atomic checkpoints
    log_every: int = 50  # steps between progress-bar loss updates
    seed: int = 0
    device: str = "auto"  # "auto" = CUDA when present, else CPU; under torchrun each process takes cuda:LOCAL_RANK
    num_threads: int = 0  # torch CPU threads per machine, split among torchrun's processes on it (0 = torch default)
    precision: str = "fp32"  # "fp32" | "bf16" | "fp16" (autocast, fp16 with a gradient scaler); CUDA only, the CPU runs fp32


@dataclass(frozen=True)
class DataSourceConfig:
    source: str = "eth_ucy"  # "eth_ucy" or "synthetic"
    holdout: tuple[str, ...] = ("students003.txt",)  # evaluation scenes never used in training
    stride: int = 5  # columns (0.1 s each) between window starts
    rotate: bool = True  # random rotation augmentation of every batch
    dt: float = 0.1  # s
    interpolation: str = "cubic"  # resampling of the 2.5 Hz annotations: "cubic" spline or "linear"
    horizon: int = 80  # controls per window (8 s)
    synthetic_windows: int = 20000  # windows generated when source == "synthetic"


@dataclass(frozen=True)
class RobotConfig:
    """The robot a model plans for: its dynamics (:mod:`cobl.dynamics`) and their limits. The
    single integrator (the paper's) has none: its speed limit is the scenario's."""

    dynamics: str = "single-integrator"  # "single-integrator" | "unicycle" | "double-integrator"
    v_min: float = 0.0  # m/s, unicycle: the lowest forward speed (below 0 it may reverse)
    v_max: float = 2.0  # m/s, unicycle and double integrator: the highest speed
    omega_max: float = 2.0  # rad/s, unicycle: the turn rate's bound
    a_max: float = 3.0  # m/s², double integrator: the acceleration's bound


@dataclass(frozen=True)
class TrainRunConfig:
    data: DataSourceConfig = field(default_factory=DataSourceConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    diffusion: DiffusionConfig = field(default_factory=DiffusionConfig)
    train: TrainConfig = field(default_factory=TrainConfig)


@dataclass(frozen=True)
class GuidanceConfig:
    """Reward guidance of the reverse diffusion (Algorithm 1). Defaults: the paper's rewards and
    CBF coefficient; the fields the paper leaves open, the obstacle selection and the CLF
    coefficient were chosen on development suites only — random crossings
    (``crossing-dev``) and dense windows of the training files (``crowd-dev``), never on the
    benchmark scenes; see the documentation's design note *Guidance defaults*."""

    safety: str = "cbf"  # "cbf" | "dcbf" | "dist" | "none"
    goal: str = "clf"  # "clf" | "dclf" | "none"
    safety_coef: float = 0.3  # paper: 0.3 (CBF and distance)
    goal_coef: float = 0.1  # paper: 0.1 single-agent, 0.01 multi-agent; 0.1 everywhere here (chosen on crowd-dev)
    alpha: float = 3.0  # 1/s, class-K gain of the CBF, alpha(h) = alpha·h (paper: unspecified)
    clf_alpha: float = 0.1  # 1/s, rate λ of the CLF, and gamma of the discrete CLF (paper: unspecified)
    dcbf_alpha: float = 0.5  # discrete CBF gain, must lie in (0, 1] so that alpha(h) < h
    obstacles: str = "all"  # "all" present obstacles (chosen on crowd-dev) | "nearest" (paper) | "k-nearest" | "worst-k": the k most violating, weighted k:…:1 (authors' code)
    k_nearest: int = 3  # k of "k-nearest" and "worst-k"
    gradient: str = "dynamics"  # "dynamics": through the rollout (closed form for the single integrator) | "autograd": the same by autograd (previous path) | "direct": the paper's L_g h
    iterations: int = 3  # guidance updates per denoising step
    noise_scaling: str = "uncertainty"  # g on u^i scaled by √ᾱ_i·√(1−ᾱ_i) | "signal": √ᾱ_i | "none": 1 (paper)
    evaluate_on: str = "prediction"  # rewards on the predicted clean controls | "sample": the noisy u^i (paper)
    mask: bool = True  # zero the gradient where W_k >= 0 (Algorithm 1 line 9)
    static_margin: float = 0.1  # m the robot's edge keeps from walls, polygons and maps (h = d − robot radius − margin)
    static_coef: float = 0.3  # coefficient of the wall barrier (walls, polygons, maps); the people's is safety_coef
    hold_off_iterations: int = 200  # at most this many pushes of Guidance.hold_off on a finished plan that still comes closer to static geometry than robot radius + static_margin (chosen on the -dev indoor suites: 60 left 1.2 % of room-dev plans touching furniture, 200 none)
    route: bool = True  # around static geometry the goal reward pulls along the shortest route the robot fits (cobl.geometry.route), not straight at the goal
    radius_growth: float = 0.0  # m/s: the barrier radius grows by this per second of PREDICTED obstacle motion (after the scenario's known_index; ours, not in the paper)
    normalize: str = "none"  # "per-step": each reward's gradient rescaled at every time step to the norm of the controls it is evaluated on (authors' code) | "none"
    final_guidance: bool = False  # also guide the output of the last denoising step, so the returned plan is the guided one (authors' code)
    speed_limit: bool = True  # hold a single integrator's planned velocities to the robot's max_speed (the other robots' controls always are held to their limits); False: the paper's planner, whose plans may be faster (cobl reproduce)
    limit_steps: bool = True  # hold the clean estimate of every denoising step to the robot's limits too (a projection; the single integrator's only with speed_limit), not only the output, so the guidance acts on plans the robot can drive (chosen on the dev scenes: docs/design/speed-limit.md)


def _describe(hint) -> str:
    """``int`` -> "int", ``tuple[float, float]`` -> "a list of 2 floats" (for error messages)."""
    if typing.get_origin(hint) is tuple:
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {args[0].__name__}s"
        if len(set(args)) == 1:
            return f"a list of {len(args)} {args[0].__name__}s"
        return "a list (" + ", ".join(a.__name__ for a in args) + ")"
    return hint.__name__


def _typed(value: Any, hint, where: str) -> Any:
    """``value`` as the field type ``hint`` (bool, int, float, str, tuple[X, ...], tuple[X, Y]).

    ``int`` and ``bool`` are exact (``True`` is not an int, ``1`` not a bool); a ``float`` field
    also takes an int; a tuple field takes a list or tuple of the right length and element types.
    """
    if hint is bool or hint is str:
        ok = isinstance(value, hint)
    elif hint is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif hint is float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        value = float(value) if ok else value
    elif typing.get_origin(hint) is tuple and isinstance(value, (list, tuple)):
        args = typing.get_args(hint)
        types = [args[0]] * len(value) if len(args) == 2 and args[1] is Ellipsis else list(args)
        if len(types) == len(value):
            return tuple(_typed(v, t, f"{where}[{i}]") for i, (v, t) in enumerate(zip(value, types)))
        ok = False
    else:
        ok = False
    if not ok:
        hint_yaml = ""
        if hint is float and isinstance(value, str):
            with contextlib.suppress(ValueError):
                float(value)
                hint_yaml = f" (YAML reads {quoted(value)[1:-1]} as text: write it with a decimal point, e.g. 2.0e-5)"
        raise ConfigError(f"{where}: expected {_describe(hint)}, got {quoted(value)}{hint_yaml}")
    return value


def _from_dict(cls, data: dict[str, Any], where: str):
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = set(data) - set(names)
    if unknown:
        raise ConfigError(f"{where}: unknown keys {quoted(sorted(map(str, unknown)))}; known: {sorted(names)}")
    kwargs = {}
    for name, value in data.items():
        if dataclasses.is_dataclass(hints[name]):
            kwargs[name] = _from_dict(hints[name], value, f"{where}.{name}")
        else:
            kwargs[name] = _typed(value, hints[name], f"{where}.{name}")
    return cls(**kwargs)


def config_from_dict(cls, data: dict[str, Any]):
    """Build the frozen dataclass ``cls`` from nested plain data, rejecting unknown keys."""
    return _from_dict(cls, data, cls.__name__)


def config_to_dict(config) -> dict[str, Any]:
    """Nested plain data (tuples as lists) for JSON/YAML."""
    return json.loads(json.dumps(dataclasses.asdict(config)))


def check_ranges(config: TrainRunConfig) -> None:
    """Raise :class:`ConfigError` naming the field for a value out of its range or choices
    (the types are checked when the config is built)."""
    from cobl.data.eth_ucy import INTERPOLATION
    from cobl.devices import PRECISIONS

    from cobl.dynamics import DYNAMICS

    d, m, t, r = config.data, config.model, config.train, config.robot
    levels = len(m.channel_mults)
    rules = [
        ("robot.dynamics", r.dynamics in DYNAMICS, " or ".join(map(repr, DYNAMICS))),
        ("robot.v_max", r.v_max > 0 and math.isfinite(r.v_max), "a finite number > 0"),
        ("robot.v_min", r.v_min <= r.v_max and math.isfinite(r.v_min), "a finite number <= robot.v_max"),
        ("robot.omega_max", r.omega_max > 0 and math.isfinite(r.omega_max), "a finite number > 0"),
        ("robot.a_max", r.a_max > 0 and math.isfinite(r.a_max), "a finite number > 0"),
        ("model.kind", r.dynamics == "single-integrator" or m.kind == "cobl",
         "'cobl' for a robot other than the single integrator (Diffuser's sequences are velocities)"),
        ("data.source", d.source in ("eth_ucy", "synthetic"), "'eth_ucy' or 'synthetic'"),
        ("data.interpolation", d.interpolation in INTERPOLATION, " or ".join(map(repr, INTERPOLATION))),
        ("data.horizon", d.horizon >= 1 and d.horizon % 2 ** max(levels - 1, 0) == 0,
         f"a positive multiple of {2 ** max(levels - 1, 0)} (model.channel_mults has {levels} levels)"),
        ("data.stride", d.stride >= 1, ">= 1"),
        ("data.dt", d.dt > 0, "> 0"),
        ("data.synthetic_windows", d.synthetic_windows >= 2, ">= 2"),
        ("model.channel_mults", levels >= 1 and min(m.channel_mults, default=0) >= 1, "a non-empty list of integers >= 1"),
        ("train.steps", t.steps >= 1, ">= 1"),
        ("train.batch_size", t.batch_size >= 1, ">= 1"),
        ("train.lr", t.lr > 0 and math.isfinite(t.lr), "a finite number > 0"),
        ("train.betas", all(0 <= b < 1 for b in t.betas), "two numbers in [0, 1)"),
        ("train.ema_decay", 0 <= t.ema_decay <= 1, "in [0, 1]"),
        ("train.ema_start", t.ema_start >= 0, ">= 0"),
        ("train.grad_clip", t.grad_clip >= 0, ">= 0 (0 disables clipping)"),
        ("train.val_fraction", 0 < t.val_fraction < 1, "in (0, 1)"),
        ("train.val_every", t.val_every >= 1, ">= 1"),
        ("train.checkpoint_every", t.checkpoint_every >= 1, ">= 1"),
        ("train.log_every", t.log_every >= 1, ">= 1"),
        ("train.num_threads", t.num_threads >= 0, ">= 0 (0 = torch's default)"),
        ("train.precision", t.precision in PRECISIONS, " or ".join(map(repr, PRECISIONS))),
    ]
    for name, ok, wanted in rules:
        if not ok:
            section, key = name.split(".")
            raise ConfigError(f"{name}: must be {wanted}, got {quoted(getattr(getattr(config, section), key))}")


def _tree_size(node, sizes: dict[int, float], active: set[int]) -> float:
    """Values of the YAML node graph under ``node`` counted as a tree (every alias expanded),
    counting stops past :data:`MAX_YAML_NODES`; a recursive alias is unbounded (``inf``).
    ``sizes`` memoises shared nodes, ``active`` holds the nodes being counted."""
    key = id(node)
    if key in sizes:
        return sizes[key]
    if key in active:
        return math.inf
    active.add(key)
    if isinstance(node, yaml.SequenceNode):
        children = node.value
    elif isinstance(node, yaml.MappingNode):
        children = [part for pair in node.value for part in pair]
    else:
        children = []
    total = 1
    for child in children:
        total += _tree_size(child, sizes, active)
        if total > MAX_YAML_NODES:
            break
    active.discard(key)
    sizes[key] = total
    return total


class _ConfigLoader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):
    """PyYAML's safe loader (libyaml's when present) refusing documents whose aliases expand to
    more than :data:`MAX_YAML_NODES` values."""

    def get_single_node(self):
        node = super().get_single_node()
        if node is not None and _tree_size(node, {}, set()) > MAX_YAML_NODES:
            raise ConfigError(f"too many YAML aliases (the document expands to more than {MAX_YAML_NODES} values)")
        return node


def _parse(raw: bytes, yaml_file: bool):
    """The plain data of a config file's bytes (YAML or JSON)."""
    text = raw.decode("utf-8-sig")
    return yaml.load(text, Loader=_ConfigLoader) if yaml_file else json.loads(text)


def read_data_file(path: str | Path) -> Any:
    """The plain data of a small YAML (``.yaml`` / ``.yml``) or JSON file: a config, or a map's
    metadata (:mod:`cobl.geometry.occupancy`).

    Raises:
        ConfigError: the file cannot be read or parsed, is not a regular file, is larger than
            :data:`MAX_CONFIG_BYTES` or expands beyond :data:`MAX_YAML_NODES` (the message
            starts with the file name).
    """
    try:
        return _parse(read_bounded(path, MAX_CONFIG_BYTES), str(path).endswith((".yaml", ".yml")))
    except FileLimitError as error:
        raise ConfigError(f"{path}: {error}") from None
    except OSError as error:
        raise ConfigError(f"cannot read config {path}: {error.strerror or error}") from None
    except ConfigError as error:
        raise ConfigError(f"{path}: {error}") from None
    except RecursionError:
        raise ConfigError(f"{path}: not a valid config file: nested too deeply") from None
    except (yaml.YAMLError, ValueError) as error:  # ValueError: JSON and text decoding errors
        raise ConfigError(f"{path}: not a valid config file: {error}") from None


def load_config(path: str | Path, cls=TrainRunConfig):
    """Read a YAML or JSON file (:func:`read_data_file`) into ``cls`` (a :class:`TrainRunConfig`
    is also checked by :func:`check_ranges`).

    Raises:
        ConfigError: the file cannot be read or parsed, or a key or value is invalid (the
            message starts with the file name).
    """
    data = read_data_file(path)
    try:
        config = config_from_dict(cls, {} if data is None else data)
        if isinstance(config, TrainRunConfig):
            check_ranges(config)
        return config
    except ConfigError as error:
        raise ConfigError(f"{path}: {error}") from None


def save_config(config, path: str | Path) -> None:
    path = Path(path)
    data = config_to_dict(config)
    if str(path).endswith((".yaml", ".yml")):
        path.write_text(yaml.safe_dump(data, sort_keys=False))
    else:
        path.write_text(json.dumps(data, indent=2) + "\n")
