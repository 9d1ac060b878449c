"""How many phases: one information criterion for the number of phases and for every merge.

Phases are the distinct force-to-motion laws of a demonstration. The model selection asks, pair by pair,
whether two phases obey one law, by the Bayesian information criterion (or AIC) of that hypothesis — with
the parameter count written out and with the *effective* number of samples, so that its answer does not
depend on the noise level, the sample rate, the block size or the force units:

* :func:`select_n_phases` -- fit ``K = k_max`` (``start='k_max'``, default) or the best of a sweep over K
  (``start='bic'``), then :func:`merge_phases`;
* :func:`merge_phases` -- merge the pair whose pooled law is best by the criterion, refit, repeat while the
  criterion does not get worse;
* :func:`pair_test` -- the test of one pair: statistic, threshold and the two BICs; :func:`law_parameters`
  and :func:`boundary_counts` -- what its parameter count is made of;
* :func:`autocorrelation_time`, :func:`residual_sequences`, :func:`effective_samples` -- how many independent
  samples the autocorrelated residuals are worth;
* :func:`contact_threshold`, :func:`contact_fractions` -- per phase, how much of it is in contact (the
  option that keeps contact and free space apart), split from free space by Otsu's rule on ``log |F|``.

The rule, written out (docs/SEGMENTATION.md, "Model selection"): for phases i, j with responsibilities
``γ_i, γ_j`` (``n_m = Σ_t γ_tm`` transitions) and each phase's noise covariance re-estimated from its own
residuals, the log-likelihood lost when both follow one law is
``ΔL = Σ_{m=i,j} n_m/2 (log det Σ_m^pooled - log det Σ_m^own)`` (nats). With ``τ`` the integrated
autocorrelation time of the standardised residuals (transitions per independent sample) and
``N_eff = N / τ``,

    statistic  Λ = 2 ΔL / τ                                  (a likelihood ratio on N_eff samples)
    BIC:       merge if  Λ <= Δp ln N_eff                    (BIC_pooled <= BIC_separate)
    AIC:       merge if  Λ <= 2 Δp

where ``Δp = n_law + b_ij``: ``n_law`` scalars of one law — ``d(d+1)/2 + d`` for the passive (symmetric,
positive semi-definite) gain and offset of ``d`` paired inputs and outputs (position / force, rotation /
torque), ``q · ds`` for an unconstrained law with ``q`` regressors — and ``b_ij`` switches between i and j
on the most probable path (each boundary's place was fitted too). Rescaling the forces rescales the gain
only; a faster sample rate or a smaller block gives more, more correlated samples and the same ``N_eff``.
"""
from __future__ import annotations

import warnings

import numpy as np

from lmc_learning.hmm.em import n_parameters, passive_ridge, weighted_ridge
from lmc_learning.hmm.features import INPUT_FEATURES, SequenceData
from lmc_learning.hmm.inference import LOG2PI
from lmc_learning.hmm.model import MAX_PHASES, HMMConvergenceWarning, InputDrivenARHMM, InsufficientDataError

__all__ = ["autocorrelation_time", "residual_sequences", "effective_samples", "law_parameters", "boundary_counts",
           "pair_test", "contact_threshold", "contact_fractions", "merge_phases", "select_n_phases"]

# the input that answers each state feature: power pairs (velocity . force, angular velocity . torque)
_POWER_PAIR = {"position": "force", "rotation": "torque"}


