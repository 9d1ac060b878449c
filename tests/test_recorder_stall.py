"""A recorder that falls behind loses nothing: the sim node as a real process publishing in real time, the
recorder stopped (SIGSTOP) for 0.6 s of sim time in the middle of a bag, as a loaded machine or a paused
process would stall it. Every state the sim sent while the bag was open is in the bag, 2 ms apart, once the
recorder's ``~/status`` shows each topic up to the sim's time (what ``lmc record-demos`` waits for).

DDS reports no loss when a reliable writer drops samples a slow reader has not acknowledged, so the publisher
has to keep them (``lmc_msgs_py.ros_main.STREAM_DEPTH``) until it resends them."""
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


def test_a_stalled_recorder_loses_no_state(tmp_path):
    from std_msgs.msg import String

    from lmc.procs import NodeGroup
    from lmc.record import recorder_catch_up
    from lmc.ros_client import RosClient
    from lmc_msgs_py.ros_main import STREAM_DEPTH

    client = RosClient("test_recorder_stall")
    sim_t = lambda: json.loads(client.latest("/sim_status").data)["t"]  # noqa: E731
    try:
        client.subscribe_latest(String, "/sim_status")
        with NodeGroup(log_dir=tmp_path / "logs") as group:
            group.start("sim", "sim", {"world": "valley"})
            rec = group.start("rec", "recorder", {"topics": TOPICS, "output_dir": str(tmp_path),
                                                  "bag_name": "stalled"}, name="lmc_recorder")
            client.wait_for(lambda: client.latest("/sim_status") is not None, 60, "sim_status",
                            check=group.check_alive)
            assert client.wait_recorder_matched("/lmc_recorder", 60, check=group.check_alive) == ""
            ok, msg = client.trigger("/lmc_recorder/start", 30.0)
            assert ok, msg
            t0 = sim_t()
            client.wait_for(lambda: sim_t() > t0 + 0.3, 60, "0.3 s of sim time", check=group.check_alive)
            os.kill(rec.pid, signal.SIGSTOP)
            try:
                t1 = sim_t()
                stall = 0.6
                assert stall * 500 < STREAM_DEPTH  # what the publisher keeps covers the stall
                client.wait_for(lambda: sim_t() > t1 + stall, 60, "the stall's sim time")
            finally:
                os.kill(rec.pid, signal.SIGCONT)
            t2 = sim_t()
            client.wait_for(lambda: sim_t() > t2 + 0.3, 60, "0.3 s of sim time after the stall",
                            check=group.check_alive)
            # DDS resends what the stalled reader missed only once the writer hears from it again: the bag is
            # closed once the recorder says every topic has reached the sim's time
            assert recorder_catch_up(client, "/lmc_recorder", int(sim_t() * 1e9), 30.0) == []
            ok, msg = client.trigger("/lmc_recorder/stop", 30.0)
            assert ok, msg
            counts = json.loads(msg)["counts"]
    finally:
        client.close()
    for topic in TOPICS:
        st = _stamps(tmp_path / "stalled", topic)
        assert counts[topic] == len(st)
        span = (st[-1] - st[0]) / 1e9
        assert span > 1.1, (topic, span)  # the bag runs over the stall
        steps = np.diff(st) / 2e6  # in feedback periods (2 ms)
        assert np.all(np.abs(steps - 1.0) < 1e-3), (
            topic, f"{int((steps > 1.5).sum())} gaps, the largest {steps.max() * 2:.1f} ms")
