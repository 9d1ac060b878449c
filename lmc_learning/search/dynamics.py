"""Pose-invariant dynamics (thesis eq. 5.3): a joint Gaussian of the state change and the teacher's wrench.

``N(Δs, a | μ, Σ)`` of the state change over ``dt`` and ``a = [-F, -T]`` (``F``, ``T`` = what the
environment applies to the tool); conditioning on the planned ``Δs`` (:func:`condition_gaussian`) gives the
feed-forward ``F_f, T_f`` for the impedance law (eq. 2.3).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lmc_msgs_py.policy import PolicyError

from .frame import STATE_NAMES, demo_states
from .timing import DEFAULT_SPEED, DEFAULT_YAW_SPEED, sample_path

#: the action part of the dynamics, the negated environment wrench (the policy's ``search.dynamics.order``)
WRENCH_NAMES = ("-F_x", "-F_y", "-F_z", "-T_x", "-T_y", "-T_z")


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
        Searching samples (:func:`~lmc_learning.search.search_mask`).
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
            raise ValueError(f"pose-invariant dynamics: need at least {data.shape[1] + 1} samples, "
                             f"got {len(data)}")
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
        m/s, rad/s, as for :func:`~lmc_learning.search.time_parametrize`.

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
