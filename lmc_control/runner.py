"""Running a policy: the controllers of its phases, and the phases one after another or switched online.

:func:`default_controller_factory` chooses by the phase kinds of the policy: only ``lmc`` phases (the default
kind) -> :class:`~lmc_control.lmc_controller.LMCController` for each; a ``kind: search`` phase among them ->
:func:`~lmc_control.search_controller.search_controller_factory`, which gives a search phase a
:class:`~lmc_control.search_controller.SearchController` and every other phase an LMCController.
:class:`PolicyRunner` holds one controller per phase and decides which one runs;
:class:`lmc_control.executor_core.ExecutorCore` supervises it.
"""
from __future__ import annotations

import numpy as np

from lmc_control.execution import DEFAULT_EXECUTION, lmc_overrides
from lmc_control.lmc_controller import LMCController
from lmc_control.low_gravity import ContactForceController
from lmc_control.phase_switch import PhaseSwitcher, policy_has_hmm
from lmc_control.search_controller import search_controller_factory

__all__ = ["PolicyRunner", "default_controller_factory", "force_phases"]

_END = -1  # a fallback entered after the last regular phase: its end ends the run


def default_controller_factory(policy):
    """The ``controller_factory`` of a policy when none is given: :func:`search_controller_factory` if a phase
    is ``kind: search`` (it also takes the LMC phases, with the LMC's overrides only), else
    :class:`LMCController` itself (which then refuses an override it does not know). Phases with
    ``controller: force`` or ``low_gravity`` get a
    :class:`~lmc_control.low_gravity.ContactForceController` over their own LMC (which runs until first
    contact), see :func:`force_phases`."""
    base = search_controller_factory if any(ph.get("kind", "lmc") == "search" for ph in policy["phases"]) \
        else LMCController
    if any(ph.get("controller", "impedance") != "impedance" for ph in policy["phases"]):
        return force_phases(base)
    return base


def force_phases(factory):
    """``factory`` with the phases whose ``controller`` is ``force`` or ``low_gravity`` built as a
    :class:`~lmc_control.low_gravity.ContactForceController` (the phase's LMC as its approach)."""
    def make(phase, **overrides):
        if phase.get("controller", "impedance") == "impedance" or phase.get("kind", "lmc") != "lmc":
            return factory(phase, **overrides)
        kw = lmc_overrides(overrides)
        return ContactForceController(phase, approach=LMCController(phase, **kw), **kw)
    return make


