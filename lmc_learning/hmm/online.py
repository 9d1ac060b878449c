"""The forward filter one step at a time: what the executor runs on live pose and wrench (eqs. 6.4-6.7).

Two choices beyond the thesis' filter, both off by default (the filter is then eqs. 6.1-6.2 exactly):

* ``evidence`` — what each step conditions on: ``"motion"`` (eq. 6.1, the thesis: the transition
  ``s_t -> s_{t+1}`` under each phase's force-to-motion law), ``"contact"`` (the contact formation seen in
  the force, :mod:`lmc_learning.hmm.contact`) or ``"motion+contact"`` (both, as independent observations);
  ``weight`` multiplies the log-likelihood of each step (``1/τ``: one 50 Hz block carries ``1/τ`` of an
  independent sample's evidence, τ the autocorrelation time of the fit's residuals);
* ``transition_matrix`` — a fixed (K, K) matrix used instead of the input-driven softmax (eq. 6.2): the
  latter is linear in the raw force and extrapolates to any switch probability on a force larger than the
  demonstrations showed (an impact on a chamfer gave 0.8 per step); :func:`mean_transition_matrix` is eq.
  6.2 averaged over the demonstrations' own inputs (the geometric duration of each phase they showed);
* ``allowed`` — a (K, K) mask of the transitions the filter may make; :func:`left_to_right` forbids going
  back to an earlier policy phase. Forbidden entries get probability 0 and each row is renormalised over
  the permitted ones (stay is always permitted).

:func:`execution_terms` gives the same per-step terms for a whole sequence, so the batch
:func:`~lmc_learning.hmm.forward_filter` over them is the online filter step for step (tests: 1e-9).
"""
from __future__ import annotations

import numpy as np

from lmc_learning.hmm.contact import check_contact_model, contact_log_likelihoods, force_slice
from lmc_learning.hmm.inference import LOG2PI, condition_step, logsumexp, predict_step

__all__ = ["OnlinePhaseFilter", "EVIDENCE", "left_to_right", "mask_transitions", "execution_terms",
           "mean_transition_matrix"]

EVIDENCE = ("motion", "contact", "motion+contact")


def left_to_right(phase_to_policy):
    """Transitions that never return to an earlier policy phase.

    Parameters
    ----------
    phase_to_policy : sequence of int, length K
        Policy phase of each HMM phase (policy phases are numbered in the teacher's order).

    Returns
    -------
    allowed : array of bool, shape (K, K)
        ``allowed[i, j]`` iff ``phase_to_policy[j] >= phase_to_policy[i]``.
    """
    p = np.asarray(phase_to_policy, int)
    return p[None, :] >= p[:, None]


def mean_transition_matrix(model, states, inputs, gamma):
    """Eq. 6.2 averaged over the demonstrations where each phase was: ``P̄_ij = Σ_t γ_{t-1,i} p(ρ_t = j |
    ρ_{t-1} = i, ξ_t) / Σ_t γ_{t-1,i}`` — the expected transition counts out of phase i per step in it, so
    ``1 / (1 - P̄_ii)`` is the phase's mean duration in the demonstrations, in steps.

    Parameters
    ----------
    model : InputDrivenARHMM
        Fitted.
    states, inputs : sequence of array, shapes (m_d, ds), (m_d, da)
        The model-rate features of the demonstrations (``model.features``), in the order of the fit.
    gamma : array, shape (Σ_d (m_d - 1), K)
        Responsibilities of their transitions (``model.train_gamma_``).

    Returns
    -------
    P : array, shape (K, K)
        Rows sum to 1.
    """
    k = model.n_phases_
    n_tr = sum(len(s) - 1 for s in states)
    if n_tr != len(gamma):
        raise ValueError(f"mean_transition_matrix: gamma has {len(gamma)} rows for {n_tr} transitions")
    num, den = np.zeros((k, k)), np.zeros(k)
    start = 0
    for s, a in zip(states, inputs):
        s, a = np.asarray(s, float), np.asarray(a, float)
        n = len(s) - 1
        g = np.asarray(gamma, float)[start:start + n]
        start += n
        if n < 2:
            continue
        p = np.exp(model._log_trans(model._xi(s[1:n], a[1:n]), model.transition_weights_))  # into t = 1..n-1
        num += np.einsum("ti,tij->ij", g[:-1], p)
        den += g[:-1].sum(0)
    out = np.where(den[:, None] > 0, num / np.maximum(den, 1e-300)[:, None], np.eye(k))
    return out / out.sum(1, keepdims=True)


def _check_matrix(P, k):
    if P is None:
        return None
    try:
        P = np.asarray(P, float)
    except (TypeError, ValueError):
        raise ValueError(f"transition_matrix: expected a ({k}, {k}) matrix of numbers") from None
    if P.shape != (k, k) or not np.all(P >= 0) or not np.allclose(P.sum(1), 1.0, atol=1e-6):
        raise ValueError(f"transition_matrix: expected a ({k}, {k}) matrix of probabilities with rows summing "
                         f"to 1, got shape {P.shape}")
    with np.errstate(divide="ignore"):
        return np.log(P)


