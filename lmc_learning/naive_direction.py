"""The naive desired direction: the direction of ``-F_m`` taken as the teacher's intention.

With the F/T sensor between the wrist and the tool (the handle on the wrist side, thesis Fig. 3.1a) the sensor
measures the sum of the environment's forces (thesis eq. 3.1), ``F_m = F_N + F_mu`` while sliding, not the
teacher's push. Reading ``-F_m`` as the intention (the assumption the thesis' first publication made, §3.4)
gives the normal force turned by friction: on a plate of slope ``theta`` with friction ``mu`` and a push
straight down, ``-F_m`` lies ``theta - atan(mu)`` from the push. This module computes that estimate so the
bias study (:mod:`lmc.bench.bias`) can put it beside the LMC learner's sector vote.

Pure numpy, world frame, SI units.
"""
from __future__ import annotations

import numpy as np

__all__ = ["contact_samples", "naive_direction", "angle_deg", "error_stats"]


def contact_samples(t, force_world, force_threshold=1.5, impact_skip_s=0.02):
    """Samples in contact, without the impact right after each contact onset.

    Parameters
    ----------
    t : array, shape (n,)
        Sample times, s (increasing).
    force_world : array, shape (n, 3)
        Force the environment applies to the tool, world frame, N.
    force_threshold : float
        ``|F_m|`` (N) above which a sample is in contact (the LMC learner's default, 1.5 N).
    impact_skip_s : float
        Time (s) after each contact onset left out: a rigid impact spikes the force for a few ms.

    Returns
    -------
    mask : array of bool, shape (n,)
    """
    t = np.asarray(t, float)
    F = np.asarray(force_world, float)
    on = np.isfinite(F).all(axis=1)
    on[on] = np.linalg.norm(F[on], axis=1) > force_threshold
    mask = on.copy()
    onsets = np.flatnonzero(on & ~np.concatenate([[False], on[:-1]]))
    for i in onsets:
        mask[i:np.searchsorted(t, t[i] + impact_skip_s, side="left")] = False
    return mask


def naive_direction(t, force_world, force_threshold=1.5, impact_skip_s=0.02):
    """Unit mean of ``-F_m / |F_m|`` over the contact samples of one demonstration.

    Each sample counts once whatever its force magnitude (a hard press must not outweigh a light slide),
    as a direction estimate from unit sectors would.

    Parameters
    ----------
    t : array, shape (n,)
        Sample times, s.
    force_world : array, shape (n, 3)
        Force the environment applies to the tool, world frame, N.
    force_threshold, impact_skip_s : float
        See :func:`contact_samples`.

    Returns
    -------
    direction : array, shape (3,), or None
        Unit vector, world frame; None when no sample is in contact.
    n_used : int
        Contact samples averaged.
    """
    F = np.asarray(force_world, float)
    m = contact_samples(t, F, force_threshold, impact_skip_s)
    if not m.any():
        return None, 0
    u = -F[m] / np.linalg.norm(F[m], axis=1, keepdims=True)
    s = u.sum(axis=0)
    n = np.linalg.norm(s)
    return (s / n if n > 0 else None), int(m.sum())


def angle_deg(a, b):
    """Angle between two vectors (any length > 0), deg; NaN when either is None."""
    if a is None or b is None:
        return float("nan")
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    c = float(a @ b) / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def error_stats(errors_deg):
    """Mean, standard deviation, variance and range of direction errors (deg); NaNs (no estimate) counted apart.

    Parameters
    ----------
    errors_deg : sequence of float
        Per-demonstration angle errors, deg; NaN where the estimator gave no direction.

    Returns
    -------
    dict
        ``n``, ``n_without_estimate``, ``mean_deg``, ``std_deg`` (sample, ddof 1), ``variance_deg2`` (its
        square), ``median_deg``, ``min_deg``, ``max_deg`` (None when no estimate exists).
    """
    e = np.asarray(errors_deg, float)
    ok = e[np.isfinite(e)]
    out = {"n": int(len(e)), "n_without_estimate": int(len(e) - len(ok))}
    if len(ok) == 0:
        return {**out, **{k: None for k in ("mean_deg", "std_deg", "variance_deg2", "median_deg", "min_deg",
                                               "max_deg")}}
    std = float(np.std(ok, ddof=1)) if len(ok) > 1 else 0.0
    return {**out, "mean_deg": round(float(ok.mean()), 3), "std_deg": round(std, 3),
            "variance_deg2": round(std * std, 3), "median_deg": round(float(np.median(ok)), 3),
            "min_deg": round(float(ok.min()), 3), "max_deg": round(float(ok.max()), 3)}
