"""Input-driven autoregressive HMM for multi-phase segmentation (thesis ch. 6, METHODS §5).

Model, one hidden phase ``ρ_t`` per transition ``s_t -> s_{t+1}`` of the (downsampled) demonstration::

    s_{t+1} | ρ_t = k   ~  N(A_k s_t + B_k [a_t; 1], Σ_k)                       (eq. 6.1)
    p(ρ_t = j | ρ_{t-1} = i, ξ_t) = softmax_j(W_ij^T ξ_t),  W_ii = 0             (eq. 6.2)
    p(ρ_0 = k) = π_k

with the transition features ``ξ_t``:

* ``transitions='input'`` (the thesis): ``ξ_t = [a_t; 1]`` — phase changes are triggered by the wrench;
* ``transitions='state'`` (Kroemer et al.): ``ξ_t = [s_t; 1]`` — triggered by the pose;
* ``transitions='fixed'``: ``ξ_t = [1]`` — an ordinary (stationary) transition matrix.

Defaults and why
----------------
* ``s`` = TCP position (m, world frame), ``a`` = contact force (N, world frame). The position is what a
  compliant phase moves and the force is what the environment answers with; orientation and torque are
  available (``state=("position", "rotation")``, ``inputs=("force", "torque")``) for rotational phases.
* ``autoregression='identity'``: ``A_k = I`` is fixed, so a phase is ``Δs = B_k [a; 1] + noise`` — a
  force-to-motion law plus a constant velocity (the desired direction), exactly the form of an LMC. It does
  not depend on *where* in the workspace the phase happens, so sliding down the left and the right plate is
  the same phase. ``'full'`` learns ``A_k`` (ridge-shrunk towards ``I``), which lets a phase encode position
  attractors — more expressive, but the same motion at a different place then looks like another phase.
* ``rate_hz=50``: samples are block-averaged to 50 Hz before EM. The forward–backward pass is a Python loop
  over time, so 10x fewer samples is ~10x faster EM; the averaging also removes sensor noise, and a
  boundary resolution of 20 ms is well inside the 0.1 s goal. The executor's filter runs at the same rate.

Everything here is numpy/scipy; the online filter (:class:`OnlinePhaseFilter`) steps the very functions the
batch forward pass uses (:func:`predict_step`, :func:`condition_step`).
"""
from __future__ import annotations

import warnings

import numpy as np
from scipy.cluster.vq import kmeans2
from scipy.spatial.transform import Rotation

__all__ = [
    "MAX_PHASES", "HMMConvergenceWarning", "InsufficientDataError", "demo_features", "predict_step",
    "condition_step",
    "forward_filter", "backward_pass", "viterbi", "n_parameters", "InputDrivenARHMM", "OnlinePhaseFilter",
    "merge_phases", "select_n_phases", "segments",
]

MAX_PHASES = 10
_STATE_FEATURES = {"position": 3, "rotation": 3}
_INPUT_FEATURES = {"force": 3, "torque": 3}
_LOG2PI = np.log(2.0 * np.pi)


class HMMConvergenceWarning(UserWarning):
    """EM stopped at ``max_iter`` before the log-likelihood settled (see ``converged_``)."""


class InsufficientDataError(ValueError):
    """More phases than the demonstrations can support (the message gives the sample counts)."""


# ----------------------------------------------------------------------------------------------- features
def demo_features(demo, state=("position",), inputs=("force",), rate_hz=50.0):
    """State and input features of one demonstration, block-averaged to ``rate_hz``.

    Parameters
    ----------
    demo : lmc_msgs_py.demo.Demo
    state : tuple of str
        Parts of the pose forming ``s``, in order: ``"position"`` (m, world frame) and/or ``"rotation"``
        (rotation vector of ``R_world_tcp(t) R_world_tcp(0)^-1``, rad, world frame).
    inputs : tuple of str
        Parts of the wrench forming ``a``: ``"force"`` (N, world frame) and/or ``"torque"`` (N m).
    rate_hz : float or None
        Target rate; the demo is averaged over blocks of ``round(source_rate / rate_hz)`` samples.
        ``None`` keeps every sample.

    Returns
    -------
    s : array, shape (m, ds)
    a : array, shape (m, da)
    t : array, shape (m,)
        Mean time of each block, s.
    """
    n = len(demo.t)
    if n < 2:
        raise ValueError(f"Demo {demo.name!r} has {n} sample(s); at least 2 are needed")
    parts_s = []
    for name in state:
        if name == "position":
            parts_s.append(np.asarray(demo.position_world, float))
        elif name == "rotation":
            rot = Rotation.from_quat(np.asarray(demo.quat_xyzw, float))
            parts_s.append((rot * rot[0].inv()).as_rotvec())
        else:
            raise ValueError(f"state feature {name!r} unknown; choose from {sorted(_STATE_FEATURES)}")
    parts_a = []
    for name in inputs:
        if name == "force":
            parts_a.append(np.asarray(demo.force_world, float))
        elif name == "torque":
            parts_a.append(np.asarray(demo.torque_world, float))
        else:
            raise ValueError(f"input feature {name!r} unknown; choose from {sorted(_INPUT_FEATURES)}")
    s = np.hstack(parts_s)
    a = np.hstack(parts_a)
    t = np.asarray(demo.t, float)
    if not (np.all(np.isfinite(s)) and np.all(np.isfinite(a)) and np.all(np.isfinite(t))):
        raise ValueError(f"Demo {demo.name!r} contains NaN or inf in its pose, wrench or stamps")
    factor = _block_factor(t, rate_hz)
    if factor > 1:
        starts = np.arange(0, n, factor)
        counts = np.diff(np.append(starts, n))[:, None]
        s = np.add.reduceat(s, starts, axis=0) / counts
        a = np.add.reduceat(a, starts, axis=0) / counts
        t = np.add.reduceat(t, starts) / counts[:, 0]
    return s, a, t


