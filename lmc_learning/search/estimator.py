"""The estimator: :class:`SearchLearner` fits the exploration distribution and the dynamics, plans, and
round-trips through a policy file's ``search:`` block."""
from __future__ import annotations

import numpy as np

from lmc_msgs_py.policy import PolicyError

from .dynamics import PoseInvariantDynamics, dynamics_pairs, feedforward_along
from .frame import STATE_NAMES, check_dim, effective_sample_size, search_frame_points, thin_by_arclength
from .gmm import SearchDistribution, fit_exploration_distribution
from .planners import plan
from .timing import DEFAULT_SPEED, DEFAULT_YAW_SPEED


class SearchLearner:
    """Learns the search from demonstrations: exploration distribution + pose-invariant dynamics.

    Parameters
    ----------
    dim : {2, 3}
        2: search over (x, y); 3: over (x, y, yaw).
    max_components : int
        Largest mixture size BIC may choose (1 = always a single Gaussian).
    contact_force : float
        N, see :func:`~lmc_learning.search.search_mask`.
    drop_depth : float
        m, see :func:`~lmc_learning.search.search_mask`.
    point_spacing : float
        Arc-length thinning of the search points, m (:func:`~lmc_learning.search.thin_by_arclength`).
    yaw_scale : float
        m/rad, weight of yaw in distances (3-D).
    dynamics_dt : float
        Horizon of Δs for the dynamics, s.
    min_std : tuple of float
        Degeneracy floors (m, m, rad), see :func:`~lmc_learning.search.fit_exploration_distribution`.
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
        check_dim(self.dim)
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
        """``(t, states, force_ff, torque_ff)`` along a path, see
        :func:`~lmc_learning.search.feedforward_along`."""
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
