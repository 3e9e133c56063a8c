"""The field's test protocols: CrowdNav's circle-crossing test cases drawn as CrowdNav draws them,
and ``--scene crowdnav`` running with the protocol's fixed settings."""

import json

import numpy as np
import pytest

from cobl.cli import main
from cobl.sim.protocols import PROTOCOLS, crowdnav_test_case
from cobl.sim.scenes import make_scenes


def test_a_crowdnav_test_case_is_drawn_from_its_seed():
    case = crowdnav_test_case(0)
    np.testing.assert_array_equal(case.start, [0.0, -4.0])
    np.testing.assert_array_equal(case.goal, [0.0, 4.0])
    assert case.num_people == 5 and case.name == "crowdnav#0"
    np.testing.assert_array_equal(case.people_goal, -case.people_start)  # each walks to its antipode
    # the first human by hand: np.random.seed(1000), three draws (the seed's first start is clear of the robot)
    u = np.random.RandomState(1000).random_sample(3)
    first = 4.0 * np.array([np.cos(2 * np.pi * u[0]), np.sin(2 * np.pi * u[0])]) + (u[1:] - 0.5)
    np.testing.assert_allclose(case.people_start[0], first, atol=1e-12)
    points = np.concatenate([case.people_start, case.people_goal, [case.start, case.goal]])
    for i, p in enumerate(case.people_start):  # every start keeps 0.8 m from everything drawn before it
        earlier = np.concatenate([case.people_start[:i], case.people_goal[:i], [case.start, case.goal]])
        assert np.linalg.norm(earlier - p, axis=1).min() >= 0.8
    assert np.all(np.abs(np.linalg.norm(case.people_start, axis=1) - 4.0) <= 0.5 * np.sqrt(2) + 1e-12)
    assert points.shape == (12, 2)


def test_the_protocols_scenes_are_its_test_cases_in_order():
    scenes = make_scenes("crowdnav", 3, seed=0)
    assert [s.name for s in scenes] == ["crowdnav#0", "crowdnav#1", "crowdnav#2"]
    np.testing.assert_array_equal(make_scenes("crowdnav", 1, seed=2)[0].people_start, scenes[2].people_start)
    protocol = PROTOCOLS["crowdnav"]
    assert protocol.episodes == 500 and protocol.people == 5 and protocol.invisible
    assert protocol.config["timeout_s"] == 24.0 and protocol.config["max_speed"] == 1.0


def test_simulate_runs_the_protocol_with_its_settings(tmp_path, capsys):
    out = tmp_path / "cn"
    assert main(["simulate", "--scene", "crowdnav", "--planners", "orca", "--episodes", "2", "--out", str(out),
                 "--no-progress"]) == 0
    results = json.loads((out / "results.json").read_text())
    text = json.dumps(results)
    assert '"invisible": true' in text and '"max_speed": 1.0' in text and '"timeout_s": 24.0' in text
    rc = main(["simulate", "--scene", "crowdnav", "--people", "3", "--planners", "orca", "--out", str(tmp_path / "x")])
    assert rc != 0 and "fixed protocol" in capsys.readouterr().err


def test_the_flows_walk_their_ways():
    rng = np.random.default_rng(3)
    flow = make_scenes("flow", 1, seed=3, people=20)[0]
    direction = np.sign(flow.people_goal[:, 0] - flow.people_start[:, 0])
    np.testing.assert_allclose(np.abs(flow.people_goal[:, 0] - flow.people_start[:, 0]), 12.0)  # 12 m along the band
    np.testing.assert_array_equal(direction, -np.sign(flow.people_start[:, 0]))  # from their side across
    np.testing.assert_array_equal(flow.people_goal[:, 1], flow.people_start[:, 1])
    assert np.all(np.abs(flow.people_start[:, 1]) <= 1.5) and {-1.0, 1.0} <= set(direction)
    cross = make_scenes("crossing-flow", 1, seed=3, people=12)[0]
    np.testing.assert_allclose(cross.people_goal[:, 1] - cross.people_start[:, 1], 12.0)
    np.testing.assert_array_equal(cross.people_goal[:, 0], cross.people_start[:, 0])
    assert np.all(cross.people_start[:, 1] <= -1.0)
    for scene in (flow, cross):
        points = scene.people_start
        d = np.linalg.norm(points[:, None] - points[None], axis=-1) + np.eye(len(points)) * 9
        assert d.min() >= 0.8 and np.linalg.norm(points - scene.start, axis=1).min() >= 0.8
    assert rng is not None


