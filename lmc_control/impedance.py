"""Cartesian impedance control (METHODS §1, eq. 2.3).

    F = K_f (x_d - x) - D_f v + F_f
    T = K_o e_R      - D_o w + T_f,     e_R = rotation vector of R_d R^T

Everything is in the world frame, at the TCP. Quaternions are (x, y, z, w) -- the ROS and PyBullet order.
``K`` and ``D`` are full symmetric positive semi-definite 3x3 matrices; a zero eigenvalue is a free
(gravity-compensated) axis. Damping is subtracted: it always opposes the measured motion (the thesis prints
``+D v``; that would pump energy in).

Pure numpy, no state. A wrench is an array of shape (6,): force (N) then torque (N m). The quaternion helpers
(``quat_*``, ``orientation_error``, ``rotate_world``) come from :mod:`lmc_msgs_py.rotations`, the one rotations
module, and are re-exported here for the importers that take them from this module.
"""
from __future__ import annotations

import numpy as np

from lmc_msgs_py.rotations import (orientation_error, quat_conjugate, quat_from_rotvec, quat_multiply,
                                  quat_normalize, quat_to_matrix, quat_to_rotvec, rotate_world)

__all__ = ["check_gain", "impedance_force", "impedance_torque", "impedance_wrench", "nullspace_projector",
           "orientation_error", "quat_conjugate", "quat_from_rotvec", "quat_multiply", "quat_normalize",
           "quat_to_matrix", "quat_to_rotvec", "rotate_world", "saturate"]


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
