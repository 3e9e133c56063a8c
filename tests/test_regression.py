"""Quality regression of the SHIPPED checkpoint with the default guidance (issue 7).

A small fixed set: the single-agent scene and the first six crossing scenes (no data needed),
8 samples each, seed 0. The limits sit above what the defaults measured when they were chosen
(README, "Guidance defaults"), so this fails when a change to the sampler, the guidance or the
checkpoint makes plans collide more or miss the goal by more.
"""

from __future__ import annotations

import numpy as np
import pytest

from cobl.eval.metrics import concat_metrics, episode_metrics
from cobl.planners.registry import make_planner
from cobl.scenarios.crossing import crossing_scenarios
from cobl.scenarios.single_agent import single_agent_scenario

SAMPLES = 8
# suite -> (max collision %, max mean goal error m, max mean smoothness m/s)
LIMITS = {"single-agent": (0.0, 0.35, 0.45), "crossing": (2.5, 0.7, 0.45)}


@pytest.fixture(scope="module")
def planner():
    return make_planner("cobl")


@pytest.mark.slow
@pytest.mark.parametrize("suite", sorted(LIMITS))
def test_shipped_checkpoint_keeps_its_quality(planner, suite):
    scenarios = [single_agent_scenario()] if suite == "single-agent" else crossing_scenarios()[:6]
    plans = planner.plan_many(scenarios, SAMPLES, seed=0)
    m = concat_metrics([episode_metrics(p, s) for p, s in zip(plans, scenarios)])
    collision = 100 * np.mean(m["collision"])
    goal, smooth = float(np.mean(m["goal_error"])), float(np.mean(m["smoothness"]))
    max_collision, max_goal, max_smooth = LIMITS[suite]
    assert np.isfinite(m["goal_error"]).all()
    assert collision <= max_collision, f"{suite}: {collision:.1f} % collisions > {max_collision} %"
    assert goal <= max_goal, f"{suite}: goal error {goal:.3f} m > {max_goal} m"
    assert smooth <= max_smooth, f"{suite}: smoothness {smooth:.3f} m/s > {max_smooth} m/s"