def test_a_crowdnav_plus_test_case_is_drawn_from_its_seed():
    from cobl.sim.protocols import crowdnav_plus_seed, crowdnav_plus_test_case

    assert [crowdnav_plus_seed(i) for i in (0, 1, 249, 250, 499, 500)] == [1425, 1427, 1923, 1425, 1923, 2425]
    case = crowdnav_plus_test_case(3)
    # the robot by hand: np.random.seed(1431), four uniforms in [−6, 6] until 8 m apart
    rng = np.random.RandomState(1431)
    while True:
        r = rng.uniform(-6, 6, 4)
        if np.hypot(r[0] - r[2], r[1] - r[3]) >= 8:
            break
    np.testing.assert_array_equal(case.start, r[:2])
    np.testing.assert_array_equal(case.goal, r[2:])
    assert case.num_people == 20
    assert np.all((case.people_radius >= 0.3) & (case.people_radius <= 0.5))
    assert np.all((case.people_speed >= 0.5) & (case.people_speed <= 1.5))
    np.testing.assert_array_equal(case.people_goal, -case.people_start)
    offset = case.people_start - 6 * np.sqrt(2) * case.people_start / np.linalg.norm(case.people_start, axis=1, keepdims=True)
    assert np.linalg.norm(case.people_start, axis=1).min() > 6 * np.sqrt(2) - 2 * np.sqrt(2)  # noise U(0, 2) per axis
    assert offset.shape == (20, 2)
    for i, p in enumerate(case.people_start):  # clear of the robot's and every earlier human's start and goal
        for q, g, r_q in [(case.start, case.goal, 0.3)] + [(case.people_start[j], case.people_goal[j], case.people_radius[j]) for j in range(i)]:
            assert min(np.linalg.norm(p - q), np.linalg.norm(p - g)) >= case.people_radius[i] + r_q + 0.25 - 1e-12
    np.testing.assert_array_equal(crowdnav_plus_test_case(253).people_start, case.people_start)  # each case twice
    assert case.crowd.orca.safety_space == 0.15 and case.crowd.orca.max_neighbors == 19


def test_crowdnav_plus_rules_change_goals_every_5_s_and_replace_people_at_their_goals():
    from cobl.sim.people import ORCAPeople
    from cobl.sim.protocols import CrowdNavPlusRules
    from cobl.sim.records import RobotState

    robot = RobotState(np.array([0.0, -5.0]), np.zeros(2), 0.3, np.array([0.0, 5.0]))
    # person 0 stands 0.1 m from its goal (radius 0.4): replaced after the first tick
    people = ORCAPeople(np.array([[3.0, 0.0], [-3.0, 0.0]]), np.array([[3.1, 0.0], [3.0, 8.0]]), np.array([1.0, 1.0]), 0.1,
                        radius=np.array([0.4, 0.3]), visible=False, rules=CrowdNavPlusRules(np.random.RandomState(0), 0.1))
    people.step(0.1, robot)
    assert people.ids.tolist() == [2, 1]
    assert 0.3 <= people.radii[0] <= 0.5 and 0.5 <= people.speeds[0] <= 1.5
    np.testing.assert_allclose(people.goals[0], -people.positions[0])
    assert np.linalg.norm(people.positions[0]) > 6 * np.sqrt(2) - 2 * np.sqrt(2)
    goals = people.goals.copy()
    for _ in range(48):  # ticks 2..49: no goal change yet
        people.step(0.1, robot)
    np.testing.assert_array_equal(people.goals[1], goals[1])
    changed = []
    for seed in range(20):  # at 5 s each person takes a new goal with chance 0.5
        p = ORCAPeople(np.array([[-3.0, 0.0]]), np.array([[3.0, 8.0]]), np.array([1.0]), 0.1, visible=False,
                       rules=CrowdNavPlusRules(np.random.RandomState(seed), 0.1))
        for _ in range(50):
            p.step(0.1, robot)
        changed.append(not np.array_equal(p.goals[0], [3.0, 8.0]))
        if changed[-1]:
            assert abs(np.linalg.norm(p.goals[0]) - 6 * np.sqrt(2)) <= 0.5 * np.sqrt(2) + 1e-9
    assert 3 <= sum(changed) <= 17


