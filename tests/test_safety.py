"""Watchdog rules and the ROS-free executor core (the code path the node and an in-process bench share)."""
import numpy as np

from _lmc_pointmass import simulate, valley_force, valley_policy
from lmc_control import safety
from lmc_control.executor_core import ExecutorCore
from lmc_msgs_py.names import FT_WRENCH, TCP_POSE, TCP_TWIST

TOPICS = (TCP_POSE, TCP_TWIST, FT_WRENCH)


def _feed_all(wd, now, force=(0.0, 0.0, 0.0), frame="world"):
    for t in TOPICS:
        wd.observe(t, now, frame, [0.0, 0.0, 0.0], force=force if t == FT_WRENCH else None)


def test_watchdog_rules():
    wd = safety.Watchdog(TOPICS, stale_timeout=0.05, startup_timeout=1.0, max_force=30.0)
    assert wd.check(0.0).action == safety.WAIT  # not started
    wd.start(10.0)
    assert wd.check(10.5).action == safety.WAIT
    _feed_all(wd, 10.5)
    assert wd.check(10.54).action == safety.OK
    v = wd.check(10.6)  # 100 ms old
    assert v.action == safety.ZERO and "stale feedback on tcp_pose" in v.fault and "100 ms" in v.fault
    _feed_all(wd, 10.6)
    assert wd.check(10.61).action == safety.OK and wd.stale_count == 1  # transient
    assert "stale" in wd.last_fault
    assert wd.observe(FT_WRENCH, 10.62, "world", [0, 0, 40.0], force=[0, 0, 40.0]) is None  # one-sample spike
    assert wd.observe(FT_WRENCH, 10.62, "world", [0, 0, 5.0], force=[0, 0, 5.0]) is None
    assert wd.check(10.62).action == safety.OK
    assert wd.observe(FT_WRENCH, 10.62, "world", [0, 0, 40.0], force=[0, 0, 40.0]) is None
    assert wd.observe(FT_WRENCH, 10.62, "world", [0, 0, 40.0], force=[0, 0, 40.0]).action == safety.STOP
    assert wd.check(10.63) == (safety.STOP, "measured force 40.0 N above max_force 30.0 N")
    wd.start(20.0)  # a new start clears latched faults
    _feed_all(wd, 20.0, frame="tool0")
    assert wd.check(20.01) == (safety.FAULT, "wrong frame on tcp_pose: 'tool0', expected 'world'")
    wd.start(30.0)
    wd.observe(TCP_POSE, 30.0, "world", [np.nan, 0, 0])
    assert wd.check(30.0).fault == "non-finite value on tcp_pose"
    wd.start(40.0)
    wd.observe(TCP_POSE, 40.5, "world", [0.0, 0, 0])
    assert wd.check(41.01) == (safety.FAULT, "no messages on tcp_twist, ft_wrench")


def test_executor_core_drives_point_mass_to_valley_bottom():
    """ExecutorCore fed like the node feeds it (lockstep: stamps = sim time) does what LMCController does."""
    core = ExecutorCore(valley_policy(), lockstep=True)

    class Adapter:  # the simulate() reset/update API over the core's feed/step API
        done, reason = False, None

        def reset(self, p, q, t):
            core.start(0.0)

        def update(self, t, p, q, v, w, f, tq):
            for topic, a, b in ((TCP_POSE, p, q), (TCP_TWIST, v, w), (FT_WRENCH, f, tq)):
                core.feed(topic, 0.0, "world", t, a, b)
            assert core.set_complete()
            wrench = core.step(0.0)
            self.done, self.reason = core.state == "done", core.runner.reason
            return wrench

    r, _ = simulate(Adapter(), [0.04, 0.0, 0.08], env=valley_force)
    assert r["reason"] == "stalled" and abs(r["position"][0]) < 0.002
    s = core.status()
    assert s["state"] == "done" and s["phase"] == 0 and s["phase_name"] == "descend" and s["last_fault"] is None


def test_executor_core_zero_unless_running_and_lockstep_stamp_check():
    core = ExecutorCore(valley_policy(), lockstep=True, stale_timeout=0.05)
    assert not core.step(0.0).any() and core.state == "idle"
    core.start(0.0)
    core.feed(TCP_POSE, 0.0, "world", 1.0, [0, 0, 0.1], [0, 0, 0, 1])
    core.feed(TCP_TWIST, 0.0, "world", 1.0, [0, 0, 0], [0, 0, 0])
    assert not core.set_complete()
    core.feed(FT_WRENCH, 0.0, "world", 0.9, [0, 0, 0], [0, 0, 0])  # 100 ms older than the pose
    assert core.set_complete()
    assert not core.step(0.0).any() and "stamps 100 ms apart" in core.last_fault
    core.stop()
    assert core.state == "stopped" and not core.step(0.0).any()
