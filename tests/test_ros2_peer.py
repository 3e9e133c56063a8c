"""Interoperability with a real ROS 2 node: an rclpy node on Fast DDS (ROS 2 Jazzy's default
middleware), run from its own Python 3.12 environment (``.ci/run`` builds ``.venv-ros2-peer``
with the ``ros-jazzy-*`` wheels; ``COBL_ROS2_PEER_PYTHON`` names another), publishes a robot's
odometry and a goal and drives by the cobl node's cmd_vel; the people come from a Cyclone DDS
participant in this process (``people_msgs`` is not among those wheels). Loopback only, a
random domain id, a bounded time. Skipped where the peer environment is missing."""

import json
import os
import random
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("cyclonedds")

from cobl.ros2 import messages as m  # noqa: E402
from cobl.ros2.dds import Participant  # noqa: E402
from cobl.ros2.node import NodeConfig, PlanningNode  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PEER = Path(os.environ.get("COBL_ROS2_PEER_PYTHON", ROOT / ".venv-ros2-peer" / "bin" / "python"))


@pytest.mark.skipif(not PEER.is_file(), reason=f"no ROS 2 peer environment at {PEER}")
def test_an_rclpy_node_on_fast_dds_drives_by_the_cobl_node():
    domain = random.randint(100, 200)
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp",
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    # the node first, its planner processes warm, so that the peer's timed run finds it up on a busy machine
    node = PlanningNode(NodeConfig(planner="straight", stale_after_s=0.3), Participant(domain, "lo"))
    people = Participant(domain, "lo").writer("/people", m.People)
    peer = subprocess.Popen([str(PEER), str(ROOT / "tests" / "ros2_peer" / "peer.py"), "2.0", "0.0", "9.0", "1.0"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30.0
        while peer.poll() is None and time.monotonic() < deadline:
            people.write(m.People(m.Header(m.Time(0, 0), "odom"), []))
            node.step()
            time.sleep(0.01)
        out, err = peer.communicate(timeout=10)
    finally:
        if peer.poll() is None:
            peer.kill()
        node.close()
    assert peer.returncode == 0, err[-2000:]
    result = json.loads(out.strip().splitlines()[-1])
    assert result["cmd_vel"] > 0 and result["plans"] > 0, result
    assert abs(result["end"][0] - 2.0) < 0.4 and abs(result["end"][1]) < 0.4, result  # it drove to the goal
    assert result["zero_after_stale"], result  # and was stopped when its odometry went stale
