"""Learned search for holes without a chamfer (thesis ch. 5, METHODS §4): TSHIX and its baselines.

The pipeline, each step a pure function below:

1. **Search frame** (:func:`search_frame_points`): every demonstration is expressed relative to its own
   *start* (the first sample in contact with the surface while searching), not to the goal, because the
   goal is what the executor does not know. Axes stay parallel to the world axes; in the 3-D variant the
   third coordinate is the tool's yaw about world z relative to its yaw at the start.
2. **Search points** (:func:`search_mask`): samples pressed onto the surface (normal force above a
   threshold) and not yet dropped into the hole (height within ``drop_depth`` of the contact height).
   They are thinned by arc length (:func:`thin_by_arclength`) so that dwelling does not weigh more than
   moving.
3. **Exploration distribution** (:func:`fit_exploration_distribution`): a Gaussian, or a Gaussian
   mixture fitted by EM (:func:`gmm_fit`) where BIC prefers it. The points are trajectory samples and
   strongly autocorrelated, so BIC uses an *effective* sample count (:func:`effective_sample_size`) and
   the log-likelihood scaled to it; with the raw count every wandering path looks multimodal.
4. **TSHIX** (:func:`plan_tshix`): ``n_samples`` draws from the distribution, an open TSP path from the
   start through all of them (LKH via ``elkai``; nearest neighbour + 2-opt if it raises), resampled by arc
   length and smoothed with a Savitzky-Golay filter.
5. **Pose-invariant dynamics** (:class:`PoseInvariantDynamics`, eq. 5.3): a joint Gaussian
   ``N(Δs, a | μ, Σ)`` of the state change over ``dt`` and the teacher's wrench ``a = [-F, -T]``
   (``F``, ``T`` = what the environment applies to the tool); conditioning on the planned ``Δs``
   (:func:`condition_gaussian`) gives the feed-forward ``F_f, T_f`` for the impedance law (eq. 2.3).

Baselines sharing the planner interface ``plan_x(distribution_or_region, start_xy, rng, **params) ->
waypoints (m, d)`` in the world frame: ergodic coverage (:func:`plan_ergodic`, spectral multiscale
coverage feedback law of Mathew & Mezić 2011 at a bounded speed), Archimedean spiral
(:func:`plan_spiral`, 2-D) and a random walk (:func:`plan_random_walk`). :func:`time_parametrize` and
:func:`sample_path` turn any of them into a timed path at the same speed limits.

Conventions: ``d`` is 2 (state ``(x, y)``, m) or 3 (``(x, y, yaw)``, m, m, rad). "Search frame" =
world axes, origin at the start (and yaw relative to the start yaw). Quaternions are ``(x, y, z, w)``.
No rclpy here.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.signal import savgol_filter
from scipy.spatial.transform import Rotation

from lmc_msgs_py.policy import PolicyError

#: largest integer edge weight handed to LKH (x PRECISION 100 must stay far below 2**31)
_LKH_MAX_WEIGHT = 100_000

METHODS = ("tshix", "ergodic", "spiral", "random")
STATE_NAMES = {2: ("x", "y"), 3: ("x", "y", "yaw")}
WRENCH_NAMES = ("-F_x", "-F_y", "-F_z", "-T_x", "-T_y", "-T_z")

#: default translation speed of every planner's time-parametrisation, m/s
DEFAULT_SPEED = 0.01
#: default yaw speed, rad/s (3-D variant)
DEFAULT_YAW_SPEED = 0.2


# ----------------------------------------------------------------------------------------------------
# search frame and search points
# ----------------------------------------------------------------------------------------------------

def tool_yaw(quat_xyzw):
    """Yaw of the tool about world z, unwrapped.

    Parameters
    ----------
    quat_xyzw : array, shape (n, 4)
        Tool orientation in the world frame, quaternion in (x, y, z, w) order.

    Returns
    -------
    yaw : array, shape (n,)
        Angle of the tool's x axis projected on the world x-y plane, rad, unwrapped along the samples.
        Well defined for a tool pointing down (or up), the search posture.
    """
    x_axis = Rotation.from_quat(np.asarray(quat_xyzw, dtype=float)).apply([1.0, 0.0, 0.0])
    return np.unwrap(np.arctan2(x_axis[:, 1], x_axis[:, 0]))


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
        2: ``(x, y)`` in m; 3: ``(x, y, yaw)`` with yaw from :func:`tool_yaw`, rad.

    Returns
    -------
    states : array, shape (n, dim)
    """
    _check_dim(dim)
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


def _metric_scale(dim, yaw_scale):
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
    scale = _metric_scale(points.shape[1], yaw_scale)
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


# ----------------------------------------------------------------------------------------------------
# Gaussian mixtures (a small weighted EM)
# ----------------------------------------------------------------------------------------------------

def gaussian_logpdf(x, mean, cov):
    """Log density of a multivariate Gaussian.

    Parameters
    ----------
    x : array, shape (m, d)
    mean : array, shape (d,)
    cov : array, shape (d, d)
        Symmetric positive definite.

    Returns
    -------
    logp : array, shape (m,)
    """
    x = np.atleast_2d(np.asarray(x, dtype=float))
    d = x.shape[1]
    chol = np.linalg.cholesky(cov)
    z = np.linalg.solve(chol, (x - mean).T)
    return -0.5 * np.sum(z * z, axis=0) - np.sum(np.log(np.diag(chol))) - 0.5 * d * np.log(2 * np.pi)


def gmm_logpdf(x, weights, means, covariances):
    """Log density of a Gaussian mixture.

    Parameters
    ----------
    x : array, shape (m, d)
    weights : array, shape (K,)
        Sum to 1.
    means : array, shape (K, d)
    covariances : array, shape (K, d, d)

    Returns
    -------
    logp : array, shape (m,)
    """
    comp = np.stack([np.log(w) + gaussian_logpdf(x, mu, c)
                     for w, mu, c in zip(weights, means, covariances)], axis=1)
    top = comp.max(axis=1, keepdims=True)
    return (top + np.log(np.exp(comp - top).sum(axis=1, keepdims=True)))[:, 0]


def gmm_n_parameters(n_components, dim):
    """Free parameters of a full-covariance mixture: ``(K-1) + K d + K d (d+1) / 2`` (weights, means,
    covariances), the ``k`` of BIC.

    Parameters
    ----------
    n_components : int
    dim : int

    Returns
    -------
    k : int
    """
    return (n_components - 1) + n_components * dim + n_components * dim * (dim + 1) // 2


