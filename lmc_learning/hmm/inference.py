"""Inference kernels of the AR-HMM, in log space: the forward filter's two steps, the backward pass, Viterbi.

The batch :func:`forward_filter` is nothing but :func:`predict_step` and :func:`condition_step` in a loop,
and :class:`~lmc_learning.hmm.online.OnlinePhaseFilter` steps the same two functions one sample at a time,
so the online posterior is the batch one (dynamax's habit). :func:`e_step` runs forward and backward over
several padded sequences at once for EM.
"""
from __future__ import annotations

import numpy as np

__all__ = ["LOG2PI", "logsumexp", "safe_log", "predict_step", "condition_step", "forward_filter",
           "backward_pass", "viterbi", "pad", "e_step"]

LOG2PI = np.log(2.0 * np.pi)


def logsumexp(z, axis=-1):
    """``log Σ exp(z)`` along ``axis``, stable; an all ``-inf`` slice gives ``-inf`` (no warning)."""
    m = np.max(z, axis=axis, keepdims=True)
    m = np.where(np.isfinite(m), m, 0.0)
    with np.errstate(divide="ignore"):
        out = np.log(np.sum(np.exp(z - m), axis=axis, keepdims=True)) + m
    return np.squeeze(out, axis=axis)


def safe_log(x):
    """``log(x)`` elementwise with 0 mapped to ``-inf`` without a warning."""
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
    return safe_log(pred) + m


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
        log_beta[..., t - 1, :] = safe_log(v) + m - log_norm[..., t, None]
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



def pad(data, flat, fill):
    """Per-transition values as a padded (n_seq, t_max, ...) array.

    Parameters
    ----------
    data : SequenceData
    flat : array, shape (n, ...)
        One row per transition of ``data``.
    fill : float or array
        Value of the padding past each sequence's end (broadcast to a row).

    Returns
    -------
    array, shape (n_seq, t_max, ...)
    """
    shape = (data.n_seq, data.t_max) + flat.shape[1:]
    out = np.empty(shape)
    out[...] = fill
    out[data.d_idx, data.t_idx] = flat
    return out


def e_step(data, log_pi, log_trans_flat, log_lik_flat, need_zeta=True):
    """E-step of EM: smoothed phase posteriors of all sequences, by one forward and one backward pass.

    The sequences are padded to one length with identity transitions and zero log-likelihood, which leaves
    every real step's posterior unchanged.

    Parameters
    ----------
    data : SequenceData
    log_pi : array, shape (K,)
        Log start probabilities.
    log_trans_flat : array, shape (n, K, K)
        Log transition matrix into every transition (the first of a sequence is ignored).
    log_lik_flat : array, shape (n, K)
        Log emission likelihood of every transition under every phase.
    need_zeta : bool
        Also compute the pairwise posteriors (not needed with K = 1).

    Returns
    -------
    ll : float
        Log-likelihood of all sequences, nats.
    gamma : array, shape (n, K)
        ``p(ρ_t = k | data)``.
    zeta : array, shape (n - n_seq, K, K) or None
        ``p(ρ_{t-1} = i, ρ_t = j | data)`` for every transition that is not a sequence's first.
    """
    k = log_lik_flat.shape[1]
    eye = np.where(np.eye(k, dtype=bool), 0.0, -np.inf)
    log_lik = pad(data, log_lik_flat, 0.0)
    log_trans = pad(data, log_trans_flat, eye)
    log_alpha, log_norm = forward_filter(log_pi, log_trans, log_lik)
    log_beta = backward_pass(log_trans, log_lik, log_norm)
    log_gamma = log_alpha + log_beta
    gamma = np.exp(log_gamma - logsumexp(log_gamma, axis=-1)[..., None])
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
