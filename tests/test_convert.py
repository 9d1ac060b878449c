"""Message <-> numpy conversions: round trips on real rclpy messages, in-place filling, checks."""
import math
import subprocess
import sys

import numpy as np
import pytest

from lmc_msgs_py import convert

pytest.importorskip("geometry_msgs.msg")

RNG = np.random.default_rng(7)


def test_importing_does_not_import_rclpy():
    code = ("import sys, lmc_msgs_py.convert as c, lmc_msgs_py.bags, lmc_msgs_py.bag_writer\n"
            "m = c.new_wrench_stamped(); c.fill_wrench(m, [1, 2, 3, 4, 5, 6]); c.wrench_to_numpy(m)\n"
            "assert 'rclpy' not in sys.modules, 'rclpy imported'\n")
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("ns", [0, 1, 999_999_999, 10**9, 1_700_000_000_123_456_789, -1, -1_500_000_000])
def test_stamp_round_trip(ns):
    st = convert.ns_to_stamp(ns)
    assert 0 <= st.nanosec < 1_000_000_000
    assert convert.stamp_to_ns(st) == ns
    assert convert.stamp_to_sec(st) == pytest.approx(ns * 1e-9, rel=1e-15, abs=1e-9)


def test_sec_stamp_round_trip():
    for t in RNG.uniform(0, 2e9, 50):
        st = convert.sec_to_stamp(t)
        assert abs(convert.stamp_to_sec(st) - t) <= 1e-9 + 4 * np.finfo(float).eps * t


def test_pose_round_trip_in_place():
    msg = convert.new_pose_stamped()
    assert msg.header.frame_id == "world" and msg.pose.orientation.w == 1.0
    for _ in range(20):
        p, q = RNG.normal(size=3), RNG.normal(size=4)
        out = convert.fill_pose(msg, p, q, stamp_ns=123_456_789_012)
        assert out is msg
        p2, q2 = convert.pose_to_numpy(msg)
        np.testing.assert_array_equal(p2, p)
        np.testing.assert_array_equal(q2, q)
        np.testing.assert_array_equal(convert.pose_to_array(msg), np.r_[p, q])
        buf = np.empty(7)
        assert convert.pose_to_array(msg.pose, out=buf) is buf
        np.testing.assert_array_equal(buf, np.r_[p, q])
        assert convert.stamp_to_ns(msg.header.stamp) == 123_456_789_012


def test_pose_accepts_numpy_scalars_and_lists():
    msg = convert.new_pose_stamped("tool")
    convert.fill_pose(msg, np.float32([1, 2, 3]), [0, 0, 0, 1], frame_id="world")
    assert msg.pose.position.y == 2.0 and isinstance(msg.pose.position.y, float)
    assert msg.header.frame_id == "world"


def test_twist_round_trip():
    msg = convert.new_twist_stamped()
    v, w = RNG.normal(size=3), RNG.normal(size=3)
    convert.fill_twist(msg, v, w, stamp_ns=5)
    np.testing.assert_array_equal(convert.twist_to_numpy(msg), np.r_[v, w])
    assert msg.header.stamp.nanosec == 5


def test_wrench_round_trip_forms():
    msg = convert.new_wrench_stamped()
    w = RNG.normal(size=6)
    assert convert.fill_wrench(msg, w) is msg  # in place: a node refills one message per cycle
    np.testing.assert_array_equal(convert.wrench_to_numpy(msg), w)
    convert.fill_wrench(msg, w[:3], w[3:])
    f, m = convert.wrench_to_force_torque(msg)
    np.testing.assert_array_equal(f, w[:3])
    np.testing.assert_array_equal(m, w[3:])
    convert.fill_wrench(msg, [1, 2, 3])
    np.testing.assert_array_equal(convert.wrench_to_numpy(msg), [1, 2, 3, 0, 0, 0])
    out = np.zeros(6)
    assert convert.wrench_to_numpy(msg.wrench, out=out) is out
    with pytest.raises(ValueError):
        convert.fill_wrench(msg, [1, 2])
    with pytest.raises(ValueError):
        convert.fill_wrench(msg, w, w[:3])
    with pytest.raises(ValueError):
        convert.fill_wrench(msg, [1, 2, 3], [1, 2])


def test_vector3_joint_state_int32():
    v = convert.new_vector3_stamped()
    convert.fill_vector3(v, [0.0, 0.0, -1.0], stamp_ns=3 * 10**9)
    np.testing.assert_array_equal(convert.vector3_to_numpy(v), [0, 0, -1])
    assert v.header.stamp.sec == 3

    js = convert.new_joint_state([f"j{i}" for i in range(7)])
    q, dq, tau = RNG.normal(size=(3, 7))
    convert.fill_joint_state(js, q, dq, tau, stamp_ns=7)
    names, q2, dq2, tau2 = convert.joint_state_to_numpy(js)
    assert names == [f"j{i}" for i in range(7)]
    np.testing.assert_array_equal(q2, q)
    np.testing.assert_array_equal(dq2, dq)
    np.testing.assert_array_equal(tau2, tau)
    convert.fill_joint_state(js, q[:2], names=["a", "b"])
    assert js.name == ["a", "b"] and len(js.position) == 2 and len(js.velocity) == 7

    i = convert.new_int32(4)
    assert convert.int32_value(i) == 4
    assert convert.int32_value(convert.fill_int32(i, -3)) == -3


def test_finite_checks():
    msg = convert.new_wrench_stamped()
    convert.fill_wrench(msg, [1, 2, 3, 4, 5, 6])
    assert convert.is_finite_wrench(msg) and convert.is_finite_wrench(msg.wrench)
    for k, bad in enumerate([math.nan, math.inf, -math.inf, math.nan, 0.0, math.nan]):
        w = np.arange(6.0)
        w[k] = bad
        convert.fill_wrench(msg, w)
        assert convert.is_finite_wrench(msg) == math.isfinite(bad)
    pose = convert.new_pose_stamped()
    assert convert.is_finite_pose(pose)
    convert.fill_pose(pose, [0, 0, 0], [0, 0, math.nan, 1])
    assert not convert.is_finite_pose(pose)
    v = convert.new_vector3_stamped()
    assert convert.is_finite_vector3(v)
    convert.fill_vector3(v, [math.inf, 0, 0])
    assert not convert.is_finite_vector3(v)


def test_frame_checks():
    msg = convert.new_wrench_stamped("world")
    assert convert.has_frame(msg) and convert.frame_of(msg) == "world"
    convert.check_frame(msg)
    msg.header.frame_id = "/world"
    assert convert.has_frame(msg, "world")
    msg.header.frame_id = "tool0"
    assert not convert.has_frame(msg)
    with pytest.raises(convert.FrameError, match="tool0"):
        convert.check_frame(msg, what="ft_wrench")
    assert issubclass(convert.FrameError, ValueError)


def test_readers_take_rosbags_messages():
    """The same readers decode messages deserialized by rosbags (duck typing)."""
    from rclpy.serialization import serialize_message

    from lmc_msgs_py.bag_writer import typestore
    msg = convert.new_pose_stamped()
    convert.fill_pose(msg, [1, 2, 3], [0, 0, 0.6, 0.8], stamp_ns=42)
    rb = typestore().deserialize_cdr(serialize_message(msg), "geometry_msgs/msg/PoseStamped")
    np.testing.assert_array_equal(convert.pose_to_array(rb), convert.pose_to_array(msg))
    assert convert.stamp_to_ns(rb.header.stamp) == 42 and convert.has_frame(rb)
