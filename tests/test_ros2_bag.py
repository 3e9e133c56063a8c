"""ROS 2 bags of the closed loop: an episode written as a bag reads back through ``rosbags``
with the ROS 2 types, and replaying a bag made from a JSON scene gives the plans of simulating
that JSON scene."""

import numpy as np
import pytest

pytest.importorskip("rosbags")

from cobl.cli import main  # noqa: E402
from cobl.scenarios.io import save_scenario  # noqa: E402
from cobl.types import Scenario  # noqa: E402


def _scene_file(tmp_path):
    T = 80
    t = np.arange(T + 1) * 0.1
    walker = np.stack([4.0 - 0.8 * t, 0.3 + 0.0 * t])  # walks at the robot along y = 0.3
    crosser = np.stack([2.5 + 0.0 * t, -3.0 + 0.9 * t])
    late = np.stack([5.0 - 0.5 * t, 2.0 + 0.0 * t])
    late[:, :20] = np.nan  # appears after 2 s
    obstacles = np.stack([walker, crosser, late])
    path = tmp_path / "scene.json"
    save_scenario(Scenario("bag-check", start=[0.0, 0.0], goal=[6.0, 0.0], obstacles=obstacles, horizon=T), path)
    return path


def test_a_bag_of_an_episode_reads_back_with_the_ros2_types(tmp_path):
    from rosbags.rosbag2 import Reader

    from cobl.ros2.bag import typestore

    scene = _scene_file(tmp_path)
    out = tmp_path / "run"
    assert main(["simulate", "--scene", str(scene), "--planners", "straight", "--episodes", "1", "--record-bag",
                 "--out", str(out), "--no-progress"]) == 0
    bag = out / "bags" / "straight" / "episode_0"
    store = typestore()
    counts, first_people = {}, None
    with Reader(bag) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types == {"/odom": "nav_msgs/msg/Odometry", "/people": "people_msgs/msg/People",
                         "/cmd_vel": "geometry_msgs/msg/Twist", "/cobl/plan": "nav_msgs/msg/Path"}
        for connection, ns, raw in reader.messages():
            message = store.deserialize_cdr(raw, connection.msgtype)
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
            if connection.topic == "/people" and first_people is None:
                first_people = message
    assert counts["/odom"] == counts["/people"] == counts["/cmd_vel"] + 1
    assert [p.name for p in first_people.people] == ["person0", "person1"]  # the late walker is not there yet
    assert first_people.people[0].position.x == pytest.approx(4.0)
    assert counts["/cobl/plan"] >= 1


@pytest.mark.parametrize("planner", ["cbf-qp", "cobl"])
def test_replaying_the_bag_gives_the_plans_of_the_json_scene(tmp_path, planner):
    scene = _scene_file(tmp_path)
    direct, again = tmp_path / "direct", tmp_path / "again"
    extra = ["--steps", "4"] if planner == "cobl" else []
    assert main(["simulate", "--scene", str(scene), "--planners", planner, "--episodes", "1", "--record-bag",
                 "--out", str(direct), "--no-progress", *extra]) == 0
    bag = direct / "bags" / planner / "episode_0"
    assert main(["simulate", "--scene", str(bag), "--planners", planner, "--episodes", "1", "--out", str(again),
                 "--no-progress", *extra]) == 0
    a, b = np.load(direct / "episodes.npz"), np.load(again / "episodes.npz")
    plans = [k for k in a.files if "plan" in k]
    assert plans
    for key in plans + [k for k in a.files if k.endswith("robot")]:
        np.testing.assert_allclose(b[key], a[key], atol=1e-9, err_msg=key)


def test_the_human_row_of_a_bag_drives_its_recorded_robot_again(tmp_path):
    scene = _scene_file(tmp_path)
    direct, again = tmp_path / "direct", tmp_path / "again"
    assert main(["simulate", "--scene", str(scene), "--planners", "vo", "--episodes", "1", "--record-bag",
                 "--out", str(direct), "--no-progress"]) == 0
    bag = direct / "bags" / "vo" / "episode_0"
    assert main(["simulate", "--scene", str(bag), "--planners", "human", "--episodes", "1", "--out", str(again),
                 "--no-progress"]) == 0
    a, b = np.load(direct / "episodes.npz"), np.load(again / "episodes.npz")
    recorded = [k for k in a.files if k.endswith("robot")][0]
    replayed = [k for k in b.files if k.endswith("robot")][0]
    n = min(a[recorded].shape[-1], b[replayed].shape[-1])
    np.testing.assert_allclose(b[replayed][..., :n], a[recorded][..., :n], atol=1e-6)  # the same path, tick by tick


def test_a_scenes_walls_travel_in_the_bag_as_its_map(tmp_path):
    from cobl.ros2.bag import bag_scene
    from cobl.sim.scenes import make_scenes

    out = tmp_path / "walls"
    assert main(["simulate", "--scene", "corridor", "--humans", "orca", "--people", "2", "--planners", "straight",
                 "--episodes", "1", "--timeout", "1", "--record-bag", "--out", str(out), "--no-progress"]) == 0
    scene = bag_scene(out / "bags" / "straight" / "episode_0")
    original = make_scenes("corridor", 1, seed=0, people=2)[0].static
    assert scene.static is not None
    low, high = scene.static.bounds  # the drawn map, 2 m beyond the walls and the paths
    assert np.all(low <= original.bounds[0] - 2.0) and np.all(high >= original.bounds[1] + 2.0)
    g = np.random.default_rng(0)
    points = low + (high - low) * g.random((2000, 2))
    near = original.distance_np(points) < np.min(np.concatenate([points - low, high - points], axis=1), axis=1) - 0.1
    points = points[near]  # nearer a wall than the map's edge (beyond which a map is occupied)
    assert len(points) > 500
    # the map's distance field follows the walls' to within two 5 cm cells
    np.testing.assert_allclose(scene.static.distance_np(points), original.distance_np(points), atol=0.1)
    assert np.abs(scene.static.distance_np(points) - original.distance_np(points)).max() > 0.0  # a map, not the walls
