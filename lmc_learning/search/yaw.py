"""The yaw stage of the staged 3-D search: where the rotation search happens and a growing sweep over it."""
from __future__ import annotations

import numpy as np


def rotation_prior(distribution, min_yaw_std=0.02):
    """``(mean, std)`` of the yaw (rad, search frame) where the rotation search happens.

    The components whose yaw std exceeds ``min_yaw_std`` are the rotation search of the demonstrations (the
    translation components keep the yaw still, std of a few mrad); their yaw marginal is summarised by the
    law of total variance. Without such a component the whole mixture's yaw marginal is used.
    """
    if distribution.dim != 3:
        raise ValueError(f"rotation_prior needs an (x, y, yaw) distribution, got dim {distribution.dim}")
    std = np.sqrt(distribution.covariances[:, 2, 2])
    sel = std > min_yaw_std
    if not sel.any():
        sel = np.ones_like(sel)
    w = distribution.weights[sel] / distribution.weights[sel].sum()
    mu = distribution.means[sel, 2]
    mean = float(w @ mu)
    var = float(w @ (std[sel] ** 2) + w @ (mu - mean) ** 2)
    return mean, float(np.sqrt(var))


def yaw_sweep(yaw_now, center, std, n_std=3):
    """Waypoints (rad) of a 1-D search about ``center``: from ``yaw_now`` to the centre, then out and back
    with growing amplitude, ``center ± k std`` for k = 1..``n_std``, the side nearer the start first.

    The first-order search for a unimodal prior: every amplitude is covered before a larger one, so the
    expected time to reach the true yaw grows with its distance from the centre, not with the sweep's
    length. Returns an array of shape (2 n_std + 2,).
    """
    if not std > 0:
        raise ValueError(f"yaw_sweep: std must be > 0, got {std!r}")
    first = 1.0 if yaw_now >= center else -1.0
    out = [float(yaw_now), float(center)]
    for k in range(1, int(n_std) + 1):
        out += [center + first * k * std, center - first * k * std]
    return np.asarray(out, float)
