"""A planner in a process of its own: the same plans as in this process, its variants, its
errors raised here, and the static geometry sent once per map."""

import numpy as np
import pytest

from cobl.errors import ConfigError
from cobl.geometry import StaticGeometry
from cobl.planners.process import ProcessPlanner
from cobl.planners.registry import make_planner
from cobl.types import Plan, Scenario

T = 80
WALL = StaticGeometry.build(walls=[[[2.0, -10.0], [2.0, -0.8]], [[2.0, 0.8], [2.0, 10.0]]])  # a wall with a door


def _scenario(static=None, name="door") -> Scenario:
    person = np.broadcast_to(np.array([3.0, 2.0])[:, None], (1, 2, T + 1)).copy()
    return Scenario(name, start=[0.0, 0.0], goal=[4.0, 0.0], obstacles=person, static=static,
                    barrier_radius=1.0, collision_radius=0.7)


@pytest.fixture(scope="module")
def qp():
    planner = ProcessPlanner("cbf-qp")
    yield planner
    planner.close()


def test_plans_made_in_the_child_are_the_plans_made_here(qp):
    here = make_planner("cbf-qp")
    for static in (None, WALL, WALL):  # the map sent once, then referred to
        s = _scenario(static)
        np.testing.assert_array_equal(qp.plan(s, 1, 3).controls, here.plan(s, 1, 3).controls)
    assert qp._pool.children[0].static is WALL
    assert qp.name == "cbf-qp" and qp.robots == tuple(here.robots)


def test_a_planner_without_previous_plan_is_not_passed_one(qp):
    s = _scenario()
    previous = Plan("x", np.zeros((1, 2, T)), np.zeros((1, 2, T + 1)), np.zeros(1))
    assert qp.plan(s, 1, 0, previous_plan=previous).controls.shape == (1, 2, T)


def test_errors_in_the_child_are_raised_here(qp):
    with pytest.raises(ConfigError, match="n_samples"):
        qp.plan(_scenario(), 0, 0)
    assert qp.plan(_scenario(), 1, 0).controls.shape == (1, 2, T)  # and it goes on serving
    with pytest.raises(ConfigError, match="unknown planner"):
        ProcessPlanner("no-such-planner")


def test_a_variant_is_made_in_the_same_child():
    planner = ProcessPlanner("cobl", steps=2)
    try:
        variant = planner.variant(refine="always")
        assert (planner.refine, variant.refine) == ("never", "always")
        assert variant._pool is planner._pool
        s = _scenario(name="variant")
        here = make_planner("cobl", steps=2).variant(refine="always")
        np.testing.assert_allclose(variant.plan(s, 1, 5).controls, here.plan(s, 1, 5).controls, atol=1e-6)
    finally:
        planner.close()
    assert planner._pool.children[0].process.poll() is not None  # closed: the child has ended


def test_two_workers_a_plan_asked_for_while_one_child_plans_is_made_by_the_other():
    planner = ProcessPlanner("cbf-qp", workers=2)
    here = make_planner("cbf-qp")
    try:
        assert planner.workers == 2 and len({c.process.pid for c in planner._pool.children}) == 2
        first, second = planner._pool.children
        np.testing.assert_array_equal(planner.plan(_scenario(WALL), 1, 1).controls, here.plan(_scenario(WALL), 1, 1).controls)
        assert (first.static, second.static) == (WALL, None)  # the first child makes the plans that do not overlap
        busy = planner._pool.free.get()  # as if it were planning
        assert busy is first
        np.testing.assert_array_equal(planner.plan(_scenario(WALL), 1, 2).controls, here.plan(_scenario(WALL), 1, 2).controls)
        assert second.static is WALL  # made by the other child, sent the map first
        planner._pool.free.put(busy)
    finally:
        planner.close()
    assert all(c.process.poll() is not None for c in planner._pool.children)
    with pytest.raises(ConfigError, match="workers"):
        ProcessPlanner("cbf-qp", workers=0)
