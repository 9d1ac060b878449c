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

Modules (everything public is re-exported here):

* :mod:`~lmc_learning.hmm.features` -- :func:`demo_features`, :func:`block_factor`, :class:`SequenceData`,
  :func:`segments`;
* :mod:`~lmc_learning.hmm.inference` -- the kernels :func:`predict_step`, :func:`condition_step`,
  :func:`forward_filter`, :func:`backward_pass`, :func:`viterbi` and EM's :func:`e_step`;
* :mod:`~lmc_learning.hmm.em` -- the M-step and initialisation as pure functions, :func:`n_parameters`;
* :mod:`~lmc_learning.hmm.model` -- the estimator :class:`InputDrivenARHMM` (fit, predict, score, sample,
  merged);
* :mod:`~lmc_learning.hmm.serialise` -- its dict form, the policy file's ``hmm:`` block;
* :mod:`~lmc_learning.hmm.online` -- :class:`OnlinePhaseFilter`, which steps the very functions the batch
  forward pass uses (:func:`predict_step`, :func:`condition_step`), with the executor's options (contact
  evidence, left-to-right order, mean transitions) and their batch form ``execution_terms``;
* :mod:`~lmc_learning.hmm.contact` -- the contact formation as an observation of the phase (free space or
  the dyad of the force direction), what the executor's filter conditions on;
* :mod:`~lmc_learning.hmm.selection` -- :func:`select_n_phases` and :func:`merge_phases` (one information
  criterion on the effective sample count for K and for every merge), :func:`pair_test`,
  :func:`effective_samples`, :func:`contact_fractions`.

Everything here is numpy/scipy.
"""
from __future__ import annotations

from lmc_learning.hmm.em import n_parameters
from lmc_learning.hmm.features import (INPUT_FEATURES, STATE_FEATURES, SequenceData, block_factor, demo_features,
                                       segments)
from lmc_learning.hmm.inference import backward_pass, condition_step, forward_filter, predict_step, viterbi
from lmc_learning.hmm.model import MAX_PHASES, HMMConvergenceWarning, InputDrivenARHMM, InsufficientDataError
from lmc_learning.hmm.online import OnlinePhaseFilter
from lmc_learning.hmm.selection import (autocorrelation_time, boundary_counts, contact_fractions, contact_threshold,
                                       effective_samples, merge_phases, pair_test, select_n_phases)

__all__ = [
    "MAX_PHASES", "HMMConvergenceWarning", "InsufficientDataError", "demo_features", "predict_step",
    "condition_step", "forward_filter", "backward_pass", "viterbi", "n_parameters", "InputDrivenARHMM",
    "OnlinePhaseFilter", "merge_phases", "select_n_phases", "segments", "block_factor", "SequenceData",
    "contact_fractions", "contact_threshold", "pair_test", "boundary_counts", "effective_samples",
    "autocorrelation_time", "STATE_FEATURES", "INPUT_FEATURES",
]