def gmm_fit(points, n_components, rng, sample_weight=None, max_iter=300, tol=1e-6, n_init=3,
            reg_covar=1e-3):
    """Fit a full-covariance Gaussian mixture by EM (k-means++ initialisation, best of ``n_init``).

    Parameters
    ----------
    points : array, shape (m, d)
    n_components : int
        K >= 1; K = 1 is the closed-form (weighted) mean and covariance.
    rng : numpy.random.Generator
    sample_weight : array, shape (m,) or None
        Non-negative weights, default all 1.
    max_iter : int
    tol : float
        Stop when the mean weighted log-likelihood changes by less than this.
    n_init : int
    reg_covar : float
        Added to every covariance as ``reg_covar**2 * diag(spread)``: a floor relative to the data's
        per-axis variance (``spread``), so a component cannot collapse on a few points.

    Returns
    -------
    weights : array, shape (K,)
    means : array, shape (K, d)
    covariances : array, shape (K, d, d)
    loglik : float
        Weighted total log-likelihood ``sum_i w_i log p(x_i)``.
    """
    x = np.asarray(points, dtype=float)
    m, d = x.shape
    w_s = np.ones(m) if sample_weight is None else np.asarray(sample_weight, dtype=float)
    if n_components < 1 or m < n_components:
        raise ValueError(f"gmm_fit: need at least {n_components} points for {n_components} components, got {m}")
    spread = np.average((x - np.average(x, axis=0, weights=w_s)) ** 2, axis=0, weights=w_s)
    floor = np.diag(np.maximum(spread, 1e-300) * reg_covar ** 2)

    def m_step(resp):
        nk = resp.T @ w_s + 1e-300
        means = (resp * w_s[:, None]).T @ x / nk[:, None]
        covs = np.empty((len(nk), d, d))
        for k in range(len(nk)):
            diff = x - means[k]
            covs[k] = (diff * (resp[:, k] * w_s)[:, None]).T @ diff / nk[k] + floor
        return nk / nk.sum(), means, covs

    if n_components == 1:
        wts, means, covs = m_step(np.ones((m, 1)))
        return wts, means, covs, float(w_s @ gaussian_logpdf(x, means[0], covs[0]))

    best = None
    for _ in range(max(1, n_init)):
        # k-means++ seeding, then a few Lloyd steps, as the initial responsibilities
        centers = [x[rng.choice(m, p=w_s / w_s.sum())]]
        for _k in range(1, n_components):
            d2 = np.min([np.sum((x - c) ** 2, axis=1) for c in centers], axis=0) * w_s
            centers.append(x[rng.choice(m, p=d2 / d2.sum())] if d2.sum() > 0 else x[rng.integers(m)])
        centers = np.array(centers)
        for _l in range(10):
            lab = np.argmin(((x[:, None, :] - centers[None]) ** 2).sum(-1), axis=1)
            centers = np.array([x[lab == k].mean(0) if np.any(lab == k) else centers[k]
                                for k in range(n_components)])
        resp = np.eye(n_components)[lab]
        wts, means, covs = m_step(resp)
        prev = -np.inf
        for _it in range(max_iter):
            comp = np.stack([np.log(wts[k]) + gaussian_logpdf(x, means[k], covs[k])
                             for k in range(n_components)], axis=1)
            top = comp.max(axis=1, keepdims=True)
            lse = top + np.log(np.exp(comp - top).sum(axis=1, keepdims=True))
            resp = np.exp(comp - lse)
            ll = float(w_s @ lse[:, 0])
            wts, means, covs = m_step(resp)
            if abs(ll - prev) < tol * w_s.sum():
                break
            prev = ll
        ll = float(w_s @ gmm_logpdf(x, wts, means, covs))
        if best is None or ll > best[3]:
            best = (wts, means, covs, ll)
    return best


@dataclass
class SearchDistribution:
    """Exploration distribution: a Gaussian mixture in the search frame (origin at the start).

    Attributes
    ----------
    weights : array, shape (K,)
    means : array, shape (K, d)
        m, m[, rad].
    covariances : array, shape (K, d, d)
    """

    weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray

    def __post_init__(self):
        self.weights = np.asarray(self.weights, dtype=float).reshape(-1)
        self.means = np.atleast_2d(np.asarray(self.means, dtype=float))
        self.covariances = np.asarray(self.covariances, dtype=float).reshape(
            len(self.weights), self.means.shape[1], self.means.shape[1])
        self.weights = self.weights / self.weights.sum()

    @property
    def dim(self):
        return self.means.shape[1]

    @property
    def mean(self):
        """array, shape (d,): mean of the mixture."""
        return self.weights @ self.means

    @property
    def cov(self):
        """array, shape (d, d): covariance of the mixture (law of total covariance)."""
        mu = self.mean
        diff = self.means - mu
        return np.einsum("k,kij->ij", self.weights, self.covariances) + (diff * self.weights[:, None]).T @ diff

    def logpdf(self, x):
        """array, shape (m,): log density at ``x`` (shape (m, d), search frame)."""
        return gmm_logpdf(np.atleast_2d(x), self.weights, self.means, self.covariances)

    def pdf(self, x):
        """array, shape (m,): density at ``x`` (shape (m, d), search frame)."""
        return np.exp(self.logpdf(x))

    def sample(self, n, rng):
        """array, shape (n, d): ``n`` draws in the search frame."""
        comp = rng.choice(len(self.weights), size=n, p=self.weights)
        out = np.empty((n, self.dim))
        for k in range(len(self.weights)):
            sel = comp == k
            out[sel] = rng.multivariate_normal(self.means[k], self.covariances[k], size=int(sel.sum()))
        return out

    def bounding_box(self, n_std=3.0):
        """(lo, hi), arrays of shape (d,): the box holding every component's mean ± ``n_std`` std."""
        std = np.sqrt(np.stack([np.diag(c) for c in self.covariances]))
        return (self.means - n_std * std).min(axis=0), (self.means + n_std * std).max(axis=0)

    def inside(self, x, n_std=3.0):
        """array of bool, shape (m,): within ``n_std`` Mahalanobis distance of at least one component."""
        x = np.atleast_2d(x)
        ok = np.zeros(len(x), dtype=bool)
        for mu, c in zip(self.means, self.covariances):
            diff = x - mu
            ok |= np.einsum("ij,ij->i", diff @ np.linalg.inv(c), diff) <= n_std ** 2
        return ok

    def marginal(self, axes):
        """The mixture over the state components ``axes`` (e.g. ``[0, 1]``: x, y of an x, y, yaw mixture)."""
        ax = np.asarray(axes, dtype=int)
        return SearchDistribution(self.weights.copy(), self.means[:, ax],
                                  self.covariances[:, ax][:, :, ax])

    def to_dict(self):
        return {"weights": self.weights.tolist(), "means": self.means.tolist(),
                "covariances": self.covariances.tolist()}

    @classmethod
    def from_dict(cls, block, where="search.distribution"):
        try:
            w = np.asarray(block["weights"], dtype=float).reshape(-1)
            mu = np.asarray(block["means"], dtype=float)
            cov = np.asarray(block["covariances"], dtype=float)
        except (KeyError, TypeError, ValueError) as exc:
            raise PolicyError(f"{where}: expected weights, means, covariances as numbers ({exc})") from exc
        if mu.ndim != 2 or mu.shape[1] not in (2, 3) or len(w) != len(mu):
            raise PolicyError(f"{where}.means: expected shape (K, 2|3) with K = len(weights) = {len(w)}, "
                              f"got {mu.shape}")
        d = mu.shape[1]
        if cov.shape != (len(w), d, d):
            raise PolicyError(f"{where}.covariances: expected shape {(len(w), d, d)}, got {cov.shape}")
        if np.any(w < 0) or w.sum() <= 0:
            raise PolicyError(f"{where}.weights: expected non-negative weights with a positive sum")
        for k, c in enumerate(cov):
            if not np.allclose(c, c.T, atol=1e-12) or np.linalg.eigvalsh(c).min() <= 0:
                raise PolicyError(f"{where}.covariances[{k}]: expected a symmetric positive definite matrix")
        return cls(w, mu, cov)


