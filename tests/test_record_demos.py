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
           "--out", str(out), "--seed", "3"]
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
    a, b = read_demo(out / "valley_0"), read_demo(tmp_path / "valley_0")
    # the robot rests (in lockstep) for as long as the services take before the teacher's first push, so
    # align on that push and compare the demonstration itself
    ia = int(np.argmax(np.linalg.norm(a.position_world - a.position_world[0], axis=1) > 1e-4))
    ib = int(np.argmax(np.linalg.norm(b.position_world - b.position_world[0], axis=1) > 1e-4))
    m = min(len(a) - ia, len(b) - ib)
    assert m > 0.8 * (len(a) - ia)
    np.testing.assert_allclose(a.position_world[ia:ia + m], b.position_world[ib:ib + m], atol=1e-4)


def test_refuses_to_overwrite(recorded):
    out, _ = recorded
    cmd = [sys.executable, "-m", "lmc", "record-demos", "--world", "valley", "--count", "1",
           "--out", str(out)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2
    assert "refusing to overwrite" in res.stderr and "Traceback" not in res.stderr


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