def mask_transitions(log_trans, allowed):
    """Log transition matrices restricted to ``allowed`` and renormalised per row.

    Parameters
    ----------
    log_trans : array, shape (..., K, K)
    allowed : array of bool, shape (K, K), or None (no restriction)

    Returns
    -------
    array, shape (..., K, K)
        ``-inf`` where not allowed; each row a log distribution over the allowed targets.
    """
    if allowed is None:
        return log_trans
    z = np.where(allowed, log_trans, -np.inf)
    return z - logsumexp(z, axis=-1)[..., None]


def _check_options(model, evidence, contact, weight):
    if evidence not in EVIDENCE:
        raise ValueError(f"evidence: expected one of {', '.join(EVIDENCE)}, got {evidence!r}")
    weight = float(weight)
    if not 0.0 < weight <= 1.0:
        raise ValueError(f"weight: expected 0 < weight <= 1 (the evidence of one step), got {weight!r}")
    terms = None
    if evidence != "motion":
        fs = force_slice(tuple(model.inputs))
        if fs is None:
            raise ValueError(f"evidence {evidence!r} needs a force among the model's inputs, got "
                             f"{list(model.inputs)}")
        if contact is None:
            raise ValueError(f"evidence {evidence!r} needs the policy's hmm.contact block (learned with the "
                             "segmentation); none given")
        terms = (fs, *check_contact_model(contact, model.n_phases_))
    return evidence, weight, terms


def execution_terms(model, s_prev, a, s_next, evidence="motion", contact=None, allowed=None, weight=1.0,
                    transition_matrix=None):
    """Per-step terms of the execution filter over a whole sequence: ``(log π, log_trans, log_lik)``.

    The arguments after ``s_next`` as :class:`OnlinePhaseFilter`; ``s_prev, a, s_next`` as the model's
    ``_seq_terms`` (shapes (T, ds), (T, da), (T, ds)). ``forward_filter(*execution_terms(...))`` is the
    online filter fed the same transitions.
    """
    evidence, weight, terms = _check_options(model, evidence, contact, weight)
    log_pi, log_trans, log_lik = model._seq_terms(s_prev, a, s_next)
    fixed = _check_matrix(transition_matrix, model.n_phases_)
    if fixed is not None:
        log_trans = np.broadcast_to(fixed, log_trans.shape)
    log_trans = mask_transitions(log_trans, allowed)
    if evidence == "contact":
        log_lik = np.zeros_like(log_lik)
    if terms is not None:
        fs, *c = terms
        log_lik = log_lik + contact_log_likelihoods(np.asarray(a, float)[:, fs], *c)
    return log_pi, log_trans, weight * log_lik