def _block_factor(t, rate_hz):
    if rate_hz is None or len(t) < 2:
        return 1
    dt = float(np.median(np.diff(t)))
    if dt <= 0:
        raise ValueError("demo stamps must increase")
    return max(1, int(round((1.0 / dt) / float(rate_hz))))


# --------------------------------------------------------------------------------------- step functions
def _logsumexp(z, axis=-1):
    m = np.max(z, axis=axis, keepdims=True)
    m = np.where(np.isfinite(m), m, 0.0)
    with np.errstate(divide="ignore"):
        out = np.log(np.sum(np.exp(z - m), axis=axis, keepdims=True)) + m
    return np.squeeze(out, axis=axis)


def _safe_log(x):
    """log that maps 0 to -inf without a warning."""
    return np.log(x, out=np.full(x.shape, -np.inf), where=x > 0)


def predict_step(log_alpha_prev, log_trans_t):
    """One prediction step of the forward algorithm (eq. 6.5), in log space.

    Parameters
    ----------
    log_alpha_prev : array, shape (..., K)
        Log filtered phase probabilities at t-1 (normalised).
    log_trans_t : array, shape (..., K, K)
        Log transition matrix into step t, ``[i, j] = log p(ρ_t = j | ρ_{t-1} = i, ξ_t)``.

    Returns
    -------
    log_pred : array, shape (..., K)
        ``log p(ρ_t = j | data up to t-1) = logsumexp_i(log_alpha_prev[i] + log_trans_t[i, j])``.
    """
    m = log_alpha_prev.max(axis=-1, keepdims=True)  # finite: at least one phase is possible
    pred = np.matmul(np.exp(log_alpha_prev - m)[..., None, :], np.exp(log_trans_t))[..., 0, :]
    return _safe_log(pred) + m


def condition_step(log_pred, log_lik_t):
    """One update step of the forward algorithm (eqs. 6.6-6.7): condition on the newest transition.

    Parameters
    ----------
    log_pred : array, shape (..., K)
        Log predicted phase probabilities (from :func:`predict_step`, or ``log π`` at t = 0).
    log_lik_t : array, shape (..., K)
        ``log N(s_{t+1}; A_k s_t + B_k [a_t; 1], Σ_k)`` for every phase k.

    Returns
    -------
    log_alpha : array, shape (..., K)
        Log filtered probabilities ``log p(ρ_t | data up to t)``, normalised.
    log_norm : array, shape (...)
        ``log p(s_{t+1} | data up to t)``; summed over t it is the log-likelihood.
    """
    z = log_pred + log_lik_t
    m = z.max(axis=-1, keepdims=True)
    log_norm = np.log(np.exp(z - m).sum(axis=-1, keepdims=True)) + m
    return z - log_norm, log_norm[..., 0]


def forward_filter(log_startprob, log_trans, log_lik):
    """Batch forward pass built from :func:`predict_step` and :func:`condition_step`.

    Parameters
    ----------
    log_startprob : array, shape (K,)
    log_trans : array, shape (..., T, K, K)
        Time-varying log transition matrices; entry t is used for the step into t (entry 0 is ignored).
    log_lik : array, shape (..., T, K)
        Per-step log emission likelihoods.

    Returns
    -------
    log_alpha : array, shape (..., T, K)
        Log filtered phase probabilities (each row normalised).
    log_norm : array, shape (..., T)
        Per-step log predictive likelihoods; ``log_norm.sum(-1)`` is the log-likelihood.
    """
    log_lik = np.asarray(log_lik, float)
    n_t = log_lik.shape[-2]
    log_alpha = np.empty_like(log_lik)
    log_norm = np.empty(log_lik.shape[:-1])
    pred = np.broadcast_to(log_startprob, log_lik[..., 0, :].shape)
    for t in range(n_t):
        if t > 0:
            pred = predict_step(log_alpha[..., t - 1, :], log_trans[..., t, :, :])
        log_alpha[..., t, :], log_norm[..., t] = condition_step(pred, log_lik[..., t, :])
    return log_alpha, log_norm


