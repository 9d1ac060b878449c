"""Frames: expressing wrenches and twists in another frame, and the names that tie a frame to its pose.

A *wrench in frame A* is a force (N) and the torque (N m) about A's origin, both in A's axes; a *twist in
frame A* is the linear velocity (m/s) of the point at A's origin and the angular velocity (rad/s), both in
A's axes. That is what a ``geometry_msgs/*Stamped`` with ``header.frame_id = A`` means (the convention tf2's
transforms of these messages follow). Given the pose of A in B (``R_b_a``, ``p_b_a``: A's axes and origin
in B coordinates) the same quantity in frame B is

* wrench: ``f_b = R f_a``, ``tau_b = R tau_a + p x (R f_a)``;
* twist:  ``w_b = R w_a``, ``v_b = R v_a + p x (R w_a)``.

Our robot topics use one more frame: **world axes about the TCP** (``frame_id: world`` on ``ft_wrench``
and ``tcp_twist``, torque and velocity taken at the TCP): what :class:`~lmc_msgs_py.demo.Demo` holds and the
controllers use. :func:`wrench_to_tcp_world` takes a wrench in any frame whose world pose is known into it.

Poses of frames travel as ``geometry_msgs/PoseStamped`` in ``world`` on a topic named after the frame:
the pose of frame ``F`` is on ``/F_pose`` (:func:`pose_topic_of`), so ``robot1/ft_sensor`` is on
``/robot1/ft_sensor_pose`` and the TCP frame ``robot1/tcp`` on ``/robot1/tcp_pose``. A bag that holds a
wrench in ``F`` and the topic ``/F_pose`` carries all it needs to be read in the world.

Rotations come from :mod:`lmc_msgs_py.rotations`. Nothing here imports rclpy.
"""
from __future__ import annotations

import math

import numpy as np

from . import names
from .rotations import cross_tuple, quat_multiply_tuple, quat_to_matrix, quat_to_matrix_tuple

__all__ = [
    "CENTRES", "FT_SENSOR", "FramePoses", "centre_offset", "command_at_tcp", "state_at_centre", "frame_of_pose_topic", "interpolate_poses", "is_world", "pose_topic_of",
    "robot_frame", "sensor_pose", "sensor_pose_tuple", "tcp_world_to_frame", "tcp_world_to_frame_tuple",
    "twist_in_frame", "wrench_in_frame", "wrench_to_tcp_world",
]

FT_SENSOR = "ft_sensor"
"""Name of a robot's F/T sensor frame (prefixed by the robot namespace: ``robot1/ft_sensor``)."""

_POSE_SUFFIX = "_pose"

CENTRES = ("tooltip", "wrist")
"""Named centres of compliance: the TCP itself, or the wrist (the flange side of the F/T sensor)."""


# ----------------------------------------------------------------------------------------------- names

def robot_frame(prefix: str, frame: str) -> str:
    """Frame name of a robot's ``frame`` under its namespace ``prefix`` ("" or ``"robot1/"``)."""
    return prefix.strip("/") + "/" + frame if prefix.strip("/") else frame


def is_world(frame_id: str) -> bool:
    """True for the world frame (a leading '/' is ignored, as tf2 does)."""
    return frame_id.lstrip("/") == names.WORLD_FRAME


def pose_topic_of(frame_id: str) -> str:
    """Absolute name of the topic that carries the world pose of ``frame_id``: ``/<frame>_pose``."""
    return "/" + frame_id.strip("/") + _POSE_SUFFIX


def frame_of_pose_topic(topic: str) -> str | None:
    """The frame whose pose an absolute topic name carries (inverse of :func:`pose_topic_of`), or None when
    the name does not end in ``_pose``."""
    t = topic.strip("/")
    if not t.endswith(_POSE_SUFFIX) or len(t) == len(_POSE_SUFFIX):
        return None
    return t[:-len(_POSE_SUFFIX)]


# ----------------------------------------------------------------------------------------------- math

