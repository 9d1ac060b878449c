"""The contact formation as an observation of the phase: free space or the direction of the contact force.

In execution the motion is the executor's own doing: the running phase's LMC produces the motion of its
own law (eq. 6.1), so the motion likelihood tells which controller runs rather than which phase the task
is in, and a controller stalled by the next contact (the descent resting in the V) still fits its own law
(the contact force cancels its push). What the environment answers with is the contact force, and its
*direction* is set by the surfaces that touch: the normals of the contact formation. This module models,
per phase, the observation ``o_t`` made from the input block ``a_t``:

* ``free`` if ``|F| <= threshold`` (Otsu's split of ``log |F|`` over the demonstrations,
  :func:`~lmc_learning.hmm.selection.contact_threshold`: no force threshold to choose, rescaling every
  force rescales it);
* otherwise the **dyad** of the force direction ``u = F / |F|``: the 6 independent entries of ``u uᵀ``,
  ``[ux², uy², uz², √2 ux uy, √2 ux uz, √2 uy uz]`` (an isometry of the symmetric matrix). ``u`` and ``-u``
  give the same dyad, and mirror-image contacts (the left and the right plate of a V, normals
  ``(±sin θ, 0, cos θ)``) share ``ux², uz²`` and differ only in the sign of ``ux uz``, which therefore gets
  a large variance in a phase demonstrated on both; "both plates push" (``u ≈ e_z``) is told from "one
  plate pushes" by ``uz²`` (1 against cos² θ). Any rotation of the world rotates the dyad with it.

Per phase k, from the responsibilities ``γ_tk`` of the fit and the autocorrelation time ``τ`` of its
residuals (consecutive 50 Hz blocks are not independent: ``n / τ`` effective samples, as in the model
selection):

    p(free | k)        = (n_free,k / τ + 1) / (n_k / τ + 2)                     (Laplace, effective counts)
    d | contact, k     ~ (1 − ε_k) N(μ_k, diag v_k) + ε_k N(μ_pool, diag v_pool)
    v_k = (m_k / τ · v̂_k + v_pool) / (m_k / τ + 1),   ε_k = 0 as learned (``novel``)

``v̂_k`` the γ-weighted variance of the phase's contact dyads (``m_k`` of them), shrunk towards the pooled
variance of all contact dyads with the weight of one effective sample; a phase with no contact samples
gets the pooled mean and variance. ``ε_k`` (``novel``) mixes in the pooled Gaussian; the learner writes 0:
with ``ε_k = 1 / (m_k / τ + 1)`` (the predictive probability of an unseen kind of sample, a Dirichlet process
of concentration 1) the tool standing in the V without sliding — novel to both phases, since the teacher
never stood there — was judged by the pooled density for both and the switch came 1 s late; without it the
less unlikely phase (both plates push: ``uz² ≈ 1``) wins within 0.2 s. Everything is in units of the dyad
(dimensionless) and counts of effective samples: nothing depends on N, the rate or the block size.
"""
from __future__ import annotations

import numpy as np

from lmc_learning.hmm.features import INPUT_FEATURES
from lmc_learning.hmm.inference import LOG2PI
from lmc_learning.hmm.selection import contact_threshold

__all__ = ["force_slice", "force_dyads", "fit_contact_model", "contact_log_likelihoods", "check_contact_model"]

_SQRT2 = np.sqrt(2.0)


def force_slice(inputs):
    """Columns of the force in the input vector ``a`` of a model with input features ``inputs``, or None."""
    start = 0
    for name in inputs:
        if name == "force":
            return slice(start, start + 3)
        start += INPUT_FEATURES[name]
    return None


def force_dyads(forces):
    """Dyad features of force directions.

    Parameters
    ----------
    forces : array, shape (n, 3)
        Forces, N, any frame (the dyads are in the same frame).

    Returns
    -------
    dyads : array, shape (n, 6)
        ``[ux², uy², uz², √2 ux uy, √2 ux uz, √2 uy uz]`` of ``u = F / |F|``; rows of a zero force are zero.
    """
    f = np.atleast_2d(np.asarray(forces, float))
    mag = np.linalg.norm(f, axis=1, keepdims=True)
    u = np.divide(f, mag, out=np.zeros_like(f), where=mag > 0)
    x, y, z = u[:, 0], u[:, 1], u[:, 2]
    return np.stack([x * x, y * y, z * z, _SQRT2 * x * y, _SQRT2 * x * z, _SQRT2 * y * z], axis=1)