@dataclass
class SearchRegion:
    """A box in the search frame with a uniform distribution, for planners given a region instead of a
    learned distribution.

    Attributes
    ----------
    lo, hi : array, shape (d,)
        Corners, m, m[, rad].
    """

    lo: np.ndarray
    hi: np.ndarray

    def __post_init__(self):
        self.lo = np.asarray(self.lo, dtype=float)
        self.hi = np.asarray(self.hi, dtype=float)
        if self.lo.shape != self.hi.shape or self.lo.ndim != 1 or np.any(self.hi <= self.lo):
            raise ValueError(f"SearchRegion: expected lo < hi of equal shape (d,), got {self.lo} / {self.hi}")

    @property
    def dim(self):
        return len(self.lo)

    @property
    def mean(self):
        return 0.5 * (self.lo + self.hi)

    @property
    def cov(self):
        return np.diag((self.hi - self.lo) ** 2 / 12.0)

    def pdf(self, x):
        x = np.atleast_2d(x)
        inside = np.all((x >= self.lo) & (x <= self.hi), axis=1)
        return inside / np.prod(self.hi - self.lo)

    def sample(self, n, rng):
        return rng.uniform(self.lo, self.hi, size=(n, self.dim))

    def bounding_box(self, n_std=3.0):
        return self.lo.copy(), self.hi.copy()

    def inside(self, x, n_std=3.0):
        x = np.atleast_2d(x)
        return np.all((x >= self.lo) & (x <= self.hi), axis=1)


def fit_exploration_distribution(points, rng, max_components=3, n_effective=None, min_std=(1e-5, 1e-5, 1e-3)):
    """Exploration distribution over the search points: the mixture size K in 1..max_components with the
    lowest BIC.

    ``BIC(K) = k(K) ln n_eff - 2 (n_eff / m) sum_i log p(x_i)`` with ``k`` from :func:`gmm_n_parameters`:
    the log-likelihood of the ``m`` autocorrelated points is scaled to ``n_eff`` independent ones.

    Parameters
    ----------
    points : array, shape (m, d)
        Search points in the search frame (m, m[, rad]).
    rng : numpy.random.Generator
        For the EM initialisation.
    max_components : int
    n_effective : float or None
        Effective sample count for BIC; None uses ``m`` (independent points).
    min_std : sequence of float
        Per-axis floors (m, m, rad): a spread below them along any principal axis is a degenerate
        distribution.

    Returns
    -------
    distribution : SearchDistribution
    bic : dict
        ``{K: BIC}`` for every K tried.

    Raises
    ------
    ValueError
        Fewer than d + 1 points, or a degenerate spread (e.g. all points equal).
    """
    x = np.asarray(points, dtype=float)
    if x.ndim != 2 or x.shape[1] not in (2, 3):
        raise ValueError(f"search points: expected shape (m, 2|3), got {x.shape}")
    m, d = x.shape
    if m < d + 1:
        raise ValueError(f"search points: need at least {d + 1} points to fit a {d}-D Gaussian, got {m}")
    cov = np.cov(x.T)
    eig = np.linalg.eigvalsh(cov)
    floor = float(np.min(np.asarray(min_std, dtype=float)[:d]))
    if not np.all(np.isfinite(eig)) or np.sqrt(max(eig.min(), 0.0)) < floor:
        raise ValueError(
            f"degenerate exploration distribution: the {m} search points spread by "
            f"{np.sqrt(np.maximum(eig, 0)).round(7).tolist()} along their principal axes, below the "
            f"minimum {floor:g} (all points equal, or no motion along one axis"
            + ("; no yaw change: use dim=2)" if d == 3 else ")"))
    n_eff = float(m if n_effective is None else np.clip(n_effective, 1.0, m))
    bic = {}
    fits = {}
    for k in range(1, max_components + 1):
        if gmm_n_parameters(k, d) >= n_eff or k > m:
            break
        w, mu, c, ll = gmm_fit(x, k, rng)
        bic[k] = float(gmm_n_parameters(k, d) * np.log(n_eff) - 2.0 * (n_eff / m) * ll)
        fits[k] = (w, mu, c)
    best = min(bic, key=bic.get)
    return SearchDistribution(*fits[best]), bic


# ----------------------------------------------------------------------------------------------------
# timing shared by every planner
# ----------------------------------------------------------------------------------------------------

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


def _check_start(start_xy, dim, workspace=None):
    s = np.asarray(start_xy, dtype=float).reshape(-1)
    if s.shape != (dim,):
        raise ValueError(f"start_xy: expected shape ({dim},) to match the {dim}-D distribution, got {s.shape}")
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


def _clip_to_workspace(waypoints, workspace):
    if workspace is None:
        return waypoints
    lo, hi = (np.asarray(v, dtype=float)[:2] for v in workspace)
    out = waypoints.copy()
    out[:, :2] = np.clip(out[:, :2], lo, hi)
    return out


# ----------------------------------------------------------------------------------------------------
# TSHIX: samples -> TSP -> Savitzky-Golay
# ----------------------------------------------------------------------------------------------------

def _distance_matrix(points, scale):
    p = np.asarray(points, dtype=float) * scale
    return np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)


def open_path_length(points, order, scale=None):
    """float: length of the open path visiting ``points[order]`` in turn (m; yaw scaled by ``scale``)."""
    p = np.asarray(points, dtype=float)[np.asarray(order)]
    if scale is not None:
        p = p * scale
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def nearest_neighbour_2opt(dist, start_index=0, max_passes=100):
    """Open TSP path by nearest neighbour then 2-opt (the fallback solver).

    Parameters
    ----------
    dist : array, shape (n, n)
        Symmetric distances.
    start_index : int
        The path starts here; its end is free.
    max_passes : int

    Returns
    -------
    order : array of int, shape (n,)
        A permutation of ``0..n-1`` starting with ``start_index``.
    """
    n = len(dist)
    unvisited = np.ones(n, dtype=bool)
    order = [start_index]
    unvisited[start_index] = False
    for _ in range(n - 1):
        row = np.where(unvisited, dist[order[-1]], np.inf)
        nxt = int(np.argmin(row))
        order.append(nxt)
        unvisited[nxt] = False
    order = np.asarray(order)
    for _ in range(max_passes):
        improved = False
        for i in range(1, n - 1):
            a, b = order[i - 1], order[i]
            j = np.arange(i + 1, n)
            c = order[j]
            d_next = np.where(j + 1 < n, order[np.minimum(j + 1, n - 1)], -1)
            old = dist[a, b] + np.where(d_next >= 0, dist[c, np.maximum(d_next, 0)], 0.0)
            new = dist[a, c] + np.where(d_next >= 0, dist[b, np.maximum(d_next, 0)], 0.0)
            gain = old - new
            k = int(np.argmax(gain))
            if gain[k] > 1e-12 * max(1.0, dist[a, b]):
                jj = j[k]
                order[i:jj + 1] = order[i:jj + 1][::-1]
                improved = True
        if not improved:
            break
    return order


