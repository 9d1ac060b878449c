"""Online phase switching for multi-phase policies: the forward filter on live pose and wrench.

A multi-phase ``lmc-policy/1`` file carries an ``hmm:`` block (``InputDrivenARHMM.to_dict()`` plus
``online``, see :func:`lmc_learning.multiphase.learn_multiphase`). :class:`PhaseSwitcher` turns the
executor's feedback stream into the model's features exactly as :func:`lmc_learning.hmm.demo_features`
does for a recorded demonstration, and steps :class:`lmc_learning.hmm.OnlinePhaseFilter` (which steps the
batch filter's own :func:`~lmc_learning.hmm.predict_step` / :func:`~lmc_learning.hmm.condition_step`, STYLE
§4) once per completed block:

* **Blocks.** The model works at ``rate_hz`` (default 50 Hz). ``demo_features`` averages blocks of
  ``factor = round(source_rate / rate_hz)`` consecutive samples (``source_rate`` from the median sample
  interval); the switcher estimates the source rate from the first ``rate_samples`` intervals of the stream
  (or takes ``source_rate_hz``) and then averages the same count-based blocks: position (m, world), rotation
  (rotation vector of ``R(t) R(0)^-1``, rad, world, ``R(0)`` the first sample after :meth:`reset`), force
  (N, world), torque (N m, world), and the stamps.
* **Filter step.** When block ``k + 1`` completes, ``update(s_k, s_{k+1}, a_k)`` — the transition
  ``s_k -> s_{k+1}`` under the input block at ``s_k``, as in the batch pass over ``demo_features``. The
  posterior of a recorded demo is therefore the batch forward pass of its ``demo_features`` step for step
  (tests: 1e-9); only the demo's final, partial block has no online counterpart.
* **Selection.** Active HMM phase = ``argmax α``; the policy phase is ``hmm.online.phase_to_policy`` of it.
  Before the first filter step (two blocks, 40 ms at 50 Hz) it is the mapped ``argmax π``.
* **Evidence and order** (``hmm.online.evidence``, ``hmm.online.order``, or the arguments): ``"contact"``
  conditions each step on the contact formation seen in the force (:mod:`lmc_learning.hmm.contact`, the
  policy's ``hmm.contact`` block) with the weight ``1/τ`` of one block (τ of the fit, recorded in that
  block); ``"motion"`` is the thesis' filter (eqs. 6.1-6.2, weight 1); ``"motion+contact"`` both, weight
  ``1/τ``. ``order="left_to_right"`` forbids transitions back to an earlier policy phase (the demonstrations
  go forward; :func:`lmc_learning.hmm.online.left_to_right`), ``"free"`` permits all.
  ``hmm.online.transitions``: ``"input"`` (eq. 6.2 on the live force) or ``"mean"`` (eq. 6.2 averaged over
  the demonstrations, ``hmm.online.transition_matrix``). A policy without these fields (learned before
  them) runs the thesis' filter: motion evidence, eq. 6.2, free order.
* **Executed hand-overs** are given to the filter by :meth:`force` (the runner does so with the
  left-to-right order, for its own switches and the stall fallback's): its posterior is conditioned on the
  new policy phase, so filter and runner agree on where the task is.

Samples whose stamp does not advance are ignored (a control tick that re-uses the last feedback). In
lockstep the samples are the feedback sets; with a free-running control timer they are the control ticks
(the feedback held between ticks), and the block factor follows the tick rate.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from lmc_learning.hmm import InputDrivenARHMM, OnlinePhaseFilter, block_factor
from lmc_learning.hmm.online import EVIDENCE, left_to_right

ORDERS = ("left_to_right", "free")

__all__ = ["PhaseSwitcher", "policy_has_hmm"]


def policy_has_hmm(policy):
    """True if ``policy`` (lmc-policy/1 dict) carries an ``hmm:`` block for online phase switching."""
    return isinstance(policy.get("hmm"), dict) and bool(policy["hmm"])


class PhaseSwitcher:
    """Forward filter over block-averaged live features; picks the active policy phase.

    Parameters
    ----------
    policy : dict
        lmc-policy/1 with an ``hmm:`` block.
    source_rate_hz : float, optional
        Rate of the samples passed to :meth:`update`, Hz. Default: estimated from the first
        ``rate_samples`` sample intervals (median, as ``demo_features``).
    rate_samples : int
        Intervals used for that estimate (>= 1).
    evidence : {"motion", "contact", "motion+contact"}, optional
        Default ``hmm.online.evidence``, else ``"motion"``.
    order : {"left_to_right", "free"}, optional
        Default ``hmm.online.order``, else ``"free"``.
    transitions : {"input", "mean"}, optional
        Eq. 6.2 on the live input, or ``hmm.online.transition_matrix`` (eq. 6.2 averaged over the demos);
        default ``hmm.online.transitions``, else ``"input"``.

    Attributes
    ----------
    model : InputDrivenARHMM
    filter : OnlinePhaseFilter
    phase_to_policy : list of int
        HMM phase -> policy phase index.
    phase : int
        Current policy phase index.
    hmm_phase : int or None
        Current HMM phase (argmax α), None before the first filter step.
    posterior : array, shape (K,) or None
        Last filtered α.
    factor : int or None
        Samples per block (None until estimated).
    switches : list of dict
        ``{"t": s, "from": policy phase, "to": policy phase, "hmm_from": int, "hmm_to": int}`` per change of
        the selected policy phase; ``t`` is the stamp of the sample that completed the block.
    """

    def __init__(self, policy, source_rate_hz=None, rate_samples=10, evidence=None, order=None,
                 transitions=None):
        if not policy_has_hmm(policy):
            raise ValueError("policy has no hmm: block; PhaseSwitcher needs a multi-phase policy")
        block = policy["hmm"]
        self.model = InputDrivenARHMM.from_dict(block)
        k = self.model.n_phases_
        n_pol = len(policy["phases"])
        online = block.get("online") or {}
        if not isinstance(online, dict):
            raise ValueError(f"hmm.online: expected a mapping, got {type(online).__name__}")
        evidence = online.get("evidence", "motion") if evidence is None else evidence
        order = online.get("order", "free") if order is None else order
        trans = online.get("transitions", "input") if transitions is None else transitions
        if trans not in ("input", "mean"):
            raise ValueError(f"hmm.online.transitions: expected 'input' (eq. 6.2) or 'mean', got {trans!r}")
        matrix = None
        if trans == "mean":
            matrix = online.get("transition_matrix")
            if matrix is None:
                raise ValueError("hmm.online.transitions 'mean' needs hmm.online.transition_matrix; none given")
        if evidence not in EVIDENCE:
            raise ValueError(f"hmm.online.evidence: expected one of {', '.join(EVIDENCE)}, got {evidence!r}")
        if order not in ORDERS:
            raise ValueError(f"hmm.online.order: expected one of {', '.join(ORDERS)}, got {order!r}")
        mapping = online.get("phase_to_policy")
        if mapping is None:
            mapping = list(range(k))
        if not isinstance(mapping, list) or not all(isinstance(p, int) and not isinstance(p, bool)
                                                    for p in mapping):
            raise ValueError(f"hmm.online.phase_to_policy: expected a list of {k} policy phase indices")
        if len(mapping) != k:
            raise ValueError(f"hmm.online.phase_to_policy: {len(mapping)} entries for {k} HMM phases")
        bad = [p for p in mapping if not 0 <= p < n_pol]
        if bad:
            raise ValueError(f"hmm.online.phase_to_policy: {bad} outside the policy's {n_pol} phase(s)")
        if online.get("rate_hz", self.model.rate_hz) != self.model.rate_hz:
            raise ValueError(f"hmm.online.rate_hz {online['rate_hz']} differs from hmm.rate_hz "
                             f"{self.model.rate_hz}")
        self.phase_to_policy = mapping
        contact = block.get("contact")
        weight = 1.0
        if evidence != "motion":
            if not isinstance(contact, dict):
                raise ValueError(f"hmm.online.evidence {evidence!r} needs an hmm.contact block (learned with "
                                 "the segmentation); the policy has none")
            tau = contact.get("tau", 1.0)
            if not isinstance(tau, (int, float)) or isinstance(tau, bool) or not tau >= 1.0:
                raise ValueError(f"hmm.contact.tau: expected a number >= 1 (transitions per independent "
                                 f"sample), got {tau!r}")
            weight = 1.0 / float(tau)
        self.evidence, self.order = evidence, order
        self.filter = OnlinePhaseFilter(self.model, evidence=evidence, contact=contact,
                                        allowed=left_to_right(mapping) if order == "left_to_right" else None,
                                        weight=weight, transition_matrix=matrix)
        self.transitions = trans
        self.rate_hz = self.model.rate_hz
        self.state_features = tuple(self.model.state)
        self.input_features = tuple(self.model.inputs)
        self.source_rate_hz = None if source_rate_hz is None else float(source_rate_hz)
        self.rate_samples = max(1, int(rate_samples))
        self._initial_phase = mapping[int(np.argmax(self.model.startprob_))]
        self.reset()

    # ------------------------------------------------------------------------------------ state
    def reset(self):
        """Forget the stream: the next sample is the first (rotation reference, rate estimate)."""
        self.filter.reset()
        self.phase = self._initial_phase
        self.hmm_phase = None
        self.posterior = None
        self.switches = []
        self.n_samples = 0
        self.n_blocks = 0
        self._rot0 = None
        self._t_last = None
        self._pending = []  # raw samples kept until the block factor is known
        if self.rate_hz is None:
            self.factor = 1
        elif self.source_rate_hz is not None:
            self.factor = max(1, int(round(self.source_rate_hz / float(self.rate_hz))))
        else:
            self.factor = None
        self._acc_s = self._acc_a = None
        self._acc_t, self._acc_n = 0.0, 0
        self._prev = None  # (s, a) of the last completed block

    def force(self, policy_phase):
        """An executed hand-over to ``policy_phase`` (the stall fallback's, or the filter's own once the runner
        has acted on it): condition the filter on it (:meth:`OnlinePhaseFilter.restrict` to the HMM phases of
        that policy phase) and select it."""
        policy_phase = int(policy_phase)
        phases = [i for i, p in enumerate(self.phase_to_policy) if p == policy_phase]
        if not phases:  # a policy phase no HMM phase maps to is one the filter cannot represent: left as is
            return
        self.filter.restrict(phases)
        if self.filter.log_alpha is not None:
            self.posterior = np.exp(self.filter.log_alpha)
            self.hmm_phase = self.filter.phase
        self.phase = policy_phase

    @property
    def last_switch(self):
        """The newest entry of :attr:`switches`, or None."""
        return self.switches[-1] if self.switches else None

    # ------------------------------------------------------------------------------------ features
    def _raw(self, position, quat_xyzw, force, torque):
        parts_s = []
        for name in self.state_features:
            if name == "position":
                parts_s.append(np.asarray(position, float))
            else:  # rotation, as demo_features: rotvec of R(t) R(0)^-1
                rot = Rotation.from_quat(np.asarray(quat_xyzw, float))
                if self._rot0 is None:
                    self._rot0 = rot
                parts_s.append((rot * self._rot0.inv()).as_rotvec())
        parts_a = [np.asarray(force if name == "force" else torque, float) for name in self.input_features]
        return np.concatenate(parts_s), np.concatenate(parts_a)

    def _add(self, t, s, a):
        if self._acc_n == 0:
            self._acc_s, self._acc_a, self._acc_t = s.copy(), a.copy(), t
        else:
            self._acc_s += s
            self._acc_a += a
            self._acc_t += t
        self._acc_n += 1
        if self._acc_n < self.factor:
            return
        n = self._acc_n
        s_b, a_b = self._acc_s / n, self._acc_a / n
        self._acc_n = 0
        self.n_blocks += 1
        if self._prev is not None:
            s_prev, a_prev = self._prev
            self.posterior = self.filter.update(s_prev, s_b, a_prev)
            self.hmm_phase = self.filter.phase
            new = self.phase_to_policy[self.hmm_phase]
            if new != self.phase:
                old_hmm = self.switches[-1]["hmm_to"] if self.switches else None
                self.switches.append({"t": float(t), "from": int(self.phase), "to": int(new),
                                      "hmm_from": old_hmm, "hmm_to": int(self.hmm_phase)})
                self.phase = new
        self._prev = (s_b, a_b)

    # ------------------------------------------------------------------------------------ update
    def update(self, t, position, quat_xyzw, force, torque):
        """One feedback sample; returns the active policy phase index.

        Parameters
        ----------
        t : float
            Sample stamp, s. A stamp that does not advance past the previous one is ignored.
        position : array, shape (3,)
            TCP position, world, m.
        quat_xyzw : array, shape (4,)
            TCP orientation, world.
        force, torque : array, shape (3,)
            Measured F/T (environment on the tool), world, at the TCP, N and N m.

        Returns
        -------
        phase : int
            Policy phase index (``phase_to_policy[argmax α]``); changes only when a block completes.
        """
        t = float(t)
        if self._t_last is not None and t <= self._t_last:
            return self.phase
        self._t_last = t
        self.n_samples += 1
        s, a = self._raw(position, quat_xyzw, force, torque)
        if self.factor is None:
            self._pending.append((t, s, a))
            if len(self._pending) <= self.rate_samples:
                return self.phase
            self.factor = block_factor(np.array([p[0] for p in self._pending]), self.rate_hz)
            pending, self._pending = self._pending, []
            for item in pending:
                self._add(*item)
            return self.phase
        self._add(t, s, a)
        return self.phase
