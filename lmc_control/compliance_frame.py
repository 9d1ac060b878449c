"""A learned impedance as diagonal gains in one compliance frame: what Cartesian impedance controllers of
real arms take (FZI cartesian_controllers, franka_ros2 / libfranka).

A symmetric 3x3 stiffness ``K = R diag(k) Rᵀ`` is exactly diagonal in its eigenframe ``R``. Such a
controller has one frame for all its gains (translational and rotational stiffness, and damping where it
takes any), so :func:`common_compliance_frame` takes the eigenframe of the translational stiffness,
turns it within the eigenspaces of repeated eigenvalues so the other blocks come out as diagonal as they
can, and :func:`diagonal_gains` says how much of each block a diagonal in that frame cannot hold (the
relative Frobenius residual). The residual is 0 (to rounding) whenever the blocks share an eigenframe.
"""
from __future__ import annotations

import numpy as np

TIE_RTOL = 1e-9
"""Eigenvalues closer than this (relative to the largest magnitude) are one repeated eigenvalue."""


SNAP_RTOL = 1e-12
"""A gain smaller than this times the block's largest is rounding noise of an exact zero (a compliant
axis)."""


def eigenframe(K, tie_breakers=()):
    """Right-handed eigenframe of a symmetric 3x3 matrix.

    Parameters
    ----------
    K : array, shape (3, 3)
        Symmetric (its symmetric part is used).
    tie_breakers : sequence of arrays, shape (3, 3)
        Symmetric matrices that choose the axes within an eigenspace of a repeated eigenvalue of ``K``:
        there the axes are the eigenvectors of their (norm-weighted) sum restricted to that eigenspace, so
        a matrix that commutes with ``K`` comes out diagonal too.

    Returns
    -------
    R : array, shape (3, 3)
        Columns are unit eigenvectors; ``det(R) = +1``; ``K = R diag(k) Rᵀ``.
    k : array, shape (3,)
        Eigenvalues in ascending order (units of ``K``).
    """
    K = np.asarray(K, float)
    k, V = np.linalg.eigh(0.5 * (K + K.T))
    scale = max(np.abs(k).max(), np.finfo(float).tiny)
    weights = (1.0, 1 / np.sqrt(2.0), 1 / np.sqrt(3.0), 1 / np.sqrt(5.0), 1 / np.sqrt(7.0))
    S = np.zeros((3, 3))
    for w, T in zip(weights, tie_breakers):
        T = np.asarray(T, float)
        n = np.linalg.norm(T)
        if n > 0:
            S += w * 0.5 * (T + T.T) / n
    i = 0
    while i < 3:
        j = i + 1
        while j < 3 and abs(k[j] - k[i]) <= TIE_RTOL * scale:
            j += 1
        if j - i > 1 and np.any(S):
            B = V[:, i:j]
            _, U = np.linalg.eigh(B.T @ S @ B)
            V[:, i:j] = B @ U
        i = j
    if np.linalg.det(V) < 0:
        V[:, 2] = -V[:, 2]
    return V, k


def diagonal_gains(M, R):
    """The diagonal of ``M`` in the frame ``R`` and what that diagonal leaves out.

    Parameters
    ----------
    M : array, shape (3, 3)
        A symmetric gain matrix (stiffness or damping) in the parent frame.
    R : array, shape (3, 3)
        Rotation, columns the compliance axes in the parent frame.

    Returns
    -------
    gains : array, shape (3,)
        ``diag(Rᵀ M R)``: the gain along each compliance axis.
    residual : float
        ``||M - R diag(gains) Rᵀ||_F / ||M||_F`` (0 for ``M = 0``): the part a diagonal cannot express.
    """
    M = 0.5 * (np.asarray(M, float) + np.asarray(M, float).T)
    gains = np.diag(R.T @ M @ R).copy()
    gains[np.abs(gains) <= SNAP_RTOL * np.abs(gains).max(initial=0.0)] = 0.0  # rounding of a zero gain
    norm = np.linalg.norm(M)
    residual = float(np.linalg.norm(M - compose(R, gains)) / norm) if norm > 0 else 0.0
    return gains, residual


def compose(R, gains):
    """``R diag(gains) Rᵀ``: the matrix in the parent frame of diagonal ``gains`` (3,) on the axes ``R``."""
    return (R * np.asarray(gains, float)) @ R.T


def common_compliance_frame(blocks):
    """One compliance frame for several gain blocks, and each block's diagonal gains and residual.

    Parameters
    ----------
    blocks : dict of str -> array, shape (3, 3)
        Ordered: the first block's eigenframe is the frame (exact for it); the others only choose the axes
        within its repeated eigenvalues. Typically ``translation.stiffness``, then ``translation.damping``,
        ``rotation.stiffness``, ``rotation.damping``, all in the policy frame.

    Returns
    -------
    R : array, shape (3, 3)
        The compliance frame's axes in the policy frame (right-handed).
    gains : dict of str -> array, shape (3,)
    residuals : dict of str -> float
        Relative Frobenius norm of what the diagonal leaves out (see :func:`diagonal_gains`).
    """
    items = [(name, np.asarray(M, float)) for name, M in blocks.items()]
    R, _ = eigenframe(items[0][1], [M for _, M in items[1:]])
    gains, residuals = {}, {}
    for name, M in items:
        gains[name], residuals[name] = diagonal_gains(M, R)
    return R, gains, residuals


def homogeneous_column_major(R, p=(0.0, 0.0, 0.0)):
    """A 4x4 homogeneous transform [R p; 0 1] as 16 numbers in column-major order (libfranka's ``EE_T_K``).

    Parameters
    ----------
    R : array, shape (3, 3)
    p : array, shape (3,)
        Translation, m.

    Returns
    -------
    list of float, length 16
    """
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return [float(v) for v in T.flatten(order="F")]


def from_column_major(values):
    """The inverse of :func:`homogeneous_column_major`: (R (3, 3), p (3,))."""
    T = np.asarray(values, float).reshape(4, 4, order="F")
    return T[:3, :3], T[:3, 3]
