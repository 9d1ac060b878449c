"""Bad feedback into a running executor node (real time, loopback DDS): it fails safe and says why.

Each case starts a run that pushes (about 10 N along -z), then spoils one thing in the fake simulator's
feedback: the node must command a zero wrench, keep answering, and name the problem on its status.
"""
import pytest

rclpy = pytest.importorskip("rclpy")
from std_srvs.srv import Trigger  # noqa: E402

from _helpers import wait_until  # noqa: E402
from test_executor_node import pushing, rig_factory  # noqa: E402,F401  (the fixture)

pytestmark = pytest.mark.ros


def _zero_and_status(rig, state, fault_part, timeout=3.0):
    wait_until(lambda: rig.status_is(state, fault_part) and not rig.sim.last_command().any(), timeout,
               lambda: f"state {state!r} with {fault_part!r} and a zero wrench; status {rig.sim.status}, "
                       f"last command {rig.sim.last_command()}")


def _running(rig):
    rig.bring_up()
    wait_until(lambda: pushing(rig) and rig.status_is("running"), 5.0, lambda: f"pushing; {rig.sim.status}")


@pytest.mark.parametrize("quat, text", [((0.0, 0.0, 0.0, 0.0), "norm 0"), ((0.0, 0.0, 0.0, 1.01), "norm 1.01")],
                         ids=["zero", "not-unit"])
def test_non_unit_quaternion_is_a_fault(rig_factory, quat, text):  # noqa: F811
    rig = rig_factory()
    _running(rig)
    rig.sim.quat = quat
    _zero_and_status(rig, "fault", "tcp_pose: quaternion")
    assert text in rig.sim.status["last_fault"] and "unit" in rig.sim.status["last_fault"]
    rig.sim.quat = (0.0, 0.0, 0.0, 1.0)
    assert rig.call(Trigger, "/executor/start", Trigger.Request()).success  # the node lives: a new run
    wait_until(lambda: pushing(rig), 5.0, "pushing again")


def test_zero_quaternion_before_the_first_step_is_a_fault(rig_factory):  # noqa: F811
    """The controller's reset normalises the first pose: a zero one there must not reach it."""
    rig = rig_factory()
    rig.sim.quat = (0.0, 0.0, 0.0, 0.0)
    rig.bring_up()
    _zero_and_status(rig, "fault", "quaternion")


def test_quaternion_within_tolerance_runs(rig_factory):  # noqa: F811
    rig = rig_factory()
    rig.sim.quat = (0.0, 0.0, 0.0, 1.0005)
    _running(rig)


def test_old_stamps_hold_zero_and_recover(rig_factory):  # noqa: F811
    """Feedback measured 200 ms before it arrives (a stamp that old: delayed, not a fault of the data)."""
    rig = rig_factory()
    rig.sim.stamp_offset = -0.2  # from the start: moving it back during a run would be stamps going back
    rig.bring_up()
    _zero_and_status(rig, "waiting", "ms old")
    assert rig.sim.status["holding"] and "stamp on tcp_pose" in rig.sim.status["last_fault"]
    assert "expected at most 50 ms" in rig.sim.status["last_fault"]
    rig.sim.stamp_offset = 0.0
    wait_until(lambda: pushing(rig), 5.0, "control resuming on fresh stamps")


def test_stamp_ahead_of_the_clock_is_a_fault(rig_factory):  # noqa: F811
    rig = rig_factory()
    _running(rig)
    rig.sim.stamp_offset = 0.5
    _zero_and_status(rig, "fault", "ahead of the clock")


def test_stamp_going_backwards_is_a_fault(rig_factory):  # noqa: F811
    rig = rig_factory()
    _running(rig)
    step = rig.sim.step
    rig.sim.stamp_offset = 0.03  # within the clock tolerance (stale_timeout, 50 ms)...
    wait_until(lambda: rig.sim.step >= step + 4, 2.0, "a few feedback sets 30 ms ahead")
    rig.sim.stamp_offset = -0.02  # ...then 50 ms back, still recent
    _zero_and_status(rig, "fault", "went back")


def test_frozen_stamp_holds_zero(rig_factory):  # noqa: F811
    rig = rig_factory()
    _running(rig)
    rig.sim.freeze = True
    _zero_and_status(rig, "running", "frozen")
    # status and command are separate topics: the status saying so may arrive a tick after the zero
    wait_until(lambda: rig.sim.status["holding"] and "frozen" in (rig.sim.status["last_fault"] or ""), 3.0,
               lambda: f"holding reported while the stamps are frozen; status {rig.sim.status}")
    rig.sim.freeze = False
    wait_until(lambda: pushing(rig), 5.0, "control resuming when the stamps move again")


def test_pose_jump_is_a_fault(rig_factory):  # noqa: F811
    rig = rig_factory()
    _running(rig)
    rig.sim.z_offset = 0.3
    _zero_and_status(rig, "fault", "tcp_pose jumped")


def test_frame_with_a_leading_slash_is_the_same_frame(rig_factory):  # noqa: F811
    rig = rig_factory()
    rig.sim.frame = "/world"
    _running(rig)
    assert rig.sim.status["last_fault"] is None


def test_bytes_that_are_no_message_are_a_fault(rig_factory):  # noqa: F811
    """A publisher that sends serialized bytes of the wrong layout (the executor reads its feedback raw)."""
    from lmc_msgs_py import names

    rig = rig_factory()
    _running(rig)
    bad = b"\x00\x01\x00\x00\x05\x00"
    # the feedback queue keeps the newest message only: sent until one is read before a good pose replaces it
    wait_until(lambda: rig.sim.pubs[names.TCP_POSE].publish(bad) or rig.status_is("fault"), 5.0,
               lambda: f"a fault; status {rig.sim.status}")
    _zero_and_status(rig, "fault", "unreadable message on tcp_pose")
    assert "\n" not in rig.sim.status["last_fault"]
    assert rig.call(Trigger, "/executor/start", Trigger.Request()).success  # the node lives: a new run
    wait_until(lambda: pushing(rig), 5.0, "pushing again")