def backward_pass(log_trans, log_lik, log_norm):
    """Scaled backward pass (log space), companion of :func:`forward_filter`.

    Parameters
    ----------
    log_trans : array, shape (..., T, K, K)
    log_lik : array, shape (..., T, K)
    log_norm : array, shape (..., T)
        From :func:`forward_filter`; used as the per-step scaling so that ``alpha * beta`` is the posterior.

    Returns
    -------
    log_beta : array, shape (..., T, K)
        ``log_alpha + log_beta`` is the log smoothed posterior ``log γ_t``.
    """
    n_t = log_lik.shape[-2]
    log_beta = np.zeros_like(log_lik)
    trans = np.exp(log_trans)
    for t in range(n_t - 1, 0, -1):
        z = log_lik[..., t, :] + log_beta[..., t, :]
        m = z.max(axis=-1, keepdims=True)
        v = np.matmul(trans[..., t, :, :], np.exp(z - m)[..., :, None])[..., 0]
        log_beta[..., t - 1, :] = _safe_log(v) + m - log_norm[..., t, None]
    return log_beta


def viterbi(log_startprob, log_trans, log_lik):
    """Most probable phase path of one sequence.

    Parameters
    ----------
    log_startprob : array, shape (K,)
    log_trans : array, shape (T, K, K)
    log_lik : array, shape (T, K)

    Returns
    -------
    path : array of int, shape (T,)
    log_prob : float
        Joint log-probability of the path and the data.
    """
    n_t, k = log_lik.shape
    delta = log_startprob + log_lik[0]
    back = np.zeros((n_t, k), dtype=int)
    for t in range(1, n_t):
        scores = delta[:, None] + log_trans[t]
        back[t] = np.argmax(scores, axis=0)
        delta = scores[back[t], np.arange(k)] + log_lik[t]
    path = np.empty(n_t, dtype=int)
    path[-1] = int(np.argmax(delta))
    for t in range(n_t - 1, 0, -1):
        path[t - 1] = back[t, path[t]]
    return path, float(np.max(delta))


# ----------------------------------------------------------------------------------- parameter counting
def n_parameters(n_phases, n_state, n_input, transitions="input", autoregression="identity",
                 covariance_type="diag", convention="full", input_gain="phase"):
    """Number of free scalars of the model, as used by BIC and AIC.

    ``convention='full'`` (default) counts everything that is fitted::

        start probabilities   K - 1
        transitions           K (K - 1) p      p = da + 1 ('input'), ds + 1 ('state'), 1 ('fixed');
                                               W_ii = 0 is the reference class of each softmax
        dynamics, per phase   ds^2  (A, only for autoregression='full')
                              ds (da + 1)      (B, including the constant-velocity column)
                              ds               (Σ, covariance_type='diag'), or
                              ds (ds + 1) / 2  (Σ, covariance_type='full')

    with ``input_gain='shared'`` the ``ds da`` force columns of ``B`` are counted once, not per phase.
    So for ds = da = 3, input transitions, A = I, diagonal Σ:
    ``p(K) = (K - 1) + 4 K (K - 1) + 15 K`` (per-phase gains) or ``(K - 1) + 4 K (K - 1) + 9 + 6 K``
    (shared gain).

    ``convention='thesis'`` is the thesis' ``p = K^2 + 2K - 1``, which counts only start and transition
    parameters (of a plain HMM) and ignores the dynamics; kept for comparison (docs/SEGMENTATION.md).
    """
    k = int(n_phases)
    if convention == "thesis":
        return k * k + 2 * k - 1
    if convention != "full":
        raise ValueError(f"convention must be 'full' or 'thesis', got {convention!r}")
    p = {"input": n_input + 1, "state": n_state + 1, "fixed": 1}[transitions]
    n_cov = n_state * (n_state + 1) // 2 if covariance_type == "full" else n_state
    per_phase = n_state * (n_input + 1) + n_cov
    if autoregression == "full":
        per_phase += n_state * n_state
    shared = 0
    if input_gain == "shared":
        per_phase -= n_state * n_input
        shared = n_state * n_input
    return (k - 1) + k * (k - 1) * p + k * per_phase + shared


def _weighted_ridge(X, Y, w, lam):
    """``argmin_θ Σ_t w_t |Y_t - X_t θ|² + Σ_w Σ_c lam_c θ_c²`` (ridge scaled by the weight sum), (q, ds)."""
    sw = max(float(w.sum()), 1e-12)
    Xw = X * w[:, None]
    G = X.T @ Xw + np.diag(lam * sw + 1e-12)
    return np.linalg.solve(G, Xw.T @ Y)


