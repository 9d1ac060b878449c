"""Exploration distribution: a Gaussian mixture fitted by a small weighted EM, its size chosen by BIC.

The search points are trajectory samples and strongly autocorrelated, so BIC uses an *effective* sample
count (:func:`lmc_learning.search.frame.effective_sample_size`) and the log-likelihood scaled to it; with
the raw count every wandering path looks multimodal. :class:`SearchRegion` is the uniform box for planners
given a region instead of a learned distribution. All in the search frame (m, m[, rad]).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lmc_msgs_py.policy import PolicyError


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
        raise ValueError(f"gmm_fit: need at least {n_components} points for {n_components} components, "
                         f"got {m}")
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
        within = np.einsum("k,kij->ij", self.weights, self.covariances)
        return within + (diff * self.weights[:, None]).T @ diff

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
