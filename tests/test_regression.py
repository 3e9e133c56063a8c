"""Quality regression of the SHIPPED checkpoint with the default guidance.

A small fixed set: the single-agent scene and the first six crossing scenes (no data needed),
8 samples each, seed 0, for ``cobl`` and ``cobl-select``. The limits sit above what the defaults
measured when they were chosen (README, "Guidance defaults"; at 15833a9, with the 1.07 M model
then shipped, this set measured cobl 0 % / 0.23 m / 0.25 and 0 % / 0.24 m / 0.29, cobl-select
0 % / 0.09 m / 0.17 and 0 % / 0.17 m / 0.20; with the 0.30 M model shipped since eee7e9c:
cobl 0 % / 0.21 m / 0.27 and 0 % / 0.27 m / 0.30, cobl-select 0 % / 0.12 m / 0.20 and
0 % / 0.20 m / 0.26), so this fails when a change to the sampler, the guidance, the choice rule
or the checkpoint makes plans collide more or miss the goal by more. ``crossing-init`` is the
same crossing scenes at init knowledge, where ``cobl-select`` chooses by intrusion probability
under the shipped deviation model (at 56fcd2b, among 8 draws: 0 % / 0.35 m / 0.31; at b9b0b9f,
among 16 of which half widen the barrier, trading goal error for safety: 0 % / 0.45 m / 0.33).
"""

from __future__ import annotations

import numpy as np
import pytest

from cobl.eval.metrics import concat_metrics, episode_metrics
from cobl.planners.registry import PLANNERS, make_planner
from cobl.scenarios.crossing import crossing_scenarios
from cobl.scenarios.knowledge import with_knowledge
from cobl.scenarios.single_agent import single_agent_scenario

SAMPLES = 8
# (planner, suite) -> (max collision %, max mean goal error m, max mean smoothness m/s)
LIMITS = {
    ("cobl", "single-agent"): (0.0, 0.35, 0.45), ("cobl", "crossing"): (2.5, 0.7, 0.45),
    ("cobl-select", "single-agent"): (0.0, 0.2, 0.3), ("cobl-select", "crossing"): (0.0, 0.3, 0.3),
    ("cobl-select", "crossing-init"): (0.0, 0.6, 0.4),
}


@pytest.fixture(scope="module")
def planners():
    main = make_planner("cobl")
    preset = PLANNERS["cobl-select"][2]  # the registered options, sharing the loaded network
    return {"cobl": main, "cobl-select": main.variant(name="cobl-select", **preset)}


@pytest.mark.slow
@pytest.mark.parametrize("name, suite", sorted(LIMITS))
def test_shipped_checkpoint_keeps_its_quality(planners, name, suite):
    scenarios = [single_agent_scenario()] if suite == "single-agent" else crossing_scenarios()[:6]
    if suite == "crossing-init":
        scenarios = [with_knowledge(s, "init") for s in scenarios]
    plans = planners[name].plan_many(scenarios, SAMPLES, seed=0)
    m = concat_metrics([episode_metrics(p, s) for p, s in zip(plans, scenarios)])
    collision = 100 * np.mean(m["collision"])
    goal, smooth = float(np.mean(m["goal_error"])), float(np.mean(m["smoothness"]))
    max_collision, max_goal, max_smooth = LIMITS[name, suite]
    assert np.isfinite(m["goal_error"]).all()
    assert collision <= max_collision, f"{suite}: {collision:.1f} % collisions > {max_collision} %"
    assert goal <= max_goal, f"{suite}: goal error {goal:.3f} m > {max_goal} m"
    assert smooth <= max_smooth, f"{suite}: smoothness {smooth:.3f} m/s > {max_smooth} m/s"
