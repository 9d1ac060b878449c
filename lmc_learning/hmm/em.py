"""EM's M-step and initialisation for the AR-HMM, as pure functions, and the count of what EM fits.

* :func:`weighted_ridge`, :func:`solve_shared`, :func:`m_step_dynamics` -- the dynamics ``A_k, B_k, Σ_k``
  by weighted ridge regression of ``Δs`` on the regressors (force gain per phase or shared by all);
* :func:`passive_ridge` -- the same regression with the gain constrained to a passive admittance (symmetric,
  positive semi-definite), for the merge test of :mod:`lmc_learning.hmm.selection`;
* :func:`m_step_transitions` -- the transition weights ``W`` by damped Newton steps on a weighted softmax;
* :func:`kmeans_init` -- starting responsibilities from k-means on smoothed velocity and force, and
  :func:`grouped_responsibilities` -- from a fit whose phases are being merged;
* :func:`n_parameters` -- the free scalars of the model (BIC, AIC).

Shapes: ``n`` transitions, ``K`` phases, ``ds`` / ``da`` state / input dimensions, ``q`` regressors
(``da + 1``, or ``ds + da + 1`` with a learned ``A``), ``p`` transition features.
"""
from __future__ import annotations

import warnings

import numpy as np
from scipy.cluster.vq import kmeans2

from lmc_learning.hmm.inference import logsumexp

__all__ = ["n_parameters", "weighted_ridge", "passive_ridge", "solve_shared", "m_step_dynamics",
           "m_step_transitions", "kmeans_init", "grouped_responsibilities"]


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


# ------------------------------------------------------------------------------------------ dynamics
def weighted_ridge(X, Y, w, lam):
    """Weighted ridge regression ``argmin_θ Σ_t w_t |Y_t - X_t θ|² + Σ_w Σ_c lam_c θ_c²``.

    The ridge is scaled by the weight sum ``Σ_w``, so it shrinks a phase by the same relative amount
    whatever its share of the data.

    Parameters
    ----------
    X : array, shape (n, q)
    Y : array, shape (n, ds)
    w : array, shape (n,)
        Sample weights (a phase's responsibilities).
    lam : array, shape (q,)
        Ridge weight per column of ``X``.

    Returns
    -------
    theta : array, shape (q, ds)
    """
    sw = max(float(w.sum()), 1e-12)
    Xw = X * w[:, None]
    G = X.T @ Xw + np.diag(lam * sw + 1e-12)
    return np.linalg.solve(G, Xw.T @ Y)


def _psd_part(S):
    """Nearest symmetric positive semi-definite matrix (Frobenius norm): eigenvalues of ``sym(S)`` clipped at 0."""
    w, V = np.linalg.eigh(0.5 * (S + S.T))
    return (V * np.maximum(w, 0.0)) @ V.T


def passive_ridge(X, Y, w, lam, n_iter=300):
    """Weighted ridge regression ``Y ~ X θ`` whose gain block is a passive admittance.

    ``X = [F, 1]`` with ``F`` the inputs (forces, torques) paired with the outputs ``Y`` (displacements, rotations
    per step) axis by axis, so the gain ``G`` (``Y ≈ G f + c``) is square. A passive, reciprocal mechanism — an
    arm held in gravity compensation, a tool on a surface — cannot move against the force that drives it
    (``fᵀ G f >= 0``) and its admittance is symmetric, so ``G`` is constrained to be symmetric positive
    semi-definite. Without the constraint a fitted gain can "explain" a slide by the friction it causes
    (friction opposes the motion, so a negative gain maps it onto any slide).

    Minimises ``Σ_t w_t |Y_t - G F_t - c|² + Σ_w Σ_c lam_c |G[:, c]|²`` over ``c`` (free, eliminated by the
    weighted means) and ``G = Gᵀ ⪰ 0`` by accelerated projected gradient steps (FISTA; the problem is convex).

    Parameters
    ----------
    X : array, shape (n, d + 1)
        Inputs ``F`` (n, d) and a last column of ones.
    Y : array, shape (n, d)
    w : array, shape (n,)
        Sample weights.
    lam : array, shape (d + 1,)
        Ridge weight per column of ``X`` (the last, constant, one is not used).
    n_iter : int
        Most projected-gradient steps.

    Returns
    -------
    theta : array, shape (d + 1, d)
        As :func:`weighted_ridge`: ``theta[:d] = Gᵀ = G`` and ``theta[d] = c``.
    """
    d = Y.shape[1]
    F = X[:, :d]
    sw = max(float(w.sum()), 1e-12)
    fm, ym = (w @ F) / sw, (w @ Y) / sw
    Fc, Yc = F - fm, Y - ym
    H = (Fc * w[:, None]).T @ Fc + np.diag(lam[:d] * sw + 1e-12)
    b = (Fc * w[:, None]).T @ Yc
    # objective tr(Gᵀ H G) - 2 tr(Gᵀ b) on symmetric G. Its unconstrained minimiser solves the Lyapunov
    # equation H G + G H = b + bᵀ, in closed form in the eigenbasis of H; when that is positive
    # semi-definite it is the answer, else accelerated projected-gradient steps start from its projection.
    lam_h, U = np.linalg.eigh(H)
    C = U.T @ (b + b.T) @ U
    G = U @ (C / (lam_h[:, None] + lam_h[None, :])) @ U.T
    if np.linalg.eigvalsh(G)[0] < 0.0:
        step = 1.0 / (2.0 * float(lam_h[-1]))
        G = _psd_part(G)
        Z, t = G.copy(), 1.0
        for _ in range(int(n_iter)):
            G_new = _psd_part(Z - step * (H @ Z + Z @ H - b - b.T))
            t_new = 0.5 * (1.0 + np.sqrt(1.0 + 4.0 * t * t))
            Z = G_new + ((t - 1.0) / t_new) * (G_new - G)
            done = float(np.max(np.abs(G_new - G))) <= 1e-7 * float(np.max(np.abs(G_new)))
            G, t = G_new, t_new
            if done:
                break
    theta = np.empty((d + 1, d))
    theta[:d] = G
    theta[d] = ym - G @ fm
    return theta


