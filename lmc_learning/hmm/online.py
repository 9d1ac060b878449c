"""The forward filter one step at a time: what the executor runs on live pose and wrench (eqs. 6.4-6.7)."""
from __future__ import annotations

import numpy as np

from lmc_learning.hmm.inference import LOG2PI, condition_step, predict_step

__all__ = ["OnlinePhaseFilter"]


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
        self._const = -np.sum(np.log(np.diagonal(chol, axis1=1, axis2=2)), axis=1) - 0.5 * ds * LOG2PI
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
