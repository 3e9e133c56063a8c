"""Each way an episode can end, with scripted controllers and hand-placed people."""

import numpy as np
import pytest

from cobl.errors import ConfigError
from cobl.sim import SimConfig
from cobl.sim.controllers import PlannerController, ScriptedController, planning_goal
from cobl.sim.episode import run_episode
from cobl.sim.scenes import Scene
from cobl.sim.world import goal_fraction, segment_min_distance
from cobl.types import Plan


def _scene(start, goal, tracks=None, name="test"):
    tracks = np.zeros((0, 2, 1)) if tracks is None else np.asarray(tracks, dtype=float)
    P = tracks.shape[0]
    return Scene(name=name, start=np.asarray(start, float), goal=np.asarray(goal, float),
                 people_start=tracks[:, :, 0] if P else np.zeros((0, 2)), people_goal=tracks[:, :, -1] if P else np.zeros((0, 2)),
                 people_speed=np.ones(P), tracks=tracks, dt=0.1)


def _constant(u, n=400):
    return ScriptedController(np.repeat(np.asarray(u, float)[:, None], n, axis=1))


def test_success_when_within_the_goal_tolerance():
    # 1 m/s toward a goal 1.05 m away: 0.35 m left after 7 ticks, 0.25 m after 8 → success at 0.8 s
    ep = run_episode(_scene([0, 0], [1.05, 0]), _constant([1.0, 0.0]), "replay", SimConfig())
    assert ep.outcome == "success"
    assert ep.ticks == 8
    assert ep.duration_s == pytest.approx(0.8)
    assert ep.collision_time_s is None


def test_the_last_step_is_shortened_to_stop_at_the_goal():
    # tolerance 1 cm, goal 0.25 m ahead at 1 m/s: the third tick (0.2 -> 0.3 m) is cut at 0.25 m
    ep = run_episode(_scene([0, 0], [0.25, 0]), _constant([1.0, 0.0]), "replay", SimConfig(goal_tolerance=0.01))
    assert ep.outcome == "success"
    assert ep.ticks == 3
    np.testing.assert_allclose(ep.robot[:, -1], [0.25, 0.0], atol=1e-12)
    np.testing.assert_allclose(ep.controls[:, -1], [0.5, 0.0], atol=1e-12)


def test_goal_fraction_only_cuts_a_move_that_passes_the_goal():
    assert goal_fraction(np.zeros(2), np.array([1.0, 0.0]), np.array([0.5, 0.1]), 0.3) == pytest.approx(0.5)
    assert goal_fraction(np.zeros(2), np.array([1.0, 0.0]), np.array([0.5, 0.5]), 0.3) == 1.0  # passes 0.5 m off
    assert goal_fraction(np.zeros(2), np.array([1.0, 0.0]), np.array([2.0, 0.0]), 0.3) == 1.0  # not reached yet


def test_timeout_when_the_robot_stands_still():
    ep = run_episode(_scene([0, 0], [5, 0]), _constant([0.0, 0.0]), "replay", SimConfig(timeout_s=1.0))
    assert ep.outcome == "timeout"
    assert ep.ticks == 10
    assert ep.duration_s == pytest.approx(1.0)


def test_default_timeout_rule():
    c = SimConfig()
    assert c.timeout_for([0, 0], [3, 4]) == 20.0  # 2 × 5 m / 1 m/s = 10 s < 20 s
    assert c.timeout_for([0, 0], [15, 0]) == 30.0
    assert c.timeout_for([0, 0], [15, 0], scene_timeout=12.0) == 12.0
    assert SimConfig(timeout_s=7.0).timeout_for([0, 0], [15, 0], scene_timeout=12.0) == 7.0


def test_collision_time_with_a_standing_person():
    # person at 2.05 m, robot at 1 m/s: the centre distance 2.05 − t drops below 0.6 m during
    # the tick ending at 1.5 s (1.45 s < t)
    tracks = np.repeat(np.array([[2.05, 0.0]])[:, :, None], 400, axis=2)
    ep = run_episode(_scene([0, 0], [5, 0], tracks), _constant([1.0, 0.0]), "replay", SimConfig())
    assert ep.outcome == "collision"
    assert ep.collision_time_s == pytest.approx(1.5)
    assert ep.ticks == 15
    assert ep.collision_ticks == 1


