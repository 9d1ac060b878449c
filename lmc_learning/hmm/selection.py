"""How many phases: the BIC / AIC sweep over K, and merging phases that obey one force-to-motion law.

* :func:`select_n_phases` -- fit K = k_min..k_max, keep the best criterion, then :func:`merge_phases`;
* :func:`merge_phases` -- merge the pair whose pooled mean law loses least log-likelihood until none
  qualifies, refitting with :meth:`InputDrivenARHMM.merged` after each merge;
* :func:`contact_fractions` -- per phase, how much of it is in contact (keeps contact and free apart).
"""
from __future__ import annotations

import warnings

import numpy as np

from lmc_learning.hmm.em import weighted_ridge
from lmc_learning.hmm.features import INPUT_FEATURES, SequenceData
from lmc_learning.hmm.model import MAX_PHASES, HMMConvergenceWarning, InputDrivenARHMM, InsufficientDataError

__all__ = ["contact_fractions", "merge_phases", "select_n_phases"]


def _merge_cost(model, data, stats, i, j):
    """Loss in log-likelihood per sample when phases i and j share one mean law ``A, B`` (nats, >= ~0).

    The pair gets its own force gain even when the model shares one (``input_gain='shared'``): the question
    is whether one linear law explains both, and a gain fitted inside phases whose contact force barely
    varies is not identified (the offsets absorb the mean motion), while the pair's two contact states
    identify it. Each phase keeps its own noise covariance (re-estimated from its residuals), so the cost
    measures only how differently the two phases map (s, a) to the next s: with covariances ``Σ_m`` fitted to weighted
    residuals, ``log L_m = -n_m/2 (log det Σ_m + ds (1 + log 2π))``, and the cost is
    ``Σ_m n_m/2 (log det Σ_m^shared - log det Σ_m^own) / (n_i + n_j)``.
    """
    g = model.train_gamma_
    w = g[:, i] + g[:, j]
    n = w.sum()
    if n < 1e-9:
        return 0.0
    X, Y, floor = stats["X"], stats["Y"], stats["floor"]
    lam = stats["lam"]

    def theta(weights):
        return weighted_ridge(X, Y, weights, lam)

    def logdet(weights, th):
        r = Y - X @ th
        sw = max(weights.sum(), 1e-12)
        c = (r * weights[:, None]).T @ r / sw
        if model.covariance_type == "diag":
            c = np.diag(np.diag(c))
        return np.linalg.slogdet(c + floor)[1]

    shared = theta(w)
    cost = 0.0
    for m in (i, j):
        wm = g[:, m]
        cost += 0.5 * wm.sum() * (logdet(wm, shared) - logdet(wm, theta(wm)))
    return float(cost / n)


def contact_fractions(model, data, contact_force):
    """Per phase, the γ-weighted fraction of transitions whose force input exceeds ``contact_force``.

    Parameters
    ----------
    model : InputDrivenARHMM
        Fitted (uses :attr:`~InputDrivenARHMM.train_gamma_`).
    data : SequenceData
        The training features at the model rate, in the order of the fit.
    contact_force : float
        N; ``|F|`` above it counts as contact.

    Returns
    -------
    fractions : array, shape (K,) or None
        In [0, 1]; None when ``"force"`` is not among the model's inputs.
    """
    if "force" not in tuple(model.inputs):
        return None
    start = 0
    for name in model.inputs:
        if name == "force":
            break
        start += INPUT_FEATURES[name]
    in_contact = np.linalg.norm(data.a[:, start:start + 3], axis=1) > contact_force
    g = model.train_gamma_
    return (g * in_contact[:, None]).sum(0) / np.maximum(g.sum(0), 1e-12)


