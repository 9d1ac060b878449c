"""lmc_msgs_py.cdr against rclpy's own serializer and rosbags' reader: the bytes the hot path writes are the
messages any node (and a bag reader) reads, and what it reads is what rclpy wrote."""
import random
import struct

import pytest

from lmc_msgs_py import cdr

serialization = pytest.importorskip("rclpy.serialization")
from rosbags.typesys import Stores, get_typestore  # noqa: E402
from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
FRAMES = ["world", "", "a", "ab", "abc", "abcd", "robot1/ft_sensor", "/world", "é/ü", "x" * 300]
FIELDS = {WrenchStamped: ("wrench", ("force", "torque"), "xyz"),
          TwistStamped: ("twist", ("linear", "angular"), "xyz"),
          PoseStamped: ("pose", ("position", "orientation"), None)}


def _fill(msg, values):
    body, parts, _ = FIELDS[type(msg)]
    if isinstance(msg, PoseStamped):
        p, o = msg.pose.position, msg.pose.orientation
        p.x, p.y, p.z, o.x, o.y, o.z, o.w = values
        return msg
    a, b = (getattr(getattr(msg, body), k) for k in parts)
    a.x, a.y, a.z, b.x, b.y, b.z = values
    return msg


@pytest.mark.parametrize("cls", [WrenchStamped, TwistStamped, PoseStamped])
def test_stamped_bytes_are_the_message_both_ways(cls):
    rng = random.Random(3)
    n = cdr.DOUBLES[cls.__name__]
    for frame in FRAMES:
        sec, nsec = rng.randint(-2**31, 2**31 - 1), rng.randint(0, 10**9 - 1)
        values = [rng.uniform(-1e6, 1e6) for _ in range(n)]
        msg = _fill(cls(), values)
        msg.header.frame_id, msg.header.stamp.sec, msg.header.stamp.nanosec = frame, sec, nsec
        ours = cdr.stamped_encoder(frame, n).encode(sec, nsec, values)
        theirs = serialization.serialize_message(msg)
        assert serialization.deserialize_message(ours, cls) == msg
        back = TYPESTORE.deserialize_cdr(ours, f"geometry_msgs/msg/{cls.__name__}")  # strict about the size
        assert (back.header.frame_id, back.header.stamp.sec) == (frame, sec)
        assert cdr.decode_stamped(theirs, n) == (sec, nsec, frame, tuple(values))


def test_joint_state_and_clock():
    rng = random.Random(4)
    for frame in FRAMES[:7]:
        for k in range(9):
            names = [f"joint_{i}" * (1 + i % 3) for i in range(k)]
            values = [rng.uniform(-3, 3) for _ in range(2 * k)]
            msg = JointState(name=names, position=values[:k], velocity=values[k:])
            msg.header.frame_id, msg.header.stamp.sec, msg.header.stamp.nanosec = frame, 7, 8
            ours = cdr.joint_state_encoder(frame, names).encode(7, 8, values)
            assert serialization.deserialize_message(ours, JointState) == msg
            back = TYPESTORE.deserialize_cdr(ours, "sensor_msgs/msg/JointState")
            assert list(back.name) == names and back.position.tolist() == values[:k]
    clock = Clock()
    clock.clock.sec, clock.clock.nanosec = 12, 345
    assert cdr.clock_encoder().encode(12, 345) == serialization.serialize_message(clock)


def test_an_encoder_reused_gives_each_message_its_own_bytes():
    enc = cdr.stamped_encoder("world", 6)
    first = enc.encode(1, 2, [1.0] * 6)
    enc.encode(3, 4, [2.0] * 6)
    assert cdr.decode_stamped(first, 6) == (1, 2, "world", (1.0,) * 6)


def test_bytes_that_are_no_message_are_refused_in_one_line():
    good = cdr.stamped_encoder("world", 6).encode(1, 2, [0.5] * 6)
    bad = [b"", b"\x00\x01\x00\x00", good[:20], good[:-8], b"\x00\x07\x00\x00" + good[4:],
           good[:12] + (10**6).to_bytes(4, "little") + good[16:],  # a frame_id longer than the message
           good[:12] + (3).to_bytes(4, "little") + good[16:],  # no NUL where its length says
           good[:16] + b"\xff\xfe" + good[18:]]  # not UTF-8
    for data in bad:
        with pytest.raises(ValueError) as info:
            cdr.decode_stamped(data, 6)
        assert "\n" not in str(info.value)


def test_a_big_endian_writer_is_read_in_its_byte_order():
    values = (1.5, -2.0, 3.25, 0.0, 1e-3, -7.0)
    data = (b"\x00\x00\x00\x00" + struct.pack(">iII", 1, 2, 6) + b"world\x00" + b"\x00" * 6
            + struct.pack(">6d", *values))
    assert cdr.decode_stamped(data, 6) == (1, 2, "world", values)