def test_collision_counted_between_ticks():
    # a runner crosses the standing robot within one tick: 0.7 m away at both ends, 0 between
    d = segment_min_distance(np.zeros(2), np.zeros(2), np.array([[-0.7, 0.0]]), np.array([[0.7, 0.0]]))
    assert d[0] == pytest.approx(0.0)
    tracks = np.full((1, 2, 400), np.nan)
    tracks[0, :, 0], tracks[0, :, 1] = [-0.7, 0.0], [0.7, 0.0]
    ep = run_episode(_scene([0, 0], [5, 5], tracks), _constant([0.0, 0.0]), "replay", SimConfig())
    assert ep.outcome == "collision"
    assert ep.collision_time_s == pytest.approx(0.1)


def test_a_person_appearing_inside_the_collision_distance_is_not_a_collision_until_apart():
    """A recorded track that starts 0.4 m from the standing robot (it could not have been seen)
    counts as an appearance overlap; once it has been 0.6 m away, coming back is a collision."""
    tracks = np.full((1, 2, 400), np.nan)
    x = np.concatenate([0.4 + 0.1 * np.arange(6), 0.9 - 0.1 * np.arange(1, 395)])  # out to 0.9 m, then back
    tracks[0, 0, 5:], tracks[0, 1, 5:] = x[:395], 0.0
    ep = run_episode(_scene([0, 0], [0, 5], tracks), _constant([0.0, 0.0]), "replay", SimConfig(timeout_s=2.0))
    assert ep.appearance_overlaps == 1
    assert ep.outcome == "collision"
    # apart from tick 7 (0.6 m) on; back below 0.6 m in the tick ending at 1.4 s (0.9 → 0.5 → …)
    assert ep.collision_time_s == pytest.approx(1.4)
    away = tracks.copy()
    away[0, 0, 5:] = 0.4 + 0.1 * np.arange(395)  # walks away and never returns
    ep = run_episode(_scene([0, 0], [0, 5], away), _constant([0.0, 0.0]), "replay", SimConfig(timeout_s=2.0))
    assert (ep.outcome, ep.appearance_overlaps, ep.collision_time_s) == ("timeout", 1, None)


def test_segment_distance_with_people_absent_at_one_end():
    d = segment_min_distance(np.zeros(2), np.array([1.0, 0.0]), np.array([[np.nan, np.nan], [0.0, 1.0], [np.nan, np.nan]]),
                             np.array([[1.0, 2.0], [np.nan, np.nan], [np.nan, np.nan]]))
    np.testing.assert_allclose(d, [2.0, 1.0, np.inf])


def test_without_stop_on_collision_the_episode_goes_on_but_still_counts_as_a_collision():
    tracks = np.repeat(np.array([[1.0, 0.0]])[:, :, None], 400, axis=2)  # the robot walks through it
    ep = run_episode(_scene([0, 0], [3, 0], tracks), _constant([1.0, 0.0]), "replay", SimConfig(stop_on_collision=False))
    assert ep.outcome == "collision"
    assert ep.collision_time_s == pytest.approx(0.5)  # 1.0 − 0.5 = 0.5 < 0.6 in the tick ending at 0.5 s
    assert ep.collision_ticks == 12  # |1 − t| < 0.6 for 0.4 < t < 1.6: the ticks ending at 0.5 … 1.6 s
    assert np.linalg.norm(ep.robot[:, -1] - ep.goal) <= 0.3


def test_speed_is_clipped_to_max_speed():
    ep = run_episode(_scene([0, 0], [10, 0]), _constant([30.0, 40.0]), "replay", SimConfig(timeout_s=0.3))
    np.testing.assert_allclose(np.linalg.norm(ep.controls, axis=0), 2.0)


class _Failing:
    name = "failing"

    def __init__(self, mode):
        self.mode = mode

    def plan(self, scenario, n_samples=1, seed=0):
        if self.mode == "raise":
            raise RuntimeError("boom")
        T = scenario.horizon
        return Plan("failing", np.full((n_samples, 2, T), np.nan), np.zeros((n_samples, 2, T + 1)), np.zeros(n_samples))


