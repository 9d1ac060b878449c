"""Step 3 of the LMC flow: the desired direction from the sectors, by half-plane geometry on a disc.

Every sample spans a sector between its motion and the push that made it; widened to a pyramid
(:func:`sector_bounding_vectors`) and projected orthographically onto the unit disc of a basis whose axis
puts all directions on one hemisphere (:func:`projection_basis`, :func:`project_to_disc`), it becomes a
convex quadrilateral given by four half-planes (:func:`quads_to_halfplanes`). A weighted vote on a grid
picks the point inside most of them (:func:`vote_on_grid`), and the Chebyshev centre of the intersection of
the quadrilaterals that contain it (:func:`chebyshev_center`, a linear programme) lifted back to the sphere
(:func:`lift_from_disc`) is the candidate direction; :func:`desired_direction_by_sectors` runs all of it.

Vectors are unit 3-vectors in the world frame; disc coordinates are ``(p . e1, p . e2)`` of the basis rows.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import HalfspaceIntersection

__all__ = ["unit", "any_perpendicular", "sector_bounding_vectors", "projection_basis", "project_to_disc",
           "lift_from_disc", "quads_to_halfplanes", "points_in_polygons", "weighted_votes", "vote_on_grid",
           "chebyshev_center", "disc_polygon", "polygon_vertices", "SectorVote", "desired_direction_by_sectors"]


def unit(v, eps=1e-12):
    """Unit vectors along the last axis of ``v`` (shape (..., 3)); norms below ``eps`` are taken as ``eps``."""
    v = np.asarray(v, dtype=float)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, eps)


def any_perpendicular(a):
    """Unit vectors orthogonal to each row of unit ``a`` (n, 3)."""
    a = np.atleast_2d(a)
    e = np.eye(3)[np.argmin(np.abs(a), axis=1)]
    return unit(np.cross(a, e))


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
    a = unit(motion_dir)
    b = unit(env_dir)
    ein = eps if eps_in_plane is None else eps_in_plane
    nrm = np.cross(a, b)
    s = np.linalg.norm(nrm, axis=1, keepdims=True)
    deg = s[:, 0] < 1e-6
    n_hat = np.where(deg[:, None], any_perpendicular(a), nrm / np.maximum(s, 1e-12))
    w_a = np.cross(n_hat, a)          # in plane, perpendicular to a, toward b
    w_b = -np.cross(n_hat, b)         # in plane, perpendicular to b, toward a
    a2 = np.cos(ein) * a - np.sin(ein) * w_a
    b2 = np.cos(ein) * b - np.sin(ein) * w_b
    off = np.tan(eps) * n_hat
    return unit(np.stack([a2 + off, b2 + off, b2 - off, a2 - off], axis=1))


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
        m = unit(mean)
    else:
        evals, evecs = np.linalg.eigh((w[:, None, None] * d[:, :, None] * d[:, None, :]).sum(0))
        m = evecs[:, -1]
        if (w * (d @ m)).sum() < 0:
            m = -m
    e1 = any_perpendicular(m[None])[0]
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
        v[low] = unit(v[low] + (min_height - h[low])[..., None] * m)
    return np.stack([v @ basis[0], v @ basis[1]], axis=-1)


def lift_from_disc(points, basis):
    """Inverse of :func:`project_to_disc`: disc coordinates (..., 2) to unit vectors (..., 3), world."""
    p = np.asarray(points, dtype=float)
    r2 = (p ** 2).sum(-1, keepdims=True)
    p = np.where(r2 > 1.0, p / np.sqrt(np.maximum(r2, 1e-300)), p)
    h = np.sqrt(np.clip(1.0 - (p ** 2).sum(-1, keepdims=True), 0.0, None))
    return unit(p[..., :1] * basis[0] + p[..., 1:2] * basis[1] + h * basis[2])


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
    a, b = unit(motion_dir), unit(env_dir)
    w = np.asarray(weights, dtype=float)
    n = len(a)
    corners = sector_bounding_vectors(a, b, eps, eps_in_plane)
    basis = projection_basis(np.vstack([a, b]), np.concatenate([w, w]))
    # a pyramid wholly beyond the horizon holds no direction of the disc's hemisphere: clipped onto the
    # horizon its corners would enclose the disc's centre, and two demonstrations turning opposite ways
    # (no common direction) would seem to agree on the majority's direction; it votes for nothing
    beyond = np.all(corners @ basis[2] < 0.0, axis=-1)
    quads = project_to_disc(corners, basis)
    H = quads_to_halfplanes(quads)
    winner, votes, gx, gy, cell = vote_on_grid(quads, H, np.where(beyond, 0.0, w), grid_size)
    inliers = points_in_polygons(H, winner[None], tol=1e-9)[:, 0] & ~beyond
    center, radius = chebyshev_center(_prune_halfplanes(quads[inliers], H[inliers], winner))
    if not np.all(np.isfinite(center)):  # cannot happen (the winner is inside every inlier) but be safe
        center, radius = winner, 0.0
    return SectorVote(basis=basis, corners=corners, quads=quads, halfplanes=H, weights=w,
                      demo_index=np.zeros(n, int) if demo_index is None else np.asarray(demo_index),
                      is_free=np.zeros(n, bool) if is_free is None else np.asarray(is_free, bool),
                      votes=votes, grid_x=gx, grid_y=gy, winner=winner, cell=cell, inliers=inliers,
                      center=center, radius=radius, direction=lift_from_disc(center, basis),
                      inlier_fraction=float(w[inliers].sum() / max(w.sum(), 1e-300)))
