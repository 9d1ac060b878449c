"""Watchdog rules and the ROS-free executor core (the code path the node and an in-process bench share)."""
import numpy as np
import pytest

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


Q1 = [0.0, 0.0, 0.0, 1.0]


def _pose(wd, now, stamp, position=(0.0, 0.0, 0.1), quat=Q1, clock=None, frame="world"):
    return wd.observe(TCP_POSE, now, frame, position, quat, stamp=stamp, clock=clock, pose=(position, quat))


def test_watchdog_quaternion_must_be_unit():
    tol = safety.QUAT_NORM_TOLERANCE
    assert tol == 1e-3
    for quat, ok in (([0, 0, 0, 1 + 0.9 * tol], True), ([0, 0, 0, 1 - 0.9 * tol], True),
                     ([0, 0, 0, 1 + 1.1 * tol], False), ([0, 0, 0, 0], False), ([0.5, 0.5, 0.5, 0.5], True)):
        wd = safety.Watchdog(TOPICS)
        wd.start(0.0)
        v = _pose(wd, 0.0, 0.0, quat=quat)
        assert (v is None) == ok, (quat, v)
        if not ok:
            assert v.action == safety.FAULT and "expected a unit quaternion (|norm - 1| <= 0.001)" in v.fault
    assert "norm 0," in safety.check_quat(TCP_POSE, [0, 0, 0, 0])


def test_watchdog_frame_ignores_a_leading_slash():
    assert safety.check_frame(TCP_POSE, "/world", "world") is None
    assert safety.check_frame(TCP_POSE, "world", "/world") is None
    assert "expected 'world'" in safety.check_frame(TCP_POSE, "/tool0", "world")


def test_watchdog_stamp_order_and_age_against_the_clock():
    wd = safety.Watchdog(TOPICS, stale_timeout=0.05)
    wd.start(0.0)
    for t in TOPICS:  # stamps 10 ms behind the clock: fine
        wd.observe(t, 1.0, "world", [0, 0, 0.1], Q1 if t == TCP_POSE else [0, 0, 0], stamp=100.0, clock=100.01)
    assert wd.check(1.0).action == safety.OK
    # 80 ms old: hold (transient), then recover
    wd.observe(TCP_TWIST, 1.005, "world", [0, 0, 0], [0, 0, 0], stamp=100.005, clock=100.085)
    v = wd.check(1.005)
    assert v.action == safety.ZERO and v.fault.startswith("stamp on tcp_twist 80 ms old, expected at most 50 ms")
    wd.observe(TCP_TWIST, 1.01, "world", [0, 0, 0], [0, 0, 0], stamp=100.08, clock=100.09)
    assert wd.check(1.01).action == safety.OK and wd.stale_count == 1
    # frozen: the same stamp again and again for more than stale_timeout while messages arrive
    for k in range(1, 8):
        wd.observe(TCP_TWIST, 1.01 + 0.01 * k, "world", [0, 0, 0], [0, 0, 0], stamp=100.08, clock=100.09)
        wd.observe(TCP_POSE, 1.01 + 0.01 * k, "world", [0, 0, 0.1], Q1, stamp=100.08 + 0.001 * k,
                   clock=100.09 + 0.001 * k)
        wd.observe(FT_WRENCH, 1.01 + 0.01 * k, "world", [0, 0, 0], [0, 0, 0], stamp=100.08 + 0.001 * k,
                   clock=100.09 + 0.001 * k)
    v = wd.check(1.08)
    assert v.action == safety.ZERO and "stamp on tcp_twist frozen for 70 ms" in v.fault  # first heard at 1.01
    # ahead of the clock by more than stale_timeout: latched
    v = wd.observe(FT_WRENCH, 1.1, "world", [0, 0, 0], [0, 0, 0], stamp=100.3, clock=100.2)
    assert v.action == safety.FAULT and v.fault.startswith("stamp on ft_wrench 100 ms ahead of the clock")
    # backwards: latched
    wd.start(2.0)
    wd.observe(FT_WRENCH, 2.0, "world", [0, 0, 0], [0, 0, 0], stamp=5.0)
    v = wd.observe(FT_WRENCH, 2.001, "world", [0, 0, 0], [0, 0, 0], stamp=4.999)
    assert v == (safety.FAULT, "stamp on ft_wrench went back 1.0 ms, expected stamps in order")
    # before the start (or after a stop) order and jumps are not judged: a reset moves the robot at once
    wd.stop()
    assert wd.observe(FT_WRENCH, 3.0, "world", [0, 0, 0], [0, 0, 0], stamp=1.0) is None