def lkh_tour(points, runs=1, max_trials=50, initial_period=50):
    """Closed TSP tour by LKH (``elkai``) on Euclidean coordinates.

    The TSPLIB problem is ``EUC_2D`` (d = 2) or ``EUC_3D`` (d = 3) with the coordinates scaled so the box
    diagonal is ``_LKH_MAX_WEIGHT`` integer units (LKH rounds each distance to an integer and multiplies it
    by its PRECISION, 100, in C ``int``: much larger values overflow and abort the whole process in an
    assertion, which no ``except`` can catch). The problem is handed to ``elkai._elkai.solve_problem``, the
    function elkai's public ``Coordinates2D.solve_tsp`` wraps, because only it takes LKH parameters:
    LKH's defaults (``MAX_TRIALS = n``, ``INITIAL_PERIOD = n/2``) took 0.7 s for 300 points here, 50/50
    takes 0.08 s and gave the same tour length on 300 and 500 Gaussian points. If that function is not
    there, the public ``Coordinates2D`` API is used (2-D only).

    Parameters
    ----------
    points : array, shape (n, d)
        Coordinates in one length unit (scale yaw before).
    runs, max_trials, initial_period : int
        LKH's RUNS, MAX_TRIALS, INITIAL_PERIOD.

    Returns
    -------
    tour : list of int, length n
        A cyclic order of ``0..n-1`` (no repeat of the first).
    """
    import elkai

    p = np.asarray(points, dtype=float)
    n, d = p.shape
    if n < 3:
        raise ValueError("LKH needs at least 3 points")
    if d not in (2, 3):
        raise ValueError(f"LKH tour: expected 2-D or 3-D points, got {d}-D")
    span = float(np.linalg.norm(p.max(axis=0) - p.min(axis=0)))
    if not span > 0:
        raise ValueError("all points coincide")
    q = np.rint((p - p.min(axis=0)) * (_LKH_MAX_WEIGHT / span)).astype(np.int64)
    low = getattr(getattr(elkai, "_elkai", None), "solve_problem", None)
    if low is None:
        if d != 2:
            raise RuntimeError("elkai without solve_problem: only 2-D tours")
        sol = elkai.Coordinates2D({i: (float(x), float(y)) for i, (x, y) in enumerate(q)}).solve_tsp(runs=runs)
        return [int(i) for i in sol[:-1]]
    params = (f"RUNS = {int(runs)}\nPROBLEM_FILE = :stdin:\nMAX_TRIALS = {int(max_trials)}\n"
              f"INITIAL_PERIOD = {int(initial_period)}\n")
    problem = (f"TYPE : TSP\nDIMENSION : {n}\nEDGE_WEIGHT_TYPE : EUC_{d}D\nNODE_COORD_SECTION\n"
               + "".join(f"{i + 1} " + " ".join(str(int(v)) for v in row) + "\n" for i, row in enumerate(q)))
    sol = low(params, problem)
    return [int(i) - 1 for i in sol]


def tsp_open_path(points, start_index=0, yaw_scale=0.05, runs=1):
    """Short open path from ``points[start_index]`` through all points (end free).

    LKH's closed tour (:func:`lkh_tour`) cut at the start, dropping the longer of the start's two tour
    edges: at most one edge longer than the optimal open path (a dummy node at distance 0 from the start
    would make it exact, but needs an explicit distance matrix, which made LKH 5-10 times slower). If LKH
    raises, or there are fewer than 3 points, the fallback is :func:`nearest_neighbour_2opt`.

    Parameters
    ----------
    points : array, shape (n, d)
        m, m[, rad].
    start_index : int
    yaw_scale : float
        Length equivalent of one radian of yaw in the distance, m/rad (d = 3).
    runs : int
        LKH runs.

    Returns
    -------
    order : array of int, shape (n,)
        Permutation of ``0..n-1`` starting with ``start_index``.
    solver : str
        ``"lkh"``, ``"nn+2opt"`` or ``"trivial"`` (one point).
    """
    p = np.asarray(points, dtype=float)
    n = len(p)
    if n == 1:
        return np.array([start_index]), "trivial"
    scaled = p * _metric_scale(p.shape[1], yaw_scale)
    try:
        tour = lkh_tour(scaled, runs)
        if sorted(tour) != list(range(n)):
            raise RuntimeError("LKH returned a tour that is not a permutation")
        k = tour.index(start_index)
        cyc = tour[k:] + tour[:k]  # starts at the start; its tour neighbours are cyc[1] and cyc[-1]
        if np.linalg.norm(scaled[cyc[1]] - scaled[start_index]) > np.linalg.norm(scaled[cyc[-1]] - scaled[start_index]):
            cyc = [cyc[0]] + cyc[1:][::-1]  # drop the longer edge: leave along the shorter one
        return np.asarray(cyc, dtype=int), "lkh"
    except Exception:  # noqa: BLE001 - any solver failure falls back, by design
        dist = _distance_matrix(p, _metric_scale(p.shape[1], yaw_scale))
        return nearest_neighbour_2opt(dist, start_index), "nn+2opt"