# ------------------------------------------------------------------------------- effective sample count
def autocorrelation_time(sequences):
    """Integrated autocorrelation time of standardised residual sequences, pooled over sequences and axes.

    ``τ = 1 + 2 Σ_{l>=1} ρ(l)``, estimated by Geyer's initial monotone sequence: the sums of consecutive pairs
    ``ρ(2m) + ρ(2m+1)`` are added while they stay positive and are made non-increasing, which needs no lag
    window to be chosen. ``τ`` is the number of transitions per independent sample: the variance of a mean
    over ``n`` autocorrelated residuals is ``τ`` times that of ``n`` independent ones. Clipped below at 1
    (a negative lag-1 correlation, e.g. from differenced position noise, does not make data worth more).

    Parameters
    ----------
    sequences : sequence of array, shape (n_d, d)
        Residuals divided by their standard deviation, one array per demonstration (no pairs across them).

    Returns
    -------
    tau : float
        >= 1.
    """
    seqs = [np.asarray(z, float) for z in sequences if len(z) > 1]
    if not seqs:
        return 1.0
    n_max = max(len(z) for z in seqs)
    num = np.zeros(n_max)
    pairs = np.zeros(n_max)
    for z in seqs:
        n = len(z)
        spec = np.fft.rfft(z, n=2 * n, axis=0)
        acov = np.fft.irfft(spec * np.conj(spec), n=2 * n, axis=0)[:n].sum(axis=1)  # Σ_axes Σ_t z_t z_{t+l}
        num[:n] += acov
        pairs[:n] += (n - np.arange(n)) * z.shape[1]
    rho = (num / np.maximum(pairs, 1)) / (num[0] / pairs[0])
    tau, prev = -1.0, np.inf
    for m in range((n_max - 1) // 2):
        g = rho[2 * m] + rho[2 * m + 1]
        if g <= 0.0:
            break
        prev = min(prev, g)
        tau += 2.0 * prev
    return max(1.0, float(tau))


def residual_sequences(model, data):
    """Standardised residuals of every transition under its most probable phase, split per sequence.

    Parameters
    ----------
    model : InputDrivenARHMM
        Fitted (uses :attr:`~InputDrivenARHMM.train_gamma_`).
    data : SequenceData
        The training features, in the order of the fit.

    Returns
    -------
    list of array, shape (n_d, ds)
        ``(Δs_t - mean_k(s_t, a_t)) / σ_k`` per axis with ``k = argmax_k γ_tk``.
    """
    k = np.argmax(model.train_gamma_, axis=1)
    u = np.hstack([data.a, np.ones((data.n, 1))])
    z = np.empty_like(data.s_next)
    for j in range(model.n_phases_):
        sel = k == j
        mean = data.s_prev[sel] @ model.A_[j].T + u[sel] @ model.B_[j].T
        z[sel] = (data.s_next[sel] - mean) / np.sqrt(np.diag(model.covars_[j]))
    return np.split(z, np.cumsum(data.lengths)[:-1])


def effective_samples(model, data):
    """Transitions, autocorrelation time and effective sample count of a fitted model's residuals.

    Parameters
    ----------
    model : InputDrivenARHMM
        Fitted.
    data : SequenceData
        The training features, in the order of the fit.

    Returns
    -------
    dict
        ``{"n": N, "tau": τ, "n_eff": N / τ}`` (see :func:`autocorrelation_time`).
    """
    tau = autocorrelation_time(residual_sequences(model, data))
    return {"n": int(data.n), "tau": tau, "n_eff": data.n / tau}


# ------------------------------------------------------------------------------------------- pair test
def law_parameters(model):
    """The law a pair is tested with, and how many scalars one such law has.

    Returns
    -------
    passive : bool
        True when the inputs pair with the state features as power pairs (position with force, rotation with
        torque, in order) and ``A = I``: the law is ``Δs = G a + c`` with ``G`` symmetric positive
        semi-definite (:func:`~lmc_learning.hmm.em.passive_ridge`).
    n_law : int
        ``d(d+1)/2 + d`` (passive, ``d = ds = da``), else ``q · ds`` with ``q`` regressors (``da + 1``, plus
        ``ds`` with a learned ``A``).
    """
    ds, da = model._n_state, model._n_input
    passive = (model.autoregression == "identity"
               and tuple(_POWER_PAIR.get(s) for s in model.state) == tuple(model.inputs))
    if passive:
        return True, ds * (ds + 1) // 2 + ds
    q = da + 1 + (ds if model.autoregression == "full" else 0)
    return False, q * ds


def _fit_law(model, stats, w):
    passive, _ = law_parameters(model)
    if passive:
        return passive_ridge(stats["X"], stats["Y"], w, stats["lam"])
    return weighted_ridge(stats["X"], stats["Y"], w, stats["lam"])


def _log_det(model, stats, w, theta):
    r = stats["Y"] - stats["X"] @ theta
    c = (r * w[:, None]).T @ r / max(float(w.sum()), 1e-12)
    if model.covariance_type == "diag":
        c = np.diag(np.diag(c))
    return float(np.linalg.slogdet(c + stats["floor"])[1])


def boundary_counts(model, data):
    """How often the most probable phase switches between each pair of phases, over all training sequences.

    Returns
    -------
    counts : array of int, shape (K, K)
        Symmetric; ``counts[i, j]`` = switches ``i -> j`` plus ``j -> i`` of ``argmax_k γ_tk`` inside sequences.
    """
    lab = np.argmax(model.train_gamma_, axis=1)
    inner = ~data.first
    prev, cur = np.roll(lab, 1)[inner], lab[inner]
    k = model.n_phases_
    counts = np.zeros((k, k), dtype=int)
    np.add.at(counts, (prev, cur), 1)
    counts = counts + counts.T
    np.fill_diagonal(counts, 0)
    return counts


def pair_test(model, stats, i, j, tau, n, criterion="bic", cache=None, boundaries=0):
    """Do phases i and j obey one law? The information criterion of "one law" against "two laws".

    Both hypotheses are fitted to the pair's transitions at the model's responsibilities, each phase with
    its own noise covariance re-estimated from its residuals (a contact damps the motion noise along its
    normal, so sliding on the left and on the right plate, or moving freely and sliding under the same push,
    differ in ``Σ`` alone, and that is not a different law). The pair's law has its own gain, even in a model
    that shares one (``input_gain='shared'``): inside a phase whose force barely varies the gain is not
    identified, two contact states identify it. ``log L_m = -n_m/2 (log det Σ_m + ds (1 + log 2π))``.

    Parameters
    ----------
    model : InputDrivenARHMM
        Fitted.
    stats : dict
        ``model._stats(data)`` of the training data.
    i, j : int
        Phases.
    tau : float
        Autocorrelation time of the residuals (:func:`autocorrelation_time`), transitions.
    n : int
        Transitions in the training data (all phases).
    criterion : {'bic', 'aic'}
    cache : dict, optional
        Own-law fits per phase, reused between pairs of one model.
    boundaries : int
        Switches between i and j in the training data (:func:`boundary_counts`). Where they are was fitted
        too: EM places them where the two laws differ most, so two laws told apart only by a boundary every
        few tenths of a second (the stretches where a teacher's push wandered high) are a fit of the noise.
        Each is one more parameter of the separate hypothesis (the location term of a change-point BIC).

    Returns
    -------
    dict
        ``phases``, ``n_pair`` (γ-weighted transitions), ``loss_nats`` (``ΔL``), ``statistic`` (``Λ = 2 ΔL / τ``),
        ``dof`` (``Δp = n_law + boundaries``), ``law_parameters``, ``boundaries``, ``threshold``
        (``Δp ln N_eff`` or ``2 Δp``), ``tau``, ``n_eff``, ``bic_separate`` / ``bic_pooled`` (or ``aic_...``:
        ``-2 log L / τ + p ln N_eff`` of the pair's transitions with ``p = 2 n_law + 2 ds + boundaries`` and
        ``n_law + 2 ds``), ``delta`` (pooled minus separate; merge when <= 0).
    """
    cache = {} if cache is None else cache
    g = model.train_gamma_
    _, n_law = law_parameters(model)
    ds = model._n_state
    pooled = _fit_law(model, stats, g[:, i] + g[:, j])
    loss, ll_sep, ll_pool, n_pair = 0.0, 0.0, 0.0, 0.0
    for m in (i, j):
        wm = g[:, m]
        if m not in cache:
            cache[m] = _fit_law(model, stats, wm)
        nm = float(wm.sum())
        own, shared = _log_det(model, stats, wm, cache[m]), _log_det(model, stats, wm, pooled)
        const = ds * (1.0 + LOG2PI)
        ll_sep -= 0.5 * nm * (own + const)
        ll_pool -= 0.5 * nm * (shared + const)
        loss += 0.5 * nm * (shared - own)
        n_pair += nm
    n_eff = max(n / tau, 1.0)
    per_param = np.log(n_eff) if criterion == "bic" else 2.0
    p_sep, p_pool = 2 * n_law + 2 * ds + int(boundaries), n_law + 2 * ds
    sep = -2.0 * ll_sep / tau + p_sep * per_param
    pool = -2.0 * ll_pool / tau + p_pool * per_param
    return {"phases": [int(i), int(j)], "n_pair": round(n_pair, 1), "loss_nats": float(loss),
            "statistic": float(2.0 * loss / tau), "dof": int(n_law + boundaries), "law_parameters": int(n_law),
            "boundaries": int(boundaries), "threshold": float((n_law + boundaries) * per_param),
            "tau": float(tau), "n_eff": float(n_eff),
            f"{criterion}_separate": float(sep), f"{criterion}_pooled": float(pool), "delta": float(pool - sep)}


# ------------------------------------------------------------------------------------------ contact
def contact_threshold(forces):
    """The force magnitude that splits a set of demonstrations into free space and contact, by Otsu's rule.

    Otsu's threshold on ``log |F|``: the split maximising the variance between the two classes. Free-space
    samples sit at the sensor's noise or bias level, contact samples at the load the teacher pushes with —
    one to three decades apart, whatever the force units, the teacher's strength or the sensor's noise — so
    the split needs no force threshold (rescaling every force rescales it). Meaningful only when the demos
    contain both (a task that starts in free space).

    Parameters
    ----------
    forces : sequence of array, shape (n_d, 3)
        Forces at the model rate (block means), N.

    Returns
    -------
    threshold : float
        N; ``|F| > threshold`` is contact. ``inf`` when all forces are zero.
    """
    mag = np.concatenate([np.linalg.norm(np.asarray(f, float), axis=1) for f in forces])
    top = float(mag.max()) if len(mag) else 0.0
    if top <= 0.0:
        return np.inf
    x = np.sort(np.log(np.maximum(mag, 1e-12 * top)))
    n = len(x)
    if n < 2 or x[-1] == x[0]:
        return float(np.exp(x[0]))
    c = np.cumsum(x)
    k = np.arange(1, n)                     # the first k samples are free space
    w0, w1 = k / n, 1.0 - k / n
    m0, m1 = c[k - 1] / k, (c[-1] - c[k - 1]) / (n - k)
    between = w0 * w1 * (m0 - m1) ** 2
    between[x[1:] == x[:-1]] = -1.0         # a split between equal values is no split
    best = int(np.argmax(between))
    return float(np.exp(0.5 * (x[best] + x[best + 1])))


def contact_fractions(model, inputs):
    """Per phase, the γ-weighted fraction of its transitions in contact (``|F| >`` :func:`contact_threshold`).

    Parameters
    ----------
    model : InputDrivenARHMM
        Fitted (uses :attr:`~InputDrivenARHMM.train_gamma_`).
    inputs : sequence of array, shape (n_d, da)
        The training inputs at the model rate, one per demo, in the order of the fit (the transition out of
        sample t has the input of sample t).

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
    forces = [np.asarray(a, float)[:-1, start:start + 3] for a in inputs]
    thr = contact_threshold(forces)
    in_contact = np.concatenate([np.linalg.norm(f, axis=1) > thr for f in forces])
    g = model.train_gamma_
    return (g * in_contact[:, None]).sum(0) / np.maximum(g.sum(0), 1e-12)


# -------------------------------------------------------------------------------------------- merging
def _features(model, demos):
    feats = [model.features(d) for d in demos]
    return [f[0] for f in feats], [f[1] for f in feats]


def merge_phases(model, demos, criterion="bic", contact=False, k_min=1, max_merges=MAX_PHASES):
    """Merge phases that obey one force-to-motion law, by the information criterion; refit after each merge.

    Every pair is tested with :func:`pair_test`; the pair whose pooled law is best (lowest ``delta``) is merged
    if the criterion does not get worse (``delta <= 0``), EM is rerun from the merged responsibilities
    (:meth:`InputDrivenARHMM.merged`), and the pairs of the new model are tested, until no pair qualifies.
    ``τ`` is re-estimated from each refitted model and the largest value so far is kept: a model with more
    phases than the task follows the slow part of the noise (a wandering push) and its residuals look less
    correlated than the noise is. For the same reason a best pair that fails is tested once more with ``τ``
    of the model it would give (the pair merged, refitted) — the ``τ`` of the hypothesis under test.

    Parameters
    ----------
    model : InputDrivenARHMM
        Fitted.
    demos : sequence of Demo
        The training demos, in the order of the fit.
    criterion : {'bic', 'aic'}
    contact : bool
        Never merge a phase mostly in contact (> half of its transitions, :func:`contact_fractions`) with
        one mostly in free space: the same push gives the same law in free space and sliding on a plate
        (``v = g (f_teacher + f_contact)``), but they are different contact formations.
    k_min : int
        Stop at this many phases.
    max_merges : int

    Returns
    -------
    model : InputDrivenARHMM
        A new fitted model (or the same one), with ``merged_`` (one record per merge: the :func:`pair_test`
        dict plus ``k_before`` and ``log_likelihood_after``), ``merge_stop_`` (the test of the pair kept
        apart, plus ``k``; None when ``k_min`` phases are left) and ``tau_`` (the final ``τ``).
    """
    if criterion not in ("bic", "aic"):
        raise ValueError(f"criterion must be 'bic' or 'aic', got {criterion!r}")
    demos = model._demo_list(demos)
    states, inputs = _features(model, demos)
    data = SequenceData(states, inputs)
    tau = effective_samples(model, data)["tau"]
    merges, stop = [], None
    for _ in range(max_merges):
        k = model.n_phases_
        if k <= max(1, k_min):
            stop = None
            break
        stats = model._stats(data)
        frac = contact_fractions(model, inputs) if contact else None
        bounds = boundary_counts(model, data)
        cache = {}
        tests = [pair_test(model, stats, i, j, tau, data.n, criterion, cache, bounds[i, j])
                 for i in range(k) for j in range(i + 1, k)
                 if frac is None or (frac[i] > 0.5) == (frac[j] > 0.5)]
        if not tests:
            stop = None
            break
        best = min(tests, key=lambda r: r["delta"])
        i, j = best["phases"]
        keep = [m for m in range(k) if m not in (i, j)]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", HMMConvergenceWarning)
            merged = model.merged([[i, j]] + [[m] for m in keep], demos)
        tau_merged = max(tau, effective_samples(merged, data)["tau"])
        if best["delta"] > 0.0 and tau_merged > tau:
            # the test again with τ of the model under the hypothesis (the pair merged): with more phases than
            # the task has, the residuals lack the slow part of the noise and τ comes out too small
            best = pair_test(model, stats, i, j, tau_merged, data.n, criterion, cache, bounds[i, j])
        if best["delta"] > 0.0:
            stop = {**best, "k": int(k)}
            break
        merges.append({**best, "k_before": int(k), "log_likelihood_after": float(merged.log_likelihood_)})
        model, tau = merged, tau_merged
    model.merged_ = merges
    model.merge_stop_ = stop
    model.tau_ = tau
    if not model.converged_:
        warnings.warn("EM did not converge after merging phases", HMMConvergenceWarning, stacklevel=2)
    return model


def _criterion_value(model, tau, criterion, convention, k=None, log_likelihood=None):
    """``-2 log L / τ + p ln(N / τ)`` (BIC) or ``-2 log L / τ + 2 p`` (AIC) of a fitted model (or of the
    model's settings with ``k`` phases and log-likelihood ``log_likelihood``)."""
    k = model.n_phases_ if k is None else k
    ll = model.log_likelihood_ if log_likelihood is None else log_likelihood
    p = n_parameters(k, model._n_state, model._n_input, model.transitions, model.autoregression,
                     model.covariance_type, convention, model.input_gain)
    penalty = p * np.log(max(model.n_samples_ / tau, 1.0)) if criterion == "bic" else 2.0 * p
    return float(-2.0 * ll / tau + penalty)


def select_n_phases(demos, k_max=6, criterion="bic", k_min=1, merge=True, start="k_max", convention="full",
                    contact=False, **kwargs):
    """Choose the number of phases by one information criterion on the effective sample count.

    ``start='k_max'`` (default): fit ``K = k_max`` (or the largest K the data support) and let
    :func:`merge_phases` bring it down — every decision on K is then a pair test of one criterion, and the
    pairs are fitted from a partition fine enough to contain the true boundaries. ``start='bic'``: fit
    ``K = k_min..k_max``, start from the lowest ``-2 log L / τ + p ln(N / τ)`` (``τ`` from the largest fit),
    then merge; kept for comparison (a small-K fit can group the phases wrongly before any merge is tried).

    Parameters
    ----------
    demos : sequence of Demo
    k_max, k_min : int
        Range of K; K values the data cannot support (see ``fit``) are skipped and reported.
    criterion : {'bic', 'aic'}
    merge : bool
        Apply :func:`merge_phases` to the start model.
    start : {'k_max', 'bic'}
    convention : {'full', 'thesis'}
        Parameter count of the whole model for the reported scores (see :func:`n_parameters`).
    contact : bool
        Keep contact and free-space phases apart when merging (see :func:`merge_phases`).
    **kwargs
        Passed to :class:`InputDrivenARHMM` (``transitions``, ``random_state``, ``n_restarts`` ...).

    Returns
    -------
    model : InputDrivenARHMM
        Fitted, with ``selection_ = {"criterion", "convention", "start", "k_start", "k_best" (= k_start),
        "scores": {K: criterion of every model fitted or reached by merging, at the final τ}, "skipped",
        "merged": [...], "stop": {...} or None, "tau", "n_samples", "n_eff", "n_phases", "converged"}``.
    """
    if criterion not in ("bic", "aic"):
        raise ValueError(f"criterion must be 'bic' or 'aic', got {criterion!r}")
    if start not in ("k_max", "bic"):
        raise ValueError(f"start must be 'k_max' or 'bic', got {start!r}")
    if not (1 <= k_min <= k_max <= MAX_PHASES):
        raise ValueError(f"need 1 <= k_min <= k_max <= {MAX_PHASES}, got k_min={k_min}, k_max={k_max}")
    probe = InputDrivenARHMM(n_phases=1, **kwargs)
    demos = probe._demo_list(demos)
    names = [d.name or f"demo[{i}]" for i, d in enumerate(demos)]
    states, inputs = _features(probe, demos)
    models, skipped = {}, {}
    ks = range(k_max, k_min - 1, -1)
    for k in ks:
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
        models[k] = m
        if start == "k_max":
            break
    data = SequenceData(states, inputs)
    k_top = max(models)
    tau0 = effective_samples(models[k_top], data)["tau"]
    k_start = k_top if start == "k_max" else min(models, key=lambda k: _criterion_value(models[k], tau0,
                                                                                         criterion, convention))
    model = models[k_start]
    if merge:
        model = merge_phases(model, demos, criterion=criterion, contact=contact, k_min=k_min)
        tau = model.tau_
    else:
        model.merged_, model.merge_stop_, model.tau_ = [], None, tau0
        tau = tau0
        if not model.converged_:
            warnings.warn(f"EM did not converge for K={k_start}", HMMConvergenceWarning, stacklevel=2)
    scores = {int(k): _criterion_value(m, tau, criterion, convention) for k, m in models.items()}
    for rec in model.merged_:  # the models the merges reached
        k = rec["k_before"] - 1
        scores[k] = _criterion_value(model, tau, criterion, convention, k, rec["log_likelihood_after"])
    model.selection_ = {"criterion": criterion, "convention": convention, "start": start,
                        "k_start": int(k_start), "k_best": int(k_start), "scores": dict(sorted(scores.items())),
                        "skipped": skipped, "merged": model.merged_, "stop": model.merge_stop_,
                        "tau": float(tau), "n_samples": int(data.n), "n_eff": float(data.n / tau),
                        "n_phases": int(model.n_phases_),
                        "converged": {k: bool(m.converged_) for k, m in models.items()}}
    return model
