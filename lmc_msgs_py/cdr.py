"""The serialized form (CDR) of the hot-path standard messages, written and read with ``struct``.

rclpy converts a message object to C field by field on every publish (~8 us for a WrenchStamped here) and back
on every take; a publisher also takes the serialized bytes as they are (``Publisher.publish(bytes)``) and a
subscription created with ``raw=True`` hands them over untouched (~2.5 us a publish). The nodes' control loops
use that: the topics keep their standard types (``geometry_msgs``, ``sensor_msgs``, ``rosgraph_msgs``) and any
subscriber reads them as usual; only the two ends of the hot path skip the object conversion. The layout is
the one rclpy's own serializer writes (``rclpy.serialization``; the tests compare the two byte for byte and
value for value). No ROS import: these are plain bytes.

Layout (XCDR1, the encoding ROS 2's DDS layers use for these types): a 4-byte encapsulation header
(``00 01 00 00``: CDR, little endian), then the fields in order, each aligned to its own size counted from
the end of that header; a string is its length with the terminating NUL (uint32), its bytes and the NUL; a
sequence is its element count (uint32) and the elements.

Messages handled: ``builtin_interfaces/Time`` in ``rosgraph_msgs/Clock``; any stamped message whose body is
only float64 fields after ``std_msgs/Header`` (``PoseStamped``: 7, ``TwistStamped`` and ``WrenchStamped``: 6);
``sensor_msgs/JointState`` with fixed names, positions and velocities (no efforts).
"""
from __future__ import annotations

import struct

ENCAPSULATION_LE = b"\x00\x01\x00\x00"
"""CDR, little endian, options 0: the header every message here starts with."""
_ENCAPSULATIONS = {b"\x00\x01": "<", b"\x00\x00": ">"}  # what a reader accepts: CDR little / big endian
_HEAD = {"<": struct.Struct("<iII"), ">": struct.Struct(">iII")}  # stamp sec, nanosec, frame_id length

DOUBLES = {"PoseStamped": 7, "TwistStamped": 6, "WrenchStamped": 6}
"""float64 fields after the header, by message type name."""


class _Layout:
    """Offsets and padding of fields written one after the other (offsets counted after the encapsulation)."""

    def __init__(self):
        self.parts = []  # bytes (constant) or (struct format, count of values)
        self.offset = 0

    def const(self, data):
        self.parts.append(bytes(data))
        self.offset += len(data)

    def align(self, size):
        pad = -self.offset % size
        if pad:
            self.const(b"\x00" * pad)

    def uint32(self, value):
        self.align(4)
        self.const(struct.pack("<I", value))

    def string(self, text):
        data = text.encode("utf-8") + b"\x00"
        self.uint32(len(data))
        self.const(data)

    def stamp(self):
        """A slot for ``builtin_interfaces/Time``: sec (int32), nanosec (uint32)."""
        self.align(4)
        self.parts.append(("<iI", 2))
        self.offset += 8

    def doubles(self, n):
        """A slot for ``n`` float64 values, filled at each :meth:`Encoder.encode` (0: none, no padding)."""
        if n == 0:
            return
        self.align(8)
        self.parts.append(("<%dd" % n, n))
        self.offset += 8 * n


class Encoder:
    """Serialized bytes of one message layout whose only changing fields are the stamp and float64 slots.

    Built by :func:`clock_encoder`, :func:`stamped_encoder`, :func:`joint_state_encoder`: the constant
    parts are written once into a buffer, :meth:`encode` packs the stamp and the values of every slot (in
    order, one flat sequence of floats) into it and returns a copy. One encoder per thread."""

    def __init__(self, layout):
        # no padding after the last field: what the publishers here put on the wire, and what strict readers
        # (rosbags allows at most 3 bytes more) take; rclpy's serialize_message pads to a multiple of 8
        buf = bytearray(ENCAPSULATION_LE)
        slots, n = [], 0
        for p in layout.parts:
            if isinstance(p, bytes):
                buf += p
            else:
                fmt, k = p
                slots.append((struct.Struct(fmt), len(buf), n, n + k))
                buf += b"\x00" * struct.calcsize(fmt)
                n += k
        stamp = slots.pop(0)  # every layout here starts with its stamp
        assert stamp[2:] == (0, 2) and stamp[1] == 4
        self._buf, self._stamp = buf, stamp[0]
        self._slots = [(st, off, a - 2, b - 2) for st, off, a, b in slots]
        self._one = self._slots[0][:2] if len(self._slots) == 1 else None  # the common case, unrolled
        self.n_values = n - 2

    def encode(self, sec, nanosec, values=()):
        """bytes of the message stamped ``sec``, ``nanosec`` with ``values`` (``n_values`` floats)."""
        buf = self._buf
        self._stamp.pack_into(buf, 4, sec, nanosec)
        if self._one is not None:
            self._one[0].pack_into(buf, self._one[1], *values)
        else:
            for st, off, a, b in self._slots:
                st.pack_into(buf, off, *values[a:b])
        return bytes(buf)


def _stamped_layout(frame_id):
    layout = _Layout()
    layout.stamp()
    layout.string(frame_id)
    return layout


def clock_encoder():
    """Encoder of ``rosgraph_msgs/Clock`` (its one field, ``builtin_interfaces/Time``)."""
    layout = _Layout()
    layout.stamp()
    return Encoder(layout)


def stamped_encoder(frame_id, n_doubles):
    """Encoder of a header (``frame_id``) followed by ``n_doubles`` float64 fields (:data:`DOUBLES`)."""
    layout = _stamped_layout(frame_id)
    layout.doubles(n_doubles)
    return Encoder(layout)


def joint_state_encoder(frame_id, names):
    """Encoder of ``sensor_msgs/JointState`` with ``names``; values: the positions, then the velocities (one
    per name each); the efforts are empty."""
    layout = _stamped_layout(frame_id)
    n = len(names)
    layout.uint32(n)
    for name in names:
        layout.string(name)
    for _ in range(2):  # position, velocity
        layout.uint32(n)
        layout.doubles(n)
    layout.uint32(0)  # effort
    return Encoder(layout)


def decode_stamped(data, n_doubles):
    """Stamp, frame and values of a serialized message of a header and ``n_doubles`` float64 fields.

    Parameters
    ----------
    data : bytes
        As a ``raw=True`` subscription hands it over.
    n_doubles : int
        :data:`DOUBLES` of the message type.

    Returns
    -------
    sec : int
    nanosec : int
    frame_id : str
    values : tuple of float, length n_doubles

    Raises
    ------
    ValueError
        Bytes that are not such a message (too short, another encapsulation, a frame_id that does not end
        where its length says, not UTF-8): the caller refuses the message.
    """
    order = _ENCAPSULATIONS.get(bytes(data[:2]))
    if order is None or len(data) < 16:
        raise ValueError(f"not a CDR message ({len(data)} bytes, encapsulation {bytes(data[:4]).hex()})")
    try:
        sec, nanosec, length = _HEAD[order].unpack_from(data, 4)
        end = 16 + length
        if length < 1 or data[end - 1] != 0:
            raise ValueError("frame_id: no terminating NUL where its length says")
        frame = bytes(data[16:end - 1]).decode("utf-8")
        offset = end + (-(end - 4) % 8)
        values = struct.unpack_from("%s%dd" % (order, n_doubles), data, offset)
    except (struct.error, IndexError, UnicodeDecodeError) as exc:
        raise ValueError(f"malformed message of {len(data)} bytes: {exc}") from None
    return sec, nanosec, frame, values