@pytest.mark.parametrize("mode", ["raise", "nan"])
def test_a_failing_planner_stops_the_robot_and_is_never_a_success(mode):
    ep = run_episode(_scene([0, 0], [1, 0]), PlannerController(_Failing(mode)), "replay", SimConfig(timeout_s=1.0))
    assert ep.outcome == "planner_failure"
    assert ep.planner_failures == 3  # replans at ticks 0, 4, 8
    np.testing.assert_array_equal(ep.robot, 0.0)
    assert ("boom" in ep.failure_message) if mode == "raise" else ("non-finite" in ep.failure_message)


class _Recording:
    """A planner that plans straight to its goal at 1 m/s and records its inputs."""

    name = "recording"

    def __init__(self, warm=False):
        self.scenarios, self.previous = [], []
        if warm:
            self.plan = self._plan_warm

    def plan(self, scenario, n_samples=1, seed=0):
        self.scenarios.append(scenario)
        T = scenario.horizon
        d = scenario.goal - scenario.start
        u = np.repeat((d / np.linalg.norm(d))[None, :, None], T, axis=2) * np.linspace(1.0, 0.5, T)[None, None]
        from cobl.planners.base import rollout_np

        return Plan("recording", u, rollout_np(scenario.start, u, scenario.dt), np.zeros(1))

    def _plan_warm(self, scenario, n_samples=1, seed=0, previous_plan=None):
        self.previous.append(previous_plan)
        return _Recording.plan(self, scenario, n_samples, seed)


def test_the_planner_sees_a_scenario_built_from_the_prediction_and_the_carrot():
    tracks = np.stack([np.stack([np.linspace(0, 4, 400), np.full(400, -3.0)])])  # walks along +x, behind the robot
    planner = _Recording()
    run_episode(_scene([0, 0], [0, 2], tracks), PlannerController(planner), "replay", SimConfig(timeout_s=0.8))
    first, second = planner.scenarios[:2]
    np.testing.assert_allclose(first.start, [0, 0])
    np.testing.assert_allclose(first.goal, [0, 8.0])  # carrot: 1 m/s × 8 s toward the goal
    assert first.horizon == 80 and first.dt == pytest.approx(0.1)
    assert first.collision_radius == pytest.approx(0.6) and first.barrier_radius == pytest.approx(1.0)
    np.testing.assert_array_equal(first.obstacles, first.known_obstacles)
    step = 4.0 / 399
    # second replan at tick 4: constant velocity from ticks 3 and 4 of the track
    np.testing.assert_allclose(second.known_obstacles[0, :, 0], [4 * step, -3.0], atol=1e-12)
    np.testing.assert_allclose(second.known_obstacles[0, :, 10], [14 * step, -3.0], atol=1e-12)


def test_planning_goal_modes():
    c = SimConfig()
    np.testing.assert_allclose(planning_goal(np.array([1.0, 1.0]), np.array([1.0, 3.0]), c), [1.0, 9.0])
    np.testing.assert_allclose(planning_goal(np.array([1.0, 1.0]), np.array([1.0, 3.0]), c.replace(goal_mode="goal")), [1.0, 3.0])


def test_the_carrot_past_the_goal_keeps_the_barrier_radius_from_predicted_people():
    """Robot at the origin, goal (3, 0): a person standing at (5, 0) stops the carrot 1 m short of
    them, at (4, 0) (on the 5 cm grid the extent is checked on); the same person walking off at
    3 m/s along +y is 1 m away from the line by the time a 1 m/s robot gets past the goal, so the
    carrot is the straight one at (8, 0); a person only predicted at NaN is nobody."""
    c = SimConfig()
    T = c.horizon
    standing = np.repeat(np.array([[5.0], [0.0]]), T + 1, axis=1)[None]  # [1, 2, T+1]
    np.testing.assert_allclose(planning_goal(np.zeros(2), np.array([3.0, 0.0]), c, people=standing), [4.0, 0.0])
    t = np.arange(T + 1) * c.dt
    walking = np.stack([np.full(T + 1, 5.0), 3.0 * t])[None]
    np.testing.assert_allclose(planning_goal(np.zeros(2), np.array([3.0, 0.0]), c, people=walking), [8.0, 0.0])
    np.testing.assert_allclose(planning_goal(np.zeros(2), np.array([3.0, 0.0]), c, people=np.full((1, 2, T + 1), np.nan)), [8.0, 0.0])
    far = np.array([20.0, 0.0])  # beyond the carrot distance: the carrot is on the way, people or not
    np.testing.assert_allclose(planning_goal(np.zeros(2), far, c, people=standing), [8.0, 0.0])


