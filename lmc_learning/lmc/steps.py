"""Steps 1, 2, 4 and 5 of the LMC flow as pure functions (step 3 is :mod:`lmc_learning.lmc.geometry`).

1. :func:`pitch` -- mean translational speed / mean rotational speed.
2. :func:`virtual_work`, :func:`three_dof_test` -- did the environment or the teacher move the tool?
4. :func:`mean_motion_directions`, :func:`compliant_axes_bic` -- uncentred PCA + BIC for the compliant axes.
5. :func:`stiffness_damping` -- symmetric PSD, zero on compliant axes, critically damped elsewhere.

All vectors are in the world frame, SI units.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lmc_learning.lmc.geometry import any_perpendicular, unit

__all__ = ["pitch", "virtual_work", "three_dof_test", "mean_motion_directions", "bic_parameter_count",
           "CompliantFit", "compliant_axes_bic", "fit_psi_along", "stiffness_damping"]


# --------------------------------------------------------------------------------------------- 1. pitch
def pitch(velocity, omega, moving_trans, moving_rot, dt):
    """Pitch of a demonstration: mean translational speed over mean rotational speed (condition 4).

    Both means are taken over the same samples (those that translate *or* rotate), i.e. the pitch is
    path length over rotation angle; this keeps it right when stop-and-go motion drops one part below its
    stationary threshold before the other.

    Parameters
    ----------
    velocity : array, shape (n, 3)
        TCP velocity, world frame, m/s.
    omega : array, shape (n, 3)
        TCP angular velocity, world frame, rad/s.
    moving_trans, moving_rot : array of bool, shape (n,)
        Samples in which the TCP translates / rotates.
    dt : array, shape (n,)
        Time each sample stands for, s.

    Returns
    -------
    pitch : float or None
        m/rad; None if either translation or rotation never moves.
    nu, lam : float
        Mean translational speed (m/s) over the translating samples and mean rotational speed (rad/s)
        over the rotating samples (0 where there are none).
    """
    dt = np.asarray(dt, dtype=float)
    sv, sw = np.linalg.norm(velocity, axis=1), np.linalg.norm(omega, axis=1)
    tt, tr = dt[moving_trans].sum(), dt[moving_rot].sum()
    nu = float((sv[moving_trans] * dt[moving_trans]).sum() / tt) if tt > 0 else 0.0
    lam = float((sw[moving_rot] * dt[moving_rot]).sum() / tr) if tr > 0 else 0.0
    if nu <= 0 or lam <= 0:
        return None, nu, lam
    either = moving_trans | moving_rot
    return float((sv[either] * dt[either]).sum() / (sw[either] * dt[either]).sum()), nu, lam


# -------------------------------------------------------------------------------------- 2. virtual work
def virtual_work(wrench_part, motion, dt):
    """Virtual work of the measured wrench on each interval (eq. 4.4).

    Parameters
    ----------
    wrench_part : array, shape (n, 3)
        Force (N) or torque (N m) the environment applies to the tool, world frame.
    motion : array, shape (n, 3)
        Smoothed velocity (m/s) or angular velocity (rad/s), world frame.
    dt : array, shape (n,)
        Interval lengths, s.

    Returns
    -------
    work : array, shape (n,)
        J (N m for translation, N m rad for rotation). Positive: the environment moved the tool.
    """
    return np.einsum("ij,ij->i", np.asarray(wrench_part, float), np.asarray(motion, float)) * np.asarray(dt, float)


def three_dof_test(work, min_work):
    """3-DoF compliance: did the environment do more work than the teacher, by at least ``min_work``?

    Parameters
    ----------
    work : array, shape (n,)
        Per-interval virtual work, J, from :func:`virtual_work` on *smoothed* motion.
    min_work : float
        J. The environment's surplus must exceed this, so that noise on nearly still or free-space samples
        (where both sums are tiny) never flags 3-DoF compliance.

    Returns
    -------
    three_dof : bool
    work_environment : float
        Sum of the positive work, J.
    work_teacher : float
        Magnitude of the sum of the negative work, J.
    """
    w = np.asarray(work, dtype=float)
    env = float(w[w > 0].sum())
    teacher = float(-w[w < 0].sum())
    return bool(env > teacher and env - teacher > min_work), env, teacher


# ----------------------------------------------------------------------------- 4. compliant axes
def mean_motion_directions(motion_dirs_per_demo):
    """``psi_a,j``: the mean actual direction of motion of each demonstration.

    Parameters
    ----------
    motion_dirs_per_demo : list of arrays, shape (n_j, 3)
        Unit motion directions of the moving samples of demonstration j (may be empty).

    Returns
    -------
    psi : array, shape (J, 3)
        Mean of the unit vectors (length <= 1; zero for a demonstration that did not move).
    """
    return np.array([np.mean(u, axis=0) if len(u) else np.zeros(3) for u in motion_dirs_per_demo]).reshape(-1, 3)


def bic_parameter_count(d, p):
    """Free parameters of a rank-``d`` model in ``p`` dimensions: ``k = d p - d (d - 1) / 2``.

    The ``d`` axes (``d p`` numbers, minus the ``d (d - 1) / 2`` orthogonality constraints; their unit
    norms are traded for one spread per axis).
    """
    return d * p - d * (d - 1) // 2


@dataclass
class CompliantFit:
    """Result of :func:`compliant_axes_bic`: ``axes`` (d, 3) world frame, ``bic`` {d: value},
    ``residual`` {d: sum of squared residuals}, ``n_axes`` = d chosen, ``margin`` = BIC gap to the runner-up."""

    axes: np.ndarray
    n_axes: int
    bic: dict
    residual: dict
    margin: float


def compliant_axes_bic(psi, desired_direction=None, sigma=0.1, max_axes=None):
    """Number and directions of the compliant axes by uncentred PCA + BIC (eqs. 4.5-4.7).

    With a desired direction ``d``, its component is removed from every ``psi_j`` first and the analysis
    runs in the plane orthogonal to it (``p = 2``, ``d <= 2``, axes orthogonal to ``d``: condition 3);
    without, in 3-D (``p = 3``, ``d <= 3``).

    ``BIC(d) = ln(J) k(d) - 2 ln L_d``, ``L_d = prod_j N(eps_d,j | 0, sigma^2 I)``,
    ``eps_d,j = (I - U_d) psi_j``, ``k(d)`` from :func:`bic_parameter_count`, J demonstrations.

    Parameters
    ----------
    psi : array, shape (J, 3)
        Mean motion directions per demonstration (see :func:`mean_motion_directions`), world frame.
    desired_direction : array, shape (3,) or None
        Unit, world frame.
    sigma : float
        Teacher noise as a direction residual (unit-vector units; 0.1 ~ 6 degrees). Too small turns a
        consistent drift into an extra axis; too large hides a real one. The default 0.1 is right on the
        valley, funnel and free-space cases together (docs/LEARNING.md).
    max_axes : int or None
        Upper bound on d (default ``p``).

    Returns
    -------
    CompliantFit
    """
    psi = np.asarray(psi, dtype=float).reshape(-1, 3)
    J = len(psi)
    if desired_direction is not None:
        dd = unit(desired_direction)
        e1 = any_perpendicular(dd[None])[0]
        B = np.vstack([e1, np.cross(dd, e1)])  # (2, 3) basis of the orthogonal plane
    else:
        B = np.eye(3)
    p = len(B)
    X = psi @ B.T  # (J, p)
    _, _, Vt = np.linalg.svd(X, full_matrices=True) if J else (None, None, np.eye(p))
    dmax = p if max_axes is None else min(p, max_axes)
    bic, res = {}, {}
    for d in range(dmax + 1):
        U = Vt[:d]
        eps = X - (X @ U.T) @ U
        ssq = float((eps ** 2).sum())
        neg2ll = ssq / sigma ** 2 + J * p * np.log(2 * np.pi * sigma ** 2)
        bic[d] = float(np.log(max(J, 1)) * bic_parameter_count(d, p) + neg2ll)
        res[d] = ssq
    order = sorted(bic, key=lambda k: (bic[k], k))
    best = order[0]
    margin = bic[order[1]] - bic[best] if len(order) > 1 else np.inf
    axes = Vt[:best] @ B
    if len(axes):
        axes = np.linalg.qr(axes.T)[0].T * 1.0  # orthonormal rows, same span
        axes = axes * np.sign(axes[np.arange(len(axes)), np.argmax(np.abs(axes), axis=1)])[:, None]
    return CompliantFit(axes=axes.reshape(-1, 3), n_axes=best, bic=bic, residual=res, margin=float(margin))


def fit_psi_along(psi, axis):
    """Components (J,) of the mean motion directions ``psi`` (J, 3) along a unit ``axis`` (3,)."""
    return np.asarray(psi, float) @ np.asarray(axis, float)


# ------------------------------------------------------------------------------------ 5. stiffness
def stiffness_damping(compliant_axes, stiffness, mass, compliant_damping):
    """Stiffness zero along the compliant axes, ``stiffness`` elsewhere; damping critical for ``mass``.

    ``K = k (I - P)``, ``D = 2 sqrt(k m) (I - P) + d_c P``, ``P`` the projector on the compliant axes:
    both symmetric PSD, ``K a = 0`` for every compliant axis ``a``.

    Parameters
    ----------
    compliant_axes : array, shape (d, 3)
        World frame (orthonormalised here).
    stiffness : float
        N/m (translation) or N m/rad (rotation).
    mass : float
        Apparent mass, kg (or inertia, kg m^2).
    compliant_damping : float
        Damping along the compliant axes, N s/m (or N m s/rad).

    Returns
    -------
    K, D : arrays, shape (3, 3)
    """
    A = np.asarray(compliant_axes, dtype=float).reshape(-1, 3)
    if len(A):
        Q = np.linalg.svd(A, full_matrices=False)[2][:np.linalg.matrix_rank(A)]
        P = Q.T @ Q
    else:
        P = np.zeros((3, 3))
    S = np.eye(3) - P
    S = 0.5 * (S + S.T)
    P = 0.5 * (P + P.T)
    return stiffness * S, 2.0 * np.sqrt(stiffness * mass) * S + compliant_damping * P
