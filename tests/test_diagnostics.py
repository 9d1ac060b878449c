"""/diagnostics: the levels of the pure rules, and a recorder fault (a message its bag cannot hold) reaching
/diagnostics through a real recorder process (waited for with a deadline; the latency is measured by
benchmarks/bench_diagnostics.py, not asserted here)."""
import os
import time

import pytest

from lmc_learning.recorder import RecorderCore
from lmc_msgs_py.diagnostics import ERROR, OK, STALE, WARN, executor_entry, rate_entry
from tests._helpers import wait_until


def test_rate_entry_levels():
    assert rate_entry(1.0, 1.0, 1000, 1.0).level == OK
    assert rate_entry(0.95, 1.0, 950, 1.0).level == OK  # within the 10 % tolerance
    behind = rate_entry(0.5, 1.0, 500, 1.0)
    assert behind.level == WARN and "behind" in behind.message and behind.values["real_time_factor"] == 0.5
    assert rate_entry(0.1, 1.0, 100, None).level == OK  # lockstep: no target, reported only
    assert rate_entry(1.0, 0.0, 0, 1.0).level == STALE
    # scale-free: the same fraction of any target is judged alike
    assert rate_entry(4.0, 1.0, 4000, 5.0).level == WARN and rate_entry(4.6, 1.0, 4600, 5.0).level == OK


def test_executor_entry_levels():
    assert executor_entry({"state": "running", "phase_name": "slide"}).level == OK
    assert executor_entry({"state": "stopped", "last_fault": None}).level == OK  # asked to stop: no fault
    for status in ({"state": "fault", "last_fault": "no tcp_pose for 1.0 s"},
                   {"state": "stopped", "last_fault": "measured force 80.0 N above max_force 50.0 N"},
                   {"state": "unconfigured", "last_fault": "configure refused: p.yaml: no such policy file"}):
        e = executor_entry(status)
        assert e.level == ERROR and status["last_fault"] in e.message and e.values["state"] == status["state"]
    assert executor_entry({"state": "running", "holding": True, "stale_count": 3}).level == WARN
    # the status keeps the last fault into later runs: a new run is OK again, the fault still shown
    again = executor_entry({"state": "running", "last_fault": "stale feedback"})
    assert again.level == OK and again.values["last_fault"] == "stale feedback"


def test_recorder_health_follows_the_open_bag(tmp_path):
    from lmc_msgs_py import convert
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import serialize_message

    core = RecorderCore(["/tcp_pose"], 10, 0.01, "none")
    assert core.health().level == OK and core.health().message == "idle"
    core.start(tmp_path / "b", 0.0)
    assert core.health().level == OK and "recording to" in core.health().message
    m = PoseStamped()
    m.header.frame_id = "world"
    convert.fill_pose(m, [0.5, 0.0, 0.1], [0.0, 0.0, 0.0, 1.0], stamp_ns=10**9)
    core.write("/tcp_pose", "geometry_msgs/msg/PoseStamped", serialize_message(m))
    assert core.health().level == OK
    assert core.status() == {"recording": True, "bag": str(tmp_path / "b"), "newest_ns": {"/tcp_pose": 10**9}}
    m.header.stamp.sec = -3
    core.write("/tcp_pose", "geometry_msgs/msg/PoseStamped", serialize_message(m))
    h = core.health()
    assert h.level == WARN and "/tcp_pose" in h.message and h.values["skipped_negative_stamp"] == 1
    core.note_lost("/tcp_pose", 4)
    assert core.health().values["lost_in_transport"] == 4 and "4 lost in transport" in core.health().message
    assert core.status()["newest_ns"] == {"/tcp_pose": 10**9}  # the skipped one does not count
    result = core.stop()
    assert result["lost"] == {"/tcp_pose": 4} and result["total"] == 1
    assert core.status() == {"recording": False, "bag": None, "newest_ns": {"/tcp_pose": 10**9}}
    core.seen("/tcp_pose", 2 * 10**9)  # what arrives with no bag open counts too (before a ~/start)
    assert core.status()["newest_ns"] == {"/tcp_pose": 2 * 10**9}
    after = core.health()
    assert after.level == OK and "last bag" in after.message
    core.start(tmp_path / "c", 0.0)  # a new bag starts clean
    assert core.health().level == OK
    core.writer.error = OSError("disk full")  # what the writer thread keeps when a write fails
    assert core.health().level == ERROR and "disk full" in core.health().message
    core.writer.error = None
    core.stop()