def test_previous_plan_is_passed_only_to_planners_that_take_it():
    plain, warm = _Recording(), _Recording(warm=True)
    for planner in (plain, warm):
        run_episode(_scene([0, 0], [0, 5]), PlannerController(planner), "replay", SimConfig(timeout_s=0.8))
    assert plain.previous == []
    assert warm.previous[0] is None
    shifted = warm.previous[1]  # 4 ticks after the first plan: its controls shifted by 4
    first = np.linspace(1.0, 0.5, 80)
    np.testing.assert_allclose(shifted.controls[0, 1], np.concatenate([first[4:], np.full(4, first[-1])]))
    np.testing.assert_allclose(shifted.states[0, :, 0], warm.scenarios[1].start)


class _Refining(_Recording):
    """A recording planner that refines some plans: its ``variant(refine="always")`` records
    into ``approach`` instead."""

    refine = "close"

    def __init__(self):
        super().__init__()
        self.approach = None

    def variant(self, refine):
        self.approach = _Recording()
        self.approach.refine = refine
        return self.approach


def test_within_the_approach_distance_plans_aim_at_the_goal_and_every_one_is_refined():
    """The robot walks 2.4 m to its goal at about 0.8 m/s: the replans farther than 1 m from the
    goal go to the planner with the carrot 8 m ahead, the nearer ones to its refining variant
    with the goal itself; with 0 m, none do; a planner that never refines has no variant."""
    for within, nearer in ((1.0, True), (0.0, False)):
        planner = _Refining()
        ep = run_episode(_scene([0, 0], [0, 2.4]), PlannerController(planner), "replay",
                         SimConfig(timeout_s=4.0, approach_distance=within))
        assert ep.outcome == "success"
        assert planner.approach.refine == "always"
        starts = [s.start for s in planner.scenarios]
        assert all(np.linalg.norm(np.array([0, 2.4]) - s) >= within for s in starts)
        assert bool(planner.approach.scenarios) == nearer
        assert all(np.linalg.norm(np.array([0, 2.4]) - s.start) < within for s in planner.approach.scenarios)
        np.testing.assert_allclose([s.goal for s in planner.approach.scenarios], [[0, 2.4]] * len(planner.approach.scenarios))
        np.testing.assert_allclose([np.linalg.norm(s.goal - s.start) for s in planner.scenarios], 8.0)  # the carrot
    assert PlannerController(_Recording()).approach_planner is None
    with pytest.raises(ConfigError, match="approach_distance"):
        SimConfig(approach_distance=-1.0)


def test_config_errors_name_the_field():
    with pytest.raises(ConfigError, match="replan_every"):
        SimConfig(replan_every=0)
    with pytest.raises(ConfigError, match="predictor"):
        SimConfig(predictor="kalman")
    with pytest.raises(ConfigError, match="goal_tolerance"):
        SimConfig(goal_tolerance=-1.0)


@pytest.mark.parametrize("u, expected", [
    ([30.0, 40.0], [1.2, 1.6]),  # 50 m/s → 2 m/s, same direction
    ([1e10, 0.0], [2.0, 0.0]),
    ([1e200, 0.0], [2.0, 0.0]),  # 1e200² overflows: the plain norm is inf and the scale 0
    ([-1e308, 0.0], [-2.0, 0.0]),
    ([1e308, 1e308], [2 ** 0.5, 2 ** 0.5]),
    ([1.0, 1.0], [1.0, 1.0]),  # slower than max_speed: unchanged
    ([0.0, 0.0], [0.0, 0.0]),
])
def test_speed_clipping_keeps_the_direction_of_huge_controls(u, expected):
    from cobl.sim.world import clip_speed

    np.testing.assert_allclose(clip_speed(np.array(u), 2.0), expected)
    ep = run_episode(_scene([0, 0], [0, 50]), _constant(u), "replay", SimConfig(timeout_s=0.1))
    np.testing.assert_allclose(ep.controls[:, 0], expected)


