"""Uncertainty of benchmark figures: Wilson score intervals for success rates.

The Wilson interval keeps its coverage near the nominal level at rates near 0 or 1 and at small n, where
the normal ("Wald") interval collapses to a point (29/30 would read 97 % ± 6 %, 30/30 as 100 % ± 0).
"""
from __future__ import annotations

import math

__all__ = ["wilson_interval", "rate_with_ci", "intervals_overlap"]

Z95 = 1.959963984540054  # two-sided 95 % standard-normal quantile


def wilson_interval(successes, trials, z=Z95):
    """Wilson score interval of a binomial proportion.

    Parameters
    ----------
    successes : int
        0 <= successes <= trials.
    trials : int
        >= 0; with 0 trials the interval is the whole range (0, 1).
    z : float
        Standard-normal quantile (1.96 for 95 %).

    Returns
    -------
    (lo, hi) : tuple of float
        Bounds in [0, 1].
    """
    n, k = int(trials), int(successes)
    if n < 0 or not 0 <= k <= max(n, 0):
        raise ValueError(f"wilson_interval: expected 0 <= successes <= trials, got {k} of {n}")
    if n == 0:
        return 0.0, 1.0
    p = k / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    # exact at the ends: 0 successes has lo = 0, all successes hi = 1 (rounding would leave 1e-17)
    lo = 0.0 if k == 0 else max(0.0, centre - half)
    hi = 1.0 if k == n else min(1.0, centre + half)
    return lo, hi


def rate_with_ci(successes, trials, digits=4):
    """``{"success_rate": k/n, "ci95": [lo, hi]}`` (rounded), the shape every bench JSON uses."""
    lo, hi = wilson_interval(successes, trials)
    rate = successes / trials if trials else None
    return {"success_rate": None if rate is None else round(rate, digits),
            "ci95": [round(lo, digits), round(hi, digits)]}


def intervals_overlap(a, b):
    """True if the closed intervals ``a = (lo, hi)`` and ``b`` share a point."""
    return a[0] <= b[1] and b[0] <= a[1]