def wrench_in_frame(wrench_a, R_b_a, p_b_a):
    """A wrench given in frame A expressed in frame B.

    Parameters
    ----------
    wrench_a : array, shape (6,) or (n, 6)
        Force (N) then torque about A's origin (N m), A's axes.
    R_b_a : array, shape (3, 3) or (n, 3, 3)
        Rotation mapping A coordinates to B coordinates.
    p_b_a : array, shape (3,) or (n, 3)
        A's origin in B coordinates, m.

    Returns
    -------
    wrench_b : array, shape of ``wrench_a``
        Force, and torque about B's origin, B's axes: ``(R f, R tau + p x R f)``.
    """
    w = np.asarray(wrench_a, dtype=float)
    R = np.asarray(R_b_a, dtype=float)
    p = np.asarray(p_b_a, dtype=float)
    f = np.einsum("...ij,...j->...i", R, w[..., :3])
    tau = np.einsum("...ij,...j->...i", R, w[..., 3:]) + np.cross(np.broadcast_to(p, f.shape), f)
    return np.concatenate([f, tau], axis=-1)


def twist_in_frame(twist_a, R_b_a, p_b_a):
    """A twist given in frame A expressed in frame B.

    Parameters
    ----------
    twist_a : array, shape (6,) or (n, 6)
        Linear velocity of the point at A's origin (m/s) then angular velocity (rad/s), A's axes.
    R_b_a : array, shape (3, 3) or (n, 3, 3)
        Rotation mapping A coordinates to B coordinates.
    p_b_a : array, shape (3,) or (n, 3)
        A's origin in B coordinates, m.

    Returns
    -------
    twist_b : array, shape of ``twist_a``
        Velocity of the point at B's origin, and angular velocity, B's axes: ``(R v + p x R w, R w)``.
    """
    t = np.asarray(twist_a, dtype=float)
    R = np.asarray(R_b_a, dtype=float)
    p = np.asarray(p_b_a, dtype=float)
    w = np.einsum("...ij,...j->...i", R, t[..., 3:])
    v = np.einsum("...ij,...j->...i", R, t[..., :3]) + np.cross(np.broadcast_to(p, w.shape), w)
    return np.concatenate([v, w], axis=-1)


def centre_offset(value, wrist_offset=None):
    """The offset of a centre of compliance from the TCP, tool frame.

    Parameters
    ----------
    value : str or sequence of 3 floats
        ``"tooltip"`` (the TCP), ``"wrist"``, or the offset itself (m, tool frame).
    wrist_offset : array, shape (3,), optional
        TCP -> wrist (flange / F/T sensor origin), tool frame, m; needed for ``"wrist"``.

    Returns
    -------
    r_tool : array, shape (3,)
        TCP -> centre, tool frame, m.

    Raises
    ------
    ValueError
        ``value`` is none of the above, or ``"wrist"`` without a ``wrist_offset``.
    """
    if isinstance(value, str):
        if value == "tooltip":
            return np.zeros(3)
        if value == "wrist":
            if wrist_offset is None:
                raise ValueError("centre_of_compliance 'wrist': the wrist's offset from the TCP is not known; "
                                 "expected a wrist_offset (3 numbers, m, tool frame) or the F/T sensor's pose")
            r = np.asarray(wrist_offset, dtype=float)
            if r.shape != (3,) or not np.all(np.isfinite(r)):
                raise ValueError(f"wrist_offset: expected 3 finite numbers (m, tool frame), got {wrist_offset!r}")
            return r
    elif not isinstance(value, (bytes, dict)):
        try:
            r = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            r = None
        if r is not None and r.shape == (3,) and np.all(np.isfinite(r)):
            return r
    raise ValueError(f"centre_of_compliance: expected 'tooltip', 'wrist' or 3 numbers (m, tool frame), got "
                     f"{value!r:.80}")


def _rotate(quat_xyzw, r_tool):
    """``R(q) r`` for one quaternion (4,) or many (n, 4); returns shape (3,) or (n, 3)."""
    q = np.asarray(quat_xyzw, dtype=float)
    if q.ndim == 1:
        return quat_to_matrix(q) @ r_tool
    return np.einsum("nij,j->ni", np.stack([quat_to_matrix(qi) for qi in q]), r_tool)


