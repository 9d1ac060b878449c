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


@pytest.mark.parametrize("param,words", [("dt:=0.0", "dt: expected"), ("lockstep_topic:=nonsense", "lockstep_topic"),
                                         ("object_offset:=[1.0]", "object_offset"),
                                         ("max_command_force:=-1.0", "max_command_force")])
def test_bad_settings_are_refused_in_one_line(param, words):
    res = subprocess.run([sys.executable, "-m", "lmc_sim_bridge.nodes.sim_node", "--ros-args", "-p", param],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2, res.stderr[-2000:]
    lines = [ln for ln in res.stderr.strip().splitlines() if not ln.startswith("pybullet build time")]
    assert len(lines) == 1 and words in lines[0] and "expected" in lines[0], res.stderr[-2000:]


def test_teacher_refuses_a_bad_max_time():
    res = subprocess.run([sys.executable, "-m", "lmc_sim_bridge.nodes.teacher_node", "--ros-args", "-p",
                          "max_time:=-1.0"], capture_output=True, text=True, timeout=60)
    lines = [ln for ln in res.stderr.strip().splitlines() if not ln.startswith("pybullet build time")]
    assert res.returncode == 2 and lines == ["lmc-teacher: max_time: expected a finite number of seconds > 0, "
                                             "got -1.0"], res.stderr[-2000:]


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


def _wrench(fx=0.0, tz=0.0, frame="world", sec=0, nanosec=0, value=None):
    from geometry_msgs.msg import WrenchStamped

    m = WrenchStamped()
    m.header.frame_id = frame
    m.header.stamp.sec, m.header.stamp.nanosec = sec, nanosec
    m.wrench.force.x, m.wrench.torque.z = fx, tz
    if value is not None:
        for v in (m.wrench.force, m.wrench.torque):
            v.x = v.y = v.z = value
    return m


def test_extreme_inputs_are_dropped_or_clamped_and_the_sim_lives_on(client, tmp_path):
    """Every subscribed topic with NaN, inf, 1e308, 1e9 N, wrong / empty / 10 000-character frames, bytes that
    are no message, stamps 0, far future and negative; start poses of the wrong length, far away or with a
    1e308 quaternion; two resets at once: no crash, each refused or counted, the TCP stays where a 200 N limit
    can take it."""
    from geometry_msgs.msg import WrenchStamped
    from std_msgs.msg import String
    from std_srvs.srv import Trigger

    client.subscribe_latest(String, "/sim_status")
    pubs = {t: client.node.create_publisher(WrenchStamped, "/" + t, 50) for t in ("wrench_command", "teacher_wrench")}
    with NodeGroup(log_dir=tmp_path) as group:
        group.start("sim", "sim", {"world": "valley"})
        client.wait_for(lambda: _status(client) is not None, 30, "sim_status", check=group.check_alive)
        for pub in pubs.values():
            wait_until(lambda: pub.get_subscription_count() >= 1, 10.0, "the sim subscribing")
        p0 = _status(client)["robots"]["/"]["tcp_position"]
        dropped = [_wrench(value=math.nan), _wrench(value=math.inf), _wrench(fx=-math.inf), _wrench(frame=""),
                   _wrench(frame="tool"), _wrench(frame="w" * 10_000), _wrench(value=math.nan, frame="tool"),
                   b"\x00\x01\x00\x00\x01", b"\xff" * 80]  # serialized bytes that are no WrenchStamped
        clamped = [_wrench(fx=1e9), _wrench(value=1e308), _wrench(value=-1e308, sec=2**31 - 1),
                   _wrench(tz=1e6, sec=-5), _wrench(fx=1e300, sec=0, nanosec=999_999_999)]
        for topic, pub in pubs.items():
            for m in dropped + clamped:
                pub.publish(m)
                pub.publish(_wrench())  # let go at once: the robot feels each extreme input for one message
        want = {"dropped_messages": 2 * len(dropped), "clamped_commands": len(clamped),
                "clamped_teacher_wrenches": len(clamped)}
        client.wait_for(lambda: all(_status(client)["robots"]["/"][k] == n for k, n in want.items()), 20,
                        f"the sim to count {want}", check=group.check_alive)
        p1 = _status(client)["robots"]["/"]["tcp_position"]
        # ten 200 N pushes, each lasting until the next message arrives (a few ms idle, longer on a loaded
        # machine), then the zero-stiffness arm drifts until it holds: 0.1-0.5 m measured. Unclamped, one 1e9 N
        # command threw the TCP 1.4 m, to the end of its reach; the counts above prove the clamp itself.
        assert all(math.isfinite(v) for v in p1) and math.dist(p0, p1) < 1.0, (p0, p1)
        for pose, words in (([0.6, 0.0, 0.2], "7 numbers"), ([0.6] * 8, "7 numbers"),
                            ([1e308, 0.0, 0.2, 1.0, 0.0, 0.0, 0.0], "unreachable"),
                            ([0.6, 0.0, 0.2, 1e-300, 0.0, 0.0, 0.0], "quaternion"),
                            ([math.nan, 0.0, 0.2, 1.0, 0.0, 0.0, 0.0], "finite")):
            client.set_params("/lmc_sim", {"start_pose": pose})
            ok, msg = client.trigger("/lmc_sim/reset", 30)
            assert not ok and words in msg and "\n" not in msg, (pose, msg)
        client.set_params("/lmc_sim", {"start_pose": [0.6, 0.0, 0.2, 1e308, 0.0, 0.0, 1e308]})  # 90 deg about x
        ok, msg = client.trigger("/lmc_sim/reset", 30)
        assert ok, msg
        # two resets at once: both answered
        cli = client.node.create_client(Trigger, "/lmc_sim/reset")
        futs = [cli.call_async(Trigger.Request()) for _ in range(2)]
        wait_until(lambda: all(f.done() for f in futs), 60, "both resets to be answered")
        assert all(f.result().success for f in futs), [f.result().message for f in futs]
        group.check_alive()
    log = (tmp_path / "sim.log").read_text()
    assert "Traceback" not in log and "Warning:" not in log
    assert "dropped" in log and "clamped" in log
    assert max(len(line) for line in log.splitlines()) < 400  # a 10 000-character frame id is not echoed


def test_teacher_node_skips_bad_inputs_answers_every_sample_and_refuses_bad_calls(client, tmp_path):
    from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped

    answers = []
    client.node.create_subscription(WrenchStamped, "/teacher_wrench",
                                    lambda m: answers.append((m.header.stamp.sec, m.header.stamp.nanosec)), 100)
    pose_pub = client.node.create_publisher(PoseStamped, "/tcp_pose", 50)
    twist_pub = client.node.create_publisher(TwistStamped, "/tcp_twist", 50)
    ft_pub = client.node.create_publisher(WrenchStamped, "/ft_wrench", 50)

    def pose(xyz=(0.6, 0.0, 0.2), quat=(1.0, 0.0, 0.0, 0.0), frame="world"):
        m = PoseStamped()
        m.header.frame_id = frame
        (m.pose.position.x, m.pose.position.y, m.pose.position.z) = xyz
        (m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w) = quat
        return m

    with NodeGroup(log_dir=tmp_path) as group:
        group.start("teacher", "teacher", {"world": "valley"})
        ok, msg = client.trigger("/lmc_teacher/stop", 30)
        assert ok and "not demonstrating" in msg
        for bad in ({"demo_index": -1}, {"demo_index": 0, "seed": -3}):  # refused by the parameter's range
            with pytest.raises(RuntimeError, match="parameter refused.*out of range"):
                client.set_params("/lmc_teacher", bad)
        client.set_params("/lmc_teacher", {"demo_index": 0, "seed": 0})
        ok, msg = client.trigger("/lmc_teacher/start")
        assert ok, msg
        ok, msg = client.trigger("/lmc_teacher/start")
        assert not ok and "already demonstrating" in msg
        for pub in (pose_pub, twist_pub, ft_pub):
            wait_until(lambda: pub.get_subscription_count() >= 1, 10.0, "the teacher subscribing")
        for m in (pose(), pose(xyz=(math.nan, 0, 0)), pose(quat=(0, 0, 0, 0)), pose(quat=(0, 0, 0, 2.0)),
                  pose(frame=""), pose(frame="x" * 10_000), pose(xyz=(1e308, -1e308, 1e308)), pose(xyz=(200, 0, 0))):
            pose_pub.publish(m)
        tw = TwistStamped()
        tw.header.frame_id = "world"
        tw.twist.linear.x = math.inf
        twist_pub.publish(tw)
        stamps = [(1, 0), (1, 2_000_000), (2**31 - 1, 0), (0, 0), (-100, 0), (1, 4_000_000), (1, 6_000_000)]
        for i, (sec, nsec) in enumerate(stamps):
            ft_pub.publish(_wrench(sec=sec, nanosec=nsec, value=[0.0, math.nan, 1e308][i % 3] if i > 4 else None,
                                   frame="tool" if i == 1 else "world"))
        wait_until(lambda: sorted(answers) == sorted(stamps), 20,
                   lambda: f"one teacher_wrench per ft_wrench sample; got {answers}")
        ok, msg = client.trigger("/lmc_teacher/stop")
        assert ok and msg == "stopped"
        group.check_alive()
    log = (tmp_path / "teacher.log").read_text()
    assert "Traceback" not in log and "Warning:" not in log and "skipped" in log
    assert max(len(line) for line in log.splitlines()) < 400
