"""PI force control (METHODS §1, eq. 2.2) in the project's sign convention.

The F/T sensor reads ``F_m``, the force the *environment* applies to the tool (world frame, at the TCP). The
force the tool applies to the environment is then ``F_c = -F_m``, and the thesis' law
``F = K_p (F_d - F_c) + K_i ∫ (F_d - F_c) dt`` becomes, with the force error

    e = F_d - F_c = F_d + F_m,

``F = K_p e + K_i ∫ e dt - D v``: ``F_d`` is the force the tool should press on the environment with, and
the damping ``D`` (N s/m) makes the law usable in free space (there ``e = F_d`` and the tool moves at
``K_p |F_d| / D``).

The integral is held by :class:`PIForce` with two anti-windup rules: the integral term ``K_i ∫ e`` is clamped
to ``integral_limit`` (N), and while the commanded force is saturated the integral does not grow in the
direction that deepens the saturation (conditional integration). Pure numpy; a vector is shape (3,), N.
"""
from __future__ import annotations

import numpy as np

__all__ = ["PIForce", "clamp_norm", "force_error", "pi_force", "selection_matrix"]


def selection_matrix(directions):
    """The selection matrix ``W`` of eq. 2.6: the orthogonal projector onto the force-controlled directions.

    Parameters
    ----------
    directions : array_like, shape (k, 3) or (3,), k in 1..3
        Force-controlled directions, world frame (need not be unit or orthogonal).

    Returns
    -------
    W : array, shape (3, 3)
        Symmetric, idempotent; ``I - W`` selects the other directions.

    Raises
    ------
    ValueError
        No direction (all zero or none given): a force controller needs one.
    """
    a = np.asarray(directions, dtype=float).reshape(-1, 3)
    if len(a) == 0 or not np.all(np.isfinite(a)) or np.abs(a).max() == 0.0:
        raise ValueError("force controller: no force-controlled direction (W is empty); expected "
                         "force_gains.direction or a translation.desired_direction")
    u, s, _ = np.linalg.svd(a.T, full_matrices=False)
    u = u[:, s > 1e-9 * s.max()]
    return u @ u.T


def force_error(force_desired_world, force_measured_world):
    """Force error ``e = F_d - F_c`` with ``F_c = -F_m`` (the tool's force on the environment).

    Parameters
    ----------
    force_desired_world : array, shape (3,)
        Force the tool should apply to the environment, world frame, N.
    force_measured_world : array, shape (3,)
        Sensor reading, the environment's force on the tool, world frame, N.

    Returns
    -------
    error : array, shape (3,)
        N; zero when the tool presses with exactly ``F_d``.
    """
    return np.asarray(force_desired_world, float) + np.asarray(force_measured_world, float)


def pi_force(error, integral, kp, ki):
    """The PI term of eq. 2.2: ``K_p e + K_i ∫ e``.

    Parameters
    ----------
    error : array, shape (3,)
        Force error, N (:func:`force_error`).
    integral : array, shape (3,)
        ``∫ e dt``, N s.
    kp : float
        Proportional gain, N/N.
    ki : float
        Integral gain, 1/s.

    Returns
    -------
    force_world : array, shape (3,)
        Commanded force, N.
    """
    return kp * np.asarray(error, float) + ki * np.asarray(integral, float)


def clamp_norm(vector, limit):
    """``vector`` (shape (3,)) scaled down to norm ``limit`` if longer; returns (vector, clamped)."""
    v = np.asarray(vector, float)
    n = float(np.linalg.norm(v))
    if limit is not None and n > limit:
        return v * (limit / n), True
    return v, False


class PIForce:
    """The integral state of eq. 2.2 along the force-controlled directions, with anti-windup.

    Parameters
    ----------
    kp : float
        N/N, >= 0.
    ki : float
        1/s, >= 0.
    selection : array, shape (3, 3)
        ``W``: the error is projected onto it before it is used or integrated.
    integral_limit : float
        N, bound on ``|K_i ∫ e|`` (clamp anti-windup).

    Attributes
    ----------
    integral : array, shape (3,)
        ``∫ W e dt``, N s.
    """

    def __init__(self, kp, ki, selection, integral_limit):
        self.kp, self.ki = float(kp), float(ki)
        self.W = np.asarray(selection, float)
        self.integral_limit = float(integral_limit)
        self.integral = np.zeros(3)

    def reset(self):
        """Forget the integral."""
        self.integral = np.zeros(3)

    def update(self, error, dt, saturated=False):
        """Integrate ``error`` (shape (3,), N) over ``dt`` s and return ``W (K_p e + K_i ∫ e)`` (N).

        ``saturated``: the last commanded force was saturated; the integral then only shrinks.
        """
        e = self.W @ np.asarray(error, float)
        step = e * float(dt)
        if not saturated or float(step @ self.integral) < 0.0:
            self.integral = self.integral + step
        if self.ki > 0.0:
            term, clamped = clamp_norm(self.ki * self.integral, self.integral_limit)
            if clamped:
                self.integral = term / self.ki
        return pi_force(e, self.integral, self.kp, self.ki)