class PolicyRunner:
    """Runs the phases of a policy: one after the other, or chosen online by the phase filter.

    **Sequential** (no ``hmm:`` block): phase 0 first; the next starts when one ends by goal or stall; the run
    is done when the last phase ends, or any phase times out.

    **Online switching** (the policy has an ``hmm:`` block): every update first feeds the pose and wrench to a
    :class:`lmc_control.phase_switch.PhaseSwitcher`; its choice (``phase_to_policy[argmax α]``) is the active
    phase. On a change the new phase's controller is reset at the current TCP pose (its equilibrium starts
    there, its phase time from 0), and the switch is recorded (:attr:`switches`). Policy phases are numbered
    in the teacher's order (the learner numbers them by first appearance), so:

    * the run is **done** when the *last* policy phase (index ``n - 1``) is active and ends by stall, or by
      goal *and* the TCP has come to rest (slower than ``stall_speed`` and ``stall_angular_speed``: a goal is
      declared while moving, the held equilibrium is up to a leash ahead, so ``done`` waits until the arm
      holds still), or when any active phase times out (``reason = "timeout"``);
    * an earlier phase that ends by goal or stall while the filter still selects it hands over to the next
      phase in order, as the sequential runner would (a ``"sequence"`` switch); the filter may switch again on
      any later block. The filter sees only the motion the running LMC produces; without this fallback a
      phase that has stalled (e.g. the descent resting at the bottom of the valley) could hold forever.

    * a filter switch only happens on a *change* of the filter's choice (so a ``"sequence"`` hand-over is not
      undone at the next block unless the filter changes its mind), and never away from a phase whose
      controller has ended (the last phase settling after its goal: the filter sees the arm come to rest,
      which the demos label as the coast after the teacher let go, and must not restart the task).

    With a single-phase policy that has an ``hmm:`` block the filter runs but never switches.

    **Search as a fallback** (thesis §6.4): a ``kind: search`` phase with ``fallback: true`` is not a step
    of the sequence. It is entered when the phase before it stalls *without reaching its goal* (the phase
    has a goal, ``execution.goal_position`` / ``goal_distance`` / ``goal_along``, and ended by stall; a
    phase without a goal ends by stall as its normal end). When the search ends by goal the sequence
    resumes with the next phase that is not a fallback after the stalled one (``source: "resume"``); a
    search that times out ends the run (``timeout``). The fallback entered is the phase right after the
    stalled one; the filter does not switch while a search runs (no HMM
    phase maps to it) and, with the left-to-right order, is told of the resumed phase (``force``).

    With the left-to-right order (``hmm.online.order``) every executed switch is given to the filter
    (:meth:`~lmc_control.phase_switch.PhaseSwitcher.force`); with free order (the thesis' filter) it is not.

    Parameters
    ----------
    policy : dict
        A validated lmc-policy/1 dict.
    controller_factory : callable, optional
        ``factory(phase_dict, **overrides)``; default :func:`default_controller_factory` of the policy (the
        ``stiff`` baseline passes its own).
    switching : bool, optional
        Use the phase filter; default: if the policy has an ``hmm:`` block. ``False`` runs a multi-phase
        policy sequentially.
    **overrides
        Passed to every phase controller.

    Attributes
    ----------
    phase : int
        Index of the running phase.
    done, reason
        As :class:`LMCController`; ``reason`` is the last phase's, or ``timeout`` of the phase that timed out.
    switcher : PhaseSwitcher or None
    switches : list of dict
        ``{"t", "from", "to", "source"}`` per phase change after :meth:`reset` (``source``: ``"filter"``,
        ``"sequence"``, ``"fallback"`` (into a fallback search) or ``"resume"`` (out of it)); also sequential
        runs record their hand-overs here.
    """

    def __init__(self, policy, controller_factory=None, switching=None, **overrides):
        factory = default_controller_factory(policy) if controller_factory is None else controller_factory
        self.policy = policy
        self.controllers = []
        for i, ph in enumerate(policy["phases"]):
            try:
                self.controllers.append(factory(ph, **overrides))
            except ValueError as exc:
                raise ValueError(f"phases[{i}]: {exc}") from None
        if switching is None:
            switching = policy_has_hmm(policy)
        self.switcher = PhaseSwitcher(policy) if switching else None
        self.phase, self.done, self.reason = 0, False, None
        self.switches = []
        self.fallback = [bool(ph.get("fallback", False)) for ph in policy["phases"]]
        self._resume = None  # the regular phase after the one whose stall entered the running fallback

    def _next_regular(self, i):
        """The first phase after ``i`` that is not a fallback, or None."""
        return next((j for j in range(i + 1, len(self.fallback)) if not self.fallback[j]), None)

    def _fallback_after(self, i):
        """The fallback phase right after ``i`` (before the next regular phase), or None."""
        j = i + 1
        return j if j < len(self.fallback) and self.fallback[j] else None

    @staticmethod
    def _has_goal(c):
        p = getattr(c, "params", None) or {}
        return any(p.get(k) is not None for k in ("goal_position", "goal_distance", "goal_along"))

    @property
    def current(self):
        return self.controllers[self.phase]

    @property
    def phase_name(self):
        return self.current.phase.get("name", f"phase{self.phase}")

    @property
    def phase_time(self):
        return self.current.phase_time

    @property
    def last_switch(self):
        """Newest entry of :attr:`switches`, or None."""
        return self.switches[-1] if self.switches else None

    def reset(self, position, quat_xyzw, t):
        """Start from the TCP pose at time ``t``: phase 0, or the filter's initial choice (``argmax π``)."""
        self.done, self.reason = False, None
        self.switches = []
        self.phase = 0
        self._resume = None
        if self.switcher is not None:
            self.switcher.reset()
            self.phase = self.switcher.phase
        self.current.reset(position, quat_xyzw, t)

    def _switch(self, new, t, position, quat_xyzw, source):
        self.switches.append({"t": float(t), "from": int(self.phase), "to": int(new), "source": source})
        self.phase = int(new)
        if (self.switcher is not None and not self.fallback[self.phase]
                and self.switcher.order == "left_to_right"):
            # going forward only, an executed hand-over is a fact the filter conditions on (the stall
            # fallback's, which it did not make, and its own), so "the task never left the earlier phase" is
            # no longer a hypothesis later evidence could revive. With free order (the thesis' filter) the
            # filter is left alone: conditioned on the new phase, its motion evidence moved it straight back
            # (the new LMC starts at rest) and the runner followed, 40 times a trial on valley_slide.
            self.switcher.force(self.phase)
        self.current.reset(position, quat_xyzw, t)

    def update(self, t, position, quat_xyzw, linear_velocity, angular_velocity, force, torque, **ff):
        """As :meth:`LMCController.update`; switches phases as described in the class docstring."""
        if self.switcher is not None and not self.done:
            n_before = len(self.switcher.switches)
            chosen = self.switcher.update(t, position, quat_xyzw, force, torque)
            if (len(self.switcher.switches) > n_before and chosen != self.phase and not self.current.done
                    and self._resume is None):
                self._switch(chosen, t, position, quat_xyzw, "filter")
        w = self.current.update(t, position, quat_xyzw, linear_velocity, angular_velocity, force, torque, **ff)
        c = self.current
        if c.done and not self.done:
            if self._resume is not None:  # a fallback search ended
                resume, self._resume = self._resume, None
                if c.reason == "goal" and resume != _END:
                    self._switch(resume, t, position, quat_xyzw, "resume")
                else:  # the search failed, or there is nothing to resume: its end is the run's
                    self.done, self.reason = True, c.reason
                return w
            fb = self._fallback_after(self.phase)
            nxt = self._next_regular(self.phase)
            if c.reason == "stalled" and fb is not None and self._has_goal(c):
                self._resume = _END if nxt is None else nxt
                self._switch(fb, t, position, quat_xyzw, "fallback")
            elif c.reason != "timeout" and nxt is not None:
                self._switch(nxt, t, position, quat_xyzw, "sequence")
            elif self.switcher is None or c.reason != "goal" or self._at_rest(c, linear_velocity, angular_velocity):
                self.done, self.reason = True, c.reason
        return w

    @staticmethod
    def _at_rest(c, linear_velocity, angular_velocity):
        """The TCP is slower than the phase's stall speeds (a goal-ended phase has reached its held pose)."""
        p = getattr(c, "params", None) or DEFAULT_EXECUTION
        return (float(np.linalg.norm(linear_velocity)) < p["stall_speed"]
                and float(np.linalg.norm(angular_velocity)) < p["stall_angular_speed"])