def solve_shared(X, Y, gamma, lam, sh, inv_var):
    """Weighted ridge least squares with the columns ``sh`` of ``X`` shared by all phases.

    Minimises, for every output axis d separately, ``Σ_t Σ_k γ_tk w_kd (Y_td - X_t θ_k[:, d])²`` plus
    the ridge, with ``θ_k[sh]`` equal for all k and ``w_kd = 1 / σ²_kd`` (the diagonal of the phase's
    noise; a full ``Σ_k`` is represented by its diagonal here).

    Parameters
    ----------
    X : array, shape (n, q)
    Y : array, shape (n, ds)
    gamma : array, shape (n, K)
        Responsibilities.
    lam : array, shape (q,)
        Ridge weight per column of ``X``.
    sh : array of int, shape (m,)
        Shared columns.
    inv_var : array, shape (K, ds)
        ``w_kd``.

    Returns
    -------
    theta : array, shape (K, q, ds)
        Equal in the rows ``sh`` for every phase.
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


def m_step_dynamics(X, Y, gamma, lam, floor, shared_cols, n_input, covariance_type="diag",
                    autoregression="identity"):
    """M-step for the dynamics: ``A_k, B_k, Σ_k`` of every phase from the responsibilities.

    Parameters
    ----------
    X : array, shape (n, q)
        Regressors ``[a; 1]`` (``[s; a; 1]`` with ``autoregression='full'``) of every transition.
    Y : array, shape (n, ds)
        ``Δs = s_{t+1} - s_t`` (m, or rad for rotation features).
    gamma : array, shape (n, K)
        Responsibilities.
    lam : array, shape (q,)
        Ridge weight per regressor (scaled by each phase's weight sum).
    floor : array, shape (ds, ds)
        Added to every ``Σ_k``.
    shared_cols : array of int
        Columns of ``X`` whose coefficients all phases share (the force gain with ``input_gain='shared'``);
        empty: every phase has its own.
    n_input : int
        ``da``.
    covariance_type : {'diag', 'full'}
    autoregression : {'identity', 'full'}
        ``A_k = I``, or ``A_k = I`` plus the learned state columns.

    Returns
    -------
    A : array, shape (K, ds, ds)
    B : array, shape (K, ds, da + 1)
        Last column: the constant term (desired displacement per step).
    covars : array, shape (K, ds, ds)
    """
    k = gamma.shape[1]
    ds = Y.shape[1]
    sh = shared_cols
    if len(sh) and k > 1:
        theta = solve_shared(X, Y, gamma, lam, sh, np.ones((k, ds)))
        var = np.stack([((Y - X @ theta[j]) ** 2 * gamma[:, [j]]).sum(0) / max(gamma[:, j].sum(), 1e-12)
                        for j in range(k)])
        theta = solve_shared(X, Y, gamma, lam, sh, 1.0 / (var + np.diag(floor)))
    else:
        theta = np.stack([weighted_ridge(X, Y, gamma[:, j], lam) for j in range(k)])
    A = np.empty((k, ds, ds))
    B = np.empty((k, ds, n_input + 1))
    covars = np.empty((k, ds, ds))
    for j in range(k):
        w = gamma[:, j]
        sw = max(float(w.sum()), 1e-12)
        r = Y - X @ theta[j]
        c = (r * w[:, None]).T @ r / sw
        if covariance_type == "diag":
            c = np.diag(np.diag(c))
        covars[j] = c + floor
        if autoregression == "full":
            A[j] = np.eye(ds) + theta[j][:ds].T
            B[j] = theta[j][ds:].T
        else:
            A[j] = np.eye(ds)
            B[j] = theta[j].T
    return A, B, covars


# --------------------------------------------------------------------------------------- transitions
def m_step_transitions(xi_std, zeta, W_std, l2, n_newton=3):
    """Weighted multinomial logistic regression, one softmax per previous phase i.

    Maximises ``Σ_t Σ_j ζ_t(i, j) log softmax_j(W_ij^T ξ_t) - λ/2 |W_i|^2`` over ``W_ij, j != i``
    (``W_ii = 0``) by a few damped Newton steps from the current value (the problem is concave; the
    Hessian is only ((K-1) p)^2, so Newton is cheaper and more predictable than L-BFGS here).

    Parameters
    ----------
    xi_std : array, shape (n', p)
        Standardised transition features ``ξ`` of the transitions that have a predecessor (last column 1).
    zeta : array, shape (n', K, K) or None
        Pairwise posteriors ``ζ_t(i, j)`` of those transitions (from :func:`~lmc_learning.hmm.inference.e_step`).
    W_std : array, shape (K, K, p)
        Current weights on ``xi_std``, ``W_ii = 0``.
    l2 : float
        ``λ``.
    n_newton : int
        Newton steps per softmax.

    Returns
    -------
    W : array, shape (K, K, p)
        Updated weights (``W_std`` itself with K = 1 or no pairs).
    """
    k = W_std.shape[0]
    if k == 1 or zeta is None or len(zeta) == 0:
        return W_std
    p = xi_std.shape[1]
    lam = float(l2)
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
            lse = logsumexp(logits, axis=1)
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


# ---------------------------------------------------------------------------------------- initialisation
def kmeans_init(Y, a, lengths, k, rng):
    """Starting responsibilities: k-means (k-means++ seeding) on smoothed, standardised ``[Δs, a]``.

    Each sequence is smoothed by a 5-step moving mean (shorter at its ends) so that one noisy step does not
    get a cluster of its own.

    Parameters
    ----------
    Y : array, shape (n, ds)
        ``Δs`` of every transition.
    a : array, shape (n, da)
        Input of every transition.
    lengths : array of int, shape (n_seq,)
        Transitions per sequence (they follow each other in ``Y`` and ``a``).
    k : int
        Number of phases.
    rng : numpy.random.Generator
        Draws k-means' seed (one integer).

    Returns
    -------
    gamma : array, shape (n, k)
        0.98 on the assigned cluster, the rest shared by the others (all ones for k = 1).
    """
    n = int(np.sum(lengths))
    if k == 1:
        return np.ones((n, 1))
    # smoothed velocity and force, standardised
    feats = np.hstack([Y, a])
    smooth = np.empty_like(feats)
    start = 0
    for ln in lengths:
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


def grouped_responsibilities(gamma, groups):
    """Starting responsibilities for a refit with phases grouped: the columns of each group summed.

    Parameters
    ----------
    gamma : array, shape (n, K)
        Responsibilities of a fit.
    groups : sequence of list of int
        A partition of 0..K-1; new phase g is ``groups[g]``.

    Returns
    -------
    gamma0 : array, shape (n, len(groups))
        ``gamma0[:, g] = Σ_{k in groups[g]} gamma[:, k]``.

    Notes
    -----
    Runs of single-phase groups are copied as one column block and each larger group is summed, and the
    blocks are laid side by side. The memory layout ``np.hstack`` gives them decides the order in which EM's
    einsums add up the responsibilities, which shows in the last bits of the refit; built this way, a pair
    merged next to the other phases (:func:`~lmc_learning.hmm.selection.merge_phases`) starts from exactly
    ``np.hstack([gamma[:, [i]] + gamma[:, [j]], gamma[:, others]])``.
    """
    blocks, run = [], []
    for grp in groups:
        if len(grp) == 1:
            run.append(grp[0])
            continue
        if run:
            blocks.append(gamma[:, run])
            run = []
        blocks.append(gamma[:, grp].sum(axis=1, keepdims=True))
    if run:
        blocks.append(gamma[:, run])
    return np.hstack(blocks)