def state_at_centre(position, quat_xyzw, linear_velocity, angular_velocity, force, torque, r_tool):
    """The TCP's state moved to a centre of compliance rigidly attached to the tool.

    Parameters
    ----------
    position : array, shape (3,) or (n, 3)
        TCP position, world, m.
    quat_xyzw : array, shape (4,) or (n, 4)
        TCP orientation (tool frame in world), (x, y, z, w).
    linear_velocity, angular_velocity : array, shape (3,) or (n, 3)
        TCP velocity (m/s) and angular velocity (rad/s), world axes.
    force, torque : array, shape (3,) or (n, 3)
        Wrench on the tool, world axes, torque about the TCP (N, N m).
    r_tool : array, shape (3,)
        TCP -> centre, tool frame, m (:func:`centre_offset`).

    Returns
    -------
    position, linear_velocity, torque : arrays, shapes of the inputs
        At the centre: ``c = p + R r``, ``v_c = v + w x (R r)``, ``tau_c = tau - (R r) x f``; the
        orientation, angular velocity and force do not change with the point and are not returned.
    """
    r = np.asarray(r_tool, dtype=float)
    if not np.any(r):
        return (np.asarray(position, float), np.asarray(linear_velocity, float), np.asarray(torque, float))
    d = _rotate(quat_xyzw, r)
    w = np.asarray(angular_velocity, dtype=float)
    f = np.asarray(force, dtype=float)
    return (np.asarray(position, float) + d, np.asarray(linear_velocity, float) + np.cross(w, d),
            np.asarray(torque, float) - np.cross(d, f))


def command_at_tcp(command, quat_xyzw, r_tool, kind="wrench"):
    """A command given at a centre of compliance re-expressed at the TCP (the point the robot takes it at).

    Parameters
    ----------
    command : array, shape (6,)
        ``kind="wrench"``: force (N) and torque about the centre (N m), world axes; ``kind="twist"``: the
        centre's velocity (m/s) and the angular velocity (rad/s), world axes.
    quat_xyzw : array, shape (4,)
        TCP orientation, (x, y, z, w).
    r_tool : array, shape (3,)
        TCP -> centre, tool frame, m.
    kind : {"wrench", "twist"}

    Returns
    -------
    command_tcp : array, shape (6,)
        Wrench: ``(f, tau_c + (R r) x f)``; twist: ``(v_c - w x (R r), w)``.
    """
    c = np.array(command, dtype=float)
    r = np.asarray(r_tool, dtype=float)
    if not np.any(r):
        return c
    d = _rotate(quat_xyzw, r)
    if kind == "wrench":
        c[3:] = c[3:] + np.cross(d, c[:3])
    elif kind == "twist":
        c[:3] = c[:3] - np.cross(c[3:], d)
    else:
        raise ValueError(f"kind: expected 'wrench' or 'twist', got {kind!r}")
    return c


def wrench_to_tcp_world(wrench_f, position_f, quat_f, position_tcp):
    """A wrench in frame F (whose world pose is known) in world axes about the TCP.

    Parameters
    ----------
    wrench_f : array, shape (6,) or (n, 6)
        Force (N), torque about F's origin (N m), F's axes.
    position_f : array, shape (3,) or (n, 3)
        F's origin, world frame, m.
    quat_f : array, shape (4,) or (n, 4)
        F's orientation in the world, (x, y, z, w).
    position_tcp : array, shape (3,) or (n, 3)
        TCP position, world frame, m.

    Returns
    -------
    wrench_tcp_world : array, shape of ``wrench_f``
        Force and torque about the TCP, world axes.
    """
    q = np.asarray(quat_f, dtype=float)
    R = quat_to_matrix(q) if q.ndim == 1 else np.stack([quat_to_matrix(qi) for qi in q])
    return wrench_in_frame(wrench_f, R, np.asarray(position_f, float) - np.asarray(position_tcp, float))


