"""Search frame and search points of one demonstration.

Every demonstration is expressed relative to its own *start* (the first sample pressed on the surface
while searching), not to the goal, because the goal is what the executor does not know. Axes stay parallel
to the world axes; in the 3-D variant the third coordinate is the tool's yaw about world z relative to its
yaw at the start. The searching samples are thinned by arc length so that dwelling does not weigh more than
moving, and the effective sample count measures how much an autocorrelated path really tells.

States: ``d`` = 2 (``(x, y)``, m) or 3 (``(x, y, yaw)``, m, m, rad).
"""
from __future__ import annotations

import numpy as np

from lmc_msgs_py.rotations import tool_yaw

#: state component names per search dimension (the policy file's ``search.state``)
STATE_NAMES = {2: ("x", "y"), 3: ("x", "y", "yaw")}


def check_dim(dim):
    """ValueError unless ``dim`` is a search dimension (2 or 3)."""
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 (x, y) or 3 (x, y, yaw), got {dim!r}")


def search_mask(demo, contact_force=2.0, drop_depth=2e-3):
    """Samples of a demonstration that are "searching": pressed on the surface, not yet in the hole.

    Parameters
    ----------
    demo : lmc_msgs_py.demo.Demo
        Uses ``position_world`` (m) and ``force_world`` (N, what the environment applies to the tool).
    contact_force : float
        Minimum upward (world +z) contact force for a sample to count as pressed on the surface, N.
    drop_depth : float
        The search ends at the first sample (after first contact) lower than the contact height by more
        than this, m: the peg has dropped into the hole. The contact height is the median height of the
        first 10 contact samples.

    Returns
    -------
    mask : array of bool, shape (n,)
        All False when the demo never touches the surface.
    """
    n = len(demo)
    contact = demo.force_world[:, 2] >= contact_force
    idx = np.flatnonzero(contact)
    if idx.size == 0:
        return np.zeros(n, dtype=bool)
    z = demo.position_world[:, 2]
    z_contact = float(np.median(z[idx[:10]]))
    after = np.arange(n) >= idx[0]
    dropped = np.flatnonzero(after & (z < z_contact - drop_depth))
    end = dropped[0] if dropped.size else n
    mask = contact & after
    mask[end:] = False
    return mask


def demo_states(demo, dim=2):
    """World-frame search states of every sample.

    Parameters
    ----------
    demo : lmc_msgs_py.demo.Demo
    dim : {2, 3}
        2: ``(x, y)`` in m; 3: ``(x, y, yaw)`` with yaw from
        :func:`lmc_msgs_py.rotations.tool_yaw`, rad.

    Returns
    -------
    states : array, shape (n, dim)
    """
    check_dim(dim)
    xy = demo.position_world[:, :2]
    if dim == 2:
        return xy.copy()
    return np.column_stack([xy, tool_yaw(demo.quat_xyzw)])


def search_frame_points(demo, dim=2, contact_force=2.0, drop_depth=2e-3):
    """Search points of one demonstration in its search frame (origin at its start).

    Parameters
    ----------
    demo : lmc_msgs_py.demo.Demo
    dim : {2, 3}
    contact_force, drop_depth : float
        See :func:`search_mask` (N, m).

    Returns
    -------
    points : array, shape (m, dim)
        States of the searching samples minus ``origin`` (m, m[, rad]); world axes.
    origin : array, shape (dim,) or None
        World state of the first searching sample (the start); None when there is none (then
        ``points`` is empty).
    mask : array of bool, shape (n,)
    """
    mask = search_mask(demo, contact_force, drop_depth)
    states = demo_states(demo, dim)
    if not mask.any():
        return np.zeros((0, dim)), None, mask
    origin = states[np.flatnonzero(mask)[0]].copy()
    return states[mask] - origin, origin, mask


def metric_scale(dim, yaw_scale):
    """array, shape (dim,): factors that turn a state difference into a length (m); yaw_scale in m/rad."""
    return np.ones(2) if dim == 2 else np.array([1.0, 1.0, float(yaw_scale)])


def thin_by_arclength(points, spacing, yaw_scale=0.05):
    """Keep a point each time the path has moved ``spacing`` since the last kept one.

    Parameters
    ----------
    points : array, shape (m, d)
        An ordered path, search frame (m, m[, rad]).
    spacing : float
        Arc length between kept points, m. 0 keeps all.
    yaw_scale : float
        Length equivalent of one radian of yaw, m/rad (only for d = 3).

    Returns
    -------
    kept : array of int, shape (k,)
        Indices into ``points``, always including the first one.
    """
    points = np.asarray(points, dtype=float)
    if len(points) == 0:
        return np.zeros(0, dtype=int)
    if spacing <= 0:
        return np.arange(len(points))
    scale = metric_scale(points.shape[1], yaw_scale)
    kept = [0]
    last = points[0] * scale
    for i in range(1, len(points)):
        p = points[i] * scale
        if np.linalg.norm(p - last) >= spacing:
            kept.append(i)
            last = p
    return np.asarray(kept, dtype=int)


def effective_sample_size(series):
    """Effective number of independent samples in an autocorrelated series (Geyer's initial positive
    sequence estimator of the integrated autocorrelation time).

    Parameters
    ----------
    series : array, shape (m,) or (m, d)
        Ordered samples; for d > 1 the smallest value over the columns is returned.

    Returns
    -------
    n_eff : float
        In ``[1, m]``.
    """
    x = np.asarray(series, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    m = len(x)
    if m < 4:
        return float(max(m, 1))
    best = float(m)
    for col in x.T:
        c = col - col.mean()
        var = c @ c
        if var <= 0:
            continue
        size = 1 << int(np.ceil(np.log2(2 * m)))
        f = np.fft.rfft(c, size)
        acf = np.fft.irfft(f * np.conj(f), size)[:m] / var
        # Geyer: sum pairs Γ_k = ρ_2k + ρ_2k+1 while positive
        tau = -1.0
        for k in range(0, m - 1, 2):
            pair = acf[k] + acf[k + 1]
            if pair <= 0:
                break
            tau += 2.0 * pair
        tau = max(tau, 1.0)
        best = min(best, m / tau)
    return float(np.clip(best, 1.0, m))
