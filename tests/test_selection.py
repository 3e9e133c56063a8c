"""Choosing among samples by safety (clearance, or intrusion probability), then deviation (cobl.planners.selection)."""

import numpy as np
import pytest

from cobl.planners.selection import best_of, select_sample
from cobl.types import Plan, Scenario

T = 4


def _scenario():
    obstacle = np.repeat(np.array([[2.0], [0.0]]), T + 1, axis=1)[None]  # standing at (2, 0)
    return Scenario("sel", np.zeros(2), np.array([4.0, 0.0]), obstacle, horizon=T, barrier_radius=1.0, collision_radius=0.6)


def _plan(ends_y, through=()):
    """Straight lines from the origin to (4, y); rows in ``through`` pass the obstacle at 0.2 m."""
    states = []
    for k, y in enumerate(ends_y):
        s = np.stack([np.linspace(0, 4, T + 1), np.linspace(0, y, T + 1)])
        if k in through:
            s[:, 2] = [2.0, 0.2]
        states.append(s)
    states = np.stack(states)
    controls = np.diff(states, axis=-1) / 0.1
    return Plan("p", controls, states, np.arange(1.0, len(ends_y) + 1))


def test_the_safe_sample_with_the_least_deviation_is_chosen():
    sc = _scenario()
    # row 0 passes 0.2 m from the person; rows 1-3 keep >= 1 m (capped: a tie) and end 3, 2.2, 2.5 m
    # off, deviation = goal error + (√(16 + y²) − 4) = 4.0, 2.77, 3.22 m
    plan = _plan([0.0, 3.0, 2.2, 2.5], through=(0,))
    assert select_sample(plan.controls, plan.states, sc) == 2
    # with nobody safe, the largest clearance wins over the goal error
    plan = _plan([0.0, 0.5, 0.3], through=())  # clearances 0, 0.12·4 … : the line ending farthest off
    d = [np.min(np.linalg.norm(s - sc.obstacles[0], axis=0)) for s in plan.states]
    assert select_sample(plan.controls, plan.states, sc) == int(np.argmax(d))
    # a non-finite sample is never chosen
    bad = _plan([3.0, 2.2])
    bad.states[1, 0, 3] = np.nan
    assert select_sample(bad.controls, bad.states, sc) == 0


def test_best_of_keeps_one_candidate_per_group_and_sums_their_times():
    sc = _scenario()
    plan = _plan([0.0, 3.0, 2.2, 3.0, 2.9, 2.5], through=(0,))  # groups (0,1,2) and (3,4,5)
    best = best_of(plan, sc, 3)
    np.testing.assert_array_equal(best.states, plan.states[[2, 5]])
    np.testing.assert_allclose(best.plan_time_s, [1 + 2 + 3, 4 + 5 + 6])
    with pytest.raises(ValueError, match="groups of 4"):
        best_of(plan, sc, 4)


def test_goal_error_and_detour_count_alike():
    """Far from anyone (a tie on clearance): ending 0.3 m short on a straight line (deviation
    0.3 − 0.3 = 0) beats reaching the goal over a 1 m detour (0 + 1) and ending 0.5 m to the side
    (0.5 + 0.03)."""
    far = np.repeat(np.array([[2.0], [50.0]]), T + 1, axis=1)[None]
    sc = Scenario("far", np.zeros(2), np.array([4.0, 0.0]), far, horizon=T, barrier_radius=1.0, collision_radius=0.6)
    detour = np.stack([np.array([0, 1, 2, 3, 4.0]), np.array([0, 0.75, 1.5, 0.75, 0.0])])
    short = np.stack([np.linspace(0, 3.7, T + 1), np.zeros(T + 1)])
    side = np.stack([np.linspace(0, 4, T + 1), np.linspace(0, 0.5, T + 1)])
    states = np.stack([detour, short, side])
    assert select_sample(np.diff(states, axis=-1) / 0.1, states, sc) == 1
    assert select_sample(np.diff(states[[0, 2]], axis=-1) / 0.1, states[[0, 2]], sc) == 1  # side: 0.53 < 1.0


