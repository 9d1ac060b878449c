"""Velocity-based impedance (METHODS §1, eq. 2.4): the impedance law as a twist for a velocity-controlled robot.

    v_r = v_d + Λ_x (x_d - x) + Λ_f (F_d - f_c),   Λ_f = D_f^-1,  Λ_x = D_f^-1 K_f          (eq. 2.4)
    w_r = w_d + D_o^-1 K_o e_R  + D_o^-1 (T_d - t_c)                                         (its rotation part)

``f_c`` in eq. 2.4 is the contact force the robot exerts on the environment. This project's F/T convention is
the opposite one (``F_m``: the environment's force on the tool, world frame, at the TCP), so ``f_c = -F_m``.
With the impedance wrench the controllers already compute, ``F_imp = K_f (x_d - x) + D_f (v_d - v) + F_f``
(eq. 2.3; the LMC's equilibrium is damped against zero velocity, ``v_d = 0``, and ``F_f`` is the feed-forward
force ``F_d``), eq. 2.4 is

    v_r = v + D_f^-1 (F_imp + F_m),      w_r = w + D_o^-1 (T_imp + T_m)

which is what :func:`velocity_reference` computes: the same policy (stiffness, damping, desired direction,
leash, limits) gives, with an inner loop that tracks ``v_r``, the equilibrium the wrench interface gives
(``K_f (x_d - x) + F_f + F_m = 0`` at rest). The measured velocity cancels exactly as long as the wrench was
not saturated; a saturated wrench changes the reference by at most ``D^-1 force_limit`` per control tick.

``D`` must be positive definite (its inverse is the admittance); :func:`check_damping` refuses anything else
and names the field. Pure numpy, no state.
"""
from __future__ import annotations

import numpy as np

__all__ = ["INTERFACES", "check_damping", "check_interface", "controller_damping", "velocity_reference",
           "velocity_reference_eq24"]

INTERFACES = ("wrench", "velocity")
"""What a controller sends the robot: a wrench at the TCP (eq. 2.5, FRI) or a twist at the TCP (eq. 2.4)."""


def check_interface(value, where="command_interface"):
    """``value`` if it is one of :data:`INTERFACES`, else ValueError naming ``where``."""
    if value not in INTERFACES:
        raise ValueError(f"{where}: expected one of {', '.join(INTERFACES)}, got {value!r}")
    return value


def check_damping(matrix, name="damping"):
    """A damping matrix that may be inverted: symmetric positive definite, as a float array.

    Parameters
    ----------
    matrix : array_like, shape (3, 3)
        N s/m (translation) or N m s/rad (rotation).
    name : str
        Named in the message, e.g. ``"phases[0].translation.damping"``.

    Returns
    -------
    damping : array, shape (3, 3)
        Symmetrised.

    Raises
    ------
    ValueError
        Not a finite 3x3 matrix, not symmetric, or an eigenvalue <= 1e-9 of its largest entry (the
        message gives the smallest eigenvalue).
    """
    m = np.asarray(matrix, dtype=float)
    if m.shape != (3, 3) or not np.all(np.isfinite(m)):
        raise ValueError(f"{name}: expected a finite 3x3 positive definite matrix, got shape {m.shape}")
    scale = float(np.abs(m).max())
    if not np.allclose(m, m.T, atol=1e-9 * max(scale, 1.0)):
        raise ValueError(f"{name}: expected a symmetric positive definite matrix (command_interface velocity "
                         f"divides by it)")
    m = 0.5 * (m + m.T)
    low = float(np.linalg.eigvalsh(m).min())
    if not low > 1e-9 * scale:
        raise ValueError(f"{name}: expected a positive definite matrix (command_interface velocity divides "
                         f"by it), smallest eigenvalue {low:.3g}")
    return m


def controller_damping(controller):
    """(D_f, D_o) of a phase controller: ``trans``/``rot`` gain dicts (LMC and the baselines) or ``D``/``D_o``
    (the search controller); shapes (3, 3), N s/m and N m s/rad. AttributeError for a controller with neither."""
    if hasattr(controller, "trans") and hasattr(controller, "rot"):
        return controller.trans["damping"], controller.rot["damping"]
    return controller.D, controller.D_o


def velocity_reference(wrench_world, linear_velocity_world, angular_velocity_world, force_world, torque_world,
                       damping_f, damping_o):
    """Eq. 2.4 from an impedance wrench: ``v_r = v + D_f^-1 (F_imp + F_m)``, ``w_r = w + D_o^-1 (T_imp + T_m)``.

    Parameters
    ----------
    wrench_world : array, shape (6,)
        The impedance controller's wrench (eq. 2.3, saturated as it commands it): force N, torque N m,
        world frame, at the TCP.
    linear_velocity_world, angular_velocity_world : array, shape (3,)
        Measured TCP twist, world frame, m/s and rad/s.
    force_world, torque_world : array, shape (3,)
        Measured F/T: the environment's force (N) and torque (N m) on the tool, world frame, at the TCP.
    damping_f, damping_o : array, shape (3, 3)
        Symmetric positive definite (:func:`check_damping`), N s/m and N m s/rad.

    Returns
    -------
    twist_world : array, shape (6,)
        Reference TCP velocity (m/s) then angular velocity (rad/s), world frame.
    """
    w = np.asarray(wrench_world, dtype=float)
    out = np.empty(6)
    out[:3] = np.asarray(linear_velocity_world, float) + np.linalg.solve(damping_f, w[:3] + force_world)
    out[3:] = np.asarray(angular_velocity_world, float) + np.linalg.solve(damping_o, w[3:] + torque_world)
    return out


def velocity_reference_eq24(position_world, position_d_world, velocity_d_world, stiffness_f, damping_f,
                            contact_force_world, force_d_world=None):
    """Eq. 2.4 as printed (translation): ``v_r = v_d + D^-1 K (x_d - x) + D^-1 (F_d - f_c)``.

    Parameters
    ----------
    position_world, position_d_world : array, shape (3,)
        TCP and equilibrium position, world frame, m.
    velocity_d_world : array, shape (3,)
        Desired velocity ``v_d``, m/s.
    stiffness_f, damping_f : array, shape (3, 3)
        N/m; N s/m, positive definite.
    contact_force_world : array, shape (3,)
        ``f_c``: the force the robot exerts on the environment, N (this project's ``-F_m``).
    force_d_world : array, shape (3,), optional
        Desired contact force ``F_d``, N (default 0).

    Returns
    -------
    velocity_r_world : array, shape (3,)
        m/s.
    """
    lam_f = np.linalg.inv(damping_f)
    lam_x = lam_f @ stiffness_f
    f_d = np.zeros(3) if force_d_world is None else np.asarray(force_d_world, float)
    return (np.asarray(velocity_d_world, float) + lam_x @ (np.asarray(position_d_world, float) - position_world)
            + lam_f @ (f_d - np.asarray(contact_force_world, float)))
