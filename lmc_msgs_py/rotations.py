"""Rotations: the one place where quaternions, rotation matrices and rotation vectors are converted.

Conventions (pytransform3d's habit of naming frames and orders):

- Quaternions are ``quat_xyzw``: (x, y, z, w), the ROS and PyBullet order (scipy's too).
- ``R_a_b`` maps b coordinates to a coordinates; :func:`quat_to_matrix` of a TCP orientation gives
  ``R_world_tcp``.
- The Hamilton product ``quat_multiply(p, q)`` applies q first, then p.
- Rotation vectors are axis * angle (rad).

Two flavours of the same arithmetic:

- the numpy functions (``quat_*``, :func:`tool_yaw`, ...) take arrays of shape (4,) or (n, 4) where it says
  so and return arrays;
- the ``*_tuple`` functions take and return plain tuples of floats. They exist for the simulator's 1 kHz
  inner loop, where numpy's per-call overhead on 3- and 4-vectors costs more than the arithmetic.

Both do the operations in the same order, so they agree to the last bit.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = [
    "continuous_quaternions", "cross", "cross_tuple", "matrix_to_quat", "orientation_error",
    "quat_conjugate", "quat_from_axes_tuple", "quat_from_axis_angle", "quat_from_rotvec", "quat_multiply",
    "quat_multiply_tuple", "quat_normalize", "quat_to_matrix", "quat_to_matrix_tuple", "quat_to_rotvec",
    "rotate_world", "tool_yaw", "yaw_of", "yaw_quat",
]

#: a quaternion norm below this is taken as zero (no rotation can be read from it)
_MIN_NORM = 1e-9


# ----------------------------------------------------------------------------------------- tuple flavour
def quat_multiply_tuple(a, b):
    """Hamilton product ``a * b`` of two (x, y, z, w) quaternions as a tuple of floats."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