def sensor_pose_tuple(position_tcp, quat_tcp, offset_position, offset_quat):
    """World pose of a frame S rigidly attached to the TCP (plain floats, for the simulator's loop).

    Parameters
    ----------
    position_tcp : sequence of 3 float
        TCP position, world frame, m.
    quat_tcp : sequence of 4 float
        TCP orientation (x, y, z, w), unit.
    offset_position : sequence of 3 float
        S's origin in TCP coordinates, m.
    offset_quat : sequence of 4 float
        S's orientation relative to the TCP (x, y, z, w), unit.

    Returns
    -------
    position_s : tuple of 3 float
        World frame, m.
    quat_s : tuple of 4 float
        (x, y, z, w) = ``quat_tcp * offset_quat``, normalised.

    Notes
    -----
    ``quat_tcp`` is normalised first: a measured orientation is unit only to its sensor's precision (PyBullet's
    ~1e-7), and the readers of the result normalise what they read, so both sides rotate by the same matrix.
    """
    x, y, z, w = quat_tcp
    n = math.sqrt(x * x + y * y + z * z + w * w)
    q = (x / n, y / n, z / n, w / n)
    (r0, r1, r2) = quat_to_matrix_tuple(q)
    o0, o1, o2 = offset_position
    position = (position_tcp[0] + r0[0] * o0 + r0[1] * o1 + r0[2] * o2,
                position_tcp[1] + r1[0] * o0 + r1[1] * o1 + r1[2] * o2,
                position_tcp[2] + r2[0] * o0 + r2[1] * o1 + r2[2] * o2)
    x, y, z, w = quat_multiply_tuple(q, offset_quat)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    return position, (x / n, y / n, z / n, w / n)


def sensor_pose(position_tcp, quat_tcp, offset_position, offset_quat):
    """:func:`sensor_pose_tuple` on arrays of poses.

    Parameters
    ----------
    position_tcp : array, shape (n, 3)
    quat_tcp : array, shape (n, 4)
    offset_position : array, shape (3,)
    offset_quat : array, shape (4,)

    Returns
    -------
    position_s : array, shape (n, 3)
    quat_s : array, shape (n, 4)
    """
    rows = [sensor_pose_tuple(p, q, offset_position, offset_quat)
            for p, q in zip(np.asarray(position_tcp, float).tolist(), np.asarray(quat_tcp, float).tolist())]
    return (np.array([r[0] for r in rows]).reshape(-1, 3), np.array([r[1] for r in rows]).reshape(-1, 4))


def tcp_world_to_frame_tuple(force_world, torque_tcp_world, position_tcp, position_s, quat_s):
    """What a sensor in frame S reads of a wrench known in world axes about the TCP (plain floats).

    Parameters
    ----------
    force_world : sequence of 3 float
        N, world axes.
    torque_tcp_world : sequence of 3 float
        N m about the TCP, world axes.
    position_tcp, position_s : sequence of 3 float
        TCP and S origin, world frame, m.
    quat_s : sequence of 4 float
        S's orientation in the world (x, y, z, w), unit.

    Returns
    -------
    wrench_s : tuple of 6 float
        Force, torque about S's origin, S's axes: ``R_s_w f`` and ``R_s_w (tau + (p_tcp - p_s) x f)``.
    """
    R = quat_to_matrix_tuple(quat_s)  # R_w_s; its transpose maps world to S coordinates
    lever = (position_tcp[0] - position_s[0], position_tcp[1] - position_s[1], position_tcp[2] - position_s[2])
    m = cross_tuple(lever, force_world)
    tau = (torque_tcp_world[0] + m[0], torque_tcp_world[1] + m[1], torque_tcp_world[2] + m[2])
    f = force_world
    return (R[0][0] * f[0] + R[1][0] * f[1] + R[2][0] * f[2],
            R[0][1] * f[0] + R[1][1] * f[1] + R[2][1] * f[2],
            R[0][2] * f[0] + R[1][2] * f[1] + R[2][2] * f[2],
            R[0][0] * tau[0] + R[1][0] * tau[1] + R[2][0] * tau[2],
            R[0][1] * tau[0] + R[1][1] * tau[1] + R[2][1] * tau[2],
            R[0][2] * tau[0] + R[1][2] * tau[1] + R[2][2] * tau[2])