def test_watchdog_pose_jump():
    wd = safety.Watchdog(TOPICS)
    wd.start(0.0)
    assert _pose(wd, 0.0, 10.0) is None
    assert _pose(wd, 0.002, 10.002, position=(0.0, 0.0, 0.1 + 0.012)) is None  # 1.2 cm in 2 ms: within bound
    assert _pose(wd, 0.1, 10.1, position=(0.0, 0.0, 0.27)) is None  # 16 cm in 98 ms: 1.6 m/s, a fast arm
    wd.start(1.0)
    assert _pose(wd, 1.0, 20.0) is None
    v = _pose(wd, 1.002, 20.002, position=(0.0, 0.0, 0.2))
    assert v.action == safety.FAULT
    assert v.fault.startswith("tcp_pose jumped 100 mm in 2.0 ms, expected at most 14 mm")
    wd.start(2.0)
    assert _pose(wd, 2.0, 30.0) is None
    turned = [0.0, 0.0, np.sin(0.25), np.cos(0.25)]  # 0.5 rad about z
    v = _pose(wd, 2.002, 30.002, quat=turned)
    assert v.action == safety.FAULT and v.fault.startswith("tcp_pose jumped 0.50 rad in 2.0 ms")
    wd.start(3.0)  # q and -q are one orientation
    assert _pose(wd, 3.0, 40.0) is None and _pose(wd, 3.002, 40.002, quat=[0, 0, 0, -1.0]) is None


def test_executor_core_faults_instead_of_raising():
    """A zero quaternion never reaches the controller (whose reset would raise on it)."""
    core = ExecutorCore(valley_policy(), stale_timeout=0.05)
    core.start(0.0)
    core.feed(TCP_POSE, 0.0, "world", 1.0, [0, 0, 0.1], [0, 0, 0, 0], clock=1.0)
    core.feed(TCP_TWIST, 0.0, "world", 1.0, [0, 0, 0], [0, 0, 0], clock=1.0)
    core.feed(FT_WRENCH, 0.0, "world", 1.0, [0, 0, 0], [0, 0, 0], clock=1.0)
    assert not core.step(0.001).any() and core.state == "fault" and "quaternion norm 0" in core.last_fault
    # and a controller that raises on its numbers faults the run with its message
    core = ExecutorCore(valley_policy(), lockstep=True)
    core.runner.update = lambda *a: (_ for _ in ()).throw(np.linalg.LinAlgError("singular matrix"))
    core.start(0.0)
    for t in TOPICS:
        core.feed(t, 0.0, "world", 1.0, [0, 0, 0.1], Q1 if t == TCP_POSE else [0, 0, 0])
    assert not core.step(0.0).any() and core.state == "fault"
    assert core.last_fault == "controller failed: singular matrix"


def test_executor_core_from_settings_names_the_file(tmp_path, monkeypatch):
    from lmc_control import executor_core
    from lmc_control.executor_core import SETTINGS

    settings = {k: d for k, (d, _) in SETTINGS.items()}
    with pytest.raises(ValueError, match=r"^\(no policy\): policy: parameter not set"):
        ExecutorCore.from_settings(settings)
    path = tmp_path / "p.yaml"
    settings["policy"] = str(path)
    with pytest.raises(ValueError, match=f"^{path}: no such policy file"):
        ExecutorCore.from_settings(settings)

    def no_memory(p):
        raise MemoryError()
    monkeypatch.setattr(executor_core, "load_policy", no_memory)
    with pytest.raises(ValueError, match=f"^{path}: MemoryError$"):
        ExecutorCore.from_settings(settings)
    settings["execution"] = "{force_limit: 1.0e+300}"
    with pytest.raises(ValueError, match=f"^{path}: execution.force_limit: expected a number <= 200, got 1e"):
        ExecutorCore.from_settings(settings)


def test_lockstep_set_waits_for_one_state_not_a_mix_of_two():
    """A state sent again (the sim re-publishes an unanswered one) while the next arrives: the pose of the
    newer state with the twist and wrench of the older is not a set; the newer state's rest completes it."""
    core = ExecutorCore(valley_policy(), lockstep=True, stale_timeout=0.05)
    core.start(0.0)
    for topic, a, b in ((TCP_POSE, [0, 0, 0.1], [0, 0, 0, 1]), (TCP_TWIST, [0, 0, 0], [0, 0, 0]),
                        (FT_WRENCH, [0, 0, 0], [0, 0, 0])):
        core.feed(topic, 0.0, "world", 1.000 if topic != TCP_POSE else 1.002, a, b)
    assert not core.set_complete()
    core.feed(TCP_TWIST, 0.0, "world", 1.002, [0, 0, 0], [0, 0, 0])
    assert not core.set_complete()
    core.feed(FT_WRENCH, 0.0, "world", 1.002, [0, 0, 0], [0, 0, 0])
    assert core.set_complete()
