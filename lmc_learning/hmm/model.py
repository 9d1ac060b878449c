"""The input-driven AR-HMM estimator: :class:`InputDrivenARHMM`, fitted by EM (thesis ch. 6, eqs. 6.1-6.2).

sklearn/hmmlearn habits: constructor arguments are the settings (:meth:`InputDrivenARHMM.get_params`),
learned values end in ``_``, ``fit`` returns ``self``. The E-step is :func:`~lmc_learning.hmm.inference.e_step`
and the M-step and initialisation are the pure functions of :mod:`lmc_learning.hmm.em`; this module holds
what ties them to demonstrations: features, validation, the EM loop, prediction and serialisation.
"""
from __future__ import annotations

import warnings

import numpy as np

from lmc_learning.hmm.em import (grouped_responsibilities, kmeans_init, m_step_dynamics, m_step_transitions,
                                 n_parameters)
from lmc_learning.hmm.features import INPUT_FEATURES, STATE_FEATURES, SequenceData, demo_features
from lmc_learning.hmm.inference import LOG2PI, backward_pass, e_step, forward_filter, logsumexp, viterbi
from lmc_learning.hmm.serialise import model_from_dict, model_to_dict

__all__ = ["MAX_PHASES", "HMMConvergenceWarning", "InsufficientDataError", "InputDrivenARHMM"]

#: most phases a model may have
MAX_PHASES = 10


class HMMConvergenceWarning(UserWarning):
    """EM stopped at ``max_iter`` before the log-likelihood settled (see ``converged_``)."""


class InsufficientDataError(ValueError):
    """More phases than the demonstrations can support (the message gives the sample counts)."""


