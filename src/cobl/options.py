"""Planner options: one set of values, checks and command-line flags for every way of making a
planner.

* :class:`DiffusionOptions` (the diffusion planners: checkpoint, sampler, steps, eta, device,
  precision) and :class:`GuidedOptions` (the guided ones: guidance, warm start) check their
  values in ``__post_init__``; the planners (:mod:`cobl.planners.cobl`,
  :mod:`cobl.planners.diffuser`) check theirs with them, so the Python API and the command line
  accept and refuse the same values, as :class:`~cobl.errors.OptionError` naming the option.
  What depends on the model (DDIM steps up to its diffusion steps, warm-start steps below the
  sampler's) is checked when the planner loads it (:meth:`DiffusionOptions.sampler_for`).
* :func:`add_planner_options` adds the same flags to ``demo``, ``plan``, ``benchmark`` and
  ``simulate``; :func:`planner_options` turns them into ``{planner name: make_planner
  options}``, refusing a flag that no listed planner takes.
* :func:`check_seed`: the one rule for seeds (``--seed`` and the planners' ``seed``).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import numbers
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

from cobl.config import GuidanceConfig, config_from_dict
from cobl.errors import ConfigError, OptionError
from cobl.planners.registry import DIFFUSION_PLANNERS, GUIDED_PLANNERS, PLANNERS

SEED_LIMIT = 2**32  # seeds are NumPy / torch generator seeds: 0 <= seed < 2**32
SAMPLERS: tuple[str, ...] = ("ddim", "ddpm")  # cobl.diffusion.samplers.make_sampler
# CoBLPlanner(refine=...): which plans cobl.planners.refine refines (never; among static geometry;
# those and the plans that come closer to a person than the barrier radius; every plan)
REFINE_MODES: tuple[str, ...] = ("never", "static", "close", "always")


def check_seed(value, name: str = "seed") -> int:
    """``value`` as an ``int`` in ``[0, 2**32)``; NumPy integers count, bools and floats do not.

    Raises:
        ConfigError: naming ``name``.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or not 0 <= value < SEED_LIMIT:
        raise ConfigError(f"{name} must be an integer in [0, 2**32), got {value!r}")
    return int(value)