# --------------------------------------------------------------------------------------------- estimator
class _Data:
    """Flattened and padded views of several feature sequences (internal)."""

    def __init__(self, seqs_s, seqs_a):
        self.lengths = np.array([len(s) - 1 for s in seqs_s])
        self.s_prev = np.vstack([s[:-1] for s in seqs_s])
        self.s_next = np.vstack([s[1:] for s in seqs_s])
        self.a = np.vstack([a[:-1] for a in seqs_a])
        self.n = int(self.lengths.sum())
        self.n_seq = len(seqs_s)
        self.t_max = int(self.lengths.max())
        self.d_idx = np.repeat(np.arange(self.n_seq), self.lengths)
        self.t_idx = np.concatenate([np.arange(n) for n in self.lengths])
        self.first = self.t_idx == 0


class InputDrivenARHMM:
    """Autoregressive HMM with input-driven (or state-driven, or fixed) transitions, fitted by EM.

    Parameters
    ----------
    n_phases : int
        Number of phases K, 1..10.
    transitions : {'input', 'state', 'fixed'}
        Transition features ``ξ``: ``[a; 1]`` (thesis), ``[s; 1]`` (Kroemer) or ``[1]``.
    autoregression : {'identity', 'full'}
        ``A_k = I`` (default, see the module docstring) or learned.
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
            if name not in _STATE_FEATURES:
                raise ValueError(f"state feature {name!r} unknown; choose from {sorted(_STATE_FEATURES)}")
        for name in self.inputs:
            if name not in _INPUT_FEATURES:
                raise ValueError(f"input feature {name!r} unknown; choose from {sorted(_INPUT_FEATURES)}")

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
        return sum(_STATE_FEATURES[n] for n in self.state)

    @property
    def _n_input(self):
        return sum(_INPUT_FEATURES[n] for n in self.inputs)

    def _per_phase_min_samples(self):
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
            out[:, j] = -0.5 * np.sum(r * r, axis=0) - np.sum(np.log(np.diag(chol))) - 0.5 * ds * _LOG2PI
        return out

    def _log_trans(self, xi, W):
        logits = np.einsum("kjp,np->nkj", W, xi)
        return logits - _logsumexp(logits, axis=-1)[..., None]

    # ------------------------------------------------------------------ E-step
    def _padded(self, data, flat, fill):
        shape = (data.n_seq, data.t_max) + flat.shape[1:]
        out = np.empty(shape)
        out[...] = fill
        out[data.d_idx, data.t_idx] = flat
        return out

    def _e_step(self, data, log_pi, log_trans_flat, log_lik_flat, need_zeta=True):
        k = log_lik_flat.shape[1]
        eye = np.where(np.eye(k, dtype=bool), 0.0, -np.inf)
        log_lik = self._padded(data, log_lik_flat, 0.0)
        log_trans = self._padded(data, log_trans_flat, eye)
        log_alpha, log_norm = forward_filter(log_pi, log_trans, log_lik)
        log_beta = backward_pass(log_trans, log_lik, log_norm)
        log_gamma = log_alpha + log_beta
        gamma = np.exp(log_gamma - _logsumexp(log_gamma, axis=-1)[..., None])
        ll = float(np.sum(log_norm))
        gamma_flat = gamma[data.d_idx, data.t_idx]
        zeta_flat = None
        if need_zeta:
            lz = (log_alpha[:, :-1, :, None] + log_trans[:, 1:]
                  + (log_lik + log_beta)[:, 1:, None, :] - log_norm[:, 1:, None, None])
            zeta = np.exp(lz)
            sel = ~data.first
            zeta_flat = zeta[data.d_idx[sel], data.t_idx[sel] - 1]
        return ll, gamma_flat, zeta_flat

    # ------------------------------------------------------------------ M-step
    def _shared_cols(self):
        """Columns of the regressors ``X`` whose coefficients all phases share (the force columns)."""
        if self.input_gain != "shared":
            return np.zeros(0, dtype=int)
        start = self._n_state if self.autoregression == "full" else 0
        return np.arange(start, start + self._n_input)

    def _m_step_dynamics(self, data, gamma, stats):
        k = gamma.shape[1]
        ds = data.s_prev.shape[1]
        X = stats["X"]
        Y = stats["Y"]
        lam = stats["lam"]
        sh = self._shared_cols()
        if len(sh) and k > 1:
            theta = self._solve_shared(X, Y, gamma, lam, sh, np.ones((k, ds)))
            var = np.stack([((Y - X @ theta[j]) ** 2 * gamma[:, [j]]).sum(0) / max(gamma[:, j].sum(), 1e-12)
                            for j in range(k)])
            theta = self._solve_shared(X, Y, gamma, lam, sh, 1.0 / (var + np.diag(stats["floor"])))
        else:
            theta = np.stack([_weighted_ridge(X, Y, gamma[:, j], lam) for j in range(k)])
        A = np.empty((k, ds, ds))
        B = np.empty((k, ds, self._n_input + 1))
        covars = np.empty((k, ds, ds))
        for j in range(k):
            w = gamma[:, j]
            sw = max(float(w.sum()), 1e-12)
            r = Y - X @ theta[j]
            c = (r * w[:, None]).T @ r / sw
            if self.covariance_type == "diag":
                c = np.diag(np.diag(c))
            covars[j] = c + stats["floor"]
            if self.autoregression == "full":
                A[j] = np.eye(ds) + theta[j][:ds].T
                B[j] = theta[j][ds:].T
            else:
                A[j] = np.eye(ds)
                B[j] = theta[j].T
        return A, B, covars

    @staticmethod
    def _solve_shared(X, Y, gamma, lam, sh, inv_var):
        """Weighted ridge least squares with the columns ``sh`` of ``X`` shared by all phases.

        Minimises, for every output axis d separately, ``Σ_t Σ_k γ_tk w_kd (Y_td - X_t θ_k[:, d])²`` plus
        the ridge, with ``θ_k[sh]`` equal for all k and ``w_kd = 1 / σ²_kd`` (the diagonal of the phase's
        noise; a full ``Σ_k`` is represented by its diagonal here). Returns ``θ``, shape (K, q, ds).
        """
        n, q = X.shape
        k, ds = gamma.shape[1], Y.shape[1]
        own = np.setdiff1d(np.arange(q), sh)
        Xs, Xo = X[:, sh], X[:, own]
        m, p = len(sh), len(own)
        sw = gamma.sum(0)
        # per-phase blocks of the normal equations, independent of the axis weights
        Gss = np.einsum("nk,ni,nj->kij", gamma, Xs, Xs)
        Gso = np.einsum("nk,ni,nj->kij", gamma, Xs, Xo)
        Goo = np.einsum("nk,ni,nj->kij", gamma, Xo, Xo)
        rs = np.einsum("nk,ni,nd->kid", gamma, Xs, Y)
        ro = np.einsum("nk,ni,nd->kid", gamma, Xo, Y)
        theta = np.empty((k, q, ds))
        size = m + k * p
        for d in range(ds):
            w = inv_var[:, d]
            G = np.zeros((size, size))
            r = np.zeros(size)
            G[:m, :m] = np.tensordot(w, Gss, 1) + np.diag(lam[sh] * float(w @ sw))
            r[:m] = w @ rs[:, :, d]
            for j in range(k):
                sl = slice(m + j * p, m + (j + 1) * p)
                G[sl, sl] = w[j] * Goo[j] + np.diag(lam[own] * w[j] * sw[j])
                G[:m, sl] = w[j] * Gso[j]
                G[sl, :m] = G[:m, sl].T
                r[sl] = w[j] * ro[j, :, d]
            sol = np.linalg.solve(G + 1e-12 * np.eye(size), r)
            theta[:, sh, d] = sol[:m]
            for j in range(k):
                theta[j, own, d] = sol[m + j * p:m + (j + 1) * p]
        return theta

    def _m_step_transitions(self, xi_std, zeta, W_std, n_newton=3):
        """Weighted multinomial logistic regression, one softmax per previous phase i.

        Maximises ``Σ_t Σ_j ζ_t(i, j) log softmax_j(W_ij^T ξ_t) - λ/2 |W_i|^2`` over ``W_ij, j != i``
        (``W_ii = 0``) by a few damped Newton steps from the current value (the problem is concave; the
        Hessian is only ((K-1) p)^2, so Newton is cheaper and more predictable than L-BFGS here).
        """
        k = W_std.shape[0]
        if k == 1 or zeta is None or len(zeta) == 0:
            return W_std
        p = xi_std.shape[1]
        lam = float(self.transition_l2)
        W_new = W_std.copy()
        xx = (xi_std[:, :, None] * xi_std[:, None, :]).reshape(len(xi_std), p * p)
        eye = np.eye(k - 1)
        for i in range(k):
            C = zeta[:, i, :]
            n_i = C.sum(axis=1)
            if n_i.sum() < 1e-9:
                continue
            others = np.array([j for j in range(k) if j != i])

            def objective(w, C=C, n_i=n_i, others=others):
                Wi = np.zeros((k, p))
                Wi[others] = w
                logits = xi_std @ Wi.T
                lse = _logsumexp(logits, axis=1)
                f = -np.sum(C * logits) + np.sum(n_i * lse) + 0.5 * lam * np.sum(w * w)
                return f, np.exp(logits - lse[:, None])

            w = W_std[i, others].copy()
            f, prob = objective(w)
            for _ in range(n_newton):
                po = prob[:, others]
                grad = -(C[:, others] - n_i[:, None] * po).T @ xi_std + lam * w  # (K-1, p)
                cov = n_i[:, None, None] * (po[:, :, None] * eye - po[:, :, None] * po[:, None, :])
                H = (cov.reshape(len(po), -1).T @ xx).reshape(k - 1, k - 1, p, p)
                H = H.transpose(0, 2, 1, 3).reshape((k - 1) * p, (k - 1) * p)
                H += lam * np.eye((k - 1) * p)
                step = np.linalg.solve(H, grad.ravel()).reshape(k - 1, p)
                t = 1.0
                while t > 1e-4:
                    f_new, prob_new = objective(w - t * step)
                    if f_new <= f:
                        break
                    t *= 0.5
                else:
                    break
                w, f, prob = w - t * step, f_new, prob_new
                if np.max(np.abs(t * step)) < 1e-6:
                    break
            W_new[i, others] = w
        return W_new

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
        need = self.n_phases * self._per_phase_min_samples()
        if n < need:
            counts = ", ".join(f"{names[i] if names else i}: {len(s) - 1}" for i, s in enumerate(states))
            rate = f" at {self.rate_hz:g} Hz" if self.rate_hz else ""
            raise InsufficientDataError(
                f"n_phases={self.n_phases} needs at least {need} transitions{rate} "
                f"({self._per_phase_min_samples()} per phase), but the demos have {n} ({counts}); "
                "use fewer phases or longer / more demonstrations")

    def _fit_features(self, states, inputs, names=None, init_gamma=None):
        self._check_data(states, inputs, names)
        data = _Data(states, inputs)
        stats = self._stats(data)
        rng = np.random.default_rng(self.random_state)
        best = None
        inits = [init_gamma] if init_gamma is not None else [None] * int(self.n_restarts)
        for r, g0 in enumerate(inits):
            if g0 is None:
                g0 = self._kmeans_init(data, stats, rng)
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

    def _kmeans_init(self, data, stats, rng):
        k = self.n_phases
        n = data.n
        if k == 1:
            return np.ones((n, 1))
        # smoothed velocity and force, standardised
        feats = np.hstack([stats["Y"], data.a])
        smooth = np.empty_like(feats)
        start = 0
        for ln in data.lengths:
            seg = feats[start:start + ln]
            c = np.cumsum(np.vstack([np.zeros((1, seg.shape[1])), seg]), axis=0)
            w = 2
            lo = np.clip(np.arange(ln) - w, 0, ln)
            hi = np.clip(np.arange(ln) + w + 1, 0, ln)
            smooth[start:start + ln] = (c[hi] - c[lo]) / (hi - lo)[:, None]
            start += ln
        z = (smooth - smooth.mean(0)) / (smooth.std(0) + 1e-12)
        seed = int(rng.integers(2**31 - 1))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            _, labels = kmeans2(z, k, minit="++", seed=seed)
        gamma = np.full((n, k), 0.02 / max(k - 1, 1))
        gamma[np.arange(n), labels] = 0.98
        return gamma

    def _init_from_gamma(self, data, stats, gamma):
        k = gamma.shape[1]
        A, B, covars = self._m_step_dynamics(data, gamma, stats)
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
            ll, gamma, zeta = self._e_step(data, np.log(pi), log_trans, log_lik, need_zeta=k > 1)
            monitor.append(ll)
            if it > 0:
                delta = (monitor[-1] - monitor[-2]) / data.n
                if abs(delta) < self.tol:
                    converged = True
                    break
            pi = gamma[data.first].sum(0) + 1e-3
            pi /= pi.sum()
            A, B, covars = self._m_step_dynamics(data, gamma, stats)
            W = self._m_step_transitions(xi_std[~data.first], zeta, W)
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
        self._train_gamma = res["gamma"]

    def _permute(self, order):
        order = np.asarray(order)
        self.startprob_ = self.startprob_[order]
        self.transition_weights_ = self.transition_weights_[order][:, order]
        self.A_, self.B_, self.covars_ = self.A_[order], self.B_[order], self.covars_[order]
        if getattr(self, "_train_gamma", None) is not None:
            self._train_gamma = self._train_gamma[:, order]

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
        rest = [j for j in np.argsort(-self._train_gamma.sum(0)) if j not in order]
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
        return np.exp(lg - _logsumexp(lg, axis=1)[:, None])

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

    def bic(self, demos, convention="full"):
        """Bayesian information criterion, ``-2 log L + p log N`` (lower is better).

        ``N`` is the number of transitions at the model's rate and ``p`` is :meth:`n_parameters` —
        by default ``p = (K-1) + K(K-1) dim(ξ) + K [ds (da+1) + ds(ds+1)/2 (+ ds² if A is learned)]``;
        ``convention='thesis'`` uses the thesis' ``p = K² + 2K - 1``.
        """
        return -2.0 * self.score(demos) + self.n_parameters(convention) * np.log(self._n_obs(demos))

    def aic(self, demos, convention="full"):
        """Akaike information criterion, ``-2 log L + 2 p`` (lower is better); ``p`` as in :meth:`bic`."""
        return -2.0 * self.score(demos) + 2.0 * self.n_parameters(convention)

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
        """Plain-type form (lists, floats, str) for the policy file's ``hmm:`` block."""
        self._check_fitted()
        return {
            "model": "input_driven_arhmm",
            "n_phases": int(self.n_phases_),
            "transitions": self.transitions,
            "autoregression": self.autoregression,
            "state": list(self.state),
            "inputs": list(self.inputs),
            "rate_hz": None if self.rate_hz is None else float(self.rate_hz),
            "covariance_type": self.covariance_type,
            "input_gain": self.input_gain,
            "startprob": self.startprob_.tolist(),
            "transition_weights": self.transition_weights_.tolist(),
            "dynamics": [{"A": self.A_[k].tolist(), "B": self.B_[k].tolist(),
                          "covar": self.covars_[k].tolist()}
                         for k in range(self.n_phases_)],
            "log_likelihood": float(self.log_likelihood_),
            "converged": bool(self.converged_),
        }

    @classmethod
    def from_dict(cls, d):
        """Inverse of :meth:`to_dict`; checks shapes and says which field is wrong."""
        try:
            k = int(d["n_phases"])
            model = cls(n_phases=k, transitions=d["transitions"],
                        autoregression=d.get("autoregression", "identity"),
                        state=tuple(d["state"]), inputs=tuple(d["inputs"]), rate_hz=d.get("rate_hz"),
                        covariance_type=d.get("covariance_type", "full"),
                        input_gain=d.get("input_gain", "phase"))
        except KeyError as exc:
            raise ValueError(f"hmm: missing field {exc.args[0]!r}") from None
        model._check_params()
        ds, da = model._n_state, model._n_input
        p = {"input": da + 1, "state": ds + 1, "fixed": 1}[model.transitions]

        def arr(value, shape, where):
            a = np.asarray(value, dtype=float)
            if a.shape != shape:
                raise ValueError(f"hmm.{where}: expected shape {shape}, got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"hmm.{where}: contains NaN or inf")
            return a

        model.startprob_ = arr(d["startprob"], (k,), "startprob")
        model.transition_weights_ = arr(d["transition_weights"], (k, k, p), "transition_weights")
        dyn = d["dynamics"]
        if len(dyn) != k:
            raise ValueError(f"hmm.dynamics: expected {k} entries, got {len(dyn)}")
        model.A_ = np.stack([arr(e["A"], (ds, ds), f"dynamics[{i}].A") for i, e in enumerate(dyn)])
        model.B_ = np.stack([arr(e["B"], (ds, da + 1), f"dynamics[{i}].B") for i, e in enumerate(dyn)])
        model.covars_ = np.stack([arr(e["covar"], (ds, ds), f"dynamics[{i}].covar")
                                  for i, e in enumerate(dyn)])
        for i, c in enumerate(model.covars_):
            if np.any(np.linalg.eigvalsh(0.5 * (c + c.T)) <= 0):
                raise ValueError(f"hmm.dynamics[{i}].covar: not positive definite")
        model.n_phases_ = k
        model.log_likelihood_ = float(d.get("log_likelihood", np.nan))
        model.converged_ = bool(d.get("converged", True))
        model.monitor_ = []
        model.n_iter_ = 0
        model.n_samples_ = 0
        return model


# ----------------------------------------------------------------------------------------- online filter
class OnlinePhaseFilter:
    """The forward algorithm one step at a time, for the executor (eqs. 6.4-6.7).

    Steps exactly :func:`predict_step` and :func:`condition_step`, so feeding a whole sequence reproduces
    the batch :func:`forward_filter` (tests check 1e-9). Feed features at the model's rate (``rate_hz``).

    Parameters
    ----------
    model : InputDrivenARHMM
        A fitted model (or one from :meth:`InputDrivenARHMM.from_dict`).
    """

    def __init__(self, model):
        model._check_fitted()
        self.model = model
        k = model.n_phases_
        self._log_pi = np.log(model.startprob_)
        self._W = np.ascontiguousarray(model.transition_weights_.transpose(2, 0, 1).reshape(-1, k * k).T)
        self._A = model.A_
        self._A_is_identity = bool(np.all(model.A_ == np.eye(model.A_.shape[1])))
        self._Bf = np.ascontiguousarray(model.B_[:, :, :-1])
        self._c = model.B_[:, :, -1]
        chol = np.linalg.cholesky(model.covars_)
        self._Linv = np.linalg.inv(chol)
        ds = model.A_.shape[1]
        self._const = -np.sum(np.log(np.diagonal(chol, axis1=1, axis2=2)), axis=1) - 0.5 * ds * _LOG2PI
        self._mode = model.transitions
        self._k = k
        self.reset()

    def reset(self):
        """Forget the past; the next update uses the start probabilities."""
        self.log_alpha = None
        self.n_steps = 0

    def log_likelihoods(self, s_prev, s, a):
        """``log N(s; A_k s_prev + B_k [a; 1], Σ_k)`` for every phase, array of shape (K,)."""
        mean = self._Bf @ a + self._c
        mean += s_prev if self._A_is_identity else self._A @ s_prev
        z = np.matmul(self._Linv, (s - mean)[:, :, None])[:, :, 0]
        return self._const - 0.5 * (z * z).sum(axis=1)

    def log_transitions(self, s_prev, a):
        """Log transition matrix into the current step, array of shape (K, K)."""
        if self._mode == "input":
            xi = np.append(a, 1.0)
        elif self._mode == "state":
            xi = np.append(s_prev, 1.0)
        else:
            xi = np.ones(1)
        logits = (self._W @ xi).reshape(self._k, self._k)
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
        self.log_alpha, self.log_norm = condition_step(pred, self.log_likelihoods(s_prev, s, a))
        self.n_steps += 1
        return np.exp(self.log_alpha)

    @property
    def phase(self):
        """Current most probable phase (int), or None before the first update."""
        return None if self.log_alpha is None else int(np.argmax(self.log_alpha))


# ------------------------------------------------------------------------------- selection and merging
def _merge_cost(model, data, stats, i, j):
    """Loss in log-likelihood per sample when phases i and j share one mean law ``A, B`` (nats, >= ~0).

    The pair gets its own force gain even when the model shares one (``input_gain='shared'``): the question
    is whether one linear law explains both, and a gain fitted inside phases whose contact force barely
    varies is not identified (the offsets absorb the mean motion), while the pair's two contact states
    identify it. Each phase keeps its own noise covariance (re-estimated from its residuals), so the cost measures only
    how differently the two phases map (s, a) to the next s: with covariances ``Σ_m`` fitted to weighted
    residuals, ``log L_m = -n_m/2 (log det Σ_m + ds (1 + log 2π))``, and the cost is
    ``Σ_m n_m/2 (log det Σ_m^shared - log det Σ_m^own) / (n_i + n_j)``.
    """
    g = model._train_gamma
    w = g[:, i] + g[:, j]
    n = w.sum()
    if n < 1e-9:
        return 0.0
    X, Y, floor = stats["X"], stats["Y"], stats["floor"]
    lam = stats["lam"]

    def theta(weights):
        return _weighted_ridge(X, Y, weights, lam)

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
    """Per phase, the γ-weighted fraction of transitions whose force input exceeds ``contact_force`` (N).

    Needs ``"force"`` among the model's inputs (the first three input columns then); returns None otherwise.
    """
    if "force" not in tuple(model.inputs):
        return None
    start = 0
    for name in model.inputs:
        if name == "force":
            break
        start += _INPUT_FEATURES[name]
    in_contact = np.linalg.norm(data.a[:, start:start + 3], axis=1) > contact_force
    g = model._train_gamma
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
    data = _Data(states, inputs)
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
        g = model._train_gamma
        keep = [m for m in range(k) if m not in (i, j)]
        g0 = np.hstack([g[:, [i]] + g[:, [j]], g[:, keep]])
        new = InputDrivenARHMM(**{**model.get_params(), "n_phases": k - 1})
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", HMMConvergenceWarning)
            new._fit_features(states, inputs, init_gamma=g0)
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


def segments(labels, t):
    """Contiguous runs of one label.

    Parameters
    ----------
    labels : array of int, shape (n,)
    t : array, shape (n,)
        Sample times, s.

    Returns
    -------
    list of dict
        ``{"phase": int, "t_start": float, "t_end": float}`` per run; ``t_end`` is the start of the next run
        (the last run ends at ``t[-1]``).
    """
    labels = np.asarray(labels)
    t = np.asarray(t, float)
    if labels.shape != t.shape or labels.ndim != 1:
        raise ValueError(f"labels and t must be 1-D of equal length, got {labels.shape} and {t.shape}")
    if len(labels) == 0:
        return []
    change = np.flatnonzero(labels[1:] != labels[:-1]) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [len(labels) - 1]])
    return [{"phase": int(labels[s]), "t_start": float(t[s]), "t_end": float(t[e])}
            for s, e in zip(starts, ends)]