class InputDrivenARHMM:
    """Autoregressive HMM with input-driven (or state-driven, or fixed) transitions, fitted by EM.

    Parameters
    ----------
    n_phases : int
        Number of phases K, 1..10.
    transitions : {'input', 'state', 'fixed'}
        Transition features ``ξ``: ``[a; 1]`` (thesis), ``[s; 1]`` (Kroemer) or ``[1]``.
    autoregression : {'identity', 'full'}
        ``A_k = I`` (default, see :mod:`lmc_learning.hmm`) or learned.
    state, inputs : tuple of str
        Which parts of pose and wrench form ``s`` and ``a`` (see :func:`demo_features`).
    rate_hz : float or None
        Downsampling rate for EM and filtering (default 50 Hz).
    covariance_type : {'diag', 'full'}
        Shape of ``Σ_k``. ``'diag'`` (default): a contact suppresses motion noise along its normal, and a
        full ``Σ`` then tells the left plate from the right one by the orientation of that flat noise
        ellipsoid alone (over-segmentation); per-axis variances are the same for mirror-image contacts.
    n_restarts : int
        EM runs from different seeded k-means initialisations; the best log-likelihood wins.
    max_iter, tol : int, float
        EM stops when the log-likelihood per transition improves by less than ``tol`` nats.
    ridge : float
        Ridge weight of the dynamics regression, relative to each regressor's mean square over the data.
    transition_l2 : float
        L2 weight on the (standardised) transition weights ``W``.
    covar_floor : float
        Added to every ``Σ_k``, relative to the per-axis variance of ``Δs`` over the data.
    input_gain : {'phase', 'shared'}
        ``'phase'``: every phase has its own force columns of ``B_k`` (eq. 6.1 as written). ``'shared'``:
        the force columns are one matrix for all phases and only the constant column (the desired
        displacement per step) and ``Σ_k`` are per phase. For a person guiding a gravity-compensated arm
        that is the physics: the arm's admittance (force -> motion) does not change with the task phase,
        only the person's intention does; per-phase force gains can instead "explain" a slide by the
        friction it causes (docs/SEGMENTATION.md).
    random_state : int or None

    Attributes
    ----------
    n_phases_ : int
    startprob_ : array, shape (K,)
    transition_weights_ : array, shape (K, K, p)
        ``W[i, j]`` acting on the physical features ``ξ`` (not standardised); ``W[i, i] = 0``.
    A_ : array, shape (K, ds, ds)
    B_ : array, shape (K, ds, da + 1)
        Last column: the constant term (desired displacement per step).
    covars_ : array, shape (K, ds, ds)
    log_likelihood_ : float
        Training log-likelihood of the best restart.
    monitor_ : list of float
        Per-iteration log-likelihood of the best restart.
    converged_ : bool
    n_iter_ : int
    n_samples_ : int
        Number of (downsampled) transitions used for fitting.
    train_gamma_ : array, shape (n_samples_, K) or None
        Smoothed responsibilities ``γ`` of the training transitions (the demos one after the other, in the
        order given to ``fit``), columns in the final phase numbering; None for a model from
        :meth:`from_dict`. :meth:`merged` and :func:`~lmc_learning.hmm.selection.merge_phases` start from it.
    """

    def __init__(self, n_phases=3, transitions="input", autoregression="identity", state=("position",),
                 inputs=("force",), rate_hz=50.0, covariance_type="diag", n_restarts=3, max_iter=100,
                 tol=1e-4, ridge=1e-3, transition_l2=1.0, covar_floor=1e-3, input_gain="phase",
                 random_state=None):
        self.n_phases = n_phases
        self.transitions = transitions
        self.autoregression = autoregression
        self.state = state
        self.inputs = inputs
        self.rate_hz = rate_hz
        self.covariance_type = covariance_type
        self.n_restarts = n_restarts
        self.max_iter = max_iter
        self.tol = tol
        self.ridge = ridge
        self.transition_l2 = transition_l2
        self.covar_floor = covar_floor
        self.input_gain = input_gain
        self.random_state = random_state

    _PARAMS = ("n_phases", "transitions", "autoregression", "state", "inputs", "rate_hz", "covariance_type",
               "n_restarts", "max_iter", "tol", "ridge", "transition_l2", "covar_floor", "input_gain",
               "random_state")

    def get_params(self):
        """Constructor arguments as a dict (sklearn style)."""
        return {name: getattr(self, name) for name in self._PARAMS}

    # ------------------------------------------------------------------ validation and features
    def _check_params(self):
        k = self.n_phases
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)):
            raise ValueError(f"n_phases must be an integer 1..{MAX_PHASES}, got {k!r}")
        if not 1 <= k <= MAX_PHASES:
            raise ValueError(f"n_phases must be in 1..{MAX_PHASES}, got {k}")
        if self.transitions not in ("input", "state", "fixed"):
            raise ValueError(f"transitions must be 'input', 'state' or 'fixed', got {self.transitions!r}")
        if self.autoregression not in ("identity", "full"):
            raise ValueError(f"autoregression must be 'identity' or 'full', got {self.autoregression!r}")
        if self.covariance_type not in ("full", "diag"):
            raise ValueError(f"covariance_type must be 'full' or 'diag', got {self.covariance_type!r}")
        if self.input_gain not in ("phase", "shared"):
            raise ValueError(f"input_gain must be 'phase' or 'shared', got {self.input_gain!r}")
        if int(self.n_restarts) < 1:
            raise ValueError(f"n_restarts must be >= 1, got {self.n_restarts}")
        for name in self.state:
            if name not in STATE_FEATURES:
                raise ValueError(f"state feature {name!r} unknown; choose from {sorted(STATE_FEATURES)}")
        for name in self.inputs:
            if name not in INPUT_FEATURES:
                raise ValueError(f"input feature {name!r} unknown; choose from {sorted(INPUT_FEATURES)}")

    def features(self, demo):
        """``(s, a, t)`` of one demo at the model's rate (see :func:`demo_features`)."""
        return demo_features(demo, self.state, self.inputs, self.rate_hz)

    def _demo_list(self, demos):
        if hasattr(demos, "position_world"):
            demos = [demos]
        demos = list(demos)
        if not demos:
            raise ValueError("no demonstrations given")
        for d in demos:
            if not hasattr(d, "position_world"):
                raise ValueError(f"expected lmc_msgs_py.demo.Demo objects, got {type(d).__name__}")
        return demos

    @property
    def _n_state(self):
        return sum(STATE_FEATURES[n] for n in self.state)

    @property
    def _n_input(self):
        return sum(INPUT_FEATURES[n] for n in self.inputs)

    def per_phase_min_samples(self):
        """Fewest transitions (at the model rate) one phase needs: ``max(10, 2 (q + ds))``.

        ``q`` regressors and ``ds`` variances per phase: twice as many samples as the phase's parameters
        of each output axis. ``fit`` needs ``n_phases`` times this many transitions in all.
        """
        ds, da = self._n_state, self._n_input
        q = da + 1 + (ds if self.autoregression == "full" else 0)
        return max(10, 2 * (q + ds))

    def _xi(self, s_prev, a):
        ones = np.ones((len(s_prev), 1))
        if self.transitions == "input":
            return np.hstack([a, ones])
        if self.transitions == "state":
            return np.hstack([s_prev, ones])
        return ones

    def _regressors(self, s_prev, a):
        ones = np.ones((len(s_prev), 1))
        if self.autoregression == "full":
            return np.hstack([s_prev, a, ones])
        return np.hstack([a, ones])

    # ------------------------------------------------------------------ likelihoods
    def _log_lik(self, s_prev, a, s_next, A=None, B=None, covars=None):
        A = self.A_ if A is None else A
        B = self.B_ if B is None else B
        covars = self.covars_ if covars is None else covars
        u = np.hstack([a, np.ones((len(a), 1))])
        k, ds = A.shape[0], A.shape[1]
        out = np.empty((len(s_prev), k))
        for j in range(k):
            mean = s_prev @ A[j].T + u @ B[j].T
            chol = np.linalg.cholesky(covars[j])
            r = np.linalg.solve(chol, (s_next - mean).T)
            out[:, j] = -0.5 * np.sum(r * r, axis=0) - np.sum(np.log(np.diag(chol))) - 0.5 * ds * LOG2PI
        return out

    def _log_trans(self, xi, W):
        logits = np.einsum("kjp,np->nkj", W, xi)
        return logits - logsumexp(logits, axis=-1)[..., None]

    # ------------------------------------------------------------------ M-step
    def _shared_cols(self):
        """Columns of the regressors ``X`` whose coefficients all phases share (the force columns)."""
        if self.input_gain != "shared":
            return np.zeros(0, dtype=int)
        start = self._n_state if self.autoregression == "full" else 0
        return np.arange(start, start + self._n_input)

    def _m_step_dynamics(self, gamma, stats):
        """``A, B, Σ`` of every phase from the responsibilities ``gamma`` (n, K), with this model's settings."""
        return m_step_dynamics(stats["X"], stats["Y"], gamma, stats["lam"], stats["floor"], self._shared_cols(),
                               self._n_input, self.covariance_type, self.autoregression)

    # ------------------------------------------------------------------ fitting
    def fit(self, demos):
        """Fit the model by EM to one or more demonstrations.

        Parameters
        ----------
        demos : Demo or sequence of Demo
            Phases are shared: the same phase id means the same dynamics in every demo.

        Returns
        -------
        self
        """
        self._check_params()
        demos = self._demo_list(demos)
        feats = [self.features(d) for d in demos]
        names = [d.name or f"demo[{i}]" for i, d in enumerate(demos)]
        return self._fit_features([f[0] for f in feats], [f[1] for f in feats], names=names)

    def fit_features(self, states, inputs):
        """Fit on feature sequences directly (already at the model's rate).

        Parameters
        ----------
        states : sequence of array, shape (n_d, ds)
        inputs : sequence of array, shape (n_d, da)

        Returns
        -------
        self
        """
        self._check_params()
        return self._fit_features([np.asarray(s, float) for s in states],
                                  [np.asarray(a, float) for a in inputs])

    def merged(self, groups, demos, **params):
        """A new model with one phase per group of this model's phases, refitted by EM.

        EM starts from the responsibilities of each group summed (``γ_new[:, g] = Σ_{k in groups[g]} γ[:, k]``
        of :attr:`train_gamma_`), so it begins where this fit ended with the grouped phases already one.

        Parameters
        ----------
        groups : sequence of sequence of int
            A partition of the phases 0..K-1; new phase g is the union of ``groups[g]``.
        demos : Demo or sequence of Demo
            The demonstrations this model was fitted to, in the same order (``train_gamma_`` rows are
            their transitions).
        **params
            Constructor arguments to change for the new model (e.g. ``random_state``); ``n_phases`` is
            ``len(groups)``.

        Returns
        -------
        InputDrivenARHMM
            Fitted; warns :class:`HMMConvergenceWarning` if EM does not converge.

        Raises
        ------
        ValueError
            ``groups`` is not a partition of the phases, or the demos are not the training demos.
        RuntimeError
            This model has no training responsibilities (not fitted, or from :meth:`from_dict`).
        """
        self._check_fitted()
        g = getattr(self, "train_gamma_", None)
        if g is None:
            raise RuntimeError("merged() needs the training responsibilities of a model fitted by fit()")
        groups = [[int(p) for p in grp] for grp in groups]
        if sorted(p for grp in groups for p in grp) != list(range(self.n_phases_)) or not all(groups):
            raise ValueError(f"groups must partition the phases 0..{self.n_phases_ - 1}, got {groups}")
        feats = [self.features(d) for d in self._demo_list(demos)]
        states, inputs = [f[0] for f in feats], [f[1] for f in feats]
        if sum(len(s) - 1 for s in states) != len(g):
            raise ValueError(f"the demos have {sum(len(s) - 1 for s in states)} transitions at the model rate, "
                             f"the training data had {len(g)}: merged() needs the training demos")
        g0 = grouped_responsibilities(g, groups)
        new = type(self)(**{**self.get_params(), **params, "n_phases": len(groups)})
        new._check_params()
        return new._fit_features(states, inputs, init_gamma=g0)

    def _stats(self, data):
        X = self._regressors(data.s_prev, data.a)
        Y = data.s_next - data.s_prev
        msq = np.mean(X * X, axis=0)
        lam = self.ridge * msq
        lam[-1] = 0.0  # the constant column is not shrunk
        var = np.var(Y, axis=0) + 1e-18
        floor = self.covar_floor * np.diag(var) + 1e-15 * np.eye(Y.shape[1])
        xi = self._xi(data.s_prev, data.a)
        mu = xi[:, :-1].mean(axis=0) if xi.shape[1] > 1 else np.zeros(0)
        sd = xi[:, :-1].std(axis=0) + 1e-12 if xi.shape[1] > 1 else np.zeros(0)
        xi_std = np.hstack([(xi[:, :-1] - mu) / sd, xi[:, -1:]])
        return {"X": X, "Y": Y, "lam": lam, "floor": floor, "xi_std": xi_std, "xi_mu": mu, "xi_sd": sd}

    def _check_data(self, states, inputs, names=None):
        if len(states) != len(inputs) or not states:
            raise ValueError("need one input sequence per state sequence, and at least one")
        ds, da = self._n_state, self._n_input
        for i, (s, a) in enumerate(zip(states, inputs)):
            nm = names[i] if names else f"sequence {i}"
            if s.ndim != 2 or s.shape[1] != ds or a.ndim != 2 or a.shape[1] != da or len(s) != len(a):
                raise ValueError(f"{nm}: expected s of shape (n, {ds}) and a of shape (n, {da}), "
                                 f"got {s.shape} and {a.shape}")
            if len(s) < 3:
                raise ValueError(f"{nm}: {len(s)} samples at the model rate; at least 3 are needed")
            if not (np.all(np.isfinite(s)) and np.all(np.isfinite(a))):
                raise ValueError(f"{nm}: contains NaN or inf")
        n = sum(len(s) - 1 for s in states)
        need = self.n_phases * self.per_phase_min_samples()
        if n < need:
            counts = ", ".join(f"{names[i] if names else i}: {len(s) - 1}" for i, s in enumerate(states))
            rate = f" at {self.rate_hz:g} Hz" if self.rate_hz else ""
            raise InsufficientDataError(
                f"n_phases={self.n_phases} needs at least {need} transitions{rate} "
                f"({self.per_phase_min_samples()} per phase), but the demos have {n} ({counts}); "
                "use fewer phases or longer / more demonstrations")

    def _fit_features(self, states, inputs, names=None, init_gamma=None):
        self._check_data(states, inputs, names)
        data = SequenceData(states, inputs)
        stats = self._stats(data)
        rng = np.random.default_rng(self.random_state)
        best = None
        inits = [init_gamma] if init_gamma is not None else [None] * int(self.n_restarts)
        for r, g0 in enumerate(inits):
            if g0 is None:
                g0 = kmeans_init(stats["Y"], data.a, data.lengths, self.n_phases, rng)
            res = self._em(data, stats, g0)
            if best is None or res["ll"] > best["ll"]:
                best = res
        self._set_fitted(best, stats, data)
        self._canonicalise(data)
        if not self.converged_:
            warnings.warn(f"EM did not converge in {self.max_iter} iterations (K={self.n_phases_}, last "
                          f"improvement {self._last_delta:.2e} nats per sample > tol={self.tol:g})",
                          HMMConvergenceWarning, stacklevel=3)
        return self

    def _init_from_gamma(self, data, stats, gamma):
        k = gamma.shape[1]
        A, B, covars = self._m_step_dynamics(gamma, stats)
        pi = gamma[data.first].sum(0) + 1e-3
        pi /= pi.sum()
        p = stats["xi_std"].shape[1]
        W = np.zeros((k, k, p))
        if k > 1:
            # hard transition counts from the initial labels
            lab = np.argmax(gamma, axis=1)
            sel = ~data.first
            prev = np.roll(lab, 1)[sel]
            cur = lab[sel]
            counts = np.full((k, k), 0.5)
            np.add.at(counts, (prev, cur), 1.0)
            logp = np.log(counts / counts.sum(1, keepdims=True))
            W[:, :, -1] = logp - np.diag(logp)[:, None]
        return pi, W, A, B, covars

    def _em(self, data, stats, gamma0):
        k = gamma0.shape[1]
        pi, W, A, B, covars = self._init_from_gamma(data, stats, gamma0)
        xi_std = stats["xi_std"]
        monitor = []
        converged = False
        delta = np.inf
        for it in range(int(self.max_iter)):
            log_lik = self._log_lik(data.s_prev, data.a, data.s_next, A, B, covars)
            log_trans = self._log_trans(xi_std, W)
            ll, gamma, zeta = e_step(data, np.log(pi), log_trans, log_lik, need_zeta=k > 1)
            monitor.append(ll)
            if it > 0:
                delta = (monitor[-1] - monitor[-2]) / data.n
                if abs(delta) < self.tol:
                    converged = True
                    break
            pi = gamma[data.first].sum(0) + 1e-3
            pi /= pi.sum()
            A, B, covars = self._m_step_dynamics(gamma, stats)
            W = m_step_transitions(xi_std[~data.first], zeta, W, self.transition_l2)
        if k == 1 and len(monitor) >= 1 and not converged:
            converged = len(monitor) >= 2 and abs(delta) < self.tol
        return {"ll": monitor[-1], "pi": pi, "W": W, "A": A, "B": B, "covars": covars, "monitor": monitor,
                "converged": converged, "n_iter": len(monitor), "delta": delta, "gamma": gamma}

    def _set_fitted(self, res, stats, data):
        mu, sd = stats["xi_mu"], stats["xi_sd"]
        W = res["W"].copy()
        if W.shape[2] > 1:
            W_phys = np.empty_like(W)
            W_phys[..., :-1] = W[..., :-1] / sd
            W_phys[..., -1] = W[..., -1] - np.sum(W[..., :-1] * mu / sd, axis=-1)
            W = W_phys
        self.n_phases_ = res["pi"].shape[0]
        self.startprob_ = res["pi"]
        self.transition_weights_ = W
        self.A_, self.B_, self.covars_ = res["A"], res["B"], res["covars"]
        self.log_likelihood_ = float(res["ll"])
        self.monitor_ = list(res["monitor"])
        self.converged_ = bool(res["converged"])
        self.n_iter_ = int(res["n_iter"])
        self.n_samples_ = int(data.n)
        self._last_delta = float(res["delta"])
        self.train_gamma_ = res["gamma"]

    def _permute(self, order):
        order = np.asarray(order)
        self.startprob_ = self.startprob_[order]
        self.transition_weights_ = self.transition_weights_[order][:, order]
        self.A_, self.B_, self.covars_ = self.A_[order], self.B_[order], self.covars_[order]
        if getattr(self, "train_gamma_", None) is not None:
            self.train_gamma_ = self.train_gamma_[:, order]

    def _canonicalise(self, data):
        """Renumber phases by first appearance (Viterbi path) in the first sequence, then the next ..."""
        order = []
        start = 0
        for ln in data.lengths:
            sl = slice(start, start + ln)
            path = self._viterbi_flat(data.s_prev[sl], data.a[sl], data.s_next[sl])
            for p in path:
                if p not in order:
                    order.append(int(p))
            start += ln
        rest = [j for j in np.argsort(-self.train_gamma_.sum(0)) if j not in order]
        self._permute(order + [int(j) for j in rest])

    # ------------------------------------------------------------------ inference
    def _check_fitted(self):
        if not hasattr(self, "startprob_"):
            raise RuntimeError("this InputDrivenARHMM is not fitted yet; call fit(demos) or from_dict()")

    def _seq_terms(self, s_prev, a, s_next):
        log_lik = self._log_lik(s_prev, a, s_next)
        log_trans = self._log_trans(self._xi(s_prev, a), self.transition_weights_)
        return np.log(self.startprob_), log_trans, log_lik

    def _viterbi_flat(self, s_prev, a, s_next):
        return viterbi(*self._seq_terms(s_prev, a, s_next))[0]

    def _demo_terms(self, demo):
        s, a, t = self.features(demo)
        if len(s) < 2:
            raise ValueError(f"Demo {demo.name!r}: fewer than 2 samples at {self.rate_hz} Hz")
        return (s[:-1], a[:-1], s[1:]), t

    @staticmethod
    def _to_samples(values, t_model, t_demo):
        """Map per-transition values (transition k covers [t_model[k], t_model[k+1])) to every sample."""
        idx = np.searchsorted(t_model, t_demo, side="right") - 1
        idx = np.clip(idx, 0, len(values) - 1)
        return values[idx]

    def predict(self, demo, method="viterbi"):
        """Phase label of every sample of ``demo`` (at the demo's own rate).

        Parameters
        ----------
        demo : Demo
        method : {'viterbi', 'posterior', 'filter'}
            Most probable path; argmax of the smoothed posterior γ; or argmax of the filtered α (what the
            executor sees online).

        Returns
        -------
        labels : array of int, shape (len(demo),)
        """
        self._check_fitted()
        (sp, a, sn), t = self._demo_terms(demo)
        if method == "viterbi":
            lab = self._viterbi_flat(sp, a, sn)
        elif method == "posterior":
            lab = np.argmax(self._posterior(sp, a, sn), axis=1)
        elif method == "filter":
            log_alpha, _ = forward_filter(*self._seq_terms(sp, a, sn))
            lab = np.argmax(log_alpha, axis=1)
        else:
            raise ValueError(f"method must be 'viterbi', 'posterior' or 'filter', got {method!r}")
        return self._to_samples(lab, t, np.asarray(demo.t, float))

    def _posterior(self, sp, a, sn):
        log_pi, log_trans, log_lik = self._seq_terms(sp, a, sn)
        log_alpha, log_norm = forward_filter(log_pi, log_trans, log_lik)
        log_beta = backward_pass(log_trans, log_lik, log_norm)
        lg = log_alpha + log_beta
        return np.exp(lg - logsumexp(lg, axis=1)[:, None])

    def predict_proba(self, demo):
        """Smoothed phase posterior γ of every sample, array of shape (len(demo), K)."""
        self._check_fitted()
        (sp, a, sn), t = self._demo_terms(demo)
        return self._to_samples(self._posterior(sp, a, sn), t, np.asarray(demo.t, float))

    def score(self, demos):
        """Total log-likelihood (nats) of one or more demos at the model's rate."""
        self._check_fitted()
        total = 0.0
        for d in self._demo_list(demos):
            (sp, a, sn), _ = self._demo_terms(d)
            total += float(np.sum(forward_filter(*self._seq_terms(sp, a, sn))[1]))
        return total

    def _n_obs(self, demos):
        return sum(len(self.features(d)[0]) - 1 for d in self._demo_list(demos))

    def n_parameters(self, convention="full"):
        """Free scalars of the fitted model; see :func:`n_parameters` for the count written out."""
        self._check_fitted()
        return n_parameters(self.n_phases_, self._n_state, self._n_input, self.transitions,
                            self.autoregression, self.covariance_type, convention, self.input_gain)

    def bic(self, demos, convention="full", tau=1.0):
        """Bayesian information criterion, ``-2 log L / τ + p log(N / τ)`` (lower is better).

        ``N`` is the number of transitions at the model's rate and ``p`` is :meth:`n_parameters` —
        by default ``p = (K-1) + K(K-1) dim(ξ) + K [ds (da+1) + ds(ds+1)/2 (+ ds² if A is learned)]``;
        ``convention='thesis'`` uses the thesis' ``p = K² + 2K - 1``. ``τ`` (transitions per independent
        sample, :func:`~lmc_learning.hmm.selection.effective_samples`) counts autocorrelated residuals as
        ``N / τ`` samples; 1 is the plain BIC.
        """
        n_eff = max(self._n_obs(demos) / float(tau), 1.0)
        return -2.0 * self.score(demos) / float(tau) + self.n_parameters(convention) * np.log(n_eff)

    def aic(self, demos, convention="full", tau=1.0):
        """Akaike information criterion, ``-2 log L / τ + 2 p`` (lower is better); ``p``, ``τ`` as in :meth:`bic`."""
        return -2.0 * self.score(demos) / float(tau) + 2.0 * self.n_parameters(convention)

    def sample(self, inputs, s0, rng=None):
        """Draw one sequence from the model for a given input sequence.

        Parameters
        ----------
        inputs : array, shape (n, da)
            ``a_t``; for ``transitions='state'`` the transitions use the sampled ``s_t``.
        s0 : array, shape (ds,)
        rng : numpy Generator or int or None

        Returns
        -------
        s : array, shape (n, ds)
        phases : array of int, shape (n - 1,)
            ``ρ_t`` of the transition ``s_t -> s_{t+1}``.
        """
        self._check_fitted()
        rng = np.random.default_rng(rng)
        a = np.asarray(inputs, float)
        n = len(a)
        k = self.n_phases_
        s = np.empty((n, len(s0)))
        s[0] = s0
        phases = np.empty(n - 1, dtype=int)
        chols = np.linalg.cholesky(self.covars_)
        rho = rng.choice(k, p=self.startprob_)
        for t in range(n - 1):
            if t > 0:
                xi = self._xi(s[t][None], a[t][None])[0]
                logits = self.transition_weights_[rho] @ xi
                p = np.exp(logits - logits.max())
                rho = rng.choice(k, p=p / p.sum())
            phases[t] = rho
            mean = self.A_[rho] @ s[t] + self.B_[rho] @ np.append(a[t], 1.0)
            s[t + 1] = mean + chols[rho] @ rng.standard_normal(len(s0))
        return s, phases

    # ------------------------------------------------------------------ serialisation
    def to_dict(self):
        """Plain-type form (lists, floats, str) for the policy file's ``hmm:`` block (see
        :func:`~lmc_learning.hmm.serialise.model_to_dict`)."""
        self._check_fitted()
        return model_to_dict(self)

    @classmethod
    def from_dict(cls, d):
        """Inverse of :meth:`to_dict`; checks shapes and says which field is wrong (see
        :func:`~lmc_learning.hmm.serialise.model_from_dict`)."""
        return model_from_dict(d, cls)