@pytest.mark.ros
def test_recorder_fault_appears_on_diagnostics(tmp_path):
    """A message the open bag cannot hold (stamped before 0) turns the recorder's entry to WARN on
    /diagnostics; stopping the bag turns it back to OK."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from lmc.procs import NodeGroup
    from lmc.ros_client import RosClient

    ns = f"/diag{os.getpid()}"
    client = RosClient("diag_test")
    seen = []
    client.node.create_subscription(DiagnosticArray, "/diagnostics",
                                    lambda m: seen.extend((s, time.monotonic()) for s in m.status), 50)
    pub = client.node.create_publisher(PoseStamped, f"{ns}/tcp_pose",
                                       QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))

    def entry(level, after=0.0):
        return next((s for s, t in reversed(seen) if s.name == f"{ns}/recorder: bag" and s.level[0] == level
                     and t >= after), None)
    try:
        with NodeGroup(log_dir=tmp_path / "logs") as group:
            group.start("rec", "recorder", {"output_dir": str(tmp_path / "bags"), "topics": ["tcp_pose"]},
                        namespace=ns)
            wait_until(lambda: entry(OK), 60, "the recorder's OK entry")
            ok, msg = client.trigger(f"{ns}/recorder/start", 30)
            assert ok, msg
            wait_until(lambda: pub.get_subscription_count() >= 1, 30, "the recorder subscribing")
            m = PoseStamped()
            m.header.frame_id = "world"
            m.pose.orientation.w = 1.0
            m.header.stamp.sec = -7
            t0 = time.monotonic()
            pub.publish(m)
            warn = wait_until(lambda: entry(WARN, t0), 10, "a WARN from the recorder on /diagnostics")
            assert "tcp_pose" in warn.message and warn.hardware_id == f"{ns}/recorder"
            values = {kv.key: kv.value for kv in warn.values}
            assert values["skipped_negative_stamp"] == "1" and values["recording"] == "True"
            t1 = time.monotonic()
            ok, msg = client.trigger(f"{ns}/recorder/stop", 30)
            assert ok, msg
            wait_until(lambda: entry(OK, t1), 10, "the recorder's entry back to OK after ~/stop")
    finally:
        client.close()


@pytest.mark.ros
def test_executor_fault_appears_on_diagnostics(tmp_path):
    """A measured force beyond max_force stops the run (latched); the executor's entry turns ERROR on
    /diagnostics, sent from the callback that saw it (waited for with a deadline)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped

    from _lmc_pointmass import valley_policy
    from lmc.execute import ACTIVATE, CONFIGURE, change_state
    from lmc.procs import NodeGroup
    from lmc.ros_client import RosClient
    from lmc_msgs_py import convert
    from lmc_msgs_py.policy import dump_policy

    ns = f"/xdiag{os.getpid()}"
    policy = tmp_path / "policy.yaml"
    policy.write_text(dump_policy(valley_policy()))
    client = RosClient("exec_diag_test")
    seen = []
    client.node.create_subscription(DiagnosticArray, "/diagnostics",
                                    lambda m: seen.extend((s, time.monotonic()) for s in m.status), 50)
    pubs = {t: client.node.create_publisher(c, f"{ns}/{t}", 10) for t, c in
            (("tcp_pose", PoseStamped), ("tcp_twist", TwistStamped), ("ft_wrench", WrenchStamped))}
    force = [0.0]
    msgs = {"tcp_pose": PoseStamped(), "tcp_twist": TwistStamped(), "ft_wrench": WrenchStamped()}

    def feed():  # a still TCP, stamped by the executor's own clock
        stamp = client.node.get_clock().now().nanoseconds
        convert.fill_pose(msgs["tcp_pose"], [0.0, 0.0, 0.1], [0.0, 0.0, 0.0, 1.0], stamp_ns=stamp)
        convert.fill_twist(msgs["tcp_twist"], [0.0] * 3, [0.0] * 3, stamp_ns=stamp)
        convert.fill_wrench(msgs["ft_wrench"], [0.0, 0.0, force[0]], stamp_ns=stamp)
        for t, m in msgs.items():
            m.header.frame_id = "world"
            pubs[t].publish(m)
    client.node.create_timer(0.005, feed)

    def entry(level, after=0.0):
        return next((s for s, t in reversed(seen) if s.name == f"{ns}/executor: run" and s.level[0] == level
                     and t >= after), None)
    try:
        with NodeGroup(log_dir=tmp_path / "logs") as group:
            group.start("exec", "executor", {"policy": str(policy)}, namespace=ns)
            assert change_state(client, f"{ns}/executor", CONFIGURE, 60)
            assert change_state(client, f"{ns}/executor", ACTIVATE, 30)
            ok, msg = client.trigger(f"{ns}/executor/start", 30)
            assert ok, msg
            wait_until(lambda: (e := entry(OK)) is not None and "running" in e.message, 30,
                       "the executor's OK entry while running")
            t0 = time.monotonic()
            force[0] = 500.0  # ten times max_force (50 N)
            err = wait_until(lambda: entry(ERROR, t0), 10, "an ERROR from the executor on /diagnostics")
            assert err.message.startswith("stopped:") and "max_force" in err.message, err.message
            assert {kv.key: kv.value for kv in err.values}["state"] == "stopped"
    finally:
        client.close()