def tcp_world_to_frame(wrench_tcp_world, position_tcp, position_s, quat_s):
    """:func:`tcp_world_to_frame_tuple` on arrays: shapes (n, 6), (n, 3), (n, 3), (n, 4) -> (n, 6)."""
    w = np.asarray(wrench_tcp_world, float).tolist()
    return np.array([tcp_world_to_frame_tuple(wi[:3], wi[3:], pt, ps, qs) for wi, pt, ps, qs in
                     zip(w, np.asarray(position_tcp, float).tolist(), np.asarray(position_s, float).tolist(),
                         np.asarray(quat_s, float).tolist())]).reshape(-1, 6)


def interpolate_poses(t_src, poses, t):
    """Poses at times ``t``: position linear, orientation normalised linear (nlerp) between the neighbours;
    held constant outside ``t_src``. At a sample time the sample itself (normalised) comes out.

    Parameters
    ----------
    t_src : array, shape (m,)
        Increasing times of the known poses (any unit, the same as ``t``).
    poses : array, shape (m, 7)
        Position then quaternion (x, y, z, w).
    t : array, shape (n,)

    Returns
    -------
    array, shape (n, 7)
    """
    t_src = np.asarray(t_src, dtype=float)
    poses = np.asarray(poses, dtype=float)
    t = np.asarray(t, dtype=float)
    q = poses[:, 3:].copy()
    # one hemisphere for neighbours, so the blend takes the short way round
    for i in range(1, len(q)):
        if np.dot(q[i], q[i - 1]) < 0:
            q[i:] *= -1.0
    hi = np.clip(np.searchsorted(t_src, t, side="left"), 0, len(t_src) - 1)
    lo = np.clip(hi - 1, 0, len(t_src) - 1)
    span = t_src[hi] - t_src[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        a = np.where(span > 0, (t - t_src[lo]) / np.where(span > 0, span, 1.0), 1.0)
    a = np.clip(a, 0.0, 1.0)[:, None]
    pos = (1 - a) * poses[lo, :3] + a * poses[hi, :3]
    quat = (1 - a) * q[lo] + a * q[hi]
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    return np.hstack([pos, quat])


# ----------------------------------------------------------------------------------------------- store

class FramePoses:
    """The latest world poses of named frames, kept for a short while, for live consumers.

    Parameters
    ----------
    keep : int
        Poses kept per frame (looked up by stamp; the newest when no stamp matches).
    """

    def __init__(self, keep=8):
        self.keep = int(keep)
        self._poses = {}  # frame -> list of (stamp, position (3,), quat (4,)), oldest first

    def update(self, frame_id, stamp, position, quat_xyzw):
        """Store the world pose of ``frame_id`` stamped ``stamp`` (s)."""
        rows = self._poses.setdefault(frame_id.lstrip("/"), [])
        rows.append((float(stamp), np.asarray(position, float), np.asarray(quat_xyzw, float)))
        if len(rows) > self.keep:
            del rows[0]

    def knows(self, frame_id) -> bool:
        """True when a pose of ``frame_id`` was stored (the world frame is always known)."""
        return is_world(frame_id) or frame_id.lstrip("/") in self._poses

    def has_stamp(self, frame_id, stamp) -> bool:
        """True when a pose of ``frame_id`` stamped exactly ``stamp`` is kept (the world: always)."""
        if is_world(frame_id):
            return True
        return any(s == float(stamp) for s, _, _ in self._poses.get(frame_id.lstrip("/"), ()))

    def pose(self, frame_id, stamp=None):
        """(position (3,), quat (4,)) of ``frame_id``: the one stamped ``stamp`` if kept, else the newest;
        None for a frame never heard of."""
        rows = self._poses.get(frame_id.lstrip("/"))
        if not rows:
            return None
        if stamp is not None:
            for s, p, q in reversed(rows):
                if s == float(stamp):
                    return p, q
        return rows[-1][1], rows[-1][2]

    def clear(self):
        self._poses.clear()
