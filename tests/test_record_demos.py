"""`lmc record-demos` end to end: sim, teacher and recorder as separate processes over loopback DDS, real MCAP
bags, read back with two independent readers (rosbags through our loader, and mcap)."""
import subprocess
import sys

import numpy as np
import pytest

from lmc_msgs_py.bags import bag_info, read_demo

pytestmark = [pytest.mark.ros, pytest.mark.slow]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    out = tmp_path_factory.mktemp("demos")
    cmd = [sys.executable, "-m", "lmc", "record-demos", "--world", "valley", "--count", "2",
           "--out", str(out), "--seed", "3", "--ft-frame", "world"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    return out, res


def test_exactly_two_bags_with_the_promised_content(recorded):
    out, res = recorded
    bags = sorted(p for p in out.iterdir() if p.is_dir() and not p.name.startswith("."))
    assert [b.name for b in bags] == ["valley_0", "valley_1"]
    assert len([ln for ln in res.stdout.splitlines() if "messages" in ln]) == 2  # one line per bag
    for bag in bags:
        info = bag_info(bag)
        names = [t["name"] for t in info["topics"]]
        assert any(n.endswith("tcp_pose") for n in names) and any(n.endswith("ft_wrench") for n in names)
        pose = next(t for t in info["topics"] if t["name"].endswith("tcp_pose"))
        assert pose["rate_hz"] >= 450
        d = read_demo(bag)
        f = np.linalg.norm(d.force_world, axis=1)
        assert f[:20].max() < 0.5  # starts in free space
        contact = (f > 1.0).mean()
        assert 0.2 <= contact <= 0.99, contact
        sideways = np.ptp(d.position_world[:, 0])  # across the valley (x)
        assert sideways > 0.010, sideways
        truth = d.intent_world[np.linalg.norm(d.intent_world, axis=1) > 0.5]
        assert len(truth) > 0.5 * len(d)  # the teacher's ground truth is in the bag


def test_both_readers_agree(recorded):
    """rosbags and mcap (mcap_ros2) decode every message of a recorded bag identically."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader

    out, _ = recorded
    bag = out / "valley_0"
    via_mcap = {}
    with open(next(bag.glob("*.mcap")), "rb") as f:
        for _, channel, message, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            via_mcap.setdefault(channel.topic, []).append((message.log_time, _values(msg)))
    via_rosbags = {}
    with AnyReader([bag]) as reader:
        for conn, ts, raw in reader.messages():
            via_rosbags.setdefault(conn.topic, []).append((ts, _values(reader.deserialize(raw, conn.msgtype))))
    assert set(via_mcap) == set(via_rosbags) and "/tcp_pose" in via_mcap
    for topic in via_mcap:
        assert via_mcap[topic] == via_rosbags[topic], topic
    assert len(via_mcap["/tcp_pose"]) >= len(read_demo(bag))


def _values(msg):
    """Plain numbers of our message types, whichever reader decoded them."""
    if hasattr(msg, "pose"):
        p, q = msg.pose.position, msg.pose.orientation
        return (p.x, p.y, p.z, q.x, q.y, q.z, q.w)
    for field in ("wrench", "twist"):
        if hasattr(msg, field):
            a, b = (msg.wrench.force, msg.wrench.torque) if field == "wrench" else (msg.twist.linear, msg.twist.angular)
            return (a.x, a.y, a.z, b.x, b.y, b.z)
    if hasattr(msg, "vector"):
        return (msg.vector.x, msg.vector.y, msg.vector.z)
    if hasattr(msg, "position") and hasattr(msg, "velocity"):
        return tuple(msg.position) + tuple(msg.velocity)
    return (msg.data,)


def test_demonstrations_are_repeatable(recorded, tmp_path):
    """Lockstep on the teacher makes (world, seed) fix the demonstration, whatever the machine load."""
    out, _ = recorded
    cmd = [sys.executable, "-m", "lmc", "record-demos", "--world", "valley", "--count", "1",
           "--out", str(tmp_path), "--seed", "3"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    assert_same_demonstration(read_demo(out / "valley_0"), read_demo(tmp_path / "valley_0"))


def _first_push(d):
    """Index of the teacher's first push: the robot rests (in lockstep) for as long as the services take."""
    return int(np.argmax(np.linalg.norm(d.position_world - d.position_world[0], axis=1) > 1e-4))


def assert_same_demonstration(a, b, atol=1e-4):
    """``a`` and ``b`` are one demonstration recorded twice: aligned on the teacher's first push (the robot
    rests for as long as the services take before it), the positions at the same sim time since that push
    agree, over at least 80 % of ``a``'s samples after it. Compared by stamp, not by index, so a sample one
    bag lacks (a recorder stalled just before its ``~/stop``, docs/BAGS.md) shifts nothing."""
    ia, ib = _first_push(a), _first_push(b)
    ta = np.round((a.t[ia:] - a.t[ia]) * 1e6).astype(np.int64)  # µs since the push (stamps 2 ms apart)
    tb = np.round((b.t[ib:] - b.t[ib]) * 1e6).astype(np.int64)
    common, ka, kb = np.intersect1d(ta, tb, return_indices=True)
    assert len(common) > 0.8 * len(ta), (len(common), len(ta), len(tb))
    np.testing.assert_allclose(a.position_world[ia + ka], b.position_world[ib + kb], atol=atol)


def test_moved_sensor_frame_through_the_nodes_learns_the_same_policy(recorded, tmp_path):
    """The same demonstrations recorded with the sim's ft_wrench in a moved, turned F/T sensor frame (the
    teacher node reads it through ft_sensor_pose, the recorder keeps it as sent) learn the valley policy of
    the world-frame recording: the same compliant-axis count, direction and compliant axis within the
    learner's own confidence cones. The sensor's numbers taken as world learn another policy."""
    import dataclasses
    import math

    from scipy.spatial.transform import Rotation

    from lmc_learning.lmc import LMCLearner
    from lmc_learning.pipeline import learn_from_bags
    from lmc_msgs_py import frames
    from lmc_sim_bridge.sim_core import parse_ft_sensor_offset
    from lmc_sim_bridge.worlds import get_world

    turn = Rotation.from_rotvec(np.deg2rad(40.0) * np.array([1.0, 2.0, 0.5]) / math.sqrt(5.25)).as_quat()
    offset = [0.03, -0.02, -0.15, *turn]  # 3 cm, 2 cm sideways, 15 cm up the tool, turned 40 deg
    cmd = [sys.executable, "-m", "lmc", "record-demos", "--world", "valley", "--count", "2", "--out",
           str(tmp_path), "--seed", "3", "--ft-frame", "sensor", "--ft-sensor-offset", *map(str, offset)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "skipped" not in (tmp_path / ".logs" / "teacher.log").read_text()  # every sample was usable
    world_dir, _ = recorded
    world_bags = [world_dir / f"valley_{i}" for i in (0, 1)]
    sensor_bags = [tmp_path / f"valley_{i}" for i in (0, 1)]
    sensor_offset = parse_ft_sensor_offset(offset, get_world("valley").tool.tcp_offset)
    raw = []
    for wb, sb in zip(world_bags, sensor_bags):
        assert "/ft_sensor_pose" in {t["name"] for t in bag_info(sb)["topics"]}
        a, b = read_demo(wb), read_demo(sb)
        assert b.meta["wrench_frames"] == ["ft_sensor"] and b.meta["dropped_unknown_frame"] == 0
        assert_same_demonstration(a, b)  # the same demonstration, as a re-recording in world repeats it
        # what the sensor sent, and the same numbers taken as world: the test has something to undo
        ps, qs = frames.sensor_pose(b.position_world, b.quat_xyzw, *sensor_offset)
        sent = frames.tcp_world_to_frame(b.wrench_world, b.position_world, ps, qs)
        contact = np.linalg.norm(b.force_world, axis=1) > 2.0
        cos = np.einsum("ij,ij->i", sent[contact, :3], b.force_world[contact]) / (
            np.linalg.norm(sent[contact, :3], axis=1) * np.linalg.norm(b.force_world[contact], axis=1))
        assert np.degrees(np.arccos(np.clip(cos, -1, 1))).min() > 20.0
        raw.append(dataclasses.replace(b, force_world=sent[:, :3], torque_world=sent[:, 3:]))
    world = learn_from_bags(world_bags, tmp_path / "world.yaml").policy["phases"][0]["translation"]
    sensor = learn_from_bags(sensor_bags, tmp_path / "sensor.yaml").policy["phases"][0]["translation"]
    naive = LMCLearner().fit(raw).to_policy(name="naive", bags=[])["phases"][0]["translation"]

    def angles(p, q):
        """Direction angle (deg, None without a direction) and the largest compliant-axis angle (deg)."""
        d = None if p["desired_direction"] is None or q["desired_direction"] is None else math.degrees(
            math.acos(np.clip(np.dot(p["desired_direction"], q["desired_direction"]), -1.0, 1.0)))
        axes = max(math.degrees(math.acos(min(1.0, abs(float(np.dot(u, v))))))
                   for u, v in zip(p["compliant_axes"], q["compliant_axes"]))
        return d, axes

    assert len(world["compliant_axes"]) == len(sensor["compliant_axes"]) == 1
    direction_deg, axes_deg = angles(world, sensor)
    cone = world["confidence"]
    assert direction_deg < cone["direction_cone_deg"] and axes_deg < cone["axes_cone_deg"], (
        direction_deg, axes_deg, cone)
    wrong = angles(world, naive)
    assert (len(naive["compliant_axes"]) != 1 or wrong[0] is None or wrong[0] > cone["direction_cone_deg"]
            or wrong[1] > cone["axes_cone_deg"]), wrong


def test_refuses_to_overwrite(recorded):
    out, _ = recorded
    cmd = [sys.executable, "-m", "lmc", "record-demos", "--world", "valley", "--count", "1",
           "--out", str(out)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2
    assert "refusing to overwrite" in res.stderr and "Traceback" not in res.stderr


def test_a_bad_sensor_offset_is_refused_before_anything_starts(tmp_path):
    cmd = [sys.executable, "-m", "lmc", "record-demos", "--out", str(tmp_path / "o"), "--ft-frame", "sensor",
           "--ft-sensor-offset", "0.1", "0", "0", "0", "0", "0", "0"]  # no rotation: a zero quaternion
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1 and "ft_sensor_offset: expected 7 numbers" in lines[0], res.stderr
    assert not (tmp_path / "o").exists()


def test_unknown_world_lists_the_worlds(tmp_path):
    cmd = [sys.executable, "-m", "lmc", "record-demos", "--world", "moon", "--out", str(tmp_path)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "valley" in res.stderr and "Traceback" not in res.stderr


def test_ctrl_c_stops_every_node(tmp_path):
    """SIGINT to `lmc record-demos` mid-run: exit 130, a clear line, and no node process left behind."""
    import os
    import signal

    from _helpers import wait_until

    cmd = [sys.executable, "-m", "lmc", "record-demos", "--world", "valley", "--count", "3",
           "--out", str(tmp_path)]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_until(lambda: (tmp_path / "valley_0").exists(), 120, "the first bag (recording never started)",
               interval=0.2)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 130, err[-2000:]
    assert "interrupted" in err and "Traceback" not in err

    def left():  # processes whose command line names this test's directory: the nodes it started
        pids = subprocess.run(["pgrep", "-f", str(tmp_path)], capture_output=True, text=True).stdout.split()
        return [pid for pid in pids if int(pid) != os.getpid()]
    wait_until(lambda: not left(), 5.0, lambda: f"every node process to exit; left: {left()}", interval=0.1)
