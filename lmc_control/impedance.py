"""Cartesian impedance control (METHODS §1, eq. 2.3) and the small rotation helpers it needs.

    F = K_f (x_d - x) - D_f v + F_f
    T = K_o e_R      - D_o w + T_f,     e_R = rotation vector of R_d R^T

Everything is in the world frame, at the TCP. Quaternions are (x, y, z, w) -- the ROS and PyBullet order.
``K`` and ``D`` are full symmetric positive semi-definite 3x3 matrices; a zero eigenvalue is a free
(gravity-compensated) axis. Damping is subtracted: it always opposes the measured motion (the thesis prints
``+D v``; that would pump energy in).

Pure numpy, no state. A wrench is an array of shape (6,): force (N) then torque (N m).
"""
from __future__ import annotations

import numpy as np

_EPS = 1e-12


# --------------------------------------------------------------------------------------------- rotations
def quat_normalize(quat_xyzw):
    """Unit quaternion, (x, y, z, w); raises ValueError on a zero or non-finite quaternion."""
    q = np.asarray(quat_xyzw, dtype=float)
    n = np.linalg.norm(q)
    if not np.isfinite(n) or n < 1e-9:
        raise ValueError(f"quaternion must be finite and non-zero, got {q.tolist()}")
    return q / n


def quat_multiply(q1_xyzw, q2_xyzw):
    """Hamilton product ``q1 * q2`` (apply q2, then q1), both (x, y, z, w).

    Returns
    -------
    q : array, shape (4,)
    """
    x1, y1, z1, w1 = q1_xyzw
    x2, y2, z2, w2 = q2_xyzw
    return np.array([w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                     w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
                     w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2])


def quat_conjugate(quat_xyzw):
    """Inverse of a unit quaternion (x, y, z, w)."""
    q = np.asarray(quat_xyzw, dtype=float)
    return np.array([-q[0], -q[1], -q[2], q[3]])


def quat_from_rotvec(rotvec):
    """Unit quaternion (x, y, z, w) of the rotation vector ``rotvec`` (axis * angle, rad)."""
    rv = np.asarray(rotvec, dtype=float)
    angle = np.linalg.norm(rv)
    if angle < 1e-9:
        # second-order Taylor expansion keeps it accurate and finite near zero
        q = np.array([0.5 * rv[0], 0.5 * rv[1], 0.5 * rv[2], 1.0 - angle * angle / 8.0])
        return q / np.linalg.norm(q)
    s = np.sin(0.5 * angle) / angle
    return np.array([rv[0] * s, rv[1] * s, rv[2] * s, np.cos(0.5 * angle)])


def quat_to_rotvec(quat_xyzw):
    """Rotation vector (axis * angle, rad, angle in [0, pi]) of a quaternion (x, y, z, w).

    ``q`` and ``-q`` give the same answer (the shorter way round).
    """
    q = quat_normalize(quat_xyzw)
    if q[3] < 0.0:
        q = -q
    v = q[:3]
    s = np.linalg.norm(v)
    if s < 1e-9:
        return 2.0 * v  # small-angle limit of 2 atan2(s, w) v / s with w ~ 1
    return (2.0 * np.arctan2(s, q[3]) / s) * v


def quat_to_matrix(quat_xyzw):
    """Rotation matrix ``R_world_tcp`` (maps tcp to world coordinates) of a quaternion (x, y, z, w).

    Returns
    -------
    R : array, shape (3, 3)
    """
    x, y, z, w = quat_normalize(quat_xyzw)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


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


# ------------------------------------------------------------------------------------------------ gains
def check_gain(matrix, name="gain"):
    """A 3x3 symmetric PSD gain as a float array; ValueError naming ``name`` otherwise.

    Parameters
    ----------
    matrix : array_like, shape (3, 3) or (3,) or scalar
        A vector is taken as the diagonal, a scalar as an isotropic gain.
    """
    m = np.asarray(matrix, dtype=float)
    if m.ndim == 0:
        m = m * np.eye(3)
    elif m.shape == (3,):
        m = np.diag(m)
    if m.shape != (3, 3):
        raise ValueError(f"{name}: expected a 3x3 symmetric PSD matrix, got shape {m.shape}")
    if not np.all(np.isfinite(m)):
        raise ValueError(f"{name}: expected finite numbers")
    scale = max(1.0, float(np.abs(m).max()))
    if not np.allclose(m, m.T, atol=1e-9 * scale):
        raise ValueError(f"{name}: expected a symmetric matrix")
    if np.linalg.eigvalsh(m).min() < -1e-9 * scale:
        raise ValueError(f"{name}: expected a positive semi-definite matrix")
    return 0.5 * (m + m.T)


