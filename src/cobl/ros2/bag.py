"""ROS 2 bags of the closed loop (``rosbags``, MCAP storage, the ROS 2 Jazzy message types):
``cobl simulate --record-bag`` writes each episode as a bag, and ``cobl simulate --scene BAG``
replays the people a bag tracked.

A bag of an episode (:func:`write_episode_bag`) holds, at every 0.1 s tick, ``/odom``
(``nav_msgs/Odometry``: the robot's position, heading and velocity), ``/people``
(``people_msgs/People``: ``person<p>`` by row, position and velocity, the people present),
``/cmd_vel`` (``geometry_msgs/Twist`` in the robot's base frame) and, at every replan,
``/cobl/plan`` (``nav_msgs/Path``); its custom data name the scene, its start and goal. Stamps
run from :data:`BAG_T0_NS`. The messages are the bytes of :mod:`cobl.ros2.messages`; the bag's
connections carry the ROS 2 type names and definitions, so ``ros2 bag`` and ``rosbags`` read
them as the ROS 2 types.

A bag as a scene (:func:`bag_scene`): the people of ``/people`` by name, resampled onto the
simulator's 0.1 s ticks (a person is present from the tick after its first message to its last
one), replayed as recorded people (:func:`~cobl.sim.scenes.tracks_scene`, as a scenario
file's); the robot's start and goal from the bag's custom data where
cobl wrote it, else the first ``/odom`` position and the last ``/goal_pose`` (or the last
``/odom`` position, where the bag has no goal). The recorded robot (``/odom`` on the same
ticks, linear between its messages, held before the first and after the last) becomes the
scene's ``robot_track``, which ``--planners human`` drives again: the Human row. A scene's
walls, furniture and maps are written once, at tick 0, as ``/map`` (``nav_msgs/OccupancyGrid``:
:func:`~cobl.ros2.convert.grid_from_static`, 5 cm cells where it is not a map already, 2 m
beyond the geometry and wherever the robot and the people went), and a
bag's last ``/map`` is the replayed scene's static geometry (occupied at 65 %, unknown cells
occupied, as the node reads it).
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path

import numpy as np

from cobl.errors import ConfigError
from cobl.ros2 import messages as m
from cobl.ros2.convert import grid_from_static, path_from_states, quaternion_of, static_from_grid, twist_from_control

BAG_T0_NS = 1_000_000_000  # ns, the stamp of tick 0 in a written bag
FRAME = "odom"
PERSON_MSG = ("string name\ngeometry_msgs/Point position\ngeometry_msgs/Point velocity\nfloat64 reliability\n"
              "string[] tagnames\nstring[] tags\n")
PEOPLE_MSG = "std_msgs/Header header\npeople_msgs/Person[] people\n"
TOPICS = {  # topic -> (ROS 2 type, struct)
    "/odom": ("nav_msgs/msg/Odometry", m.Odometry),
    "/people": ("people_msgs/msg/People", m.People),
    "/cmd_vel": ("geometry_msgs/msg/Twist", m.Twist),
    "/cobl/plan": ("nav_msgs/msg/Path", m.Path),
    "/goal_pose": ("geometry_msgs/msg/PoseStamped", m.PoseStamped),
    "/map": ("nav_msgs/msg/OccupancyGrid", m.OccupancyGrid),
}


def typestore():
    """The ROS 2 Jazzy type store of ``rosbags`` with ``people_msgs`` added."""
    from rosbags.typesys import Stores, get_typestore, get_types_from_msg

    store = get_typestore(Stores.ROS2_JAZZY)
    types = {**get_types_from_msg(PERSON_MSG, "people_msgs/msg/Person"), **get_types_from_msg(PEOPLE_MSG, "people_msgs/msg/People")}
    store.register(types)
    return store


def _stamp(tick: int, dt: float) -> tuple[int, m.Time]:
    ns = BAG_T0_NS + int(round(tick * dt * 1e9))
    return ns, m.Time(ns // 1_000_000_000, ns % 1_000_000_000)


def write_episode_bag(episode, folder: str | Path, dynamics: str = "single-integrator") -> Path:
    """``episode`` (:class:`~cobl.sim.records.Episode`) as a ROS 2 bag in ``folder`` (which must
    not exist yet; module docstring)."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = typestore()
    folder = Path(folder)
    dt, N = episode.dt, episode.controls.shape[1]
    robot, people = np.asarray(episode.robot), np.asarray(episode.people)
    velocity = np.diff(robot, axis=1) / dt  # [2, N] executed mean velocity of each tick
    headings = episode.headings if episode.headings is not None else np.zeros(robot.shape[1])
    plans_at = {int(t): k for k, t in enumerate(np.asarray(episode.replan_ticks))}
    with Writer(folder, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        writer.set_custom_data("cobl.scene", episode.scene)
        writer.set_custom_data("cobl.start", json.dumps([float(v) for v in episode.start]))
        writer.set_custom_data("cobl.goal", json.dumps([float(v) for v in episode.goal]))
        writer.set_custom_data("cobl.planner", episode.planner)
        connections = {topic: writer.add_connection(topic, name, typestore=store) for topic, (name, _) in TOPICS.items()
                       if topic != "/goal_pose" and (topic != "/map" or episode.static is not None)}
        if episode.static is not None:
            ns, stamp = _stamp(0, dt)
            cover = np.concatenate([robot.T, people.transpose(0, 2, 1).reshape(-1, 2)])
            writer.write(connections["/map"], ns, grid_from_static(episode.static, FRAME, stamp, cover=cover).serialize())
        for k in range(N + 1):
            ns, stamp = _stamp(k, dt)
            v = velocity[:, min(k, N - 1)] if N else np.zeros(2)
            yaw = float(headings[k])
            c, s = math.cos(yaw), math.sin(yaw)
            odom = m.Odometry(m.Header(stamp, FRAME), "base_link",
                              m.PoseWithCovariance(m.Pose(m.Point(float(robot[0, k]), float(robot[1, k]), 0.0), quaternion_of(yaw))),
                              m.TwistWithCovariance(m.Twist(m.Vector3(float(c * v[0] + s * v[1]), float(-s * v[0] + c * v[1]), 0.0))))
            writer.write(connections["/odom"], ns, odom.serialize())
            here = people[:, :, k]
            ahead = people[:, :, min(k + 1, N)]
            crowd = [m.Person(f"person{p}", m.Point(float(here[p, 0]), float(here[p, 1]), 0.0),
                              m.Point(*(float(x) for x in np.nan_to_num((ahead[p] - here[p]) / dt)), 0.0), 1.0)
                     for p in range(people.shape[0]) if np.all(np.isfinite(here[p]))]
            writer.write(connections["/people"], ns, m.People(m.Header(stamp, FRAME), crowd).serialize())
            if k < N:
                twist = twist_from_control(velocity[:, k], "single-integrator", yaw, np.zeros(2), dt)
                writer.write(connections["/cmd_vel"], ns, twist.serialize())
            if k in plans_at and episode.plans.shape[-1] > 0:
                path = path_from_states(episode.plans[plans_at[k]], FRAME, stamp, dt)
                writer.write(connections["/cobl/plan"], ns, path.serialize())
    return folder


def is_bag(path: str | Path) -> bool:
    """Whether ``path`` is a ROS 2 bag (a folder with ``metadata.yaml``)."""
    return (Path(path) / "metadata.yaml").is_file()


def bag_scene(path: str | Path, dt: float = 0.1):
    """The bag at ``path`` as a :class:`~cobl.sim.scenes.Scene` of recorded people (module
    docstring). :class:`ConfigError` for a bag without ``/people``."""
    from rosbags.rosbag2 import Reader

    from cobl.sim.scenes import tracks_scene

    path = Path(path)
    names: dict[str, int] = {}
    samples: list[tuple[int, int, float, float]] = []  # (ns, row, x, y)
    odom: list[tuple[int, float, float]] = []  # (ns, x, y)
    goal = grid = None
    t0 = None
    with Reader(path) as reader:
        custom = _custom_data(reader)
        for connection, ns, raw in reader.messages():
            kind = TOPICS.get(connection.topic)
            if kind is None or connection.msgtype != kind[0]:
                continue
            message = kind[1].deserialize(bytes(raw))
            t0 = ns if t0 is None else min(t0, ns)
            if connection.topic == "/people":
                for person in message.people:
                    row = names.setdefault(person.name, len(names))
                    samples.append((ns, row, person.position.x, person.position.y))
            elif connection.topic == "/odom":
                odom.append((ns, message.pose.pose.position.x, message.pose.pose.position.y))
            elif connection.topic == "/goal_pose":
                goal = (message.pose.position.x, message.pose.position.y)
            elif connection.topic == "/map":
                grid = message
    if not names:
        raise ConfigError(f"{path}: the bag has no /people messages (people_msgs/msg/People) to replay")
    last = max(s[0] for s in samples + [(o[0],) for o in odom])
    N = int(round((last - t0) / (dt * 1e9))) + 1
    order = sorted(names, key=_natural)  # rows in name order (person2 before person10)
    rows = {names[name]: r for r, name in enumerate(order)}
    tracks = np.full((len(names), 2, N), np.nan)
    for ns, row, x, y in samples:
        tracks[rows[row], :, int(round((ns - t0) / (dt * 1e9)))] = (x, y)
    odom.sort()
    start = custom.get("cobl.start") or (odom[0][1:] if odom else None)
    end = custom.get("cobl.goal") or goal or (odom[-1][1:] if odom else None)
    if start is None or end is None:
        raise ConfigError(f"{path}: the bag has neither cobl's start and goal nor /odom to take them from")
    static = None if grid is None else static_from_grid(grid)
    scene = tracks_scene(custom.get("cobl.scene") or path.name, start, end, tracks, dt, static=static,
                         metadata={"kind": "bag", "file": str(path)}, what=f"{path}: people")
    if not odom:
        return scene
    ticks = (np.array([o[0] for o in odom], dtype=np.float64) - t0) / (dt * 1e9)
    xy = np.array([o[1:] for o in odom], dtype=np.float64)
    robot = np.stack([np.interp(np.arange(N), ticks, xy[:, 0]), np.interp(np.arange(N), ticks, xy[:, 1])])
    return dataclasses.replace(scene, robot_track=robot)


def _natural(name: str) -> list:
    """Sort key of a name with its digit runs as numbers."""
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", name)]


def _custom_data(reader) -> dict:
    data = dict(getattr(getattr(reader.storage, "metadata", None), "custom", None) or {})
    out = {}
    for key in ("cobl.start", "cobl.goal"):
        if key in data:
            out[key] = json.loads(data[key])
    if "cobl.scene" in data:
        out["cobl.scene"] = data["cobl.scene"]
    return out
