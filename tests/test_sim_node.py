"""The simulator node over loopback DDS: rates, bad messages dropped and counted, hold on command timeout."""
import json
import math
import subprocess
import sys
import time

import pytest

from _helpers import wait_until
from lmc.procs import NodeGroup

pytestmark = pytest.mark.ros


@pytest.fixture
def client():
    from lmc.ros_client import RosClient

    c = RosClient("test_client")
    yield c
    c.close()


def _status(client):
    msg = client.latest("/sim_status")
    return None if msg is None else json.loads(msg.data)


def test_unknown_world_is_refused_with_the_list():
    res = subprocess.run([sys.executable, "-m", "lmc_sim_bridge.nodes.sim_node", "--ros-args", "-p", "world:=moon"],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    assert "unknown world 'moon'" in res.stderr and "valley" in res.stderr
    assert "Traceback" not in res.stderr


def test_real_time_rates_bad_messages_and_hold(client, tmp_path):
    from geometry_msgs.msg import PoseStamped, WrenchStamped
    from std_msgs.msg import String

    stamps = []
    client.node.create_subscription(PoseStamped, "/tcp_pose",
                                    lambda m: stamps.append(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec), 50)
    client.subscribe_latest(String, "/sim_status")
    pub = client.node.create_publisher(WrenchStamped, "/wrench_command", 10)
    with NodeGroup(log_dir=tmp_path) as group:
        group.start("sim", "sim", {"world": "free", "command_timeout": 0.1})
        client.wait_for(lambda: _status(client) is not None, 30, "sim_status", check=group.check_alive)
        client.wait_for(lambda: len(stamps) > 50, 20, "tcp_pose messages")
        first = _status(client)
        # the pacing from the sim's own clock readings, so a subscriber that is served late cannot skew it
        last = wait_until(lambda: (s := _status(client))["wall_time"] - first["wall_time"] >= 2.0 and s, 30.0,
                          "a sim_status 2 s after the first")
        advance = (last["t"] - first["t"]) / (last["wall_time"] - first["wall_time"])
        # sim time keeps pace with the wall clock (real time; a shared machine may slow it, never speed it up)
        assert 0.2 < advance < 1.1, advance
        # feedback on the 500 Hz grid of sim time: stamps 2 ms apart (multiples, if this subscriber lagged)
        diffs = [b - a for a, b in zip(stamps, stamps[1:])]
        assert min(diffs) == pytest.approx(0.002, abs=1e-6)
        assert all(abs(d / 0.002 - round(d / 0.002)) < 1e-3 for d in diffs)
        # NaN and wrong frame: dropped and counted, node keeps running
        wait_until(lambda: pub.get_subscription_count() >= 1, 10.0, "the sim subscribing to /wrench_command")
        bad = WrenchStamped()
        bad.header.frame_id = "world"
        bad.wrench.force.x = math.nan
        pub.publish(bad)
        wrong = WrenchStamped()
        wrong.header.frame_id = "tool"
        pub.publish(wrong)
        client.wait_for(lambda: _status(client)["robots"]["/"]["dropped_messages"] >= 2, 10,
                        "two dropped messages in sim_status", check=group.check_alive)
        assert _status(client)["robots"]["/"]["holding"] is False
        # a controller starts, then goes silent: the robot holds its pose and the status says so
        good = WrenchStamped()
        good.header.frame_id = "world"
        for _ in range(20):
            pub.publish(good)
            time.sleep(0.01)
        client.wait_for(lambda: _status(client)["robots"]["/"]["holding"] is True, 10, "holding after timeout",
                        check=group.check_alive)
        group.check_alive()


def test_reset_moves_to_start_pose_and_rejects_bad_pose(client, tmp_path):
    from geometry_msgs.msg import PoseStamped

    latest = {}
    client.node.create_subscription(PoseStamped, "/tcp_pose", lambda m: latest.__setitem__("p", m), 50)
    with NodeGroup(log_dir=tmp_path) as group:
        group.start("sim", "sim", {"world": "valley"})
        target = [0.62, 0.01, 0.19, 1.0, 0.0, 0.0, 0.0]
        client.set_params("/lmc_sim", {"start_pose": target}, 30)
        ok, msg = client.trigger("/lmc_sim/reset", 30)
        assert ok, msg

        def dist():
            p = latest["p"].pose.position if "p" in latest else None
            return math.inf if p is None else math.dist((p.x, p.y, p.z), target[:3])
        # a loaded machine may take a while to deliver the next pose
        wait_until(lambda: dist() < 1e-3, 10.0, lambda: f"tcp_pose at the reset pose (off by {dist():.4f} m)")
        client.set_params("/lmc_sim", {"start_pose": [0.6, 0.0, 0.2, 0.0, 0.0, 0.0, 0.0]})
        ok, msg = client.trigger("/lmc_sim/reset", 30)
        assert not ok and "quaternion" in msg
        group.check_alive()