def test_without_a_deviation_model_people_known_only_at_first_get_a_growing_margin():
    """At dt = 0.25 s (the deviation model is fitted at 0.1 s) with ``known_index`` 0, a sample
    ending 1.05 m from an extrapolated person at step 4 has a clearance of
    1.05 − 0.2 m/s · 1 s = 0.85 m, below the barrier, so a sample keeping 1 m wins even when it
    deviates more; without ``known_index`` both keep the barrier (a tie)."""
    from cobl.planners.selection import UNCERTAINTY_GROWTH

    assert UNCERTAINTY_GROWTH == 0.2
    person = np.repeat(np.array([[4.0], [0.0]]), T + 1, axis=1)[None]
    goal = np.array([4.0, 2.0])

    def line_to(y_end):
        return np.stack([np.linspace(0, 4, T + 1), np.linspace(0, y_end, T + 1)])

    near, far = line_to(1.05), line_to(1.5)  # end 1.05 m / 1.5 m from the person
    states = np.stack([near, far])
    controls = np.diff(states, axis=-1) / 0.25
    sc = Scenario("m", np.zeros(2), goal, person, dt=0.25, horizon=T, barrier_radius=1.0, collision_radius=0.6,
                  metadata={"known_index": 0})
    assert select_sample(controls, states, sc) == 1
    everything = Scenario("m", np.zeros(2), goal, person, dt=0.25, horizon=T, barrier_radius=1.0,
                          collision_radius=0.6)
    assert select_sample(controls, states, everything) == 1  # a tie on clearance; far ends closer to the goal
    states[1] = line_to(2.9)  # now far deviates more than near: 0.9 + 0.94 vs 0.95 + 0.14 m
    assert select_sample(np.diff(states, axis=-1) / 0.25, states, everything) == 0
    assert select_sample(np.diff(states, axis=-1) / 0.25, states, sc) == 1


def test_extrapolated_people_are_scored_by_the_chance_of_entering_their_barrier():
    """A person known only at first walks +x at 1 m/s along y = 3 from x = 0. A plan from
    (1.8, 0) straight up to (1.8, 6) crosses y = 3 at 4 s, 2.2 m behind the constant-velocity
    point: at least 1.32 m from that line at every step (a tie with any other safe
    plan if the line were the truth), but real walkers slow down and turn, so under the shipped
    deviation model it enters the barrier with positive probability. A 6 m detour to the left
    never does and is chosen, although it deviates more."""
    from cobl.data.deviations import collision_probability, shipped_deviations

    H = 80
    t = np.arange(H + 1) * 0.1
    person = np.stack([t * 1.0, np.full(H + 1, 3.0)])[None]  # [1, 2, 81] the cv line
    start, goal = np.array([1.8, 0.0]), np.array([1.8, 6.0])
    near = np.stack([np.full(H + 1, 1.8), t / 8.0 * 6.0])
    far = np.stack([1.8 - 6.0 * np.sin(np.pi * t / 8.0), t / 8.0 * 6.0])
    states = np.stack([near, far])
    controls = np.diff(states, axis=-1) / 0.1
    assert np.min(np.linalg.norm(states - person, axis=1)) > 1.0  # both clear the cv line at every step
    risk = collision_probability(states, shipped_deviations().hypotheses(person, 0, 0.1), 1.0)
    assert risk[0] > 0.1 and risk[1] == 0.0  # 0.30 with the shipped fit
    told = Scenario("r", start, goal, person, horizon=H, barrier_radius=1.0, collision_radius=0.7,
                    metadata={"known_index": 0})
    assert select_sample(controls, states, told) == 1
    everything = Scenario("r", start, goal, person, horizon=H, barrier_radius=1.0, collision_radius=0.7)
    assert select_sample(controls, states, everything) == 0  # told the truth: a tie, near deviates less