class OnlinePhaseFilter:
    """The forward algorithm one step at a time, for the executor (eqs. 6.4-6.7).

    Steps exactly :func:`predict_step` and :func:`condition_step`, so feeding a whole sequence reproduces
    the batch :func:`forward_filter` (tests check 1e-9). Feed features at the model's rate (``rate_hz``).

    Parameters
    ----------
    model : InputDrivenARHMM
        A fitted model (or one from :meth:`InputDrivenARHMM.from_dict`).
    evidence : {"motion", "contact", "motion+contact"}
        What each step conditions on (module docstring); ``"motion"`` is the thesis' filter.
    contact : dict, optional
        The ``hmm.contact`` block (needed by the contact evidences).
    allowed : array of bool, shape (K, K), optional
        Permitted transitions (e.g. :func:`left_to_right`); default all.
    weight : float
        Multiplies each step's log-likelihood, in (0, 1]; 1 is the thesis' filter.
    transition_matrix : array, shape (K, K), optional
        Fixed transition probabilities instead of eq. 6.2 (e.g. :func:`mean_transition_matrix`).
    """

    def __init__(self, model, evidence="motion", contact=None, allowed=None, weight=1.0, transition_matrix=None):
        model._check_fitted()
        self.model = model
        k = model.n_phases_
        self.evidence, self.weight, self._contact = _check_options(model, evidence, contact, weight)
        if allowed is not None:
            allowed = np.asarray(allowed, bool)
            if allowed.shape != (k, k) or not np.all(np.diag(allowed)):
                raise ValueError(f"allowed: expected a ({k}, {k}) mask that permits staying, got shape "
                                 f"{allowed.shape}")
        self.allowed = allowed
        if self._contact is not None:  # the per-step form of contact_log_likelihoods, constants hoisted
            fs, thr, lpf, lpc, mean, var, lnov, lknown, pmean, pvar = self._contact
            self._cs = (fs, thr, lpf, mean, 1.0 / var, lpc + lknown - 0.5 * (np.log(var).sum(1) + 6 * LOG2PI),
                        None if np.all(np.isneginf(lnov)) else
                        (pmean, 1.0 / pvar, lpc + lnov - 0.5 * (np.log(pvar).sum() + 6 * LOG2PI)))
        self._fixed = _check_matrix(transition_matrix, k)
        if self._fixed is not None:
            self._fixed = mask_transitions(self._fixed, allowed)
        self._log_pi0 = np.log(model.startprob_)
        self._W = np.ascontiguousarray(model.transition_weights_.transpose(2, 0, 1).reshape(-1, k * k).T)
        self._A = model.A_
        self._A_is_identity = bool(np.all(model.A_ == np.eye(model.A_.shape[1])))
        self._Bf = np.ascontiguousarray(model.B_[:, :, :-1])
        self._c = model.B_[:, :, -1]
        chol = np.linalg.cholesky(model.covars_)
        self._Linv = np.linalg.inv(chol)
        ds = model.A_.shape[1]
        self._const = -np.sum(np.log(np.diagonal(chol, axis1=1, axis2=2)), axis=1) - 0.5 * ds * LOG2PI
        self._mode = model.transitions
        self._k = k
        self.reset()

    def reset(self):
        """Forget the past; the next update uses the start probabilities."""
        self.log_alpha = None
        self.n_steps = 0
        self._log_pi = self._log_pi0

    def log_likelihoods(self, s_prev, s, a):
        """``log N(s; A_k s_prev + B_k [a; 1], Σ_k)`` for every phase, array of shape (K,)."""
        mean = self._Bf @ a + self._c
        mean += s_prev if self._A_is_identity else self._A @ s_prev
        z = np.matmul(self._Linv, (s - mean)[:, :, None])[:, :, 0]
        return self._const - 0.5 * (z * z).sum(axis=1)

    def contact_log_likelihoods(self, a):
        """:func:`~lmc_learning.hmm.contact.contact_log_likelihoods` of one input ``a`` (the same numbers,
        computed for one sample), array of shape (K,)."""
        fs, thr, lpf, mean, w, const, pool = self._cs
        f = a[fs]
        mag = np.sqrt(f @ f)
        if mag <= thr:
            return lpf.copy()
        x, y, z = f / mag
        r2 = 1.4142135623730951
        d = np.array([x * x, y * y, z * z, r2 * x * y, r2 * x * z, r2 * y * z])
        e = d - mean
        ll = const - 0.5 * (e * e * w).sum(1)
        if pool is not None:
            pmean, pw, pconst = pool
            ep = d - pmean
            ll = np.logaddexp(ll, pconst - 0.5 * (ep * ep * pw).sum())
        return ll

    def evidence_log_likelihoods(self, s_prev, s, a):
        """The step's weighted log-likelihood under the chosen ``evidence``, array of shape (K,)."""
        if self.evidence == "motion":
            ll = self.log_likelihoods(s_prev, s, a)
        else:
            ll = self.contact_log_likelihoods(a)
            if self.evidence == "motion+contact":
                ll = ll + self.log_likelihoods(s_prev, s, a)
        return ll if self.weight == 1.0 else self.weight * ll

    def log_transitions(self, s_prev, a):
        """Log transition matrix into the current step, array of shape (K, K) (``allowed`` applied)."""
        if self._fixed is not None:
            return self._fixed
        if self._mode == "input":
            xi = np.append(a, 1.0)
        elif self._mode == "state":
            xi = np.append(s_prev, 1.0)
        else:
            xi = np.ones(1)
        logits = (self._W @ xi).reshape(self._k, self._k)
        if self.allowed is not None:
            logits = np.where(self.allowed, logits, -np.inf)
        m = logits.max(axis=1, keepdims=True)
        return logits - (np.log(np.exp(logits - m).sum(axis=1, keepdims=True)) + m)

    def update(self, s_prev, s, a):
        """Condition on the transition ``s_prev -> s`` under input ``a`` (all at the model's rate).

        Parameters
        ----------
        s_prev, s : array, shape (ds,)
            Consecutive state features (e.g. TCP position, m, world frame).
        a : array, shape (da,)
            Input features at the time of ``s_prev`` (e.g. contact force, N, world frame).

        Returns
        -------
        posterior : array, shape (K,)
            Filtered phase probabilities ``α_t``; the active phase is its argmax.
        """
        s_prev = np.asarray(s_prev, float)
        s = np.asarray(s, float)
        a = np.asarray(a, float)
        if self.log_alpha is None:
            pred = self._log_pi
        else:
            pred = predict_step(self.log_alpha, self.log_transitions(s_prev, a))
        self.log_alpha, self.log_norm = condition_step(pred, self.evidence_log_likelihoods(s_prev, s, a))
        self.n_steps += 1
        return np.exp(self.log_alpha)

    def restrict(self, phases):
        """Condition the posterior on "the phase is one of ``phases``" (an executed hand-over the filter did
        not make: the sequence fallback). Their relative weights are kept; if all are 0, they share equally.
        Before the first update the start probabilities are restricted instead."""
        idx = np.asarray(sorted(set(int(p) for p in phases)), int)
        base = self._log_pi if self.log_alpha is None else self.log_alpha
        z = np.full(self._k, -np.inf)
        z[idx] = base[idx]
        if not np.any(np.isfinite(z[idx])):
            z[idx] = 0.0
        z = z - logsumexp(z)
        if self.log_alpha is None:
            self._log_pi = z
        else:
            self.log_alpha = z

    @property
    def phase(self):
        """Current most probable phase (int), or None before the first update."""
        return None if self.log_alpha is None else int(np.argmax(self.log_alpha))