def quat_to_matrix_tuple(q):
    """Rotation matrix (rows as tuples) of a unit quaternion (x, y, z, w); the quaternion is not normalised."""
    x, y, z, w = q
    return ((1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
            (2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
            (2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)))


def cross_tuple(a, b):
    """Cross product of two 3-vectors as a tuple of floats."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def quat_from_axes_tuple(x, y, z):
    """Quaternion (x, y, z, w) of the rotation whose columns are the unit vectors x, y, z (right-handed).

    Shepperd's method: the largest of the four candidates is divided by, so no branch loses precision.
    """
    m00, m10, m20 = x
    m01, m11, m21 = y
    m02, m12, m22 = z
    tr = m00 + m11 + m22
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        return ((m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, 0.25 * s)
    if m00 > m11 and m00 > m22:
        s = math.sqrt(1.0 + m00 - m11 - m22) * 2
        return (0.25 * s, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s)
    if m11 > m22:
        s = math.sqrt(1.0 + m11 - m00 - m22) * 2
        return ((m01 + m10) / s, 0.25 * s, (m12 + m21) / s, (m02 - m20) / s)
    s = math.sqrt(1.0 + m22 - m00 - m11) * 2
    return ((m02 + m20) / s, (m12 + m21) / s, 0.25 * s, (m10 - m01) / s)


def quat_from_axis_angle(axis, angle):
    """Quaternion (x, y, z, w) tuple of a turn by ``angle`` (rad) about ``axis`` (any non-zero length)."""
    s = math.sin(angle / 2)
    n = math.sqrt(axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2])
    return (axis[0] / n * s, axis[1] / n * s, axis[2] / n * s, math.cos(angle / 2))


# ----------------------------------------------------------------------------------------- numpy flavour
def cross(a, b):
    """Cross product of two 3-vectors, shape (3,) (``np.cross`` costs ~15 us on arrays this small)."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return np.array((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0))


def quat_normalize(quat_xyzw):
    """Unit quaternion (x, y, z, w), shape (4,); ValueError on a zero or non-finite quaternion."""
    q = np.asarray(quat_xyzw, dtype=float)
    n = np.linalg.norm(q)
    if not np.isfinite(n) or n < _MIN_NORM:
        raise ValueError(f"quaternion must be finite and non-zero, got {q.tolist()}")
    return q / n


def quat_multiply(p_xyzw, q_xyzw):
    """Hamilton product ``p * q`` (apply q, then p).

    Parameters
    ----------
    p_xyzw, q_xyzw : array, shape (4,) or (n, 4)
        Quaternions (x, y, z, w); shapes broadcast.

    Returns
    -------
    pq_xyzw : array, shape (4,) or (n, 4)
    """
    p = np.asarray(p_xyzw, dtype=float)
    q = np.asarray(q_xyzw, dtype=float)
    if p.ndim == 1 and q.ndim == 1:
        return np.array(quat_multiply_tuple(p, q))
    px, py, pz, pw = np.moveaxis(p, -1, 0)
    qx, qy, qz, qw = np.moveaxis(q, -1, 0)
    return np.stack([pw * qx + px * qw + py * qz - pz * qy,
                     pw * qy - px * qz + py * qw + pz * qx,
                     pw * qz + px * qy - py * qx + pz * qw,
                     pw * qw - px * qx - py * qy - pz * qz], axis=-1)


def quat_conjugate(quat_xyzw):
    """Conjugate (the inverse of a unit quaternion), shape (4,) or (n, 4)."""
    q = np.array(quat_xyzw, dtype=float)
    q[..., :3] *= -1.0
    return q


def quat_from_rotvec(rotvec):
    """Unit quaternion (x, y, z, w), shape (4,), of the rotation vector ``rotvec`` (axis * angle, rad)."""
    rv = np.asarray(rotvec, dtype=float)
    angle = np.linalg.norm(rv)
    if angle < _MIN_NORM:
        # second-order Taylor expansion keeps it accurate and finite near zero
        q = np.array([0.5 * rv[0], 0.5 * rv[1], 0.5 * rv[2], 1.0 - angle * angle / 8.0])
        return q / np.linalg.norm(q)
    s = np.sin(0.5 * angle) / angle
    return np.array([rv[0] * s, rv[1] * s, rv[2] * s, np.cos(0.5 * angle)])


def quat_to_rotvec(quat_xyzw):
    """Rotation vector (axis * angle, rad, angle in [0, pi]), shape (3,), of a quaternion (x, y, z, w).

    ``q`` and ``-q`` give the same answer (the shorter way round); the quaternion need not be unit.
    """
    q = quat_normalize(quat_xyzw)
    if q[3] < 0.0:
        q = -q
    v = q[:3]
    s = np.linalg.norm(v)
    if s < _MIN_NORM:
        return 2.0 * v  # small-angle limit of 2 atan2(s, w) v / s with w ~ 1
    return (2.0 * np.arctan2(s, q[3]) / s) * v


def quat_to_matrix(quat_xyzw):
    """Rotation matrix ``R_world_tcp`` of a quaternion (x, y, z, w); normalised first.

    Returns
    -------
    R : array, shape (3, 3)
    """
    return np.array(quat_to_matrix_tuple(quat_normalize(quat_xyzw)))


def matrix_to_quat(R):
    """Unit quaternion (x, y, z, w), shape (4,), of a rotation matrix, shape (3, 3), with w >= 0."""
    R = np.asarray(R, dtype=float)
    q = np.array(quat_from_axes_tuple(R[:, 0], R[:, 1], R[:, 2]))
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def orientation_error(quat_d_xyzw, quat_xyzw):
    """Orientation error ``e_R``: the rotation vector of ``R_d R^T``, world frame, rad.

    It is the world-frame rotation that takes the current orientation to the desired one, so
    ``K_o e_R`` turns the tool towards ``R_d``.

    Parameters
    ----------
    quat_d_xyzw : array, shape (4,)
        Desired (equilibrium) orientation, world frame.
    quat_xyzw : array, shape (4,)
        Current TCP orientation, world frame.

    Returns
    -------
    e_R : array, shape (3,)
    """
    return quat_to_rotvec(quat_multiply(quat_d_xyzw, quat_conjugate(quat_xyzw)))


def rotate_world(quat_xyzw, rotvec_world):
    """Orientation after turning ``quat_xyzw`` by ``rotvec_world`` about world axes (the ``⊕`` of eq. 4.3)."""
    return quat_normalize(quat_multiply(quat_from_rotvec(rotvec_world), quat_xyzw))


def continuous_quaternions(quat_xyzw):
    """Flip signs so that consecutive quaternions lie in one hemisphere (q and -q are one rotation).

    Parameters
    ----------
    quat_xyzw : array, shape (n, 4)

    Returns
    -------
    array, shape (n, 4)
        Unit quaternions with ``q[i] . q[i-1] >= 0``.
    """
    q = np.asarray(quat_xyzw, dtype=float)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    dots = np.einsum("ij,ij->i", q[1:], q[:-1])
    sign = np.concatenate([[1.0], np.cumprod(np.where(dots < 0, -1.0, 1.0))])
    return q * sign[:, None]


def yaw_of(quat_xyzw):
    """Yaw (rad, in (-pi, pi]) of the frame's +x axis about world z: atan2 of its world y and x components.

    Parameters
    ----------
    quat_xyzw : array, shape (4,) or (n, 4)

    Returns
    -------
    yaw : float or array, shape (n,)
    """
    q = np.asarray(quat_xyzw, dtype=float)
    if q.ndim == 1:
        x, y, z, w = (float(v) for v in q)
        return math.atan2(2 * (x * y + z * w), 1 - 2 * (y * y + z * z))
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.arctan2(2 * (x * y + z * w), 1 - 2 * (y * y + z * z))


def tool_yaw(quat_xyzw):
    """Yaw of the tool about world z along a trajectory, unwrapped.

    Parameters
    ----------
    quat_xyzw : array, shape (n, 4)
        Tool orientation in the world frame.

    Returns
    -------
    yaw : array, shape (n,)
        Angle of the tool's x axis projected on the world x-y plane, rad, unwrapped along the samples.
        Well defined for a tool pointing down (or up), the search posture.
    """
    q = np.atleast_2d(np.asarray(quat_xyzw, dtype=float))
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    return np.unwrap(np.atleast_1d(yaw_of(q)))


def yaw_quat(yaw):
    """Quaternion (x, y, z, w) of a turn by ``yaw`` (rad) about world z; shape (4,), or (n, 4) for an array."""
    yaw = np.asarray(yaw, dtype=float)
    h = 0.5 * yaw
    zero = np.zeros_like(h)
    return np.stack([zero, zero, np.sin(h), np.cos(h)], axis=-1)