@pytest.mark.parametrize("humans", ["replay", "orca", "sf"])
def test_a_robot_starting_inside_a_person_is_an_invalid_start_not_a_collision(humans):
    # a person standing 0.2 m from the robot's start (collision distance 0.6 m)
    tracks = np.repeat(np.array([[0.2, 0.0]])[:, :, None], 400, axis=2)
    with pytest.raises(ConfigError, match=r"scene 'test': invalid start: the robot starts 0.20 m from person 0, "
                                          r"closer than the collision distance 0.6 m"):
        run_episode(_scene([0, 0], [0, 5], tracks), _constant([0.0, 1.0]), humans, SimConfig())
    # 0.6 m away is outside: the episode runs
    tracks[0, 0] = 0.6
    assert run_episode(_scene([0, 0], [0, 5], tracks), _constant([0.0, 1.0]), humans, SimConfig()).ticks > 0


def test_an_invalid_start_in_a_scenario_file_is_one_line_naming_the_file(tmp_path, capsys):
    from cobl.cli import main

    path = tmp_path / "inside.json"
    path.write_text('{"start": [0, -4], "goal": [0, 4], "obstacles": [{"position": [0.2, -4], "velocity": [0, 0.5]}]}')
    code = main(["simulate", "--scene", str(path), "--humans", "sf", "--planners", "straight", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"cobl: error: {path}: invalid start: the robot starts 0.20 m from person 0")
    assert not (tmp_path / "out").exists()


class _LosingPeople:
    """A reactive people model whose one person becomes NaN in its second tick."""

    kind, reactive, radius = "sf", True, 0.3

    def __init__(self):
        self.positions, self.velocities, self.ticks = np.array([[3.0, 3.0]]), np.zeros((1, 2)), 0

    def step(self, dt, robot):
        self.ticks += 1
        if self.ticks == 2:
            self.positions = np.full((1, 2), np.nan)
        return self.positions.copy(), self.velocities.copy()

    def future(self, horizon):
        return None


def test_a_reactive_person_turning_non_finite_is_an_error_not_an_empty_scene():
    from cobl.sim.people import PeopleModelError
    from cobl.sim.world import World

    world = World(_scene([0, 0], [0, 5]), _LosingPeople(), SimConfig())
    world.step(np.array([0.0, 1.0]))
    with pytest.raises(PeopleModelError, match=r"--humans sf: people \[0\] of scene 'test' got a non-finite "
                                               r"position or velocity at t = 0.2 s"):
        world.step(np.array([0.0, 1.0]))


def test_coincident_social_force_people_no_longer_vanish_from_the_episode():
    """Two reactive people starting at the same point with the same goal: both are in every
    recorded tick, so the robot's minimum distance is to them (not 'nobody was there')."""
    track = np.stack([np.linspace(3.0, -3.0, 81), np.zeros(81)])
    scene = _scene([0, -4], [0, 4], np.stack([track, track]))
    ep = run_episode(scene, _constant([0.0, 1.0]), "sf", SimConfig(timeout_s=3.0))
    assert np.all(np.isfinite(ep.people))
    from cobl.sim.metrics import min_distance

    assert min_distance(ep) < 3.5


def test_a_larger_person_collides_farther_away_and_widens_the_planners_barrier():
    # two people standing at 2.05 m ahead (radius 0.5) and 3 m to the side (0.3): the robot at
    # 1 m/s touches the first when 2.05 − t < 0.3 + 0.5, during the tick ending at 1.3 s (1.25 s < t)
    scene = Scene(name="radii", start=np.zeros(2), goal=np.array([5.0, 0.0]),
                  people_start=np.array([[2.05, 0.0], [0.0, 3.0]]), people_goal=np.array([[2.05, 0.0], [0.0, 3.0]]),
                  people_speed=np.zeros(2), people_radius=np.array([0.5, 0.3]))
    ep = run_episode(scene, _constant([1.0, 0.0]), "orca", SimConfig(invisible=True))
    assert ep.outcome == "collision" and ep.collision_time_s == pytest.approx(1.3)
    planner = _Recording()
    run_episode(scene, PlannerController(planner), "orca", SimConfig(invisible=True, timeout_s=0.4))
    first = planner.scenarios[0]
    assert first.barrier_radius == pytest.approx(1.2) and first.collision_radius == pytest.approx(0.8)
    with pytest.raises(ConfigError, match="one radius"):
        run_episode(scene, _constant([1.0, 0.0]), "sf", SimConfig(invisible=True))


def test_the_barrier_shrinks_only_so_far_that_the_goal_is_not_shut_in():
    from cobl.sim.controllers import goal_clear_barrier

    def standing(*points):
        return np.repeat(np.asarray(points, float)[:, :, None], 81, axis=2)

    goal = np.array([0.0, 4.0])
    assert goal_clear_barrier(1.0, 0.6, goal, standing([0.85, 3.6])) == pytest.approx(np.hypot(0.85, 0.4))  # 0.94 m
    assert goal_clear_barrier(1.0, 0.6, goal, standing([0.0, 4.3], [3.0, 0.0])) == pytest.approx(0.7)  # not below 0.6 + 0.1
    assert goal_clear_barrier(1.0, 0.6, goal, standing([3.0, 4.0])) == 1.0
    assert goal_clear_barrier(1.0, 0.6, goal, np.full((1, 2, 81), np.nan)) == 1.0
    assert goal_clear_barrier(1.0, 0.6, goal, np.zeros((0, 2, 81))) == 1.0
    # the disc of success (0.3 m round the goal) outside the barrier: 0.94 − 0.3, not below 0.7
    assert goal_clear_barrier(1.0, 0.6, goal, standing([0.85, 3.6]), tolerance=0.3) == pytest.approx(0.7)
    assert goal_clear_barrier(1.0, 0.6, goal, standing([0.0, 5.2]), tolerance=0.3) == pytest.approx(0.9)


def test_the_final_approach_aims_at_the_part_of_the_disc_of_success_that_people_leave_free():
    from cobl.sim.controllers import reachable_goal

    def standing(*points):
        return np.repeat(np.asarray(points, float)[:, :, None], 81, axis=2)

    goal, robot = np.array([0.0, 4.0]), np.array([0.0, 2.0])
    # nobody within the barrier of the goal, nobody at all, nobody left: the goal itself
    np.testing.assert_array_equal(reachable_goal(goal, 0.3, 0.7, standing([0.0, 4.8]), robot), goal)
    np.testing.assert_array_equal(reachable_goal(goal, 0.3, 0.7, np.zeros((0, 2, 81)), robot), goal)
    np.testing.assert_array_equal(reachable_goal(goal, 0.3, 0.7, np.full((1, 2, 81), np.nan), robot), goal)
    # a person standing 0.6 m from the goal, beside it: the rings at 0.09 / 0.18 / 0.27 m keep
    # 0.7 m from them only on the far side; of those, the one nearest the robot (below the goal):
    # 16 directions 22.5° apart, 247.5° at 0.27 m keeps 0.746 m (270° only 0.658 m)
    aim = reachable_goal(goal, 0.3, 0.7, standing([0.6, 4.0]), robot)
    np.testing.assert_allclose(aim, goal + 0.27 * np.array([np.cos(np.radians(247.5)), np.sin(np.radians(247.5))]))
    assert np.linalg.norm(aim - [0.6, 4.0]) == pytest.approx(0.746, abs=1e-3)
    # a person 0.35 m from the goal: no point of the disc keeps 0.7 m; the farthest from them
    aim = reachable_goal(goal, 0.3, 0.7, standing([0.0, 4.35]), robot)
    np.testing.assert_allclose(aim, [0.0, 3.73], atol=1e-12)