def nullspace_projector(axes):
    """Orthogonal projector onto the span of ``axes``.

    Parameters
    ----------
    axes : array_like, shape (k, 3), k in 0..3
        Direction vectors (need not be unit or orthogonal).

    Returns
    -------
    P : array, shape (3, 3)
        ``P @ v`` is the part of ``v`` along the axes; zeros when ``k == 0``.
    """
    a = np.asarray(axes, dtype=float).reshape(-1, 3)
    if len(a) == 0:
        return np.zeros((3, 3))
    u, s, _ = np.linalg.svd(a.T, full_matrices=False)
    u = u[:, s > 1e-9 * max(1.0, s.max())]
    return u @ u.T


# ------------------------------------------------------------------------------------------- the law
def impedance_force(position_world, linear_velocity_world, position_d_world, stiffness_f, damping_f,
                    force_ff=None):
    """Translational part of eq. 2.3: ``F = K_f (x_d - x) - D_f v + F_f``.

    Parameters
    ----------
    position_world, position_d_world : array, shape (3,)
        TCP and equilibrium position, world frame, m.
    linear_velocity_world : array, shape (3,)
        TCP velocity, world frame, m/s.
    stiffness_f : array, shape (3, 3)
        Symmetric PSD, N/m.
    damping_f : array, shape (3, 3)
        Symmetric PSD, N s/m.
    force_ff : array, shape (3,), optional
        Feed-forward force, world frame, N.

    Returns
    -------
    force_world : array, shape (3,)
        Force to apply at the TCP, N.
    """
    f = stiffness_f @ (np.asarray(position_d_world, float) - np.asarray(position_world, float))
    f = f - damping_f @ np.asarray(linear_velocity_world, float)
    if force_ff is not None:
        f = f + np.asarray(force_ff, float)
    return f


def impedance_torque(quat_xyzw, angular_velocity_world, quat_d_xyzw, stiffness_o, damping_o, torque_ff=None):
    """Rotational part of eq. 2.3: ``T = K_o e_R - D_o w + T_f``, ``e_R`` from :func:`orientation_error`.

    Parameters
    ----------
    quat_xyzw, quat_d_xyzw : array, shape (4,)
        TCP and equilibrium orientation, world frame, (x, y, z, w).
    angular_velocity_world : array, shape (3,)
        rad/s, world frame.
    stiffness_o : array, shape (3, 3)
        Symmetric PSD, N m/rad.
    damping_o : array, shape (3, 3)
        Symmetric PSD, N m s/rad.
    torque_ff : array, shape (3,), optional
        Feed-forward torque, world frame, N m.

    Returns
    -------
    torque_world : array, shape (3,)
        Torque to apply about the TCP, N m.
    """
    t = stiffness_o @ orientation_error(quat_d_xyzw, quat_xyzw)
    t = t - damping_o @ np.asarray(angular_velocity_world, float)
    if torque_ff is not None:
        t = t + np.asarray(torque_ff, float)
    return t


def impedance_wrench(position_world, quat_xyzw, linear_velocity_world, angular_velocity_world,
                     position_d_world, quat_d_xyzw, stiffness_f, damping_f, stiffness_o, damping_o,
                     force_ff=None, torque_ff=None):
    """Eq. 2.3, both parts: see :func:`impedance_force` and :func:`impedance_torque` for the arguments.

    Returns
    -------
    wrench_world : array, shape (6,)
        Force (N) then torque (N m), world frame, at the TCP.
    """
    w = np.empty(6)
    w[:3] = impedance_force(position_world, linear_velocity_world, position_d_world, stiffness_f, damping_f,
                            force_ff)
    w[3:] = impedance_torque(quat_xyzw, angular_velocity_world, quat_d_xyzw, stiffness_o, damping_o, torque_ff)
    return w


def saturate(vector, limit):
    """Scale ``vector`` down to norm ``limit`` if it is longer (direction kept); ``limit`` None = no limit.

    Returns
    -------
    vector : array
    saturated : bool
    """
    v = np.asarray(vector, dtype=float)
    if limit is None:
        return v, False
    n = np.linalg.norm(v)
    if n > limit:
        return v * (limit / n), True
    return v, False