def resample_polyline(waypoints, spacing, yaw_scale=0.05):
    """Points at equal arc length along a polyline.

    Parameters
    ----------
    waypoints : array, shape (m, d)
    spacing : float
        m (yaw counted as ``yaw_scale`` m/rad).
    yaw_scale : float

    Returns
    -------
    resampled : array, shape (k, d)
        First and last waypoints included.
    """
    w = np.asarray(waypoints, dtype=float)
    scale = _metric_scale(w.shape[1], yaw_scale)
    seg = np.linalg.norm(np.diff(w * scale, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return w[:1].copy()
    keep = np.concatenate([[True], seg > 0])
    s_new = np.linspace(0.0, s[-1], max(2, int(np.ceil(s[-1] / spacing)) + 1))
    return np.column_stack([np.interp(s_new, s[keep], w[keep, j]) for j in range(w.shape[1])])


def savgol_smooth_path(waypoints, spacing, window, polyorder=3, yaw_scale=0.05):
    """Savitzky-Golay smoothing of a path resampled at equal arc length.

    Parameters
    ----------
    waypoints : array, shape (m, d)
        m, m[, rad].
    spacing : float
        Arc length between resampled points, m.
    window : float
        Filter window as an arc length, m; turned into an odd number of points >= polyorder + 2.
    polyorder : int
    yaw_scale : float
        m/rad, for d = 3.

    Returns
    -------
    smoothed : array, shape (k, d)
        ``mode="interp"``: the ends are fitted, not padded, so they stay close to the originals.
    """
    path = resample_polyline(waypoints, spacing, yaw_scale)
    n = len(path)
    win = int(round(window / spacing)) | 1
    win = max(win, polyorder + 2 + ((polyorder + 2) % 2 == 0))
    if n < win:
        return path
    return savgol_filter(path, win, polyorder, axis=0, mode="interp")


def plan_tshix(distribution, start_xy, rng, n_samples=300, spacing=0.25e-3, smooth_window=2e-3, polyorder=3,
               yaw_scale=0.05, tsp_runs=1, duration=None, speed=DEFAULT_SPEED, yaw_speed=DEFAULT_YAW_SPEED,
               workspace=None, n_shells=1, info=None):
    """TSHIX: sample the exploration distribution, order the samples by TSP, smooth the tour.

    Parameters
    ----------
    distribution : SearchDistribution or SearchRegion
        Search frame (origin at the start).
    start_xy : array, shape (d,)
        World state of the start (x, y[, yaw]), m[, rad]; the origin of the search frame.
    rng : numpy.random.Generator
    n_samples : int
        Number of samples N (thesis: success saturates from about 300).
    spacing : float
        Arc-length resolution of the output, m.
    smooth_window : float
        Savitzky-Golay window as an arc length, m.
    polyorder : int
    yaw_scale : float
        m/rad weight of yaw in the TSP distance and the arc length (d = 3).
    tsp_runs : int
    duration : float or None
        None (default, the thesis): one tour. A time budget in s: when a tour ends before it, another
        ``n_samples`` are drawn and toured from where the last one ended, until the path lasts
        ``duration`` at ``speed`` / ``yaw_speed``.
    speed, yaw_speed : float
        m/s, rad/s; only used with ``duration``.
    workspace : (lo, hi) or None
        World x-y box (m); the start must be inside, the path is clipped to it.
    n_shells : int
        1 (default, the thesis): one TSP tour over all N samples. K > 1: density-ordered tour -- the N samples
        are ranked by the distribution's density and split into K blocks of equal count (equal probability
        mass, growing area: the densest first), and each block is toured by TSP from where the previous one
        ended. The hole is distributed like the samples, so visiting the dense blocks first lowers the
        expected time to find it; an unordered tour reaches the centre at a random time.
    info : dict or None
        Filled with ``samples_world`` (N, d), ``tour_world`` (N+1, d), ``tsp_solver``, ``tour_length`` (m)
        of the first tour, and ``n_tours``.

    Returns
    -------
    waypoints : array, shape (m, d)
        World frame, starting near ``start_xy``.
    """
    start = _check_start(start_xy, distribution.dim, workspace)
    if n_samples < 1:
        raise ValueError(f"n_samples must be >= 1, got {n_samples}")
    if int(n_shells) < 1:
        raise ValueError(f"n_shells must be >= 1, got {n_shells}")
    here = np.zeros(distribution.dim)
    pieces, n_tours = [], 0
    while True:
        samples = distribution.sample(int(n_samples), rng)
        if n_shells > 1:
            rank = np.argsort(-distribution.pdf(samples), kind="stable")
            blocks = [samples[b] for b in np.array_split(rank, min(int(n_shells), len(samples)))]
        else:
            blocks = [samples]
        tours, cur = [], here
        for block in blocks:
            pts = np.vstack([cur[None], block])
            order, solver = tsp_open_path(pts, 0, yaw_scale, tsp_runs)
            tours.append(pts[order] if not tours else pts[order][1:])
            cur = pts[order][-1]
        tour = np.vstack(tours)
        smoothed = savgol_smooth_path(tour, spacing, smooth_window, polyorder, yaw_scale)
        if n_tours == 0 and info is not None:
            info.update(samples_world=samples + start, tour_world=tour + start, tsp_solver=solver,
                        tour_length=open_path_length(tour, np.arange(len(tour)),
                                                     _metric_scale(tour.shape[1], yaw_scale)))
        pieces.append(smoothed if n_tours == 0 else smoothed[1:])
        here = smoothed[-1]
        n_tours += 1
        path = np.vstack(pieces)
        if duration is None or time_parametrize(path, speed, yaw_speed)[-1] >= duration or n_tours >= 1000:
            break
    if info is not None:
        info["n_tours"] = n_tours
    return _clip_to_workspace(path + start, workspace)


# ----------------------------------------------------------------------------------------------------
# ergodic coverage (Mathew & Mezić spectral multiscale coverage)
# ----------------------------------------------------------------------------------------------------

@dataclass
class FourierDomain:
    """Cosine basis on a box: ``f_k(x) = prod_i cos(k_i π (x_i - lo_i) / L_i) / h_k`` with ``h_k`` making
    every ``f_k`` unit-norm over the box, ``k_i = 0..n_coeffs-1`` (integer wave numbers).

    Attributes
    ----------
    lo, hi : array, shape (d,)
        Box corners in the (scaled) planning coordinates, m.
    n_coeffs : int
        Wave numbers per axis; ``n_coeffs**d`` basis functions.
    """

    lo: np.ndarray
    hi: np.ndarray
    n_coeffs: int = 20
    k: np.ndarray = field(init=False)
    h: np.ndarray = field(init=False)

    def __post_init__(self):
        self.lo = np.asarray(self.lo, dtype=float)
        self.hi = np.asarray(self.hi, dtype=float)
        d = len(self.lo)
        self.k = np.arange(self.n_coeffs, dtype=float)
        length = self.hi - self.lo
        # h_k^2 = prod_i (L_i if k_i == 0 else L_i / 2), kept as a d-dim tensor
        per_axis = [np.where(self.k == 0, length[i], length[i] / 2) for i in range(d)]
        self.h = np.sqrt(_outer(per_axis))

    @property
    def dim(self):
        return len(self.lo)

    def _arg(self, x):
        x = np.atleast_2d(x)
        return (x - self.lo) / (self.hi - self.lo) * np.pi  # (m, d)

    def cos_terms(self, x):
        """array, shape (m, d, n_coeffs): cos(k π (x_i - lo_i) / L_i)."""
        return np.cos(self._arg(x)[:, :, None] * self.k)

    def coefficients(self, x):
        """array, shape (n_coeffs,)*d: time average of f_k over the (equally timed) samples x (m, d)."""
        c = self.cos_terms(x)
        m, d = c.shape[0], c.shape[1]
        letters = "abc"[:d]
        expr = ",".join(f"m{a}" for a in letters) + "->" + letters
        return np.einsum(expr, *[c[:, i, :] for i in range(d)]) / m / self.h

    def gradient(self, x, weights):
        """array, shape (d,): ``sum_k weights_k ∇f_k(x)`` at one point x (shape (d,))."""
        arg = self._arg(x)[0]
        c = np.cos(arg[:, None] * self.k)  # (d, K1)
        s = -np.sin(arg[:, None] * self.k) * self.k * (np.pi / (self.hi - self.lo))[:, None]
        d = self.dim
        w = weights / self.h
        out = np.empty(d)
        letters = "abc"[:d]
        for j in range(d):
            vecs = [s[i] if i == j else c[i] for i in range(d)]
            out[j] = np.einsum(letters + "," + ",".join(letters) + "->", w, *vecs)
        return out


def _outer(vectors):
    out = vectors[0]
    for v in vectors[1:]:
        out = np.multiply.outer(out, v)
    return out


def sobolev_weights(domain, s):
    """array, shape (n_coeffs,)*d: ``Λ_k = (1 + |k|²)^-s`` over the integer wave numbers.

    Parameters
    ----------
    domain : FourierDomain
    s : float
        Mathew & Mezić use ``s = (d + 1) / 2``; the thesis (eq. 5.1) ``s = 1``.
    """
    k2 = sum(np.meshgrid(*([domain.k ** 2] * domain.dim), indexing="ij"))
    return (1.0 + k2) ** (-float(s))


def distribution_coefficients(pdf, domain, n_grid=None):
    """Fourier coefficients ``φ_k`` of a density restricted (and renormalised) to the domain.

    Parameters
    ----------
    pdf : callable
        ``pdf(x)`` for x of shape (m, d) in the domain's coordinates, returns shape (m,).
    domain : FourierDomain
    n_grid : int or None
        Midpoint-rule points per axis; default ``max(64, 4 n_coeffs)``.

    Returns
    -------
    phi : array, shape (n_coeffs,)*d
    """
    d = domain.dim
    g = n_grid or max(64, 4 * domain.n_coeffs)
    axes = [domain.lo[i] + (np.arange(g) + 0.5) * (domain.hi[i] - domain.lo[i]) / g for i in range(d)]
    mesh = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, d)
    p = np.asarray(pdf(mesh), dtype=float).reshape((g,) * d)
    total = p.sum()
    if not total > 0:
        raise ValueError("the distribution has no mass inside the ergodic domain")
    p = p / total
    cos = [np.cos((axes[i] - domain.lo[i])[None, :] / (domain.hi[i] - domain.lo[i]) * np.pi * domain.k[:, None])
           for i in range(d)]  # (K1, g) each
    letters_g, letters_k = "xyz"[:d], "abc"[:d]
    expr = letters_g + "," + ",".join(k + x for k, x in zip(letters_k, letters_g)) + "->" + letters_k
    return np.einsum(expr, p, *cos) / domain.h


def ergodic_metric(trajectory, phi, domain, s):
    """Ergodic metric ``sum_k Λ_k (c_k - φ_k)²`` of an equally timed trajectory (eq. 5.1).

    Parameters
    ----------
    trajectory : array, shape (m, d)
        Samples at equal time steps, in the domain's coordinates.
    phi : array, shape (n_coeffs,)*d
        From :func:`distribution_coefficients`.
    domain : FourierDomain
    s : float
        Sobolev exponent of :func:`sobolev_weights`.

    Returns
    -------
    metric : float
    """
    c = domain.coefficients(trajectory)
    return float(np.sum(sobolev_weights(domain, s) * (c - phi) ** 2))


def ergodic_domain(distribution, start, n_std=3.5, margin=1e-3, scale=None, n_coeffs=20):
    """The box the ergodic planner works on: the distribution's ``n_std`` box grown to hold the start.

    Parameters
    ----------
    distribution : SearchDistribution or SearchRegion
        Search frame.
    start : array, shape (d,)
        Start in the search frame (usually 0).
    n_std : float
    margin : float
        Added around the start, m.
    scale : array, shape (d,) or None
        Planning-coordinate scale (yaw → m); None = 1.
    n_coeffs : int

    Returns
    -------
    domain : FourierDomain
        In scaled coordinates ``x * scale``.
    """
    lo, hi = distribution.bounding_box(n_std)
    lo = np.minimum(lo, start - margin)
    hi = np.maximum(hi, start + margin)
    scale = np.ones(len(lo)) if scale is None else np.asarray(scale, dtype=float)
    return FourierDomain(lo * scale, hi * scale, n_coeffs)


def plan_ergodic(distribution, start_xy, rng, duration=30.0, speed=DEFAULT_SPEED, yaw_speed=DEFAULT_YAW_SPEED,
                 dt=0.05, n_coeffs=20, sobolev_s=None, n_std=3.5, workspace=None, info=None):
    """Ergodic coverage of the distribution by the spectral-multiscale-coverage feedback law.

    First-order agent ``ẋ = u``, ``|u| = speed``: ``u = -speed B / |B|``,
    ``B = sum_k Λ_k S_k ∇f_k(x)``, ``S_k(t) = ∫_0^t f_k(x) dτ - t φ_k`` (Mathew & Mezić 2011, eq. for the
    first-order case), integrated with step ``dt``; the trajectory reflects at the domain boundary. It
    drives the ergodic metric (:func:`ergodic_metric`) down at a bounded speed; no optimisation.
    In 3-D the yaw is scaled by ``speed / yaw_speed`` (m/rad) so that one speed bound is both limits.

    Parameters
    ----------
    distribution : SearchDistribution or SearchRegion
        Search frame.
    start_xy : array, shape (d,)
        World start, m[, rad].
    rng : numpy.random.Generator
        Breaks the tie when ``B = 0`` (at t = 0).
    duration : float
        Trajectory length in time, s (the time budget).
    speed, yaw_speed : float
        m/s, rad/s.
    dt : float
        Integration step, s.
    n_coeffs : int
        Wave numbers per axis.
    sobolev_s : float or None
        ``Λ_k = (1+|k|²)^-s``; None = Mathew & Mezić's ``(d + 1) / 2``. The thesis' eq. 5.1 is ``s = 1``.
    n_std : float
        Domain = distribution's ``n_std`` box (grown to hold the start).
    workspace : (lo, hi) or None
        World x-y box, m.
    info : dict or None
        Filled with ``domain`` (FourierDomain, scaled search frame), ``phi``, ``scale``, ``sobolev_s``,
        ``metric`` (the ergodic metric at the end).

    Returns
    -------
    waypoints : array, shape (m, d)
        World frame, one per ``dt``.
    """
    d = distribution.dim
    start = _check_start(start_xy, d, workspace)
    s_exp = (d + 1) / 2.0 if sobolev_s is None else float(sobolev_s)
    scale = _metric_scale(d, speed / yaw_speed)
    domain = ergodic_domain(distribution, np.zeros(d), n_std, scale=scale, n_coeffs=n_coeffs)
    phi = distribution_coefficients(lambda z: distribution.pdf(z / scale), domain)
    lam = sobolev_weights(domain, s_exp)
    steps = int(np.ceil(duration / dt))
    z = np.zeros(d)
    traj = np.empty((steps + 1, d))
    traj[0] = z
    ck = np.zeros_like(phi)
    step = speed * dt
    for i in range(steps):
        ck += domain.coefficients(z)  # running sum of f_k(x) (times dt, folded into the t below)
        sk = (ck - (i + 1) * phi) * dt
        b = domain.gradient(z, lam * sk)
        nb = np.linalg.norm(b)
        if nb < 1e-300:
            direction = rng.normal(size=d)
            direction /= np.linalg.norm(direction)
        else:
            direction = -b / nb
        z = z + step * direction
        # reflect at the box
        z = np.where(z < domain.lo, 2 * domain.lo - z, z)
        z = np.where(z > domain.hi, 2 * domain.hi - z, z)
        traj[i + 1] = z
    if info is not None:
        info.update(domain=domain, phi=phi, scale=scale, sobolev_s=s_exp,
                    metric=ergodic_metric(traj, phi, domain, s_exp))
    return _clip_to_workspace(traj / scale + start, workspace)


# ----------------------------------------------------------------------------------------------------
# spiral and random walk
# ----------------------------------------------------------------------------------------------------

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
        raise ValueError(f"spiral: pitch, max_radius, spacing must be positive, got {pitch}, {max_radius}, {spacing}")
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
    start = _check_start(start_xy, 2, workspace)
    if max_radius is None:
        max_radius = n_std * float(np.sqrt(np.linalg.eigvalsh(dist.cov).max()))
    centre = dist.mean + start
    sp = archimedean_spiral(pitch, max_radius, spacing) + centre
    lead = resample_polyline(np.vstack([start, centre]), spacing)
    return _clip_to_workspace(np.vstack([lead, sp[1:]]), workspace)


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
    start = _check_start(start_xy, d, workspace)
    scale = _metric_scale(d, speed / yaw_speed)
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
    return _clip_to_workspace(np.asarray(out) + start, workspace)


PLANNERS = {"tshix": plan_tshix, "ergodic": plan_ergodic, "spiral": plan_spiral, "random": plan_random_walk}


def plan(method, distribution_or_region, start_xy, rng, **params):
    """Dispatch to a planner by name.

    Parameters
    ----------
    method : {"tshix", "ergodic", "spiral", "random"}
    distribution_or_region : SearchDistribution or SearchRegion
        Search frame.
    start_xy : array, shape (d,)
        World start (x, y[, yaw]).
    rng : numpy.random.Generator
    **params
        Forwarded to the planner (see each ``plan_*``).

    Returns
    -------
    waypoints : array, shape (m, d)
        World frame; time them with :func:`time_parametrize` / :func:`sample_path`.
    """
    if method not in PLANNERS:
        raise ValueError(f"unknown search method {method!r}; expected one of {METHODS}")
    return PLANNERS[method](distribution_or_region, start_xy, rng, **params)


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


# ----------------------------------------------------------------------------------------------------
# pose-invariant dynamics (eq. 5.3)
# ----------------------------------------------------------------------------------------------------

def condition_gaussian(mean, cov, x_obs, idx_obs):
    """Condition a joint Gaussian on some of its coordinates.

    ``μ_b|a = μ_b + Σ_ba Σ_aa⁻¹ (x_a - μ_a)``, ``Σ_b|a = Σ_bb - Σ_ba Σ_aa⁻¹ Σ_ab``.

    Parameters
    ----------
    mean : array, shape (n,)
    cov : array, shape (n, n)
    x_obs : array, shape (m, k) or (k,)
        Observed values of the coordinates ``idx_obs``.
    idx_obs : sequence of int, length k

    Returns
    -------
    mean_cond : array, shape (m, n - k) or (n - k,)
        Conditional mean of the remaining coordinates (in index order).
    cov_cond : array, shape (n - k, n - k)
    """
    mean = np.asarray(mean, dtype=float)
    cov = np.asarray(cov, dtype=float)
    a = np.asarray(idx_obs, dtype=int)
    b = np.setdiff1d(np.arange(len(mean)), a)
    x = np.asarray(x_obs, dtype=float)
    single = x.ndim == 1
    x = np.atleast_2d(x)
    gain = np.linalg.solve(cov[np.ix_(a, a)], cov[np.ix_(a, b)]).T  # Σ_ba Σ_aa⁻¹
    mu = mean[b] + (x - mean[a]) @ gain.T
    c = cov[np.ix_(b, b)] - gain @ cov[np.ix_(a, b)]
    return (mu[0] if single else mu), 0.5 * (c + c.T)


def dynamics_pairs(demo, mask, dim=2, dt=0.1):
    """State changes over ``dt`` and the teacher's wrench on the searching samples of one demo.

    Parameters
    ----------
    demo : lmc_msgs_py.demo.Demo
    mask : array of bool, shape (n,)
        Searching samples (:func:`search_mask`).
    dim : {2, 3}
    dt : float
        Horizon of the state change, s.

    Returns
    -------
    delta_s : array, shape (m, dim)
        ``s(t + dt) - s(t)`` (m[, rad]), frame-free (a difference), for samples whose ``t + dt`` is still
        in the same searching run.
    action : array, shape (m, 6)
        ``a = [-F, -T]`` at ``t`` (N, N m): what the teacher applied, the negated environment wrench.
    """
    states = demo_states(demo, dim)
    t = demo.t
    idx = np.flatnonzero(mask)
    if idx.size < 2:
        return np.zeros((0, dim)), np.zeros((0, 6))
    # contiguous runs of the mask: run id per sample
    run = np.cumsum(np.concatenate([[1], np.diff(idx) != 1]))
    t_end = np.array([t[idx[run == r][-1]] for r in range(1, run[-1] + 1)])[run - 1]
    ok = t[idx] + dt <= t_end + 1e-9
    sel = idx[ok]
    future = np.column_stack([np.interp(t[sel] + dt, t, states[:, j]) for j in range(dim)])
    return future - states[sel], -demo.wrench_world[sel]


@dataclass
class PoseInvariantDynamics:
    """Joint Gaussian ``N([Δs, a] | mean, cov)`` of the state change over ``dt`` and ``a = [-F, -T]``.

    Attributes
    ----------
    dim : int
        2 or 3 (length of Δs).
    dt : float
        Horizon of Δs, s.
    mean : array, shape (dim + 6,)
        Order ``(Δx, Δy[, Δyaw], -F_x, -F_y, -F_z, -T_x, -T_y, -T_z)``, m, rad, N, N m.
    cov : array, shape (dim + 6, dim + 6)
    """

    dim: int
    dt: float
    mean: np.ndarray
    cov: np.ndarray

    @classmethod
    def fit(cls, delta_s, action, dt, ridge=1e-9):
        """Maximum-likelihood joint Gaussian; ``ridge`` times each variance (plus a tiny absolute floor)
        is added to the diagonal so a constant coordinate (e.g. no yaw change) stays invertible."""
        data = np.hstack([np.asarray(delta_s, float), np.asarray(action, float)])
        if len(data) < data.shape[1] + 1:
            raise ValueError(f"pose-invariant dynamics: need at least {data.shape[1] + 1} samples, got {len(data)}")
        mean = data.mean(axis=0)
        cov = np.cov(data.T, bias=True)
        cov = cov + np.diag(ridge * np.diag(cov) + 1e-18)
        return cls(delta_s.shape[1], float(dt), mean, cov)

    def predict(self, delta_s):
        """Feed-forward wrench for planned state changes (eq. 5.3).

        Parameters
        ----------
        delta_s : array, shape (m, dim) or (dim,)
            Planned state change over ``self.dt`` (m[, rad]).

        Returns
        -------
        force_ff : array, shape (m, 3) or (3,)
            ``E[-F | Δs]``, world frame, N.
        torque_ff : array, shape (m, 3) or (3,)
            ``E[-T | Δs]``, world frame, N m.
        """
        mu, _ = condition_gaussian(self.mean, self.cov, delta_s, np.arange(self.dim))
        return mu[..., :3], mu[..., 3:]

    def predict_cov(self):
        """array, shape (6, 6): covariance of ``a`` given Δs (the same for every Δs)."""
        return condition_gaussian(self.mean, self.cov, self.mean[:self.dim], np.arange(self.dim))[1]

    def to_dict(self):
        return {"dt": self.dt, "state": list(STATE_NAMES[self.dim]), "order":
                [f"d{n}" for n in STATE_NAMES[self.dim]] + list(WRENCH_NAMES),
                "mean": self.mean.tolist(), "cov": self.cov.tolist()}

    @classmethod
    def from_dict(cls, block, where="search.dynamics"):
        try:
            dt = float(block["dt"])
            mean = np.asarray(block["mean"], dtype=float)
            cov = np.asarray(block["cov"], dtype=float)
        except (KeyError, TypeError, ValueError) as exc:
            raise PolicyError(f"{where}: expected dt, mean, cov as numbers ({exc})") from exc
        dim = len(mean) - 6
        if dim not in (2, 3):
            raise PolicyError(f"{where}.mean: expected 8 or 9 numbers (Δs then -F, -T), got {len(mean)}")
        if cov.shape != (len(mean), len(mean)):
            raise PolicyError(f"{where}.cov: expected shape {(len(mean), len(mean))}, got {cov.shape}")
        if not dt > 0:
            raise PolicyError(f"{where}.dt: expected a positive number of seconds, got {dt}")
        return cls(dim, dt, mean, cov)


def feedforward_along(waypoints, dynamics, speed=DEFAULT_SPEED, yaw_speed=DEFAULT_YAW_SPEED):
    """Feed-forward wrench along a timed path: Δs over ``dynamics.dt`` at every step of ``dynamics.dt``.

    Parameters
    ----------
    waypoints : array, shape (m, d)
        Any planner's output (world frame).
    dynamics : PoseInvariantDynamics
    speed, yaw_speed : float
        m/s, rad/s, as for :func:`time_parametrize`.

    Returns
    -------
    t : array, shape (k,)
        s.
    states : array, shape (k, d)
        The timed path.
    force_ff : array, shape (k, 3)
        N, world frame (the last sample repeats the previous Δs).
    torque_ff : array, shape (k, 3)
        N m, world frame.
    """
    t, states = sample_path(waypoints, dynamics.dt, speed, yaw_speed)
    ds = np.diff(states, axis=0)
    ds = np.vstack([ds, ds[-1:]]) if len(ds) else np.zeros((1, states.shape[1]))
    force, torque = dynamics.predict(ds)
    return t, states, force, torque


# ----------------------------------------------------------------------------------------------------
# the estimator
# ----------------------------------------------------------------------------------------------------

class SearchLearner:
    """Learns the search from demonstrations: exploration distribution + pose-invariant dynamics.

    Parameters
    ----------
    dim : {2, 3}
        2: search over (x, y); 3: over (x, y, yaw).
    max_components : int
        Largest mixture size BIC may choose (1 = always a single Gaussian).
    contact_force : float
        N, see :func:`search_mask`.
    drop_depth : float
        m, see :func:`search_mask`.
    point_spacing : float
        Arc-length thinning of the search points, m (:func:`thin_by_arclength`).
    yaw_scale : float
        m/rad, weight of yaw in distances (3-D).
    dynamics_dt : float
        Horizon of Δs for the dynamics, s.
    min_std : tuple of float
        Degeneracy floors (m, m, rad), see :func:`fit_exploration_distribution`.
    random_state : int
        Seeds the EM initialisation.

    Attributes
    ----------
    distribution_ : SearchDistribution
    mean_ : array, shape (d,)
        Mean of the exploration distribution, search frame.
    cov_ : array, shape (d, d)
    weights_, means_, covariances_ : arrays, shapes (K,), (K, d), (K, d, d)
        The mixture (K = 1: a Gaussian).
    n_components_ : int
    bic_ : dict
        ``{K: BIC}``.
    dynamics_ : PoseInvariantDynamics
    search_points_ : array, shape (m, d)
        The thinned search points of all demos, search frame.
    origins_ : array, shape (n_demos, d)
        World start of each search demo.
    n_demos_ : int
    n_effective_ : float
        Effective sample count used by BIC.
    """

    def __init__(self, dim=2, max_components=3, contact_force=2.0, drop_depth=2e-3, point_spacing=0.5e-3,
                 yaw_scale=0.05, dynamics_dt=0.1, min_std=(1e-5, 1e-5, 1e-3), random_state=0):
        self.dim = dim
        self.max_components = max_components
        self.contact_force = contact_force
        self.drop_depth = drop_depth
        self.point_spacing = point_spacing
        self.yaw_scale = yaw_scale
        self.dynamics_dt = dynamics_dt
        self.min_std = min_std
        self.random_state = random_state

    def fit(self, demos):
        """Fit the distribution and the dynamics.

        Parameters
        ----------
        demos : sequence of lmc_msgs_py.demo.Demo
            Search demonstrations (world frame). Those without searching samples are skipped.

        Returns
        -------
        self

        Raises
        ------
        ValueError
            Fewer than 2 demos with searching samples, or a degenerate distribution.
        """
        _check_dim(self.dim)
        demos = list(demos)
        pts, origins, n_eff, ds_all, a_all = [], [], 0.0, [], []
        for demo in demos:
            p, origin, mask = search_frame_points(demo, self.dim, self.contact_force, self.drop_depth)
            if origin is None or len(p) < 2:
                continue
            keep = thin_by_arclength(p, self.point_spacing, self.yaw_scale)
            pts.append(p[keep])
            origins.append(origin)
            n_eff += effective_sample_size(p[keep])
            ds, a = dynamics_pairs(demo, mask, self.dim, self.dynamics_dt)
            ds_all.append(ds)
            a_all.append(a)
        if len(pts) < 2:
            raise ValueError(
                f"search learning needs at least 2 search demonstrations (samples pressed on the surface, "
                f"force_z >= {self.contact_force} N, before the drop), got {len(pts)} of {len(demos)} demos")
        self.search_points_ = np.vstack(pts)
        self.origins_ = np.asarray(origins)
        self.n_demos_ = len(pts)
        self.n_effective_ = float(n_eff)
        rng = np.random.default_rng(self.random_state)
        self.distribution_, self.bic_ = fit_exploration_distribution(
            self.search_points_, rng, self.max_components, n_eff, self.min_std)
        self._set_distribution_attrs()
        self.dynamics_ = PoseInvariantDynamics.fit(np.vstack(ds_all), np.vstack(a_all), self.dynamics_dt)
        return self

    def _set_distribution_attrs(self):
        dist = self.distribution_
        self.mean_, self.cov_ = dist.mean, dist.cov
        self.weights_, self.means_, self.covariances_ = dist.weights, dist.means, dist.covariances
        self.n_components_ = len(dist.weights)

    def _check_fitted(self):
        if not hasattr(self, "distribution_"):
            raise RuntimeError("SearchLearner is not fitted: call fit(demos) or from_dict() first")

    def plan(self, method="tshix", n_samples=300, rng=None, start_xy=None, **params):
        """Plan a search path with any method over the learned distribution.

        Parameters
        ----------
        method : {"tshix", "ergodic", "spiral", "random"}
        n_samples : int
            TSHIX sample count (ignored by the other methods).
        rng : numpy.random.Generator or None
            None: seeded from ``random_state``.
        start_xy : array, shape (d,) or None
            World start; None plans in the search frame (start at the origin).
        **params
            Forwarded to the planner (``duration``, ``speed``, ``pitch`` ...).

        Returns
        -------
        waypoints : array, shape (m, d)
        """
        self._check_fitted()
        rng = np.random.default_rng(self.random_state) if rng is None else rng
        start = np.zeros(self.dim) if start_xy is None else start_xy
        if method == "tshix":
            params.setdefault("yaw_scale", self.yaw_scale)
            params["n_samples"] = n_samples
        return plan(method, self.distribution_, start, rng, **params)

    def feedforward(self, waypoints, speed=DEFAULT_SPEED, yaw_speed=DEFAULT_YAW_SPEED):
        """``(t, states, force_ff, torque_ff)`` along a path, see :func:`feedforward_along`."""
        self._check_fitted()
        return feedforward_along(waypoints, self.dynamics_, speed, yaw_speed)

    def to_dict(self):
        """The ``search:`` block of a policy file, plain types only."""
        self._check_fitted()
        return {
            "kind": "search",
            "frame": "start",
            "dim": int(self.dim),
            "state": list(STATE_NAMES[self.dim]),
            "distribution": self.distribution_.to_dict(),
            "dynamics": self.dynamics_.to_dict(),
            "params": {"max_components": int(self.max_components), "contact_force": float(self.contact_force),
                       "drop_depth": float(self.drop_depth), "point_spacing": float(self.point_spacing),
                       "yaw_scale": float(self.yaw_scale), "dynamics_dt": float(self.dynamics_dt),
                       "min_std": [float(v) for v in self.min_std], "random_state": int(self.random_state)},
            "diagnostics": {"n_demos": int(self.n_demos_), "n_points": int(len(self.search_points_)),
                            "n_effective": float(self.n_effective_), "n_components": int(self.n_components_),
                            "bic": {int(k): float(v) for k, v in self.bic_.items()}},
        }

    @classmethod
    def from_dict(cls, block, where="search"):
        """Rebuild a fitted learner from :meth:`to_dict` output (e.g. a loaded policy's ``search`` block).

        Raises
        ------
        lmc_msgs_py.policy.PolicyError
            A missing or malformed field, named in the message.
        """
        if not isinstance(block, dict):
            raise PolicyError(f"{where}: expected a mapping, got {type(block).__name__}")
        for key in ("dim", "distribution", "dynamics"):
            if key not in block:
                raise PolicyError(f"{where}.{key}: missing")
        dim = block["dim"]
        if dim not in (2, 3):
            raise PolicyError(f"{where}.dim: expected 2 or 3, got {dim!r}")
        params = dict(block.get("params", {}))
        if "min_std" in params:
            params["min_std"] = tuple(params["min_std"])
        try:
            self = cls(dim=dim, **params)
        except TypeError as exc:
            raise PolicyError(f"{where}.params: {exc}") from exc
        self.distribution_ = SearchDistribution.from_dict(block["distribution"], f"{where}.distribution")
        if self.distribution_.dim != dim:
            raise PolicyError(f"{where}.distribution: {self.distribution_.dim}-D, but dim is {dim}")
        self.dynamics_ = PoseInvariantDynamics.from_dict(block["dynamics"], f"{where}.dynamics")
        if self.dynamics_.dim != dim:
            raise PolicyError(f"{where}.dynamics: Δs is {self.dynamics_.dim}-D, but dim is {dim}")
        self._set_distribution_attrs()
        diag = block.get("diagnostics", {})
        self.bic_ = {int(k): float(v) for k, v in diag.get("bic", {}).items()}
        self.n_demos_ = int(diag.get("n_demos", 0))
        self.n_effective_ = float(diag.get("n_effective", 0.0))
        self.search_points_ = np.zeros((0, dim))
        self.origins_ = np.zeros((0, dim))
        return self


def _check_dim(dim):
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 (x, y) or 3 (x, y, yaw), got {dim!r}")
