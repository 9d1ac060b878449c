"""Timing, length and workspace checks shared by every planner.

A planner returns waypoints of shape (m, d) (world frame, m, m[, rad]); :func:`time_parametrize` and
:func:`sample_path` time them at the same speed limits for every method, so the methods differ only in
their path.
"""
from __future__ import annotations

import numpy as np

#: default translation speed of every planner's time-parametrisation, m/s
DEFAULT_SPEED = 0.01
#: default yaw speed, rad/s (3-D variant)
DEFAULT_YAW_SPEED = 0.2


def time_parametrize(waypoints, speed=DEFAULT_SPEED, yaw_speed=DEFAULT_YAW_SPEED):
    """Arrival time at each waypoint when moving at the speed limits.

    Each segment takes ``max(|Δxy| / speed, |Δyaw| / yaw_speed)``: the translation moves at ``speed``
    unless the yaw would exceed ``yaw_speed``.

    Parameters
    ----------
    waypoints : array, shape (m, d)
        m, m[, rad], any frame.
    speed : float
        Translation speed, m/s.
    yaw_speed : float
        Yaw rate limit, rad/s (d = 3 only).

    Returns
    -------
    t : array, shape (m,)
        s, starting at 0.
    """
    w = np.asarray(waypoints, dtype=float)
    if speed <= 0:
        raise ValueError(f"speed must be positive, got {speed}")
    seg = np.diff(w, axis=0)
    dur = np.linalg.norm(seg[:, :2], axis=1) / speed
    if w.shape[1] == 3:
        if yaw_speed <= 0:
            raise ValueError(f"yaw_speed must be positive, got {yaw_speed}")
        dur = np.maximum(dur, np.abs(seg[:, 2]) / yaw_speed)
    return np.concatenate([[0.0], np.cumsum(dur)])


def sample_path(waypoints, dt, speed=DEFAULT_SPEED, yaw_speed=DEFAULT_YAW_SPEED, duration=None):
    """The timed path at a fixed period, linear between waypoints.

    Parameters
    ----------
    waypoints : array, shape (m, d)
    dt : float
        Period, s.
    speed, yaw_speed : float
        See :func:`time_parametrize` (m/s, rad/s).
    duration : float or None
        Stop after this many seconds (the time budget); None follows the whole path.

    Returns
    -------
    t : array, shape (k,)
        s.
    states : array, shape (k, d)
    """
    w = np.asarray(waypoints, dtype=float)
    t_w = time_parametrize(w, speed, yaw_speed)
    end = t_w[-1] if duration is None else min(t_w[-1], float(duration))
    t = np.arange(0.0, end + 1e-12, dt)
    if len(t) == 0 or t[-1] < end - 1e-12:
        t = np.append(t, end)
    # drop zero-duration segments for the interpolation
    keep = np.concatenate([[True], np.diff(t_w) > 0])
    tk, wk = t_w[keep], w[keep]
    if len(tk) == 1:
        return t, np.repeat(wk, len(t), axis=0)
    return t, np.column_stack([np.interp(t, tk, wk[:, j]) for j in range(w.shape[1])])


def path_length(waypoints):
    """float: translational length of a path (m); waypoints shape (m, d), only x, y count."""
    w = np.asarray(waypoints, dtype=float)
    return float(np.linalg.norm(np.diff(w[:, :2], axis=0), axis=1).sum())


def check_start(start_xy, dim, workspace=None):
    """The start as an array of shape (dim,); ValueError for another shape or a start outside the workspace.

    Parameters
    ----------
    start_xy : array_like, shape (dim,)
        World start (x, y[, yaw]), m[, rad].
    dim : int
        Dimension of the distribution being planned over.
    workspace : (lo, hi) or None
        World x-y box, m (see :func:`check_in_workspace`).
    """
    s = np.asarray(start_xy, dtype=float).reshape(-1)
    if s.shape != (dim,):
        raise ValueError(f"start_xy: expected shape ({dim},) to match the {dim}-D distribution, "
                         f"got {s.shape}")
    if workspace is not None:
        check_in_workspace(s[:2], workspace, "start")
    return s


def check_in_workspace(point_xy, workspace, what="target"):
    """Raise ValueError unless ``point_xy`` lies in the workspace box.

    Parameters
    ----------
    point_xy : array, shape (2,)
        World frame, m.
    workspace : tuple of array, shape (2,) each
        ``(lo, hi)`` corners of the reachable x-y box, world frame, m.
    what : str
        Name used in the message ("hole", "start" ...).
    """
    p = np.asarray(point_xy, dtype=float)[:2]
    lo, hi = (np.asarray(v, dtype=float)[:2] for v in workspace)
    if not np.all(np.isfinite(p)) or np.any(p < lo) or np.any(p > hi):
        raise ValueError(f"{what} at {p.tolist()} m is outside the workspace "
                         f"x in [{lo[0]}, {hi[0]}], y in [{lo[1]}, {hi[1]}] m")


def clip_to_workspace(waypoints, workspace):
    """Waypoints (shape (m, d), world frame) with x, y clipped to the workspace box; unchanged for None."""
    if workspace is None:
        return waypoints
    lo, hi = (np.asarray(v, dtype=float)[:2] for v in workspace)
    out = waypoints.copy()
    out[:, :2] = np.clip(out[:, :2], lo, hi)
    return out
