"""Planner registry: name -> (module, class, preset options). An explicit dict; modules import
on first use. The CoBL reward ablations of paper §V-A are presets of one class."""

from __future__ import annotations

import importlib

from cobl.errors import ConfigError

_COBL = ("cobl.planners.cobl", "CoBLPlanner")

PLANNERS: dict[str, tuple[str, str, dict]] = {
    "straight": ("cobl.planners.straight", "StraightLinePlanner", {}),
    "cbf-qp": ("cobl.planners.cbf_qp", "CBFQPPlanner", {}),
    "vo": ("cobl.planners.velocity_obstacle", "VelocityObstaclePlanner", {}),
    "human": ("cobl.planners.human", "HumanReplayPlanner", {}),
    # CoBL-Diffusion: continuous-time CBF + CLF rewards
    "cobl": (*_COBL, {}),
    # CoB: CBF reward only
    "cob": (*_COBL, {"guidance": {"safety": "cbf", "goal": "none"}}),
    # dCoBL: discrete-time CBF + discrete-time CLF
    "dcobl": (*_COBL, {"guidance": {"safety": "dcbf", "goal": "dclf"}}),
    # DCoL: distance reward + CLF
    "dcol": (*_COBL, {"guidance": {"safety": "dist", "goal": "clf"}}),
    # CoBL choosing among 4 samples: the safest (capped clearance; intrusion probability under
    # partial knowledge), then the least deviation (goal error + extra path length) (not in the
    # paper; 4x the samples, cobl.planners.selection). Where the people's futures are
    # extrapolated, among 16, every second one guided with a barrier widening at 0.05 m/s around
    # the extrapolated people (see the design note on held-out deviation fits and hedging candidates);
    # the chosen plan then refined by sampling around it (cobl.planners.refine) where it comes closer
    # to someone than the barrier radius, and always among walls, furniture and maps (the design
    # notes on refining among people and on walls)
    "cobl-select": (*_COBL, {"candidates": 4, "extrapolated_candidates": 16, "candidate_radius_growths": (0.0, 0.05),
                             "refine": "close"}),
    # CoBL on the 1.07 M-parameter model (the default model before the 0.30 M one; CoBL⁻'s size)
    "cobl-1m": (*_COBL, {"shipped_checkpoint": "cobl-1m"}),
    # CoBL⁻: CoBL sampled from a model trained without the temporal covariance weighting V
    "cobl-minus": (*_COBL, {"shipped_checkpoint": "cobl-minus"}),
    # Diffuser (joint states and controls, goal by inpainting) filtered by the CBF-QP
    "diffuser": ("cobl.planners.diffuser", "DiffuserPlanner", {}),
}

# Reward-guided diffusion planners (they take the guidance option).
GUIDED_PLANNERS: tuple[str, ...] = tuple(n for n, (m, c, _) in PLANNERS.items() if (m, c) == _COBL)
# Planners built on a diffusion checkpoint (they take checkpoint / sampler / steps / eta options).
DIFFUSION_PLANNERS: tuple[str, ...] = GUIDED_PLANNERS + ("diffuser",)
# The planners that sample from the main (shipped ``cobl``) model; the others have their own.
MAIN_MODEL_PLANNERS: tuple[str, ...] = tuple(n for n in GUIDED_PLANNERS if "shipped_checkpoint" not in PLANNERS[n][2])


def make_planner(name: str, **options):
    """Instantiate the planner registered as ``name``; ``options`` override its preset.

    Raises:
        ConfigError: unknown name.
    """
    if name not in PLANNERS:
        raise ConfigError(f"unknown planner {name!r}; known: {', '.join(sorted(PLANNERS))}")
    module, cls, preset = PLANNERS[name]
    kwargs = {**preset, **options}
    if name in DIFFUSION_PLANNERS:
        kwargs.setdefault("name", name)
    return getattr(importlib.import_module(module), cls)(**kwargs)
