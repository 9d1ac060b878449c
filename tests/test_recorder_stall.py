"""A recorder that falls behind loses nothing: the sim node as a real process publishing in real time, the
recorder stopped (SIGSTOP) for 0.6 s of sim time in the middle of a bag, as a loaded machine or a paused
process would stall it. Every state the sim sent while the bag was open is in the bag, 2 ms apart, once the
recorder's ``~/status`` shows each topic up to the sim's time (what ``lmc record-demos`` waits for).

DDS reports no loss when a reliable writer drops samples a slow reader has not acknowledged, so the publisher
has to keep them (``lmc_msgs_py.ros_main.STREAM_DEPTH``) until it resends them."""
import contextlib
import json
import os
import signal

import numpy as np
import pytest

pytestmark = [pytest.mark.ros]

TOPICS = ["/tcp_pose", "/tcp_twist"]


def _stamps(bag, topic):
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        return np.array([ts for _, ts, _ in reader.messages(connections=conns)], dtype=np.int64)


@contextlib.contextmanager
def _rig(tmp_path):
    """The sim node (valley, real time) and a recorder of TOPICS as processes; yields (client, group,
    recorder process, sim time in s) once the recorder has both publishers."""
    from std_msgs.msg import String

    from lmc.procs import NodeGroup
    from lmc.ros_client import RosClient

    client = RosClient("test_recorder_stall")
    try:
        client.subscribe_latest(String, "/sim_status")
        with NodeGroup(log_dir=tmp_path / "logs") as group:
            group.start("sim", "sim", {"world": "valley"})
            rec = group.start("rec", "recorder", {"topics": TOPICS, "output_dir": str(tmp_path),
                                                  "bag_name": "stalled"}, name="lmc_recorder")
            client.wait_for(lambda: client.latest("/sim_status") is not None, 60, "sim_status",
                            check=group.check_alive)
            assert client.wait_recorder_matched("/lmc_recorder", 60, check=group.check_alive) == ""
            yield client, group, rec, lambda: json.loads(client.latest("/sim_status").data)["t"]
    finally:
        client.close()


def _stall(client, rec, sim_t, seconds=0.6):
    """Stop the recorder process for ``seconds`` of sim time (real time here)."""
    from lmc_msgs_py.ros_main import STREAM_DEPTH

    assert seconds * 500 < STREAM_DEPTH  # what the publisher keeps covers the stall
    os.kill(rec.pid, signal.SIGSTOP)
    try:
        t1 = sim_t()
        client.wait_for(lambda: sim_t() > t1 + seconds, 60, "the stall's sim time")
    finally:
        os.kill(rec.pid, signal.SIGCONT)


def test_a_stalled_recorder_loses_no_state(tmp_path):
    from lmc.record import recorder_catch_up

    with _rig(tmp_path) as (client, group, rec, sim_t):
        ok, msg = client.trigger("/lmc_recorder/start", 30.0)
        assert ok, msg
        t0 = sim_t()
        client.wait_for(lambda: sim_t() > t0 + 0.3, 60, "0.3 s of sim time", check=group.check_alive)
        _stall(client, rec, sim_t)
        t2 = sim_t()
        client.wait_for(lambda: sim_t() > t2 + 0.3, 60, "0.3 s of sim time after the stall",
                        check=group.check_alive)
        # DDS resends what the stalled reader missed only once the writer hears from it again: the bag is
        # closed once the recorder says every topic has reached the sim's time
        assert recorder_catch_up(client, "/lmc_recorder", int(sim_t() * 1e9), 30.0) == []
        ok, msg = client.trigger("/lmc_recorder/stop", 30.0)
        assert ok, msg
        counts = json.loads(msg)["counts"]
    for topic in TOPICS:
        st = _stamps(tmp_path / "stalled", topic)
        assert counts[topic] == len(st)
        span = (st[-1] - st[0]) / 1e9
        assert span > 1.1, (topic, span)  # the bag runs over the stall
        steps = np.diff(st) / 2e6  # in feedback periods (2 ms)
        assert np.all(np.abs(steps - 1.0) < 1e-3), (
            topic, f"{int((steps > 1.5).sum())} gaps, the largest {steps.max() * 2:.1f} ms")


def test_a_bag_started_after_a_stall_holds_nothing_from_before_its_start(tmp_path):
    """The recorder stalled with no bag open, then a bag started at the sim time t: once ``~/status`` shows
    every topic at t (what ``lmc record-demos`` waits for after its reset), none of the states DDS resends
    from the stall reaches the bag."""
    from lmc.record import recorder_catch_up

    with _rig(tmp_path) as (client, group, rec, sim_t):
        _stall(client, rec, sim_t)
        t_ns = int(sim_t() * 1e9)
        assert recorder_catch_up(client, "/lmc_recorder", t_ns, 30.0) == []
        ok, msg = client.trigger("/lmc_recorder/start", 30.0)
        assert ok, msg
        t0 = sim_t()
        client.wait_for(lambda: sim_t() > t0 + 0.3, 60, "0.3 s of sim time", check=group.check_alive)
        assert recorder_catch_up(client, "/lmc_recorder", int(sim_t() * 1e9), 30.0) == []
        ok, msg = client.trigger("/lmc_recorder/stop", 30.0)
        assert ok, msg
    for topic in TOPICS:
        st = _stamps(tmp_path / "stalled", topic)
        assert len(st) > 100 and st.min() >= t_ns, (topic, (t_ns - st.min()) / 1e6)
