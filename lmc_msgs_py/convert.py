"""Message <-> numpy conversions for the messages our nodes exchange, and the checks done at the boundary.

Readers (``*_to_numpy``) work on any object with the ROS field names, so they take rclpy messages and the
messages ``rosbags`` deserializes alike. Writers (``fill_*``) fill an *existing* message in place and return
it: in a hot loop build the message once (``new_*``) and refill it (constructing a WrenchStamped costs
~4.5 µs, refilling one ~0.6 µs). Message modules are imported lazily, so importing this module never
imports rclpy nor any message package.

Conventions: vectors in the frame named by the header (our topics: ``world``), SI units, quaternions in
(x, y, z, w) order (ROS and PyBullet order), wrenches as (force, torque) stacked into shape (6,).
"""
from __future__ import annotations

import math

import numpy as np

from .names import WORLD_FRAME

NS_PER_S = 1_000_000_000


class FrameError(ValueError):
    """A message carries a frame other than the expected one."""


# --------------------------------------------------------------------------------------------------- time

def stamp_to_ns(stamp) -> int:
    """builtin_interfaces/Time (or anything with ``sec``, ``nanosec``) -> integer nanoseconds."""
    return stamp.sec * NS_PER_S + stamp.nanosec


def stamp_to_sec(stamp) -> float:
    """builtin_interfaces/Time -> float seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def fill_stamp_ns(stamp, ns: int):
    """Set a builtin_interfaces/Time in place from integer nanoseconds (negative times are floored)."""
    sec, nanosec = divmod(int(ns), NS_PER_S)
    stamp.sec = sec
    stamp.nanosec = nanosec
    return stamp


def fill_stamp_sec(stamp, t: float):
    """Set a builtin_interfaces/Time in place from float seconds (rounded to the nearest ns)."""
    return fill_stamp_ns(stamp, round(t * NS_PER_S))


def ns_to_stamp(ns: int):
    """New builtin_interfaces/Time from integer nanoseconds."""
    from builtin_interfaces.msg import Time
    return fill_stamp_ns(Time(), ns)


def sec_to_stamp(t: float):
    """New builtin_interfaces/Time from float seconds."""
    from builtin_interfaces.msg import Time
    return fill_stamp_sec(Time(), t)


def _fill_header(msg, stamp_ns, frame_id):
    if stamp_ns is not None:
        fill_stamp_ns(msg.header.stamp, stamp_ns)
    if frame_id is not None:
        msg.header.frame_id = frame_id


# --------------------------------------------------------------------------------------------------- new

def new_pose_stamped(frame_id: str = WORLD_FRAME):
    """New geometry_msgs/PoseStamped with the given frame (identity orientation)."""
    from geometry_msgs.msg import PoseStamped
    msg = PoseStamped()
    msg.header.frame_id = frame_id
    msg.pose.orientation.w = 1.0
    return msg


def new_twist_stamped(frame_id: str = WORLD_FRAME):
    """New geometry_msgs/TwistStamped with the given frame."""
    from geometry_msgs.msg import TwistStamped
    msg = TwistStamped()
    msg.header.frame_id = frame_id
    return msg


def new_wrench_stamped(frame_id: str = WORLD_FRAME):
    """New geometry_msgs/WrenchStamped with the given frame."""
    from geometry_msgs.msg import WrenchStamped
    msg = WrenchStamped()
    msg.header.frame_id = frame_id
    return msg


def new_vector3_stamped(frame_id: str = WORLD_FRAME):
    """New geometry_msgs/Vector3Stamped with the given frame."""
    from geometry_msgs.msg import Vector3Stamped
    msg = Vector3Stamped()
    msg.header.frame_id = frame_id
    return msg


def new_joint_state(names=()):
    """New sensor_msgs/JointState with the given joint names."""
    from sensor_msgs.msg import JointState
    msg = JointState()
    msg.name = list(names)
    return msg


def new_int32(value: int = 0):
    """New std_msgs/Int32."""
    from std_msgs.msg import Int32
    return Int32(data=int(value))


# --------------------------------------------------------------------------------------------------- pose

def pose_to_numpy(msg):
    """PoseStamped or Pose -> (position, quat_xyzw).

    Returns
    -------
    position : array, shape (3,)
        m, in the header's frame.
    quat_xyzw : array, shape (4,)
        (x, y, z, w).
    """
    pose = getattr(msg, "pose", msg)
    p, q = pose.position, pose.orientation
    return np.array((p.x, p.y, p.z)), np.array((q.x, q.y, q.z, q.w))


def pose_to_array(msg, out=None) -> np.ndarray:
    """PoseStamped or Pose -> array, shape (7,): position (m) then quaternion (x, y, z, w).

    ``out`` (shape (7,)), if given, is filled and returned.
    """
    pose = getattr(msg, "pose", msg)
    p, q = pose.position, pose.orientation
    vals = (p.x, p.y, p.z, q.x, q.y, q.z, q.w)
    if out is None:
        return np.array(vals)
    out[:] = vals
    return out


def fill_pose(msg, position, quat_xyzw, stamp_ns: int | None = None, frame_id: str | None = None):
    """Fill a PoseStamped (or Pose) in place.

    Parameters
    ----------
    msg : geometry_msgs/PoseStamped or Pose
    position : array-like, shape (3,)
        m.
    quat_xyzw : array-like, shape (4,)
        (x, y, z, w); written as given (not normalised).
    stamp_ns : int, optional
        Header stamp in ns (PoseStamped only); left unchanged when None.
    frame_id : str, optional
        Header frame (PoseStamped only); left unchanged when None.
    """
    pose = msg.pose if hasattr(msg, "header") else msg
    x, y, z = map(float, position)
    qx, qy, qz, qw = map(float, quat_xyzw)
    p, q = pose.position, pose.orientation
    p.x, p.y, p.z = x, y, z
    q.x, q.y, q.z, q.w = qx, qy, qz, qw
    if pose is not msg:
        _fill_header(msg, stamp_ns, frame_id)
    return msg


# --------------------------------------------------------------------------------------------------- twist

def twist_to_numpy(msg) -> np.ndarray:
    """TwistStamped or Twist -> array, shape (6,): linear (m/s) then angular (rad/s) velocity."""
    tw = getattr(msg, "twist", msg)
    v, w = tw.linear, tw.angular
    return np.array((v.x, v.y, v.z, w.x, w.y, w.z))


def fill_twist(msg, linear, angular, stamp_ns: int | None = None, frame_id: str | None = None):
    """Fill a TwistStamped (or Twist) in place from linear (3,) m/s and angular (3,) rad/s velocity."""
    tw = msg.twist if hasattr(msg, "header") else msg
    v, w = tw.linear, tw.angular
    v.x, v.y, v.z = map(float, linear)
    w.x, w.y, w.z = map(float, angular)
    if tw is not msg:
        _fill_header(msg, stamp_ns, frame_id)
    return msg


# --------------------------------------------------------------------------------------------------- wrench

def wrench_to_numpy(msg, out=None) -> np.ndarray:
    """WrenchStamped or Wrench -> array, shape (6,): force (N) then torque (N m).

    ``out`` (shape (6,)), if given, is filled and returned.
    """
    wr = getattr(msg, "wrench", msg)
    f, m = wr.force, wr.torque
    vals = (f.x, f.y, f.z, m.x, m.y, m.z)
    if out is None:
        return np.array(vals)
    out[:] = vals
    return out


def wrench_to_force_torque(msg):
    """WrenchStamped or Wrench -> (force (3,) N, torque (3,) N m)."""
    w = wrench_to_numpy(msg)
    return w[:3], w[3:]


def fill_wrench(msg, force, torque=None, stamp_ns: int | None = None, frame_id: str | None = None):
    """Fill a WrenchStamped (or Wrench) in place.

    Parameters
    ----------
    force : array-like, shape (3,) or (6,)
        N; shape (6,) means force then torque, and ``torque`` must be None.
    torque : array-like, shape (3,), optional
        N m; zero when None and ``force`` has shape (3,).
    """
    wr = msg.wrench if hasattr(msg, "header") else msg
    vals = [float(v) for v in force]
    if len(vals) == 6:
        if torque is not None:
            raise ValueError("fill_wrench: give a 6-vector or force and torque, not both")
    elif len(vals) == 3:
        vals += [0.0, 0.0, 0.0] if torque is None else [float(v) for v in torque]
    else:
        raise ValueError(f"fill_wrench: force must have 3 or 6 entries, got {len(vals)}")
    if len(vals) != 6:
        raise ValueError(f"fill_wrench: torque must have 3 entries, got {len(vals) - 3}")
    f, m = wr.force, wr.torque
    f.x, f.y, f.z, m.x, m.y, m.z = vals
    if wr is not msg:
        _fill_header(msg, stamp_ns, frame_id)
    return msg


# --------------------------------------------------------------------------------------------------- vector3

def vector3_to_numpy(msg) -> np.ndarray:
    """Vector3Stamped or Vector3 -> array, shape (3,)."""
    v = getattr(msg, "vector", msg)
    return np.array((v.x, v.y, v.z))


def fill_vector3(msg, vec, stamp_ns: int | None = None, frame_id: str | None = None):
    """Fill a Vector3Stamped (or Vector3) in place from ``vec`` (3,)."""
    v = msg.vector if hasattr(msg, "header") else msg
    v.x, v.y, v.z = map(float, vec)
    if v is not msg:
        _fill_header(msg, stamp_ns, frame_id)
    return msg


# --------------------------------------------------------------------------------------------------- joints

def joint_state_to_numpy(msg):
    """JointState -> (names, position, velocity, effort).

    Returns
    -------
    names : list of str
    position, velocity, effort : array, shape (n,)
        rad (or m), rad/s, N m; an empty field gives an empty array.
    """
    return (list(msg.name), np.asarray(msg.position, dtype=float), np.asarray(msg.velocity, dtype=float),
            np.asarray(msg.effort, dtype=float))


def fill_joint_state(msg, position, velocity=None, effort=None, names=None, stamp_ns: int | None = None):
    """Fill a JointState in place; fields given as None are left unchanged (``names`` too)."""
    if names is not None:
        msg.name = list(names)
    if position is not None:
        msg.position = [float(v) for v in position]
    if velocity is not None:
        msg.velocity = [float(v) for v in velocity]
    if effort is not None:
        msg.effort = [float(v) for v in effort]
    if stamp_ns is not None:
        fill_stamp_ns(msg.header.stamp, stamp_ns)
    return msg


# --------------------------------------------------------------------------------------------------- int32

def int32_value(msg) -> int:
    """std_msgs/Int32 -> int."""
    return int(msg.data)


def fill_int32(msg, value: int):
    """Fill a std_msgs/Int32 in place."""
    msg.data = int(value)
    return msg


# --------------------------------------------------------------------------------------------------- checks

def is_finite_wrench(msg) -> bool:
    """True when every force and torque component of a WrenchStamped / Wrench is finite."""
    wr = getattr(msg, "wrench", msg)
    f, m = wr.force, wr.torque
    isf = math.isfinite
    return isf(f.x) and isf(f.y) and isf(f.z) and isf(m.x) and isf(m.y) and isf(m.z)


def is_finite_pose(msg) -> bool:
    """True when every position and quaternion component of a PoseStamped / Pose is finite."""
    pose = getattr(msg, "pose", msg)
    p, q = pose.position, pose.orientation
    isf = math.isfinite
    return isf(p.x) and isf(p.y) and isf(p.z) and isf(q.x) and isf(q.y) and isf(q.z) and isf(q.w)


def is_finite_vector3(msg) -> bool:
    """True when a Vector3Stamped / Vector3 is finite."""
    v = getattr(msg, "vector", msg)
    return math.isfinite(v.x) and math.isfinite(v.y) and math.isfinite(v.z)


def frame_of(msg) -> str:
    """The header's frame_id."""
    return msg.header.frame_id


def has_frame(msg, frame: str = WORLD_FRAME) -> bool:
    """True when the header's frame_id is ``frame`` (a leading '/' is ignored, as tf2 does)."""
    return msg.header.frame_id.lstrip("/") == frame.lstrip("/")


def check_frame(msg, frame: str = WORLD_FRAME, what: str = "message") -> None:
    """Raise FrameError (a ValueError) unless the header's frame_id is ``frame``."""
    if not has_frame(msg, frame):
        raise FrameError(f"{what}: frame {msg.header.frame_id!r}, expected {frame!r}")