def merge_phases(model, demos, tol=1.0, max_merges=MAX_PHASES, contact_force=None):
    """Merge phases whose dynamics are indistinguishable, refitting after each merge.

    Two phases i, j are merged when fitting one mean law ``A, B`` to their pooled samples (weighted by
    ``γ_i + γ_j``) loses less than ``tol`` nats of log-likelihood per sample (see ``_merge_cost``): they
    then obey the same force-to-motion law and one LMC serves both. Only the mean law is compared, not
    ``Σ``: a contact damps the motion noise along its normal, so sliding on the left and on the right
    plate (or free motion and sliding under the same push) differ in ``Σ`` alone — BIC then keeps them
    apart, which is the over-segmentation the thesis saw. Repeats on the refitted model until no pair
    qualifies.

    Parameters
    ----------
    model : InputDrivenARHMM
        Fitted.
    demos : sequence of Demo
        The training demos.
    tol : float
        Nats per sample.
    contact_force : float or None
        N. If given, a phase mostly in contact (more than half of its transitions with ``|F| >
        contact_force``) is never merged with one mostly in free space: the same push gives the same law in
        free space and sliding on a plate (``v = g (f_teacher + f_contact)``), but they are different
        contact formations and get different LMCs (stiff in free space, compliant along the contact).

    Returns
    -------
    model : InputDrivenARHMM
        A new fitted model (or the same one if nothing merged), with ``merged_`` listing the merge costs.
    """
    demos = model._demo_list(demos)
    feats = [model.features(d) for d in demos]
    states, inputs = [f[0] for f in feats], [f[1] for f in feats]
    data = SequenceData(states, inputs)
    merges = []
    for _ in range(max_merges):
        k = model.n_phases_
        if k < 2:
            break
        stats = model._stats(data)
        frac = None if contact_force is None else contact_fractions(model, data, contact_force)
        costs = {(i, j): _merge_cost(model, data, stats, i, j) for i in range(k) for j in range(i + 1, k)
                 if frac is None or (frac[i] > 0.5) == (frac[j] > 0.5)}
        if not costs:
            break
        (i, j), c = min(costs.items(), key=lambda kv: kv[1])
        if c >= tol:
            break
        keep = [m for m in range(k) if m not in (i, j)]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", HMMConvergenceWarning)
            new = model.merged([[i, j]] + [[m] for m in keep], demos)
        merges.append({"phases": [int(i), int(j)], "cost_nats_per_sample": c, "k_before": k})
        model = new
    model.merged_ = merges
    if not model.converged_:
        warnings.warn("EM did not converge after merging phases", HMMConvergenceWarning, stacklevel=2)
    return model


def select_n_phases(demos, k_max=6, criterion="bic", k_min=1, merge=True, merge_tol=1.0,
                    convention="full", merge_contact_force=None, **kwargs):
    """Fit K = k_min..k_max, keep the lowest BIC (or AIC), then merge indistinguishable phases.

    Parameters
    ----------
    demos : sequence of Demo
    k_max, k_min : int
        Range of K; K values the data cannot support (see ``fit``) are skipped and reported.
    criterion : {'bic', 'aic'}
    merge : bool
        Apply :func:`merge_phases` to the winner.
    merge_tol : float
        Nats per sample, see :func:`merge_phases`.
    merge_contact_force : float or None
        N; keep contact and free-space phases apart when merging (``contact_force`` of :func:`merge_phases`).
    convention : {'full', 'thesis'}
        Parameter count for the criterion (see :func:`n_parameters`).
    **kwargs
        Passed to :class:`InputDrivenARHMM` (``transitions``, ``random_state``, ``n_restarts`` ...).

    Returns
    -------
    model : InputDrivenARHMM
        Fitted, with ``selection_ = {"criterion", "convention", "scores": {K: value}, "k_best", "skipped",
        "merged": [...], "n_phases": K_final}``.
    """
    if criterion not in ("bic", "aic"):
        raise ValueError(f"criterion must be 'bic' or 'aic', got {criterion!r}")
    if not (1 <= k_min <= k_max <= MAX_PHASES):
        raise ValueError(f"need 1 <= k_min <= k_max <= {MAX_PHASES}, got k_min={k_min}, k_max={k_max}")
    probe = InputDrivenARHMM(n_phases=1, **kwargs)
    demos = probe._demo_list(demos)
    feats = [probe.features(d) for d in demos]
    names = [d.name or f"demo[{i}]" for i, d in enumerate(demos)]
    states, inputs = [f[0] for f in feats], [f[1] for f in feats]
    scores, models, skipped = {}, {}, {}
    n_obs = sum(len(s) - 1 for s in states)
    for k in range(k_min, k_max + 1):
        m = InputDrivenARHMM(n_phases=k, **kwargs)
        m._check_params()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", HMMConvergenceWarning)
                m._fit_features(states, inputs, names=names)
        except InsufficientDataError as exc:
            if k == k_min:
                raise
            skipped[k] = str(exc)
            continue
        p = m.n_parameters(convention)
        penalty = p * np.log(n_obs) if criterion == "bic" else 2.0 * p
        scores[k] = float(-2.0 * m.log_likelihood_ + penalty)
        models[k] = m
    k_best = min(scores, key=scores.get)
    model = models[k_best]
    if merge:
        model = merge_phases(model, demos, tol=merge_tol, contact_force=merge_contact_force)
    elif not model.converged_:
        warnings.warn(f"EM did not converge for K={k_best}", HMMConvergenceWarning, stacklevel=2)
    model.selection_ = {"criterion": criterion, "convention": convention, "scores": scores,
                        "k_best": int(k_best), "skipped": skipped, "merged": getattr(model, "merged_", []),
                        "n_phases": int(model.n_phases_),
                        "converged": {k: bool(m.converged_) for k, m in models.items()}}
    return model