def test_a_respawned_person_is_new_to_the_world_and_the_predictor():
    from cobl.sim.predictors import ConstantVelocityPredictor
    from cobl.sim.records import Observation

    def obs(tick, position, ids):
        return Observation(tick=tick, time=tick * 0.1, robot_position=np.zeros(2), robot_velocity=np.zeros(2),
                           robot_state=np.zeros(2), goal=np.ones(2), people_positions=np.array([position], float),
                           people_velocities=np.array([[0.5, 0.0]]), people_ids=np.array(ids))

    cv = ConstantVelocityPredictor()
    cv.observe(obs(0, [0.0, 0.0], [0]))
    np.testing.assert_allclose(cv.velocities(obs(1, [0.1, 0.0], [0]), 0.1), [[1.0, 0.0]])
    # the row now holds someone new 9 m away: its own reported velocity, not a 90 m/s jump
    np.testing.assert_allclose(cv.velocities(obs(2, [9.1, 0.0], [7]), 0.1), [[0.5, 0.0]])


def test_crowdnav_20_runs_with_its_fixed_settings(tmp_path, capsys):
    out = tmp_path / "cn20"
    assert main(["simulate", "--scene", "crowdnav-20", "--planners", "orca", "--episodes", "2", "--seed", "500",
                 "--out", str(out), "--no-progress"]) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["config"]["sensing_surfaces"] is True and results["config"]["timeout_s"] == 49.0
    arrays = np.load(out / "episodes.npz")
    radii, people = arrays["orca/0/people_radii"], arrays["orca/0/people"]
    assert len(radii) == len(people) >= 20 and np.all((radii >= 0.3) & (radii <= 0.5))
    assert main(["simulate", "--scene", "crowdnav-20", "--sensing-radius", "3", "--planners", "orca", "--out", str(out)]) == 2
    assert "it sets --sensing-radius itself" in capsys.readouterr().err


def test_a_replaced_person_gets_its_own_row_in_the_episode():
    from cobl.sim import SimConfig
    from cobl.sim.controllers import ScriptedController
    from cobl.sim.people import ORCAPeople
    from cobl.sim.protocols import CrowdNavPlusRules
    from cobl.sim.scenes import Scene
    from cobl.sim.world import World

    # person 0 stands 0.1 m from its goal, 1.5 m from a robot that stays put: replaced after tick 1
    scene = Scene(name="respawn", start=np.zeros(2), goal=np.array([0.0, 5.0]), people_start=np.array([[1.5, 0.0]]),
                  people_goal=np.array([[1.6, 0.0]]), people_speed=np.ones(1))
    people = ORCAPeople(scene.people_start, scene.people_goal, scene.people_speed, 0.1, radius=0.4, visible=False,
                        rules=CrowdNavPlusRules(np.random.RandomState(0), 0.1))
    world = World(scene, people, SimConfig(timeout_s=0.3))
    controller = ScriptedController(np.zeros((2, 10)))
    while not world.done:
        world.step(controller.act(world.observe()))
    _, _, tracks = world.trajectories()
    assert tracks.shape == (2, 2, 4)  # the first person, then the one who replaced it
    assert np.all(np.isfinite(tracks[0, :, :1])) and np.all(np.isnan(tracks[0, :, 1:]))  # there at t = 0 only
    assert np.all(np.isnan(tracks[1, :, :1])) and np.all(np.isfinite(tracks[1, :, 1:]))  # from t = 0.1 s on
    assert np.linalg.norm(tracks[1, :, 1]) > 6 * np.sqrt(2) - 2 * np.sqrt(2)  # on the circle, not walked there
    assert world.outcome == "timeout"


