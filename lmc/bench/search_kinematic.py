"""The kinematic search benchmark: a trial model and the method-comparison loop behind
``benchmarks/search_kinematic.py`` (the analogue of the thesis' Table 5.2) and the kinematic tests.

Kinematic only: a path finds the hole the first time it passes within the capture radius (and, in 3-D,
within the yaw tolerance); no contact forces, no jamming. The physics version is :mod:`lmc.bench.search`.
Units: world frame, m, s, rad.
"""
from __future__ import annotations

import numpy as np

from lmc_learning.search import DEFAULT_SPEED, DEFAULT_YAW_SPEED, check_in_workspace, path_length, sample_path
from lmc_learning.search.synthetic import DEFAULT_WORKSPACE


def kinematic_trial(waypoints, hole, capture_radius=1e-3, speed=DEFAULT_SPEED, time_budget=30.0,
                    yaw_speed=DEFAULT_YAW_SPEED, yaw_tolerance=0.05, workspace=DEFAULT_WORKSPACE,
                    resolution=None):
    """Follow a path at the speed limits and report whether it passes over the hole in time.

    Kinematic only: the hole is found the first time the tool comes within ``capture_radius`` of it
    (and, in 3-D, its yaw within ``yaw_tolerance``). No contact forces, no jamming.

    Parameters
    ----------
    waypoints : array, shape (m, d)
        World (x, y[, yaw]).
    hole : array, shape (d,)
        World hole pose.
    capture_radius : float
        m.
    speed, yaw_speed : float
        m/s, rad/s (see :func:`lmc_learning.search.time_parametrize`).
    time_budget : float
        s; the search is a failure after this.
    yaw_tolerance : float
        rad.
    workspace : (lo, hi) or None
        World x-y box, m; the hole must lie inside.
    resolution : float or None
        Spacing of the path check, m; default ``capture_radius / 10``.

    Returns
    -------
    result : dict
        ``success`` (bool), ``time`` (s to capture, or the time used), ``path_length`` (m travelled),
        ``closest`` (m, smallest x-y distance to the hole reached).

    Raises
    ------
    ValueError
        The hole outside the workspace, or waypoints of the wrong width.
    """
    w = np.asarray(waypoints, dtype=float)
    hole = np.asarray(hole, dtype=float)
    if w.ndim != 2 or w.shape[1] != len(hole):
        raise ValueError(f"waypoints: expected shape (m, {len(hole)}) for a {len(hole)}-D hole, "
                         f"got {w.shape}")
    if workspace is not None:
        check_in_workspace(hole[:2], workspace, "hole")
    res = capture_radius / 10.0 if resolution is None else resolution
    t, states = sample_path(w, res / speed, speed, yaw_speed, duration=time_budget)
    dist = np.linalg.norm(states[:, :2] - hole[:2], axis=1)
    hit = dist <= capture_radius
    if len(hole) == 3:
        hit &= np.abs(states[:, 2] - hole[2]) <= yaw_tolerance
    idx = np.flatnonzero(hit)
    end = idx[0] if idx.size else len(t) - 1
    return {"success": bool(idx.size), "time": float(t[end]), "path_length": path_length(states[:end + 1]),
            "closest": float(dist.min())}


def compare_methods_kinematic(learner, holes, start, methods, capture_radius=0.5e-3, speed=DEFAULT_SPEED,
                              time_budget=30.0, yaw_speed=DEFAULT_YAW_SPEED, yaw_tolerance=0.05, rng=None,
                              workspace=DEFAULT_WORKSPACE, keep_paths=False):
    """Run every method on the same holes with the same time budget and speed on the kinematic model.

    Stochastic planners (``tshix``, ``random``) plan afresh for every trial; deterministic ones
    (``ergodic``, ``spiral``) plan once, since their path does not depend on the hole.

    Parameters
    ----------
    learner : lmc_learning.search.SearchLearner
        Fitted.
    holes : array, shape (n, d)
        World hole poses.
    start : array, shape (d,)
        World start (the search frame origin at execution).
    methods : dict
        ``{label: (method, params)}`` with ``method`` in ``lmc_learning.search.METHODS`` and ``params``
        for :meth:`SearchLearner.plan` (``n_samples`` is passed for TSHIX).
    capture_radius, speed, time_budget, yaw_speed, yaw_tolerance : float
        See :func:`kinematic_trial` (m, m/s, s, rad/s, rad).
    rng : numpy.random.Generator or None
        None = ``default_rng(0)``; each method gets its own child generator so adding a method does not
        change the others' draws.
    workspace : (lo, hi) or None
    keep_paths : bool
        Keep each trial's waypoints under ``"paths"`` (for plots).

    Returns
    -------
    report : dict
        ``{label: {"method", "params", "success_rate", "trials", "mean_time", "results": [{"hole",
        "success", "time", "path_length"}], ["paths"]}}``; ``mean_time`` is over the successes (s).
    """
    rng = np.random.default_rng(0) if rng is None else rng
    children = rng.spawn(len(methods))
    report = {}
    for (label, (method, params)), child in zip(methods.items(), children):
        params = dict(params)
        n_samples = params.pop("n_samples", 300)
        results, paths, wp = [], [], None
        for hole in np.asarray(holes, dtype=float):
            if wp is None or method in ("tshix", "random"):
                wp = learner.plan(method, n_samples=n_samples, rng=child, start_xy=start, **params)
            r = kinematic_trial(wp, hole, capture_radius, speed, time_budget, yaw_speed, yaw_tolerance,
                                workspace)
            results.append({"hole": hole.tolist(), "success": r["success"], "time": r["time"],
                            "path_length": r["path_length"]})
            if keep_paths:
                paths.append(wp)
        ok = [r for r in results if r["success"]]
        report[label] = {"method": method, "params": {"n_samples": n_samples, **params} if method == "tshix"
                         else params, "success_rate": len(ok) / max(1, len(results)), "trials": len(results),
                         "mean_time": float(np.mean([r["time"] for r in ok])) if ok else None,
                         "results": results}
        if keep_paths:
            report[label]["paths"] = paths
    return report
