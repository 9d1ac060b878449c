"""How sure the LMC learner is: a probability per compliant-axis count, a 95 % cone for the desired direction
and for the compliant axes, and the next demonstration to ask for when the count is undetermined.

Compliant-axis count (:func:`axis_count_posterior`)
---------------------------------------------------
The data are the per-demonstration mean motion directions ``psi_j`` (unit-vector means, length <= 1), taken
in the ``p``-dimensional space the count is decided in (the plane orthogonal to the desired direction,
``p = 2``, or all of 3-D without one). A hypothesis is a ``d``-dimensional compliant subspace ``U``:

* along ``U`` the environment moved the tool freely: each component of ``psi_j`` there is uniform on
  ``[-1, 1]`` (density 1/2; ``|psi_j| <= 1``, so no scale is chosen);
* across ``U`` (the stiff directions ``W``) only noise: ``W psi_j ~ N(0, s_j^2 I)`` with
  ``s_j^2 = c_j + sigma^2``: ``c_j`` the variance of demonstration ``j``'s mean along its quietest direction
  (the smallest eigenvalue of the covariance of the mean from its own samples, with the effective sample
  size of autocorrelated samples, :func:`mean_direction_covariance`; along a compliant axis the spread of a
  demonstration is its motion, not noise), and ``sigma`` the teacher's systematic deviation of a whole
  demonstration from the intention (``LMCLearner.sigma``).

The evidence of ``d`` averages the likelihood over the orientations of ``U`` (uniform: a grid of angles in
the plane, a Fibonacci grid of axes or plane normals in 3-D); the count's probability is the evidence
normalised over ``d = 0 .. p`` (uniform prior). ``C_j`` is the variance of a mean over ``n_j / tau_j``
independent samples (``tau`` the integrated autocorrelation time,
:func:`lmc_learning.hmm.selection.autocorrelation_time`), so recording the same motion at 100 or 1000 Hz
gives the same answer; ``psi_j`` are directions, so the force scale does not enter.

3-DoF compliance (:func:`three_dof_probability`) is decided by the environment's work surplus; its
probability is that of the surplus exceeding the minimum under a normal law with the autocorrelation-
corrected standard error of the summed work.

Desired direction (:func:`direction_cone`)
------------------------------------------
The same per-demonstration noise of a mean direction, across the desired direction, times an empirical
factor (:data:`DIRECTION_CONE_SCALE`) measured on generated cases apart from those that check it. A block
bootstrap of the vote was tried first and rejected: re-solving the intersection of resampled sectors can
only see constraints that were observed, and its cone held the truth in 40 % of 40 cases, with an error
ratio spread 5 times wider than this statistic's.

Next demonstration (:func:`suggest_start`)
------------------------------------------
When the two most probable counts are ``d_lo < d_hi``, the disputed direction is the weakest axis of the
``d_hi`` fit: compliant under one policy, stiff under the other. Their predicted motions differ most when
the environment gets a chance to move the tool along it, so the suggested start is the demonstrations' mean
start moved along that direction by their spread of starts.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.special import logsumexp, ndtr

from lmc_learning.hmm.selection import autocorrelation_time
from lmc_learning.lmc.geometry import any_perpendicular, unit

__all__ = ["DIRECTION_CONE_SCALE", "SIGMA_RANGE", "sigma_grid", "mean_direction_covariance", "AxisCountPosterior",
           "axis_count_posterior", "three_dof_probability", "direction_cone", "credible_counts", "suggest_start",
           "hemisphere_grid"]

DIRECTION_CONE_SCALE = 2.63
"""The 95 % direction cone over the per-demonstration standard error ``s`` (:func:`direction_cone`): the 95 %
quantile of (error / s) over 120 generated cases (``benchmarks/calibration_confidence.py --fit-scale --seed 1
--cases 120``: 2.626), a seed set apart from the one the calibration table reports (docs/LEARNING.md,
"Confidence"). An isotropic
2-D normal error would give 1.73; the vote's error has heavier tails than a mean's."""

_LOG_HALF = float(np.log(0.5))

SIGMA_RANGE = (0.005, 0.1)
"""Prior range of a teacher's systematic deviation of a demonstration's mean direction beyond its own noise,
unit-vector units (0.3-5.7 deg; the upper end is ``LMCLearner.sigma``, the learner passes
``(sigma / 20, sigma)``): the data choose within it (the evidence is averaged over it, log-uniform). A wider
range lets "no compliant axis, a sloppy teacher" explain four funnel slides of 0.45 each as noise."""


def mean_direction_covariance(u):
    """Mean of one demonstration's unit motion directions and the covariance of that mean.

    The residuals are split along the principal axes of their covariance; along each, the variance of the
    mean is ``lambda_k tau_k / n`` with ``tau_k`` the integrated autocorrelation time of the standardised
    residual (:func:`lmc_learning.hmm.selection.autocorrelation_time`), i.e. ``n / tau_k`` effective samples.

    Parameters
    ----------
    u : array, shape (n, 3)
        Unit motion directions of the moving samples, in time order, world frame.

    Returns
    -------
    mean : array, shape (3,)
    cov : array, shape (3, 3)
        Covariance of ``mean`` (unit-vector units squared), symmetric PSD; zeros with fewer than 2 samples.
    tau : float
        Largest autocorrelation time over the axes, samples (>= 1).
    """
    u = np.asarray(u, dtype=float).reshape(-1, 3)
    n = len(u)
    if n < 2:
        return (u.mean(0) if n else np.zeros(3)), np.zeros((3, 3)), 1.0
    mean = u.mean(0)
    r = u - mean
    lam, V = np.linalg.eigh(r.T @ r / (n - 1))
    taus = np.ones(3)
    for k in range(3):
        if lam[k] > 1e-14:
            taus[k] = autocorrelation_time([(r @ V[:, k] / np.sqrt(lam[k]))[:, None]])
    cov = (V * (np.clip(lam, 0.0, None) * taus / n)) @ V.T
    return mean, 0.5 * (cov + cov.T), float(taus.max())


def hemisphere_grid(n):
    """``n`` unit vectors spread evenly over the upper hemisphere (``z >= 0``), a Fibonacci lattice; shape (n, 3).
    Axes and plane normals are sign-free, so a hemisphere covers them all once."""
    k = np.arange(n) + 0.5
    z = 1.0 - k / n
    r = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    phi = k * np.pi * (3.0 - np.sqrt(5.0))
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def _log_normal(x, S):
    """log N(x | 0, S) for stacked x (..., m) and S (..., m, m), m = 1 or 2 (closed forms, vectorised)."""
    m = x.shape[-1]
    if m == 1:
        v = S[..., 0, 0]
        return -0.5 * (np.log(2 * np.pi * v) + x[..., 0] ** 2 / v)
    a, b, c = S[..., 0, 0], S[..., 0, 1], S[..., 1, 1]
    det = a * c - b * b
    q = (c * x[..., 0] ** 2 - 2 * b * x[..., 0] * x[..., 1] + a * x[..., 1] ** 2) / det
    return -0.5 * (2 * np.log(2 * np.pi) + np.log(det) + q)


@dataclass
class AxisCountPosterior:
    """Result of :func:`axis_count_posterior`.

    Attributes
    ----------
    p : dict {d: float}
        Probability of each count ``d = 0 .. p_dim`` (sums to 1).
    log_evidence : dict {d: float}
        Log marginal likelihood of each count (nats).
    axes : dict {d: array (d, 3)}
        Most probable compliant axes of each count, world frame.
    axes_cone_deg : dict {d: float}
        95 % cone of the compliant subspace's tilt (of the axis for a single axis, of the stiff normal for a
        plane in 3-D); 0 when the count fixes the subspace (``d = 0`` or ``d = p_dim``).
    p_dim : int
        2 (a desired direction was given) or 3.
    basis : array, shape (p_dim, 3)
        Rows spanning the space the count is decided in, world frame.
    """

    p: dict
    log_evidence: dict
    axes: dict
    axes_cone_deg: dict
    p_dim: int
    basis: np.ndarray = field(repr=False)

    @property
    def best(self):
        """The most probable count (the smaller one on a tie)."""
        return min(self.p, key=lambda d: (-self.p[d], d))


def _cone_of_posterior(logw, cos_to_best, level=0.95):
    """Smallest angle (deg) around the best orientation holding ``level`` of the posterior mass."""
    w = np.exp(logw - logw.max())
    w /= w.sum()
    ang = np.rad2deg(np.arccos(np.clip(np.abs(cos_to_best), 0.0, 1.0)))
    order = np.argsort(ang)
    cum = np.cumsum(w[order])
    return float(ang[order][min(np.searchsorted(cum, level), len(ang) - 1)])


def axis_count_posterior(psi, psi_cov, desired_direction=None, sigma=SIGMA_RANGE, n_angles=360, n_axes3=2000):
    """Probability of each compliant-axis count from the mean motion directions (module docstring).

    Parameters
    ----------
    psi : array, shape (J, 3)
        Mean unit motion direction per demonstration, world frame.
    psi_cov : array, shape (J, 3, 3)
        Covariance of each mean (:func:`mean_direction_covariance`).
    desired_direction : array, shape (3,) or None
        Unit, world frame: the count is decided in the plane orthogonal to it (``p_dim = 2``, ``d <= 2``).
    sigma : float or (float, float)
        Systematic deviation of a demonstration's mean direction from the intention (unit-vector units;
        0.1 ~ 6 deg), added to every stiff direction's variance; a range: averaged over it, log-uniform
        (:func:`sigma_grid`; default :data:`SIGMA_RANGE`).
    n_angles, n_axes3 : int
        Orientation grid: angles over [0, pi) in the plane; axes over the hemisphere in 3-D.

    Returns
    -------
    AxisCountPosterior
    """
    psi = np.asarray(psi, dtype=float).reshape(-1, 3)
    C = np.asarray(psi_cov, dtype=float).reshape(-1, 3, 3)
    J = len(psi)
    if desired_direction is not None:
        dd = unit(desired_direction)
        e1 = any_perpendicular(dd[None])[0]
        B = np.vstack([e1, np.cross(dd, e1)])
    else:
        B = np.eye(3)
    p_dim = len(B)
    X = psi @ B.T  # (J, p)
    # the noise of a mean is taken isotropic at its quietest direction: along a compliant axis the
    # demonstration's own spread is its motion (descent, then slide), not noise
    floor = np.linalg.eigvalsh(np.einsum("ia,jab,kb->jik", B, C, B))[:, 0].clip(0.0, None)
    sig = np.atleast_1d(sigma_grid(sigma))
    s2 = floor[None, :] + sig[:, None] ** 2  # (K, J)
    x2 = (X ** 2).sum(1)  # (J,)

    def marg(ll):  # (K, ...) -> the average over the sigma grid (uniform in log sigma)
        return logsumexp(ll, axis=0) - np.log(len(sig))

    def stiff(r2, m):  # log N of residuals with squared norms r2 (J, ...) in m stiff dimensions, per sigma
        v = s2.reshape(s2.shape + (1,) * (np.ndim(r2) - 1))
        return (-0.5 * m * np.log(2 * np.pi * v) - r2[None] / (2 * v)).sum(1)

    logev, axes, cones = {}, {}, {}
    logev[0] = float(marg(stiff(x2, p_dim)))
    axes[0], cones[0] = np.zeros((0, 3)), 0.0
    logev[p_dim] = J * p_dim * _LOG_HALF
    axes[p_dim], cones[p_dim] = B.copy(), 0.0
    if p_dim == 2:
        phi = np.linspace(0.0, np.pi, n_angles, endpoint=False)
        U = np.column_stack([np.cos(phi), np.sin(phi)])  # (G, 2) compliant
        xw = X @ np.column_stack([-np.sin(phi), np.cos(phi)]).T  # (J, G) stiff component
        ll = J * _LOG_HALF + marg(stiff(xw ** 2, 1))  # (G,)
        logev[1] = float(logsumexp(ll) - np.log(len(ll)))
        g = int(np.argmax(ll))
        axes[1] = (U[g] @ B)[None]
        cones[1] = max(_cone_of_posterior(ll, U @ U[g]), 90.0 / n_angles)
    else:
        N = hemisphere_grid(n_axes3)  # (G, 3)
        spacing = float(np.rad2deg(np.sqrt(2 * np.pi / n_axes3)))
        xn2 = (X @ N.T) ** 2  # (J, G)
        # d = 1: axis n compliant, the plane orthogonal to it stiff; d = 2: the plane compliant, n stiff
        ll1 = J * _LOG_HALF + marg(stiff(np.clip(x2[:, None] - xn2, 0.0, None), 2))
        ll2 = 2 * J * _LOG_HALF + marg(stiff(xn2, 1))
        E1 = any_perpendicular(N)
        for d, ll in ((1, ll1), (2, ll2)):
            logev[d] = float(logsumexp(ll) - np.log(len(ll)))
            g = int(np.argmax(ll))
            cones[d] = max(_cone_of_posterior(ll, N @ N[g]), 0.5 * spacing)
            axes[d] = N[g][None] if d == 1 else np.vstack([E1[g], np.cross(N[g], E1[g])])
    ds = sorted(logev)
    lv = np.array([logev[d] for d in ds])
    pr = np.exp(lv - logsumexp(lv))
    return AxisCountPosterior(p={d: float(v) for d, v in zip(ds, pr)}, log_evidence=logev, axes=axes,
                              axes_cone_deg=cones, p_dim=p_dim, basis=B)


def sigma_grid(sigma, n=9):
    """The teacher-deviation values the evidence is averaged over: ``sigma`` itself for a number, ``n``
    log-spaced values for a range ``(lo, hi)`` (a log-uniform prior), unit-vector units."""
    if np.ndim(sigma) == 0:
        return np.array([float(sigma)])
    lo, hi = (float(v) for v in sigma)
    return np.geomspace(lo, hi, n)


def three_dof_probability(work, min_work):
    """Probability that the environment's work surplus exceeds ``min_work`` (the 3-DoF test).

    The surplus is ``W = sum_t w_t`` over all demonstrations; its standard error is ``std(w) sqrt(n tau)``
    with ``tau`` the autocorrelation time of ``w`` (samples, pooled over the demonstrations), so it does not
    depend on the sample rate.

    Parameters
    ----------
    work : list of array, shape (n_j,)
        Per-interval virtual work, J (or N m rad), in time order, one array per demonstration.
    min_work : float
        J.

    Returns
    -------
    p : float
        In [0, 1].
    """
    seqs = [np.asarray(w, dtype=float) for w in work if len(w)]
    w = np.concatenate(seqs) if seqs else np.zeros(0)
    sd = float(w.std()) if len(w) > 1 else 0.0
    if sd <= 0.0:
        return float(w.sum() > min_work)
    tau = autocorrelation_time([((z - w.mean()) / sd)[:, None] for z in seqs])
    se = sd * np.sqrt(len(w) * tau)
    return float(ndtr((w.sum() - min_work) / se))


def direction_cone(psi_cov, desired_direction, scale=None):
    """95 % cone (deg) around a desired direction from the demonstrations' own noise.

    ``s = sqrt(2 mean_j c_j)``: the RMS (2-D) standard error of one demonstration's mean direction across
    the desired direction, ``c_j`` its variance along the quietest direction orthogonal to it (as in
    :func:`axis_count_posterior`; effective samples from the autocorrelation time, so the cone does not
    depend on the sample rate). The cone is ``scale * s``. The sector vote's error does not shrink like a
    mean's with more demonstrations (the Chebyshev centre rests on the tightest sectors, not on an average),
    so ``s`` is per demonstration, not divided by ``sqrt(J)``.

    Parameters
    ----------
    psi_cov : array, shape (J, 3, 3)
        Covariance of each moving demonstration's mean direction (:func:`mean_direction_covariance`).
    desired_direction : array, shape (3,)
        Unit, world frame.
    scale : float or None
        None: :data:`DIRECTION_CONE_SCALE`.

    Returns
    -------
    cone_deg : float
    """
    C = np.asarray(psi_cov, dtype=float).reshape(-1, 3, 3)
    if not len(C):
        return float("nan")
    dd = unit(desired_direction)
    e1 = any_perpendicular(dd[None])[0]
    B = np.vstack([e1, np.cross(dd, e1)])
    floor = np.linalg.eigvalsh(np.einsum("ia,jab,kb->jik", B, C, B))[:, 0].clip(0.0, None)
    k = DIRECTION_CONE_SCALE if scale is None else float(scale)
    return float(np.rad2deg(k * np.sqrt(2.0 * floor.mean())))


def credible_counts(p, level):
    """The most probable counts whose probabilities add up to ``level``, as a sorted list (fewest first).

    Parameters
    ----------
    p : dict {d: float}
    level : float
        In (0, 1].
    """
    order = sorted(p, key=lambda d: (-p[d], d))
    out, total = [], 0.0
    for d in order:
        out.append(d)
        total += p[d]
        if total >= level - 1e-12:
            break
    return sorted(out)


def suggest_start(post, psi, starts, d_lo, d_hi):
    """Where the next demonstration should start to tell ``d_lo`` from ``d_hi`` compliant axes.

    Parameters
    ----------
    post : AxisCountPosterior
    psi : array, shape (J, 3)
        Mean motion directions, world frame.
    starts : array, shape (J, 3)
        Start positions of the demonstrations, world frame, m.
    d_lo, d_hi : int
        The two hypotheses, ``d_lo < d_hi``.

    Returns
    -------
    start_position : array, shape (3,)
        World frame, m.
    disputed_axis : array, shape (3,)
        Unit, world frame: compliant under ``d_hi``, stiff under ``d_lo``.
    """
    starts = np.asarray(starts, dtype=float).reshape(-1, 3)
    A_hi = np.asarray(post.axes[d_hi], float).reshape(-1, 3)
    A_lo = np.asarray(post.axes[d_lo], float).reshape(-1, 3)
    # the direction of the d_hi subspace farthest from the d_lo subspace
    P_lo = A_lo.T @ A_lo if len(A_lo) else np.zeros((3, 3))
    R = A_hi - A_hi @ P_lo
    _, s, Vt = np.linalg.svd(R)
    e = unit(Vt[0])
    e = e * (np.sign(e[np.argmax(np.abs(e))]) or 1.0)
    c = starts.mean(0)
    spread = float(np.sqrt(((starts - c) ** 2).sum(1).mean()))
    spread = max(spread, 0.01)
    # toward the side the demonstrations did not move to along it (the unexplored side)
    side = -np.sign(float(np.asarray(psi, float) @ e @ np.ones(len(psi)))) or 1.0
    return c + side * spread * e, e
