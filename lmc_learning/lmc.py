"""Linear Motion with Compliance (LMC) learned from pose + wrench demonstrations (thesis ch. 4, METHODS §3).

Each step of the flow is a pure function, tested on its own:

1. :func:`pitch` -- mean translational speed / mean rotational speed.
2. :func:`virtual_work`, :func:`three_dof_test` -- did the environment or the teacher move the tool?
3. :func:`sector_bounding_vectors` (sectors widened to pyramids, in and out of plane),
   :func:`projection_basis`, :func:`project_to_disc` (orthographic, along the normalised mean direction),
   :func:`quads_to_halfplanes`, :func:`vote_on_grid` (each demonstration weighted equally),
   :func:`chebyshev_center` (LP, ``scipy.optimize.linprog``), :func:`lift_from_disc`; all of it in
   :func:`desired_direction_by_sectors`, whose inlier fraction decides "no desired direction".
4. :func:`mean_motion_directions`, :func:`compliant_axes_bic` -- PCA + BIC for the compliant axes.
5. :func:`stiffness_damping` -- symmetric PSD, zero on compliant axes, critically damped elsewhere.

:func:`learn_motion` runs 2-5 for one of translation (``v``, ``F_m``) or rotation (``omega``, ``T_m``);
:class:`LMCLearner` is the scikit-learn-like estimator on top. All vectors are in the world frame.
Nothing here imports rclpy.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linprog

from lmc_msgs_py.demo import Demo
from lmc_learning.preprocess import CONTACT, FREE, STATIONARY, DemoError, LearningError, prepare_demo

__all__ = ["LMCLearner", "MotionLMC", "SectorVote", "DemoError", "LearningError", "pitch", "virtual_work",
           "three_dof_test", "sector_bounding_vectors", "projection_basis", "project_to_disc", "lift_from_disc",
           "quads_to_halfplanes", "points_in_polygons", "vote_on_grid", "chebyshev_center", "polygon_vertices",
           "desired_direction_by_sectors", "mean_motion_directions", "compliant_axes_bic", "stiffness_damping",
           "learn_motion", "bic_parameter_count", "vote_weights"]

AXIS_NAMES = ("x", "y", "z")


def _unit(v, eps=1e-12):
    v = np.asarray(v, dtype=float)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, eps)


def _any_perpendicular(a):
    """Unit vectors orthogonal to each row of unit ``a`` (n, 3)."""
    a = np.atleast_2d(a)
    e = np.eye(3)[np.argmin(np.abs(a), axis=1)]
    return _unit(np.cross(a, e))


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


# --------------------------------------------------------------------------- 3. sectors -> direction
def sector_bounding_vectors(motion_dir, env_dir, eps, eps_in_plane=None):
    """Bounding vectors of each sample's sector widened to a pyramid (Fig. 4.7).

    The sector spans the actual motion direction ``a = v_a`` and ``b = -F_m`` (every push in it yields the
    same motion). It is widened *in its plane* (``a`` and ``b`` each rotated away from the other by
    ``eps_in_plane``) and *out of it* (``+- tan(eps) n``, ``n`` the plane's normal). A free-space sample
    has ``b = a``: its pyramid is a square of half-width ``eps`` around ``a``.

    Parameters
    ----------
    motion_dir : array, shape (n, 3)
        Unit motion directions ``v_a`` (or ``omega_a``), world frame.
    env_dir : array, shape (n, 3)
        Unit ``-F_m`` (or ``-T_m``); equal to ``motion_dir`` for free-space samples.
    eps : float
        Out-of-plane half-width, rad.
    eps_in_plane : float or None
        In-plane widening, rad; None: ``eps``.

    Returns
    -------
    corners : array, shape (n, 4, 3)
        Unit vectors ``a'+, b'+, b'-, a'-`` in cyclic order.
    """
    a = _unit(motion_dir)
    b = _unit(env_dir)
    ein = eps if eps_in_plane is None else eps_in_plane
    nrm = np.cross(a, b)
    s = np.linalg.norm(nrm, axis=1, keepdims=True)
    deg = s[:, 0] < 1e-6
    n_hat = np.where(deg[:, None], _any_perpendicular(a), nrm / np.maximum(s, 1e-12))
    w_a = np.cross(n_hat, a)          # in plane, perpendicular to a, toward b
    w_b = -np.cross(n_hat, b)         # in plane, perpendicular to b, toward a
    a2 = np.cos(ein) * a - np.sin(ein) * w_a
    b2 = np.cos(ein) * b - np.sin(ein) * w_b
    off = np.tan(eps) * n_hat
    return _unit(np.stack([a2 + off, b2 + off, b2 - off, a2 - off], axis=1))


def projection_basis(directions, weights=None):
    """Orthonormal basis whose third row ``m`` puts all directions on one hemisphere.

    ``m`` is the normalised weighted mean of the directions; when they nearly cancel (|mean| < 0.1) the
    principal axis of their second moment is used instead, signed toward the majority.

    Parameters
    ----------
    directions : array, shape (n, 3)
        Unit vectors (all ``v_a`` and ``-F_m``), world frame.
    weights : array, shape (n,) or None

    Returns
    -------
    basis : array, shape (3, 3)
        Rows ``e1, e2, m`` (world frame); disc coordinates are ``(p . e1, p . e2)``.
    """
    d = np.asarray(directions, dtype=float)
    w = np.ones(len(d)) if weights is None else np.asarray(weights, dtype=float)
    mean = (w[:, None] * d).sum(0) / max(w.sum(), 1e-12)
    if np.linalg.norm(mean) >= 0.1:
        m = _unit(mean)
    else:
        evals, evecs = np.linalg.eigh((w[:, None, None] * d[:, :, None] * d[:, None, :]).sum(0))
        m = evecs[:, -1]
        if (w * (d @ m)).sum() < 0:
            m = -m
    e1 = _any_perpendicular(m[None])[0]
    return np.vstack([e1, np.cross(m, e1), m])


def project_to_disc(vectors, basis, min_height=np.sin(np.deg2rad(5.0))):
    """Orthographic projection of unit vectors onto the unit disc of ``basis`` (Fig. 4.9).

    Vectors below ``min_height`` above the disc (near or past the horizon of ``m``) are first tilted up to
    it, so a pyramid that reaches over the horizon is clipped rather than folded back.

    Parameters
    ----------
    vectors : array, shape (..., 3)
        Unit vectors, world frame.
    basis : array, shape (3, 3)
        From :func:`projection_basis`.

    Returns
    -------
    points : array, shape (..., 2)
        Disc coordinates.
    """
    v = np.asarray(vectors, dtype=float)
    m = basis[2]
    h = v @ m
    low = h < min_height
    if np.any(low):
        v = v.copy()
        v[low] = _unit(v[low] + (min_height - h[low])[..., None] * m)
    return np.stack([v @ basis[0], v @ basis[1]], axis=-1)


def lift_from_disc(points, basis):
    """Inverse of :func:`project_to_disc`: disc coordinates (..., 2) to unit vectors (..., 3), world."""
    p = np.asarray(points, dtype=float)
    r2 = (p ** 2).sum(-1, keepdims=True)
    p = np.where(r2 > 1.0, p / np.sqrt(np.maximum(r2, 1e-300)), p)
    h = np.sqrt(np.clip(1.0 - (p ** 2).sum(-1, keepdims=True), 0.0, None))
    return _unit(p[..., :1] * basis[0] + p[..., 1:2] * basis[1] + h * basis[2])


def quads_to_halfplanes(quads):
    """Half-planes of the convex hull of each projected pyramid (a quadrilateral, or a triangle).

    Parameters
    ----------
    quads : array, shape (n, 4, 2)
        Corners in disc coordinates, any order.

    Returns
    -------
    halfplanes : array, shape (n, 4, 3)
        Rows ``(a_x, a_y, b)`` with ``|a| = 1`` of ``a . p <= b``; a zero row (always true) where the hull
        has fewer than 4 edges.
    """
    q = np.asarray(quads, dtype=float)
    c = q.mean(axis=1, keepdims=True)
    ang = np.arctan2(q[..., 1] - c[..., 1], q[..., 0] - c[..., 0])
    P = np.take_along_axis(q, np.argsort(ang, axis=1)[..., None], axis=1)  # counter-clockwise
    prev, nxt = np.roll(P, 1, axis=1), np.roll(P, -1, axis=1)
    e1, e2 = P - prev, nxt - P
    cross = e1[..., 0] * e2[..., 1] - e1[..., 1] * e2[..., 0]
    reflex = cross < 0  # a point inside the triangle of the other three: drop it
    P = np.where(reflex[..., None], nxt, P)
    e = np.roll(P, -1, axis=1) - P
    a = np.stack([e[..., 1], -e[..., 0]], axis=-1)
    na = np.linalg.norm(a, axis=-1, keepdims=True)
    ok = na > 1e-12
    a = np.where(ok, a / np.where(ok, na, 1.0), 0.0)
    b = np.where(ok[..., 0], (a * P).sum(-1), 0.0)
    return np.concatenate([a, b[..., None]], axis=-1)


def points_in_polygons(halfplanes, points, tol=1e-12, chunk=512):
    """Which points lie in which convex polygons.

    Parameters
    ----------
    halfplanes : array, shape (n, k, 3)
        Per polygon, rows ``(a_x, a_y, b)`` of ``a . p <= b``.
    points : array, shape (m, 2)
        Disc coordinates.

    Returns
    -------
    inside : array of bool, shape (n, m)
    """
    H = np.asarray(halfplanes, dtype=float)
    p = np.asarray(points, dtype=float)
    out = np.empty((len(H), len(p)), dtype=bool)
    for s in range(0, len(H), chunk):
        h = H[s:s + chunk]
        ins = np.ones((len(h), len(p)), dtype=bool)
        for k in range(h.shape[1]):
            ins &= (h[:, k, 0:1] * p[None, :, 0] + h[:, k, 1:2] * p[None, :, 1]) <= h[:, k, 2:3] + tol
        out[s:s + chunk] = ins
    return out


def _best_point(votes, pts):
    top = votes.max()
    cand = np.flatnonzero(votes >= top - 1e-9 * max(1.0, abs(top)))
    c = pts[cand].mean(axis=0)
    return cand[np.argmin(((pts[cand] - c) ** 2).sum(1))]


def weighted_votes(halfplanes, weights, points, chunk=256):
    """Total weight of the convex polygons containing each point, shape (m,).

    Same test as :func:`points_in_polygons` (float32 over a grid, chunked so memory stays small).
    """
    H = np.asarray(halfplanes, dtype=np.float32)
    w = np.asarray(weights, dtype=np.float64)
    px = np.asarray(points, dtype=np.float32)[:, 0][None, :]
    py = np.asarray(points, dtype=np.float32)[:, 1][None, :]
    votes = np.zeros(len(points))
    for s in range(0, len(H), chunk):
        h = H[s:s + chunk]
        ins = np.ones((len(h), px.shape[1]), dtype=bool)
        for k in range(h.shape[1]):
            ins &= (h[:, k, 0:1] * px + h[:, k, 1:2] * py) <= h[:, k, 2:3] + 1e-7
        votes += w[s:s + chunk] @ ins.astype(np.float64)
    return votes


def vote_on_grid(quads, halfplanes, weights, grid_size=48, refine=16):
    """Outlier rejection by voting: the grid point inside the largest total weight of quadrilaterals.

    A ``grid_size`` x ``grid_size`` grid spans the quadrilaterals (clipped to the unit disc's square); the
    best cell is then searched again on a ``refine`` x ``refine`` grid over its 3 x 3 neighbourhood. Among
    tied points the one nearest the centre of the tied set wins.

    Parameters
    ----------
    quads : array, shape (n, 4, 2)
        Disc coordinates of each quadrilateral.
    halfplanes : array, shape (n, 4, 3)
        From :func:`quads_to_halfplanes`.
    weights : array, shape (n,)
        Vote of each quadrilateral (``1 / (n_j J)`` makes each demonstration count equally).

    Returns
    -------
    winner : array, shape (2,)
        Disc coordinates of the winning point.
    votes : array, shape (grid_size, grid_size)
        Coarse votes, ``votes[iy, ix]``.
    grid_x, grid_y : array, shape (grid_size,)
        Coarse grid coordinates.
    cell : float
        Fine cell size (disc units).
    """
    q = np.asarray(quads, dtype=float)
    w = np.asarray(weights, dtype=float)
    lo = np.clip(q.reshape(-1, 2).min(0), -1.0, 1.0)
    hi = np.clip(q.reshape(-1, 2).max(0), -1.0, 1.0)
    hi = np.maximum(hi, lo + 1e-6)
    gx, gy = np.linspace(lo[0], hi[0], grid_size), np.linspace(lo[1], hi[1], grid_size)
    X, Y = np.meshgrid(gx, gy)
    pts = np.column_stack([X.ravel(), Y.ravel()])
    votes = weighted_votes(halfplanes, w, pts)
    best = pts[_best_point(votes, pts)]
    step = (hi - lo) / max(grid_size - 1, 1)
    fx = np.linspace(best[0] - step[0], best[0] + step[0], refine)
    fy = np.linspace(best[1] - step[1], best[1] + step[1], refine)
    FX, FY = np.meshgrid(fx, fy)
    fpts = np.vstack([np.column_stack([FX.ravel(), FY.ravel()]), best[None]])
    # only the quadrilaterals whose bounding box reaches the window can change the vote there
    near = ((q[..., 0].max(1) >= fx[0]) & (q[..., 0].min(1) <= fx[-1])
            & (q[..., 1].max(1) >= fy[0]) & (q[..., 1].min(1) <= fy[-1]))
    fvotes = weighted_votes(halfplanes[near], w[near], fpts)
    winner = fpts[_best_point(fvotes, fpts)]
    return winner, votes.reshape(grid_size, grid_size), gx, gy, float(np.max(2 * step / (refine - 1)))


def chebyshev_center(halfplanes_ab):
    """Centre of the largest disc inside a convex polygon (an LP, ``scipy.optimize.linprog``/HiGHS).

    Maximise ``r`` subject to ``a_i . c + r |a_i| <= b_i``.

    Parameters
    ----------
    halfplanes_ab : array, shape (n, 3)
        Rows ``(a_x, a_y, b)`` of the half-planes ``a . p <= b``, in disc coordinates. Rows with ``a = 0``
        are ignored. The polygon must be bounded (add the disc's bounding polygon).

    Returns
    -------
    center : array, shape (2,)
        NaN if the polygon is empty.
    radius : float
        0 if the polygon is empty.
    """
    H = np.asarray(halfplanes_ab, dtype=float).reshape(-1, 3)
    na = np.linalg.norm(H[:, :2], axis=1)
    H, na = H[na > 1e-12], na[na > 1e-12]
    res = linprog(c=[0.0, 0.0, -1.0], A_ub=np.column_stack([H[:, :2], na]), b_ub=H[:, 2],
                  bounds=[(None, None), (None, None), (0.0, None)], method="highs")
    if res.status != 0:
        return np.full(2, np.nan), 0.0
    return np.asarray(res.x[:2]), float(max(res.x[2], 0.0))


def disc_polygon(n=48):
    """Half-planes (n, 3) of a regular n-gon circumscribing the unit disc."""
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.column_stack([np.cos(th), np.sin(th), np.ones(n)])


def polygon_vertices(halfplanes_ab, interior=None):
    """Vertices of a bounded convex polygon given by half-planes, counter-clockwise.

    Parameters
    ----------
    halfplanes_ab : array, shape (n, 3)
        Rows ``(a_x, a_y, b)`` of ``a . p <= b``.
    interior : array, shape (2,) or None
        A strictly interior point; None: the Chebyshev centre.

    Returns
    -------
    vertices : array, shape (m, 2)
        Empty (0, 2) if the polygon is empty; a single point if it has no interior.
    """
    from scipy.spatial import HalfspaceIntersection

    H = np.asarray(halfplanes_ab, dtype=float).reshape(-1, 3)
    H = H[np.linalg.norm(H[:, :2], axis=1) > 1e-12]
    c, r = chebyshev_center(H)
    if not np.all(np.isfinite(c)):
        return np.zeros((0, 2))
    if r < 1e-9:
        return c[None]
    ip = c if interior is None else np.asarray(interior, dtype=float)
    hs = HalfspaceIntersection(np.column_stack([H[:, :2], -H[:, 2]]), ip)
    v = hs.intersections
    v = v[np.argsort(np.arctan2(v[:, 1] - ip[1], v[:, 0] - ip[0]))]
    keep = np.ones(len(v), dtype=bool)
    keep[1:] = np.linalg.norm(np.diff(v, axis=0), axis=1) > 1e-12
    return v[keep]


def _prune_halfplanes(quads, halfplanes, point):
    """Half-planes (m, 3) of the intersection of convex polygons that all contain ``point``, without the
    ones that cannot be active: the intersection lies inside the polygon with the smallest reach ``rho``
    from ``point``, so a half-plane with slack ``b - a . point > rho`` contains it and is dropped. The unit
    disc's bounding polygon is added."""
    H = halfplanes.reshape(-1, 3)
    if len(quads):
        rho = float(np.linalg.norm(quads - point, axis=-1).max(axis=1).min())
        slack = H[:, 2] - H[:, :2] @ point
        H = H[(slack <= rho + 1e-9) & (np.linalg.norm(H[:, :2], axis=1) > 0)]
    return np.vstack([H, disc_polygon()])


@dataclass
class SectorVote:
    """Everything the sector intersection computed (for diagnostics and the disc plot).

    Attributes
    ----------
    basis : (3, 3)
        Projection basis rows ``e1, e2, m`` (world frame).
    corners : (n, 4, 3)
        Pyramid bounding vectors, world frame.   quads : (n, 4, 2) their disc coordinates.
    halfplanes : (n, 4, 3)
        Per quadrilateral ``(a_x, a_y, b)``.
    weights, demo_index, is_free : (n,)
        Vote weight, source demonstration, True for free-space samples.
    votes, grid_x, grid_y :
        Coarse voting grid (``votes[iy, ix]``).
    winner : (2,)
        Winning point.   cell : fine cell size.
    inliers : (n,) bool
        Quadrilaterals containing the winner.
    center, radius :
        Chebyshev centre of the inliers' intersection (disc coordinates) and its radius.
    direction : (3,)
        The centre lifted back to the sphere, world frame.
    inlier_fraction : float
        Weight of the inliers over the total weight.
    """

    basis: np.ndarray
    corners: np.ndarray
    quads: np.ndarray
    halfplanes: np.ndarray
    weights: np.ndarray
    demo_index: np.ndarray
    is_free: np.ndarray
    votes: np.ndarray
    grid_x: np.ndarray
    grid_y: np.ndarray
    winner: np.ndarray
    cell: float
    inliers: np.ndarray
    center: np.ndarray
    radius: float
    direction: np.ndarray
    inlier_fraction: float

    def intersection_halfplanes(self):
        """Half-planes (m, 3) of the inliers' intersection, bounded by the unit disc."""
        return np.vstack([self.halfplanes[self.inliers].reshape(-1, 3), disc_polygon()])

    def intersection_polygon(self):
        """Vertices (k, 2) of the inliers' intersection, disc coordinates, counter-clockwise."""
        return polygon_vertices(self.intersection_halfplanes())


def desired_direction_by_sectors(motion_dir, env_dir, weights, demo_index=None, is_free=None, eps=np.deg2rad(4.0),
                                 eps_in_plane=None, grid_size=48):
    """Desired direction as the Chebyshev centre of the intersection of the voted-in sectors.

    Parameters
    ----------
    motion_dir : array, shape (n, 3)
        Unit actual motion directions (``v_a`` or ``omega_a``), world frame.
    env_dir : array, shape (n, 3)
        Unit ``-F_m`` (or ``-T_m``); for free-space samples pass ``motion_dir`` (the motion is the intention).
    weights : array, shape (n,)
        Vote weights (see :func:`vote_on_grid`).
    demo_index, is_free : array, shape (n,) or None
        Kept for diagnostics and plots.
    eps, eps_in_plane : float
        Pyramid widening, rad (see :func:`sector_bounding_vectors`).
    grid_size : int
        Coarse voting grid resolution.

    Returns
    -------
    SectorVote
        ``direction`` is the candidate desired direction; compare ``inlier_fraction`` with a threshold
        to decide whether it exists.
    """
    a, b = _unit(motion_dir), _unit(env_dir)
    w = np.asarray(weights, dtype=float)
    n = len(a)
    corners = sector_bounding_vectors(a, b, eps, eps_in_plane)
    basis = projection_basis(np.vstack([a, b]), np.concatenate([w, w]))
    quads = project_to_disc(corners, basis)
    H = quads_to_halfplanes(quads)
    winner, votes, gx, gy, cell = vote_on_grid(quads, H, w, grid_size)
    inliers = points_in_polygons(H, winner[None], tol=1e-9)[:, 0]
    center, radius = chebyshev_center(_prune_halfplanes(quads[inliers], H[inliers], winner))
    if not np.all(np.isfinite(center)):  # cannot happen (the winner is inside every inlier) but be safe
        center, radius = winner, 0.0
    return SectorVote(basis=basis, corners=corners, quads=quads, halfplanes=H, weights=w,
                      demo_index=np.zeros(n, int) if demo_index is None else np.asarray(demo_index),
                      is_free=np.zeros(n, bool) if is_free is None else np.asarray(is_free, bool),
                      votes=votes, grid_x=gx, grid_y=gy, winner=winner, cell=cell, inliers=inliers,
                      center=center, radius=radius, direction=lift_from_disc(center, basis),
                      inlier_fraction=float(w[inliers].sum() / max(w.sum(), 1e-300)))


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
        dd = _unit(desired_direction)
        e1 = _any_perpendicular(dd[None])[0]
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


# ------------------------------------------------------------------------- one part (trans or rot)
@dataclass
class MotionLMC:
    """What was learned for translation or rotation (``kind_``). Learned values end in ``_``.

    Attributes
    ----------
    kind_ : str
        "translation" or "rotation".
    moved_ : bool
        Some demonstration moved in this part at all.
    three_dof_ : bool
        Virtual work says the environment moved the tool: all three axes compliant, no direction.
    work_environment_, work_teacher_ : float
        J (N m rad for rotation).
    desired_direction_ : array (3,) or None
        World frame, unit.
    candidate_direction_ : array (3,) or None
        The Chebyshev centre even when rejected by the inlier test.
    inlier_fraction_ : float or None
    eps_ : float or None
        Pyramid half-width the vote ended with, rad.
    vote_ : SectorVote or None
    psi_ : array (J, 3)
        Mean motion directions per demonstration.
    compliant_axes_ : array (d, 3)
    compliant_axes_determined_ : bool
        False with a single demonstration (BIC cannot compare models: ln 1 = 0).
    bic_ : dict {d: BIC}
    bic_margin_ : float
    stiffness_, damping_ : arrays (3, 3)
    speed_ : float
        m/s or rad/s along the desired direction (0 without one).
    mean_speed_ : float
        Mean speed over the moving samples.
    n_samples_ : int
        Moving samples used.
    warnings_ : list of str
    """

    kind_: str
    moved_: bool = False
    three_dof_: bool = False
    work_environment_: float = 0.0
    work_teacher_: float = 0.0
    desired_direction_: np.ndarray | None = None
    candidate_direction_: np.ndarray | None = None
    inlier_fraction_: float | None = None
    eps_: float | None = None
    vote_: SectorVote | None = None
    psi_: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    compliant_axes_: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    compliant_axes_determined_: bool = True
    bic_: dict = field(default_factory=dict)
    bic_margin_: float = float("inf")
    stiffness_: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    damping_: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    speed_: float = 0.0
    mean_speed_: float = 0.0
    n_samples_: int = 0
    warnings_: list = field(default_factory=list)

    @property
    def n_compliant_axes_(self):
        return len(self.compliant_axes_)


def vote_weights(demo_index, is_free, free_time, contact_time, min_time_s=0.2):
    """Vote weights: every demonstration counts equally; within one, free-space and contact samples too.

    A demonstration with at least ``min_time_s`` of both free-space and contact motion gives half its vote
    to each kind (so the short free descent that pins the valley's across-direction is not outvoted by the
    long slide, whose sectors bound that direction only loosely); otherwise its samples share its vote
    equally.

    Parameters
    ----------
    demo_index : array of int, shape (n,)
        Source demonstration of each sector.
    is_free : array of bool, shape (n,)
    free_time, contact_time : array, shape (J,)
        Seconds of free-space / contact motion of each demonstration (before any subsampling).

    Returns
    -------
    weights : array, shape (n,)
        Sum to 1.
    n_voting : int
        Demonstrations with at least one sector.
    """
    demo_index = np.asarray(demo_index)
    is_free = np.asarray(is_free, bool)
    w = np.zeros(len(demo_index))
    voting = np.unique(demo_index)
    for j in voting:
        m = demo_index == j
        mf, mc = m & is_free, m & ~is_free
        if free_time[j] >= min_time_s and contact_time[j] >= min_time_s and mf.any() and mc.any():
            w[mf] = 0.5 / np.count_nonzero(mf)
            w[mc] = 0.5 / np.count_nonzero(mc)
        else:
            w[m] = 1.0 / np.count_nonzero(m)
    return w / max(len(voting), 1), len(voting)


def part_moved(motion, moving, dt, demo_index, n_demos, min_motion_s, min_displacement):
    """Which demonstrations really moved in this part (translation or rotation).

    Moved = moving for at least ``min_motion_s`` *and* a net displacement ``|sum(motion dt)|`` over the
    moving samples of at least ``min_displacement`` (m or rad): the few degrees a held tool wobbles while
    sliding are not a rotation.

    Parameters
    ----------
    motion : array, shape (N, 3)
        m/s or rad/s, world frame.
    moving : array of bool, shape (N,)
    dt : array, shape (N,)
        s.
    demo_index : array of int, shape (N,)

    Returns
    -------
    moved : array of bool, shape (n_demos,)
    """
    out = np.zeros(n_demos, dtype=bool)
    for j in range(n_demos):
        m = moving & (demo_index == j)
        disp = np.linalg.norm((motion[m] * dt[m, None]).sum(0)) if m.any() else 0.0
        out[j] = dt[m].sum() >= min_motion_s and disp >= min_displacement
    return out


def learn_motion(kind, motion, env, labels, use, dt, demo_index, n_demos, *, eps, eps_in_plane, max_eps, grid_size,
                 min_inlier_fraction, sigma, stiffness, mass, compliant_damping, min_work, min_motion_s, min_displacement,
                 max_samples_per_demo, rng=None):
    """Steps 2-5 of the LMC flow for translation or rotation, on the concatenated demonstrations.

    Parameters
    ----------
    kind : str
        "translation" (``motion`` = v in m/s, ``env`` = F_m in N) or "rotation" (omega rad/s, T_m N m).
    motion, env : arrays, shape (N, 3)
        World frame.
    labels : array of int, shape (N,)
        FREE / CONTACT / STATIONARY.
    use : array of bool, shape (N,)
        False for excluded samples (impacts).
    dt : array, shape (N,)
        s.
    demo_index : array of int, shape (N,)
        0 .. n_demos - 1.
    other parameters
        See :class:`LMCLearner`.

    Returns
    -------
    MotionLMC
    """
    out = MotionLMC(kind_=kind)
    moving = use & (labels != STATIONARY)
    moved = part_moved(motion, moving, dt, demo_index, n_demos, min_motion_s, min_displacement)
    K_stiff, D_stiff = stiffness_damping(np.zeros((0, 3)), stiffness, mass, compliant_damping)
    out.stiffness_, out.damping_ = K_stiff, D_stiff
    if not moved.any():
        out.psi_ = np.zeros((n_demos, 3))
        return out
    out.moved_ = True
    sel = moving & moved[demo_index]
    out.n_samples_ = int(sel.sum())
    speeds = np.linalg.norm(motion, axis=1)
    out.mean_speed_ = float((speeds[sel] * dt[sel]).sum() / dt[sel].sum())

    # 2. virtual work (on the smoothed motion) over all used samples of the demonstrations that moved
    wsel = use & moved[demo_index]
    three, w_env, w_teach = three_dof_test(virtual_work(env[wsel], motion[wsel], dt[wsel]), min_work)
    out.three_dof_, out.work_environment_, out.work_teacher_ = three, w_env, w_teach
    u = _unit(motion)
    out.psi_ = mean_motion_directions([u[sel & (demo_index == j)] for j in range(n_demos)])
    if three:
        out.compliant_axes_ = np.eye(3)
        out.stiffness_, out.damping_ = np.zeros((3, 3)), compliant_damping * np.eye(3)
        return out

    # 3. sectors, equal weight per demonstration, at most max_samples_per_demo each
    idx_all = []
    for j in np.flatnonzero(moved):
        ij = np.flatnonzero(sel & (demo_index == j))
        if len(ij) > max_samples_per_demo:
            ij = ij[np.linspace(0, len(ij) - 1, max_samples_per_demo).round().astype(int)]
        idx_all.append(ij)
    idx = np.concatenate(idx_all)
    a = u[idx]
    is_free = labels[idx] == FREE
    b = np.where(is_free[:, None], a, -_unit(env[idx]))
    ok = np.einsum("ij,ij->i", a, b) > np.cos(np.deg2rad(170.0))  # antiparallel: no sector
    idx, a, b, is_free = idx[ok], a[ok], b[ok], is_free[ok]
    t_free = np.array([dt[sel & (demo_index == j) & (labels == FREE)].sum() for j in range(n_demos)])
    t_cont = np.array([dt[sel & (demo_index == j) & (labels == CONTACT)].sum() for j in range(n_demos)])
    w, n_moved = vote_weights(demo_index[idx], is_free, t_free, t_cont, min_motion_s)
    # widen the pyramids step by step (x1.5) until enough votes agree or max_eps is reached: a small
    # tolerance makes the estimate a robust mode of the sectors, the widening degrades gracefully with noise
    e = eps
    while True:
        ein = None if eps_in_plane is None else max(eps_in_plane, e)
        vote = desired_direction_by_sectors(a, b, w, demo_index[idx], is_free, e, ein, grid_size)
        if vote.inlier_fraction >= min_inlier_fraction or e >= max_eps - 1e-12:
            break
        e = min(e * 1.5, max_eps)
    out.vote_ = vote
    out.eps_ = e
    out.inlier_fraction_ = vote.inlier_fraction
    out.candidate_direction_ = vote.direction
    if vote.inlier_fraction >= min_inlier_fraction:
        out.desired_direction_ = vote.direction
        if e > eps:
            out.warnings_.append(f"{kind}: sectors widened from {np.rad2deg(eps):.1f} to {np.rad2deg(e):.1f} deg "
                                 f"before {min_inlier_fraction:.0%} of the votes agreed: noisy demonstrations, "
                                 f"the direction is less certain")
    elif vote.inlier_fraction >= min_inlier_fraction - 0.15:
        out.warnings_.append(f"{kind}: no desired direction, but the inlier fraction {vote.inlier_fraction:.2f} "
                             f"(sectors widened to {np.rad2deg(e):.1f} deg) is close to the threshold "
                             f"{min_inlier_fraction:.2f}")

    # 4. compliant axes
    dd = out.desired_direction_
    fit = compliant_axes_bic(out.psi_, dd, sigma)
    out.bic_, out.bic_margin_ = fit.bic, fit.margin
    out.compliant_axes_ = fit.axes
    if n_demos < 2:
        out.compliant_axes_determined_ = False
        out.warnings_.append(
            f"single demonstration: {kind} compliant axes undetermined because BIC compares models across "
            f"demonstrations and with one (ln n = 0) any axis fits its mean motion exactly; using the residual "
            f"direction as a best guess ({fit.n_axes} axis/axes). Give two or more demonstrations that use the "
            f"environment differently.")
    elif fit.margin < min(2.0, 0.5 * np.log(n_demos)):  # with few demos the largest possible gap is ln J
        second = sorted(fit.bic, key=fit.bic.get)[1]
        out.warnings_.append(f"{kind}: weak evidence for {fit.n_axes} compliant axes (BIC gap {fit.margin:.1f} to "
                             f"{second}); check sigma ({sigma}) or add demonstrations")
    if n_demos >= 2 and fit.n_axes > 0:
        weakest = float(np.abs(fit_psi_along(out.psi_, fit.axes[-1])).max())
        if weakest < 3 * sigma:
            out.warnings_.append(f"{kind}: compliant axis {fit.n_axes} rests on mean motions of at most "
                                 f"{weakest:.2f} along it, under 3 sigma ({3 * sigma:.2f}); it may be teacher noise")
    if n_demos >= 2 and fit.n_axes > n_moved:
        out.warnings_.append(f"{kind}: {fit.n_axes} compliant axes from {n_moved} demonstrations that moved; "
                             f"the count is not well determined")

    # 5. stiffness, damping, speed
    out.stiffness_, out.damping_ = stiffness_damping(out.compliant_axes_, stiffness, mass, compliant_damping)
    if dd is not None:
        along = np.abs(motion[sel] @ dd)
        out.speed_ = float((along * dt[sel]).sum() / dt[sel].sum())
    return out


# ------------------------------------------------------------------------------------- estimator
class LMCLearner:
    """Learn an LMC phase (desired directions, compliant axes, stiffness) from demonstrations.

    scikit-learn-like: constructor arguments are stored unchanged, :meth:`fit` returns ``self``, learned
    values end in ``_``.

    Parameters
    ----------
    eps_deg : float
        Initial widening of each sector, out of plane and in plane (deg). Small on purpose: the winning
        cell of the vote is then a robust mode of the sectors and the Chebyshev centre of the inliers'
        intersection stays near it (a wide tolerance makes every sample an inlier and the centre a
        midrange of the noise).
    max_eps_deg : float
        The widening grows by x1.5 up to this (deg) until ``min_inlier_fraction`` of the votes agree;
        if they never do there is no desired direction.
    eps_in_plane_deg : float or None
        In-plane widening (deg); None: the current out-of-plane one.
    grid_size : int
        Coarse voting grid, 48 x 48 over the quadrilaterals' span (refined 16 x 16 around the best cell).
    min_inlier_fraction : float
        Below this fraction of the (per-demonstration-weighted) votes there is no desired direction.
    sigma, rot_sigma : float
        Teacher noise as a direction residual for BIC (translation, rotation; None: ``sigma``).
    stiffness, rot_stiffness : float
        N/m and N m/rad on the non-compliant axes.
    mass, inertia : float
        Apparent mass (kg) and inertia (kg m^2) for critical damping ``2 sqrt(k m)``.
    compliant_damping, rot_compliant_damping : float
        Damping along compliant axes, N s/m and N m s/rad.
    window_s, polyorder : float, int
        Savitzky-Golay smoothing differentiator.
    speed_threshold, rot_speed_threshold : float
        m/s, rad/s below which a sample is stationary.
    force_threshold, torque_threshold : float
        N, N m above which a sample is in contact.
    impact_skip_s : float
        Time after each contact onset left out (impact spikes), s.
    min_work, min_rot_work : float
        Minimum surplus of environment work (J, N m rad) for 3-DoF compliance.
    min_motion_s : float
        A demonstration moved in a part only if it moved for this long, s ...
    min_travel_m, min_rotation_deg : float
        ... and its net translation / rotation over the moving samples reached this (m, deg).
    max_samples_per_demo : int
        Sectors used per demonstration (evenly spaced); keeps learning fast.

    Attributes
    ----------
    translation_, rotation_ : MotionLMC
    pitch_ : float or None
        m/rad (mean translational / mean rotational speed).
    n_demos_, n_samples_, n_dropped_nan_ : int
    dropped_nan_per_demo_ : list of int
    demo_names_ : list of str
    warnings_ : list of str
    """

    def __init__(self, eps_deg=4.0, max_eps_deg=16.0, eps_in_plane_deg=None, grid_size=48, min_inlier_fraction=0.6, sigma=0.1,
                 rot_sigma=None, stiffness=500.0, rot_stiffness=20.0, mass=2.0, inertia=0.05, compliant_damping=20.0,
                 rot_compliant_damping=0.5, window_s=0.1, polyorder=2, speed_threshold=0.003,
                 rot_speed_threshold=0.05, force_threshold=1.5, torque_threshold=0.1, impact_skip_s=0.02,
                 min_work=0.02, min_rot_work=0.01, min_motion_s=0.2, min_travel_m=0.005, min_rotation_deg=5.0,
                 max_samples_per_demo=150):
        self.eps_deg = eps_deg
        self.max_eps_deg = max_eps_deg
        self.eps_in_plane_deg = eps_in_plane_deg
        self.grid_size = grid_size
        self.min_inlier_fraction = min_inlier_fraction
        self.sigma = sigma
        self.rot_sigma = rot_sigma
        self.stiffness = stiffness
        self.rot_stiffness = rot_stiffness
        self.mass = mass
        self.inertia = inertia
        self.compliant_damping = compliant_damping
        self.rot_compliant_damping = rot_compliant_damping
        self.window_s = window_s
        self.polyorder = polyorder
        self.speed_threshold = speed_threshold
        self.rot_speed_threshold = rot_speed_threshold
        self.force_threshold = force_threshold
        self.torque_threshold = torque_threshold
        self.impact_skip_s = impact_skip_s
        self.min_work = min_work
        self.min_rot_work = min_rot_work
        self.min_motion_s = min_motion_s
        self.min_travel_m = min_travel_m
        self.min_rotation_deg = min_rotation_deg
        self.max_samples_per_demo = max_samples_per_demo

    _PARAMS = ("eps_deg", "max_eps_deg", "eps_in_plane_deg", "grid_size", "min_inlier_fraction", "sigma", "rot_sigma", "stiffness",
               "rot_stiffness", "mass", "inertia", "compliant_damping", "rot_compliant_damping", "window_s",
               "polyorder", "speed_threshold", "rot_speed_threshold", "force_threshold", "torque_threshold",
               "impact_skip_s", "min_work", "min_rot_work", "min_motion_s", "min_travel_m", "min_rotation_deg",
               "max_samples_per_demo")

    def get_params(self):
        """Constructor arguments as a dict."""
        return {k: getattr(self, k) for k in self._PARAMS}

    def _check_params(self):
        for k in ("eps_deg", "stiffness", "rot_stiffness", "mass", "inertia", "sigma", "window_s"):
            v = getattr(self, k)
            if not np.isfinite(v) or v <= 0:
                raise LearningError(f"LMCLearner: {k} must be a positive number, got {v!r}")
        if not 0.0 < self.min_inlier_fraction <= 1.0:
            raise LearningError(f"LMCLearner: min_inlier_fraction must be in (0, 1], got {self.min_inlier_fraction!r}")

    def fit(self, demos):
        """Learn from demonstrations.

        Parameters
        ----------
        demos : list of lmc_msgs_py.demo.Demo
            World frame, any rate (500 Hz typical), concatenated for learning.

        Returns
        -------
        self

        Raises
        ------
        DemoError
            A demonstration without motion, too short, not in the world frame ...
        LearningError
            No demonstrations, or bad parameters.
        """
        self._check_params()
        if isinstance(demos, Demo):
            demos = [demos]
        if demos is None or len(demos) == 0:
            raise LearningError("no demonstrations given")
        preps = []
        for i, d in enumerate(demos):
            if not isinstance(d, Demo):
                raise LearningError(f"demonstration {i} is not a Demo (got {type(d).__name__})")
            preps.append(prepare_demo(d, i, window_s=self.window_s, polyorder=self.polyorder,
                                      speed_threshold=self.speed_threshold,
                                      rot_speed_threshold=self.rot_speed_threshold,
                                      force_threshold=self.force_threshold, torque_threshold=self.torque_threshold,
                                      impact_skip_s=self.impact_skip_s))
        for p in preps:
            one = np.zeros(len(p), dtype=int)
            mov_t = (p.labels_trans != STATIONARY) & ~p.exclude_trans
            mov_r = (p.labels_rot != STATIONARY) & ~p.exclude_rot
            if not (part_moved(p.velocity, mov_t, p.dt, one, 1, self.min_motion_s, self.min_travel_m)[0]
                    or part_moved(p.omega, mov_r, p.dt, one, 1, self.min_motion_s,
                                  np.deg2rad(self.min_rotation_deg))[0]):
                label = f"demonstration {p.index} ({p.name!r})" if p.name else f"demonstration {p.index}"
                travel = float(np.linalg.norm((p.velocity[mov_t] * p.dt[mov_t, None]).sum(0)))
                turn = float(np.linalg.norm((p.omega[mov_r] * p.dt[mov_r, None]).sum(0)))
                raise DemoError(f"{label} has no motion: it moves {travel * 1000:.1f} mm in {p.dt[mov_t].sum():.2f} s and "
                                f"turns {np.rad2deg(turn):.1f} deg in {p.dt[mov_r].sum():.2f} s (needs "
                                f"{self.min_travel_m * 1000:.0f} mm or {self.min_rotation_deg:.0f} deg over at least "
                                f"{self.min_motion_s} s above {self.speed_threshold * 1000:.0f} mm/s / "
                                f"{np.rad2deg(self.rot_speed_threshold):.1f} deg/s)")
        cat = lambda attr: np.concatenate([getattr(p, attr) for p in preps])  # noqa: E731
        demo_index = np.concatenate([np.full(len(p), p.index) for p in preps])
        use_t, use_r = ~cat("exclude_trans"), ~cat("exclude_rot")
        dt = cat("dt")
        J = len(preps)
        common = dict(eps=np.deg2rad(self.eps_deg), max_eps=np.deg2rad(max(self.max_eps_deg, self.eps_deg)),
                      eps_in_plane=None if self.eps_in_plane_deg is None else np.deg2rad(self.eps_in_plane_deg),
                      grid_size=self.grid_size, min_inlier_fraction=self.min_inlier_fraction,
                      min_motion_s=self.min_motion_s, max_samples_per_demo=self.max_samples_per_demo)
        v, om = cat("velocity"), cat("omega")
        lt, lr = cat("labels_trans"), cat("labels_rot")
        self.translation_ = learn_motion("translation", v, cat("force"), lt, use_t, dt, demo_index, J,
                                         sigma=self.sigma, stiffness=self.stiffness, mass=self.mass,
                                         compliant_damping=self.compliant_damping, min_work=self.min_work,
                                         min_displacement=self.min_travel_m, **common)
        self.rotation_ = learn_motion("rotation", om, cat("torque"), lr, use_r, dt, demo_index, J,
                                      sigma=self.sigma if self.rot_sigma is None else self.rot_sigma,
                                      stiffness=self.rot_stiffness, mass=self.inertia,
                                      compliant_damping=self.rot_compliant_damping, min_work=self.min_rot_work,
                                      min_displacement=np.deg2rad(self.min_rotation_deg), **common)
        self.pitch_, self.mean_speed_, self.mean_rot_speed_ = pitch(v, om, use_t & (lt != STATIONARY),
                                                                    use_r & (lr != STATIONARY), dt)
        tr, ro = self.translation_, self.rotation_
        if not (tr.moved_ and ro.moved_):
            self.pitch_ = None
        # speeds consistent with the pitch when both directions exist (condition 4)
        if tr.desired_direction_ is not None and ro.desired_direction_ is not None and self.pitch_:
            ro.speed_ = tr.speed_ / self.pitch_
        self.n_demos_ = J
        self.n_samples_ = int(sum(len(p) for p in preps))
        self.dropped_nan_per_demo_ = [p.n_dropped_nan for p in preps]
        self.n_dropped_nan_ = int(sum(self.dropped_nan_per_demo_))
        self.demo_names_ = [p.name for p in preps]
        self.warnings_ = []
        if self.n_dropped_nan_:
            self.warnings_.append(f"dropped {self.n_dropped_nan_} samples with NaN values "
                                  f"(per demonstration: {self.dropped_nan_per_demo_})")
        seen = set()
        for w in tr.warnings_ + ro.warnings_:
            if w not in seen:
                seen.add(w)
                self.warnings_.append(w)
        self._prepared = preps
        return self

    # ------------------------------------------------------------------------------- outputs
    def _check_fitted(self):
        if not hasattr(self, "translation_"):
            raise LearningError("LMCLearner is not fitted: call fit(demos) first")

    @property
    def pitch_for_policy_(self):
        """The pitch when both desired directions exist (then the speeds are tied by it), else None."""
        self._check_fitted()
        both = self.translation_.desired_direction_ is not None and self.rotation_.desired_direction_ is not None
        return self.pitch_ if both else None

    def to_phase_dict(self, name="lmc"):
        """One phase of an ``lmc-policy/1`` file (plain types), for ``lmc_msgs_py.policy.new_policy``."""
        self._check_fitted()

        def part(r):
            return {"desired_direction": None if r.desired_direction_ is None else [float(x) for x in r.desired_direction_],
                    "speed": float(r.speed_),
                    "compliant_axes": [[float(x) for x in a] for a in r.compliant_axes_],
                    "stiffness": np.asarray(r.stiffness_, float).tolist(),
                    "damping": np.asarray(r.damping_, float).tolist()}

        def diag(r):
            return {"moved": bool(r.moved_), "three_dof": bool(r.three_dof_),
                    "inlier_fraction": None if r.inlier_fraction_ is None else float(r.inlier_fraction_),
                    "bic": {str(k): float(v) for k, v in r.bic_.items()},
                    "compliant_axes_determined": bool(r.compliant_axes_determined_),
                    "work_environment": float(r.work_environment_), "work_teacher": float(r.work_teacher_),
                    "n_samples": int(r.n_samples_), "mean_speed": float(r.mean_speed_)}

        return {"name": str(name), "kind": "lmc",
                "translation": part(self.translation_), "rotation": part(self.rotation_),
                "pitch": None if self.pitch_for_policy_ is None else float(self.pitch_for_policy_),
                "diagnostics": {"n_demos": int(self.n_demos_), "n_samples": int(self.n_samples_),
                                "dropped_nan": int(self.n_dropped_nan_),
                                "pitch_measured": None if self.pitch_ is None else float(self.pitch_),
                                "inlier_fraction": {"translation": diag(self.translation_)["inlier_fraction"],
                                                    "rotation": diag(self.rotation_)["inlier_fraction"]},
                                "bic": {"translation": diag(self.translation_)["bic"],
                                        "rotation": diag(self.rotation_)["bic"]},
                                "translation": diag(self.translation_), "rotation": diag(self.rotation_),
                                "warnings": list(self.warnings_)}}

    def to_policy(self, name="lmc", bags=()):
        """A whole one-phase policy dict (``lmc_msgs_py.policy.new_policy``)."""
        from lmc_msgs_py.policy import new_policy

        return new_policy([self.to_phase_dict(name)], bags=bags)

    def summary(self):
        """Short human summary: directions in degrees from the axes, compliant axes, inliers, BIC table."""
        self._check_fitted()
        lines = [f"LMC from {self.n_demos_} demonstration(s), {self.n_samples_} samples"
                 f" ({self.n_dropped_nan_} NaN samples dropped)"]
        if self.pitch_ is not None:
            lines.append(f"pitch: {self.pitch_:.4g} m/rad (mean {self.mean_speed_ * 1000:.1f} mm/s over "
                         f"{np.rad2deg(self.mean_rot_speed_):.1f} deg/s)")
        else:
            lines.append("pitch: none (translation or rotation never moves)")
        for r, unit in ((self.translation_, "m/s"), (self.rotation_, "rad/s")):
            lines.append(f"{r.kind_}:")
            if not r.moved_:
                lines.append("  no motion: held stiff")
                continue
            lines.append(f"  virtual work: teacher {r.work_teacher_:.3g}, environment {r.work_environment_:.3g}"
                         + (" -> 3-DoF compliant (the environment moved the tool), no desired direction"
                            if r.three_dof_ else ""))
            if r.three_dof_:
                continue
            if r.desired_direction_ is not None:
                lines.append(f"  desired direction {describe_direction(r.desired_direction_)}, speed "
                             f"{r.speed_:.4g} {unit}")
            else:
                lines.append("  no desired direction (sectors disagree)")
            if r.inlier_fraction_ is not None:
                lines.append(f"  inliers {r.inlier_fraction_:.2f} of the votes (threshold {self.min_inlier_fraction})")
            det = "" if r.compliant_axes_determined_ else " (undetermined: single demonstration)"
            if len(r.compliant_axes_):
                lines.append(f"  compliant axes ({len(r.compliant_axes_)}){det}:")
                for a in r.compliant_axes_:
                    lines.append(f"    {describe_direction(a, signed=False)}")
            else:
                lines.append(f"  compliant axes: none{det}")
            if r.bic_:
                best = min(r.bic_, key=r.bic_.get)
                lines.append("  BIC: " + " | ".join(f"d={k} {v:.1f}{'*' if k == best else ''}"
                                                    for k, v in sorted(r.bic_.items())))
        if self.warnings_:
            lines.append("warnings:")
            lines += [f"  - {w}" for w in self.warnings_]
        return "\n".join(lines)


def describe_direction(v, signed=True):
    """``[x, y, z]`` and its angles in degrees from the world axes (unsigned axes: from the nearer end)."""
    v = _unit(v)
    c = np.clip(v, -1.0, 1.0)
    ang = np.rad2deg(np.arccos(np.abs(c) if not signed else c))
    nearest = int(np.argmax(np.abs(v)))
    s = "" if not signed else ("+" if v[nearest] > 0 else "-")
    off = np.rad2deg(np.arccos(min(1.0, abs(v[nearest]))))
    return (f"[{v[0]:+.3f} {v[1]:+.3f} {v[2]:+.3f}] ({off:.1f} deg from {s}{AXIS_NAMES[nearest]}; from x/y/z: "
            f"{ang[0]:.1f}/{ang[1]:.1f}/{ang[2]:.1f} deg)")
