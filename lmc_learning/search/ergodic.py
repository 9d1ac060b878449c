"""Ergodic coverage: the spectral multiscale coverage feedback law of Mathew & Mezić (2011) at a bounded
speed, on a cosine basis over a box around the distribution (thesis eq. 5.1 for the metric).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .frame import metric_scale
from .timing import DEFAULT_SPEED, DEFAULT_YAW_SPEED, check_start, clip_to_workspace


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
    cos = [np.cos((axes[i] - domain.lo[i])[None, :] / (domain.hi[i] - domain.lo[i]) * np.pi
                  * domain.k[:, None]) for i in range(d)]  # (K1, g) each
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
    ``B = sum_k Λ_k S_k ∇f_k(x)``, ``S_k(t) = ∫_0^t f_k(x) dτ - t φ_k`` (Mathew & Mezić 2011, eq. for
    the first-order case), integrated with step ``dt``; the trajectory reflects at the domain boundary. It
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
    start = check_start(start_xy, d, workspace)
    s_exp = (d + 1) / 2.0 if sobolev_s is None else float(sobolev_s)
    scale = metric_scale(d, speed / yaw_speed)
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
    return clip_to_workspace(traj / scale + start, workspace)