def fit_contact_model(forces, gamma, tau=1.0, threshold=None):
    """Fit the per-phase contact observation model (module docstring).

    Parameters
    ----------
    forces : array, shape (n, 3)
        Input forces of the fitted transitions (the input at ``s_t`` of each ``s_t -> s_{t+1}``), N, world.
    gamma : array, shape (n, K)
        Phase responsibilities of those transitions (rows sum to 1).
    tau : float
        Integrated autocorrelation time of the model's residuals, transitions per independent sample (>= 1).
    threshold : float, optional
        Contact threshold, N; default Otsu's split of ``log |F|`` over ``forces``.

    Returns
    -------
    dict
        ``{"threshold": N, "tau": τ, "p_free": [K], "mean": [K][6], "var": [K][6]}`` (plain lists: the
        policy file's ``hmm.contact`` block).
    """
    f = np.asarray(forces, float)
    g = np.asarray(gamma, float)
    if f.ndim != 2 or f.shape[1] != 3 or g.ndim != 2 or g.shape[0] != f.shape[0]:
        raise ValueError(f"fit_contact_model: expected forces (n, 3) and gamma (n, K), got {f.shape} and "
                         f"{g.shape}")
    tau = max(1.0, float(tau))
    thr = float(contact_threshold([f])) if threshold is None else float(threshold)
    contact = np.linalg.norm(f, axis=1) > thr
    d = force_dyads(f)
    n_k = g.sum(0)
    n_free = (g * ~contact[:, None]).sum(0)
    p_free = (n_free / tau + 1.0) / (n_k / tau + 2.0)
    dc, gc = d[contact], g[contact]
    if len(dc) >= 2:
        mu_pool = dc.mean(0)
        var_pool = dc.var(0) + 1.0 / len(dc)  # + 1/m: a pool of identical directions still has a spread
    else:  # no contact in the demos: the dyad is uninformative (variance of a uniform direction's entries)
        mu_pool, var_pool = np.full(6, 1.0 / 3.0), np.full(6, 4.0 / 45.0)
    k = g.shape[1]
    mean, var = np.tile(mu_pool, (k, 1)), np.tile(var_pool, (k, 1))
    for j in range(k):
        m = gc[:, j].sum()
        if m <= 0:
            continue
        mu = (gc[:, j, None] * dc).sum(0) / m
        v = (gc[:, j, None] * (dc - mu) ** 2).sum(0) / m
        w = m / tau
        mean[j] = (w * mu + mu_pool) / (w + 1.0)
        var[j] = (w * v + var_pool) / (w + 1.0)
    return {"threshold": thr, "tau": tau, "p_free": p_free.tolist(), "mean": mean.tolist(),
            "var": var.tolist(), "novel": [0.0] * k, "pool_mean": mu_pool.tolist(), "pool_var": var_pool.tolist()}


def check_contact_model(block, n_phases):
    """Validate an ``hmm.contact`` dict; returns the arguments of :func:`contact_log_likelihoods` after the
    forces: ``(threshold, log_p_free, log_p_contact, mean, var, log_novel, log_known, pool_mean, pool_var)``.

    Raises
    ------
    ValueError
        Naming the field and what was expected.
    """
    if not isinstance(block, dict):
        raise ValueError(f"hmm.contact: expected a mapping, got {type(block).__name__}")
    try:
        thr = float(block["threshold"])
        p_free = np.asarray(block["p_free"], float)
        mean = np.asarray(block["mean"], float)
        var = np.asarray(block["var"], float)
        novel = np.asarray(block.get("novel", np.zeros(n_phases)), float)
        pool_mean = np.asarray(block.get("pool_mean", np.zeros(6)), float)
        pool_var = np.asarray(block.get("pool_var", np.ones(6)), float)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"hmm.contact: expected threshold, p_free, mean, var, novel, pool_mean, pool_var "
                         f"({exc})") from None
    shapes = {"p_free": (p_free.shape, (n_phases,)), "mean": (mean.shape, (n_phases, 6)),
              "var": (var.shape, (n_phases, 6)), "novel": (novel.shape, (n_phases,)),
              "pool_mean": (pool_mean.shape, (6,)), "pool_var": (pool_var.shape, (6,))}
    for key, (got, want) in shapes.items():
        if got != want:
            raise ValueError(f"hmm.contact.{key}: expected shape {want} for {n_phases} phase(s), got {got}")
    if not (thr >= 0 and np.all((p_free > 0) & (p_free < 1)) and np.all(var > 0) and np.all(pool_var > 0)
            and np.all((novel >= 0) & (novel < 1)) and np.all(np.isfinite(mean)) and np.all(np.isfinite(pool_mean))):
        raise ValueError("hmm.contact: expected threshold >= 0, 0 < p_free < 1, 0 <= novel < 1, variances > 0 "
                         "and finite means")
    with np.errstate(divide="ignore"):
        log_novel = np.log(novel)
    return (thr, np.log(p_free), np.log1p(-p_free), mean, var, log_novel, np.log1p(-novel), pool_mean,
            pool_var)


def _log_gauss(d, mean, var):
    """``log N(d_n; mean_k, diag var_k)``, array (n, K), for dyads d (n, 6), mean and var (K, 6)."""
    z = (d[:, None, :] - mean[None]) ** 2 / var[None]
    return -0.5 * (z.sum(-1) + np.log(var).sum(-1)[None] + 6 * LOG2PI)


def contact_log_likelihoods(forces, threshold, log_p_free, log_p_contact, mean, var, log_novel, log_known,
                            pool_mean, pool_var):
    """``log p(o_t | k)`` of the contact observation of each force, every phase.

    A contact dyad's density is the phase's Gaussian mixed with the pooled one (all phases' contacts), the
    pooled part with weight ``novel_k = 1 / (n_eff,k + 1)`` — the predictive probability that the next
    effective sample is unlike the ``n_eff,k`` seen (a Dirichlet process with concentration 1) — so a
    contact direction no demonstration showed (a lug catching a wall) is not decided by the far tails of
    narrow Gaussians.

    Parameters
    ----------
    forces : array, shape (n, 3)
        Input forces, N, world (the frame of the fit).
    threshold, log_p_free, log_p_contact, mean, var, log_novel, log_known, pool_mean, pool_var
        As returned by :func:`check_contact_model` (K phases: arrays (K,), (K, 6), (6,)).

    Returns
    -------
    log_lik : array, shape (n, K)
    """
    f = np.atleast_2d(np.asarray(forces, float))
    free = np.linalg.norm(f, axis=1) <= threshold
    d = force_dyads(f)
    own = _log_gauss(d, mean, var) + log_known[None]
    pool = _log_gauss(d, pool_mean[None], pool_var[None]) + log_novel[None]
    gauss = np.logaddexp(own, pool)
    return np.where(free[:, None], log_p_free[None], log_p_contact[None] + gauss)