def _is_int(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


class _Options:
    def keywords(self) -> dict:
        """The options given (not ``None``), as planner keywords."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if getattr(self, f.name) is not None}


@dataclass(frozen=True)
class DiffusionOptions(_Options):
    """Options of every diffusion planner; ``None``: the planner's default.

    Attributes:
        checkpoint: folder written by ``cobl train``, or a shipped checkpoint's name (checked when loaded).
        sampler: one of :data:`SAMPLERS`.
        steps: DDIM steps, >= 1 (and at most the model's diffusion steps, see
            :meth:`sampler_for`).
        eta: DDIM stochasticity in [0, 1] (0 deterministic given the initial noise, 1 DDPM's
            variance); beyond 1 the DDIM update has no valid variance.
        device, precision: where and how the network runs, checked by :mod:`cobl.devices` when
            the planner loads its checkpoint.

    Raises:
        OptionError: a value of the wrong type or out of range.
    """

    checkpoint: str | Path | None = None
    sampler: str | None = None
    steps: int | None = None
    eta: float | None = None
    device: str | None = None
    precision: str | None = None

    def __post_init__(self) -> None:
        if self.sampler is not None and self.sampler not in SAMPLERS:
            raise OptionError("sampler", f"must be one of {', '.join(SAMPLERS)}, got {self.sampler!r}")
        if self.steps is not None and not (_is_int(self.steps) and self.steps >= 1):
            raise OptionError("steps", f"must be an integer >= 1, got {self.steps!r}")
        eta = self.eta
        if eta is not None and not (isinstance(eta, numbers.Real) and not isinstance(eta, bool) and 0.0 <= eta <= 1.0):
            raise OptionError("eta", f"must be a number in [0, 1], got {eta!r}")

    def sampler_for(self, process, clip_x0: float | None):
        """The sampler of these options (``sampler``, ``steps`` and ``eta`` given) on the
        model's forward ``process`` (:func:`cobl.diffusion.samplers.make_sampler`).

        Raises:
            OptionError: DDIM ``steps`` beyond the model's diffusion steps.
        """
        from cobl.diffusion.samplers import make_sampler

        n_steps = process.schedule.n_steps
        try:
            return make_sampler(process, self.sampler, self.steps, self.eta, clip_x0)
        except ValueError:  # the sampler's own check: the only one the values above can fail
            raise OptionError("steps", f"must be in [1, {n_steps}] for DDIM on this model of {n_steps} diffusion "
                                       f"steps, got {self.steps}") from None


def guidance_config(guidance) -> GuidanceConfig:
    """``guidance`` (``None``: the defaults; a dict of :class:`~cobl.config.GuidanceConfig`
    fields over the defaults; a ``GuidanceConfig``) as a checked ``GuidanceConfig``.

    Raises:
        ConfigError: an unknown field or a value of the wrong type; :class:`OptionError`: a
            value out of range (:func:`cobl.guidance.compose.check_guidance`).
    """
    from cobl.guidance.compose import check_guidance  # imports torch

    if guidance is None:
        guidance = GuidanceConfig()
    elif isinstance(guidance, Mapping):
        guidance = config_from_dict(GuidanceConfig, dict(guidance))
    elif not isinstance(guidance, GuidanceConfig):
        raise ConfigError(f"guidance must be a GuidanceConfig or a dict of its fields, got {guidance!r}")
    check_guidance(guidance)
    return guidance


@dataclass(frozen=True)
class GuidedOptions(_Options):
    """Options of the reward-guided diffusion planners; ``None``: the planner's default.

    Attributes:
        guidance: :class:`~cobl.config.GuidanceConfig` fields over the defaults (a dict), or a
            ``GuidanceConfig`` (:func:`guidance_config`).
        warm_start: DDIM steps run from the previous plan when replanning, >= 0 (and below the
            sampler's steps, checked by the planner).
        refine: which plans are refined by sampling around them, one of :data:`REFINE_MODES`.

    Raises:
        ConfigError, OptionError: see :func:`guidance_config`; a ``warm_start`` that is not an
            integer >= 0; an unknown ``refine``.
    """

    guidance: Mapping | GuidanceConfig | None = None
    warm_start: int | None = None
    refine: str | None = None

    def __post_init__(self) -> None:
        if self.guidance is not None:
            guidance_config(self.guidance)
        if self.warm_start is not None and not (_is_int(self.warm_start) and self.warm_start >= 0):
            raise OptionError("warm_start", f"must be an integer number of steps >= 0, got {self.warm_start!r}")
        if self.refine is not None and self.refine not in REFINE_MODES:
            raise OptionError("refine", f"must be one of {', '.join(REFINE_MODES)}, got {self.refine!r}")


# The planners that take each option (a field of DiffusionOptions or GuidedOptions).
_TAKERS: dict[str, tuple[tuple[str, ...], str]] = {
    **{f.name: (DIFFUSION_PLANNERS, "diffusion planners") for f in dataclasses.fields(DiffusionOptions)},
    **{f.name: (GUIDED_PLANNERS, "guided diffusion planners") for f in dataclasses.fields(GuidedOptions)},
}


def add_planner_options(parser: argparse.ArgumentParser) -> None:
    """The planner flags of ``demo``, ``plan``, ``benchmark`` and ``simulate`` (one argument
    group); each defaults to ``None`` (``--guidance`` to ``[]``): the planner's own setting."""
    from cobl.argtypes import add_device_options, finite_float, non_negative_int, positive_int

    g = parser.add_argument_group("diffusion planners (" + ", ".join(DIFFUSION_PLANNERS) + ")")
    g.add_argument("--checkpoint", type=Path, default=None,
                   help="checkpoint folder, or a shipped model's name (cobl, cobl-unicycle, ...; default: the shipped "
                        "model of the robot)")
    g.add_argument("--sampler", choices=SAMPLERS, default=None, help="reverse process (default: ddim)")
    g.add_argument("--steps", type=positive_int, default=None,
                   help="DDIM steps, at most the model's diffusion steps (100 for the shipped models; default 20)")
    g.add_argument("--eta", type=finite_float, default=None,
                   help="DDIM stochasticity in [0, 1]: 0 deterministic given the initial noise, 1 (default) fresh noise "
                        "each step as in DDPM")
    add_device_options(g)
    g.add_argument("--guidance", action="append", default=[], metavar="KEY=VALUE",
                   help="override a guidance setting (cobl.config.GuidanceConfig) of the guided planners ("
                   + ", ".join(GUIDED_PLANNERS) + "), e.g. --guidance gradient=direct; repeatable")
    g.add_argument("--warm-start", type=non_negative_int, default=None, metavar="STEPS",
                   help="guided planners, when replanning in the closed loop (simulate only; refused elsewhere, where "
                        "nothing is replanned): DDIM steps run from the previous plan, shifted and re-noised, at each "
                        "replan after the first, below --steps (default 0: every replan starts from noise)")
    g.add_argument("--refine", choices=REFINE_MODES, default=None,
                   help="guided planners: which plans are refined by sampling around them (cobl.planners.refine): "
                        "never, static (among walls, furniture and maps), close (those, and plans that come closer to "
                        "a person than the barrier radius), always (default: the planner's own; cobl-select: close)")


def parse_guidance(items: Sequence[str]) -> dict:
    """``["alpha=3", "gradient=direct"]`` (``--guidance`` values) -> typed
    :class:`~cobl.config.GuidanceConfig` fields (their ranges are checked by
    :class:`GuidedOptions`).

    Raises:
        ConfigError: an unknown key, or a value that is not of the field's type (floats must
            be finite).
    """
    fields = {f.name: type(f.default) for f in dataclasses.fields(GuidanceConfig)}
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or key not in fields:
            raise ConfigError(f"--guidance {item!r}: expected KEY=VALUE with KEY one of {', '.join(fields)}")
        kind = fields[key]
        if kind is bool:
            if value.lower() not in ("true", "false", "1", "0"):
                raise ConfigError(f"--guidance {key}: expected true or false, got {value!r}")
            out[key] = value.lower() in ("true", "1")
            continue
        try:
            out[key] = kind(value)
        except ValueError:
            raise ConfigError(f"--guidance {key}: expected a {kind.__name__}, got {value!r}") from None
        if kind is float and not math.isfinite(out[key]):
            raise ConfigError(f"--guidance {key}: expected a finite number, got {value!r}")
    return out


def planner_options(names: Sequence[str], args: argparse.Namespace, replanning: bool = False) -> dict[str, dict]:
    """``{name: make_planner options}`` of the flags of :func:`add_planner_options` in
    ``args``: the diffusion options for the diffusion planners, ``guidance`` (over the preset's)
    and ``warm_start`` for the guided ones, nothing for the others (``orca`` included).
    ``replanning``: the planners run in the closed loop, where ``--warm-start`` applies.

    Raises:
        ConfigError, OptionError: a bad value, a flag given while no planner of ``names`` takes
            it, or ``--warm-start`` without ``replanning``.
    """
    diffusion = DiffusionOptions(**{f.name: getattr(args, f.name, None) for f in dataclasses.fields(DiffusionOptions)})
    overrides = parse_guidance(getattr(args, "guidance", None) or [])
    warm_start = getattr(args, "warm_start", None)
    if warm_start is not None and not replanning:
        raise ConfigError("--warm-start applies when replanning in the closed loop (cobl simulate); this command "
                          "plans once")
    refine = getattr(args, "refine", None)
    given = [*diffusion.keywords(), *(["guidance"] if overrides else []), *(["warm_start"] if warm_start is not None else []),
             *(["refine"] if refine is not None else [])]
    for option in given:
        takers, kind = _TAKERS[option]
        if not set(names) & set(takers):
            raise ConfigError(f"--{option.replace('_', '-')} applies to {kind} ({', '.join(takers)}); got {', '.join(names)}")
    options: dict[str, dict] = {}
    for name in names:
        options[name] = diffusion.keywords() if name in DIFFUSION_PLANNERS else {}
        if name in GUIDED_PLANNERS:
            guidance = {**PLANNERS[name][2].get("guidance", {}), **overrides} if overrides else None
            options[name].update(GuidedOptions(guidance, warm_start, refine).keywords())
    return options
