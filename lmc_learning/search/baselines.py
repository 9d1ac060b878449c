"""Baseline planners: an Archimedean spiral (2-D) and a random walk, with TSHIX's planner interface."""
from __future__ import annotations

import numpy as np

from .frame import metric_scale
from .timing import DEFAULT_SPEED, DEFAULT_YAW_SPEED, check_start, clip_to_workspace
from .tsp import resample_polyline


def archimedean_spiral(pitch, max_radius, spacing):
    """Archimedean spiral ``r = pitch θ / (2π)`` from the centre, at about equal arc length.

    Parameters
    ----------
    pitch : float
        Distance between successive turns, m.
    max_radius : float
        m.
    spacing : float
        Arc length between points, m (``s ≈ pitch θ² / (4π)`` is inverted for θ).

    Returns
    -------
    xy : array, shape (m, 2)
        Relative to the centre, m; starts at (0, 0).
    """
    if pitch <= 0 or max_radius <= 0 or spacing <= 0:
        raise ValueError(f"spiral: pitch, max_radius, spacing must be positive, "
                         f"got {pitch}, {max_radius}, {spacing}")
    theta_max = 2 * np.pi * max_radius / pitch
    s_max = pitch * theta_max ** 2 / (4 * np.pi)
    s = np.linspace(0.0, s_max, max(2, int(np.ceil(s_max / spacing)) + 1))
    theta = np.sqrt(4 * np.pi * s / pitch)
    r = pitch * theta / (2 * np.pi)
    return np.column_stack([r * np.cos(theta), r * np.sin(theta)])


def plan_spiral(distribution_or_region, start_xy, rng=None, pitch=2e-3, max_radius=None, n_std=3.0,
                spacing=0.25e-3, workspace=None):
    """Archimedean spiral centred on the distribution's mean (2-D only).

    Parameters
    ----------
    distribution_or_region : SearchDistribution or SearchRegion
        Search frame, d = 2.
    start_xy : array, shape (2,)
        World start, m. The path goes straight from it to the centre, then spirals out.
    rng : unused
        Kept for the common planner interface.
    pitch : float
        Turn spacing, m. Without gaps it must not exceed twice the capture radius of the hole.
    max_radius : float or None
        m; None = ``n_std`` times the largest standard deviation of the distribution.
    n_std : float
    spacing : float
        m.
    workspace : (lo, hi) or None

    Returns
    -------
    waypoints : array, shape (m, 2)
        World frame.
    """
    dist = distribution_or_region
    if dist.dim != 2:
        raise ValueError(f"the Archimedean spiral is a 2-D search; got a {dist.dim}-D distribution")
    start = check_start(start_xy, 2, workspace)
    if max_radius is None:
        max_radius = n_std * float(np.sqrt(np.linalg.eigvalsh(dist.cov).max()))
    centre = dist.mean + start
    sp = archimedean_spiral(pitch, max_radius, spacing) + centre
    lead = resample_polyline(np.vstack([start, centre]), spacing)
    return clip_to_workspace(np.vstack([lead, sp[1:]]), workspace)


def plan_random_walk(distribution_or_region, start_xy, rng, duration=30.0, speed=DEFAULT_SPEED,
                     yaw_speed=DEFAULT_YAW_SPEED, step_length=2e-3, n_std=3.0, workspace=None):
    """Random walk: straight steps of fixed length in uniformly random directions, kept inside the
    distribution's ``n_std`` region (a step that would leave it is redrawn; after 20 tries it heads for
    the mean).

    Parameters
    ----------
    distribution_or_region : SearchDistribution or SearchRegion
        Search frame.
    start_xy : array, shape (d,)
        World start.
    rng : numpy.random.Generator
    duration : float
        s; enough steps to fill it at ``speed``.
    speed, yaw_speed : float
        m/s, rad/s (the yaw part of a step is scaled by ``speed / yaw_speed`` m/rad).
    step_length : float
        m.
    n_std : float
    workspace : (lo, hi) or None

    Returns
    -------
    waypoints : array, shape (m, d)
        World frame.
    """
    dist = distribution_or_region
    d = dist.dim
    start = check_start(start_xy, d, workspace)
    scale = metric_scale(d, speed / yaw_speed)
    n_steps = int(np.ceil(duration * speed / step_length)) + 1
    x = np.zeros(d)
    out = [x.copy()]
    for _ in range(n_steps):
        for _try in range(20):
            u = rng.normal(size=d)
            cand = x + step_length * (u / np.linalg.norm(u)) / scale
            if dist.inside(cand, n_std)[0]:
                break
        else:
            toward = dist.mean - x
            cand = x + step_length * toward / max(np.linalg.norm(toward * scale), 1e-12)
        x = cand
        out.append(x.copy())
    return clip_to_workspace(np.asarray(out) + start, workspace)