def test_a_scene_cut_from_a_training_file_is_scored_without_that_file():
    """The same person and plan as above: a scene that names a training file in its metadata is
    scored by the shipped fit that left that file out, any other scene by the full fit."""
    from cobl.data.deviations import collision_probability, shipped_deviations
    from cobl.planners.selection import ACCEPTABLE_RISK, safety_score

    t = np.arange(81) * 0.1
    person = np.stack([t * 1.0, np.full(81, 3.0)])[None]
    states = np.stack([np.full(81, 1.8), t / 8.0 * 6.0])[None]
    scores = {}
    for name in (None, "students001.txt", "crowds_zara01.txt"):
        metadata = {"known_index": 0, **({"file": name} if name else {})}
        scenario = Scenario("r", np.array([1.8, 0.0]), np.array([1.8, 6.0]), person, horizon=80,
                            barrier_radius=1.0, collision_radius=0.7, metadata=metadata)
        risk = collision_probability(states, shipped_deviations(name).hypotheses(person, 0, 0.1), 1.0)
        scores[name] = float(safety_score(states, scenario)[0])
        assert scores[name] == pytest.approx(-max(float(risk[0]), ACCEPTABLE_RISK))
    assert len(set(scores.values())) == 3  # three different fits, three different chances


def test_the_safety_score_is_bounded_and_finite_whatever_the_people():
    """Property: for any people (absent stretches, standing, fast, far, on the plan) and any
    known index, the partial-knowledge score of finite plans lies in [-1, -ACCEPTABLE_RISK]
    (the barrier radius with nobody there) and a plan through a person's known position scores -1."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    from cobl.planners.selection import ACCEPTABLE_RISK, safety_score
    from cobl.scenarios.knowledge import with_knowledge

    H = 50  # 5 s: every level leaves some of it extrapolated

    @settings(max_examples=60, deadline=None, derandomize=True, database=None,
              suppress_health_check=list(HealthCheck))  # the same 60 cases on every run
    @given(st.integers(0, 2**32 - 1), st.integers(0, 5), st.sampled_from(["init", "2s", "4s"]))
    def check(seed, people, level):
        rng = np.random.default_rng(seed)
        t = np.arange(H + 1) * 0.1
        obstacles = rng.uniform(-5, 5, (people, 2, 1)) + rng.uniform(-2, 2, (people, 2, 1)) * t
        obstacles = np.where(rng.random((people, 1, H + 1)) < 0.1, np.nan, obstacles)
        sc = with_knowledge(Scenario("p", np.zeros(2), np.array([3.0, 0.0]), obstacles, horizon=H), level)
        states = np.stack([np.stack([np.linspace(0, 3, H + 1), np.full(H + 1, y)]) for y in (-1.0, 0.0, 1.0)])
        score = safety_score(states, sc)
        if people == 0:  # nobody to meet: every plan keeps the barrier
            np.testing.assert_array_equal(score, sc.barrier_radius)
            return
        assert np.all(np.isfinite(score)) and np.all((score >= -1.0) & (score <= -ACCEPTABLE_RISK))
        k = sc.metadata["known_index"]
        for q in range(people):
            if np.isfinite(obstacles[q, :, k]).all():
                through = states[:1].copy()
                through[0, :, k] = obstacles[q, :, k]  # at the person's known position at k
                assert safety_score(through, sc)[0] == -1.0

    check()


def test_a_sample_touching_a_wall_never_wins_and_clear_ones_tie():
    """Three straight samples at y = 0.1, 0.5 and 1.0 beside a wall on y = 0 (robot radius 0.3):
    the first touches it, so the second wins (it keeps more than the cap, 0.2 > 0.1, and ties
    with the third, which it beats on deviation: a shorter path to the goal at y = 0.5)."""
    from cobl.geometry import StaticGeometry
    from cobl.planners.selection import select_sample
    from cobl.types import Scenario

    T = 10
    x = np.linspace(0.0, 4.0, T + 1)
    states = np.stack([np.stack([x, np.full(T + 1, y)]) for y in (0.1, 0.5, 1.0)])
    controls = np.diff(states, axis=-1) / 0.1
    wall = StaticGeometry.build(walls=[[[-5.0, 0.0], [5.0, 0.0]]])
    scenario = Scenario("wall", start=[0.0, 0.1], goal=[4.0, 0.1], obstacles=np.zeros((0, 2, T + 1)), horizon=T,
                        static=wall)
    assert select_sample(controls, states, scenario) == 1
    open_space = Scenario("open", start=[0.0, 0.1], goal=[4.0, 0.1], obstacles=np.zeros((0, 2, T + 1)), horizon=T)
    assert select_sample(controls, states, open_space) == 0  # without the wall the closest to the goal wins