def _seen(tick, positions, velocities, ids=None):
    from cobl.sim.records import Observation

    return Observation(tick=tick, time=tick * 0.1, robot_position=np.zeros(2), robot_velocity=np.zeros(2),
                       robot_state=np.zeros(2), goal=np.array([5.0, 0.0]), people_positions=np.array(positions, float),
                       people_velocities=np.array(velocities, float), people_ids=None if ids is None else np.array(ids))


def test_the_orca_robot_remembers_people_it_no_longer_sees_as_crowdnav_plus_does():
    from cobl.sim import SimConfig
    from cobl.sim.controllers import ORCAPolicy

    nan = [np.nan, np.nan]
    for remember in (True, False):
        policy = ORCAPolicy(remember_unseen=remember)
        policy.reset(crowdnav_test_case(0), SimConfig())
        policy._people(_seen(0, [[2.0, 0.0]], [[0.0, 1.0]], ids=[4]))
        positions, velocities, radii = policy._people(_seen(5, [nan], [nan], ids=[4]))  # unseen 0.5 s later
        if remember:  # where its last seen velocity took it: 0.5 m on
            np.testing.assert_allclose(positions, [[2.0, 0.5]])
            np.testing.assert_allclose(velocities, [[0.0, 1.0]])
            np.testing.assert_allclose(radii, [0.3])
        else:
            assert positions.shape == (0, 2)
    # someone new in the row (a respawn) is not the remembered person
    policy = ORCAPolicy(remember_unseen=True)
    policy.reset(crowdnav_test_case(0), SimConfig())
    policy._people(_seen(0, [[2.0, 0.0]], [[0.0, 1.0]], ids=[4]))
    assert policy._people(_seen(1, [nan], [nan], ids=[9]))[0].shape == (0, 2)


def test_the_orca_robot_of_crowdnav_plus_takes_its_settings_and_the_peoples_neighbour_distance():
    from cobl.sim import SimConfig
    from cobl.sim.controllers import ORCAPolicy, make_controller
    from cobl.sim.protocols import CROWDNAV_PLUS_SAFETY_SPACE, crowdnav_plus_test_case

    protocol = PROTOCOLS["crowdnav-20"]
    policy = make_controller("orca", None, protocol.orca_robot)
    assert (policy.safety_space, policy.people_safety_space) == (CROWDNAV_PLUS_SAFETY_SPACE, CROWDNAV_PLUS_SAFETY_SPACE)
    assert policy.max_neighbors is None and policy.remember_unseen
    scene = crowdnav_plus_test_case(500)
    policy.reset(scene, SimConfig().replace(**protocol.config))
    assert policy.reach == scene.crowd.orca.neighbor_dist and 5.0 <= policy.reach <= 10.0
    plain = make_controller("orca", None, PROTOCOLS["crowdnav"].orca_robot)
    plain.reset(scene, SimConfig())
    assert plain.reach == 10.0 and plain.max_neighbors == 10
    # the padding turns the robot further aside from a person standing beside its way
    config = SimConfig(preferred_speed=1.0)
    obs = _seen(0, [[1.0, 0.55]], [[0.0, 0.0]])
    turns = []
    for pad in (0.0, CROWDNAV_PLUS_SAFETY_SPACE):
        policy = ORCAPolicy(safety_space=pad, people_safety_space=pad)
        policy.reset(crowdnav_test_case(0), config)
        turns.append(policy.act(obs)[1])
    assert turns[1] < turns[0] <= 0.0
