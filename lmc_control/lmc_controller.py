"""LMC execution (METHODS §3, eq. 4.3): a linear motion of the equilibrium pose, run through the impedance law.

    x_d,t = x_d,t-1 + nu     dt v*_d          (translation: desired direction v*_d, speed nu, m/s)
    b_d,t = b_d,t-1 (+) lambda dt w*_d        (rotation about the world axis w*_d, speed lambda, rad/s)

and ``lmc_control.impedance.impedance_wrench`` with the phase's ``K_f, D_f, K_o, D_o`` (zero stiffness along
the compliant axes, so the environment steers the tool there). On top of the thesis' law:

* **Leash.** The equilibrium never runs more than ``leash`` (m) ahead of the TCP along the desired direction,
  nor ``leash_angle`` (rad) ahead about the rotational one. In contact the push is then bounded by
  ``K leash``, and after a blockage the equilibrium has not run away. When the phase has a ``pitch`` and both
  a translational and a rotational direction, both advance by the same fraction of their nominal step, so a
  held-back translation also holds back the rotation (the screw motion keeps its pitch).
* **Compliant axes track the TCP.** Along the compliant axes the equilibrium position is set to the TCP's.
  ``K_f`` is zero there, so the wrench is unchanged; the equilibrium stays a meaningful line to plot.
* **Saturation.** The commanded force is scaled down to norm ``force_limit`` (N), the torque to
  ``torque_limit`` (N m); direction is kept.
* **Termination** (checked in this order): ``goal`` -- the TCP is within ``goal_tolerance`` of
  ``goal_position``, has progressed ``goal_distance`` along the desired direction from the phase start, or
  has crossed the plane ``d . p = goal_along`` (world, d the desired direction)
  (all optional, off by default: an LMC does not know where its goal is); ``stalled`` -- in contact
  (|F_m| >= ``contact_force`` or |T_m| >= ``contact_torque``), the leash taut (the equilibrium at least
  ``taut_fraction`` of the leash ahead on some moving part, or no moving part) and the TCP slower than
  ``stall_speed`` and ``stall_angular_speed`` continuously for ``stall_time``; ``timeout`` -- ``timeout``
  seconds in the phase. When done, the equilibrium stops advancing and the controller keeps holding it.

Defaults are in :data:`DEFAULT_EXECUTION`; a phase's optional ``execution:`` mapping overrides them, and
keyword overrides (node parameters) override both.
"""
from __future__ import annotations

import numpy as np

from lmc_control.impedance import (check_gain, impedance_wrench, nullspace_projector, orientation_error,
                                   quat_normalize, rotate_world, saturate)

DEFAULT_EXECUTION = {
    "leash": 0.02,  # m, equilibrium at most this far ahead of the TCP along the desired direction
    "leash_angle": 0.2,  # rad, the same about the rotational desired direction
    "force_limit": 30.0,  # N, commanded force norm
    "torque_limit": 3.0,  # N m, commanded torque norm
    "timeout": 30.0,  # s in the phase -> reason "timeout"
    "goal_position": None,  # [x, y, z] world, m; None = off
    "goal_tolerance": 0.003,  # m
    "goal_distance": None,  # m of TCP progress along the desired direction; None = off
    "goal_along": None,  # m, world coordinate d . p along the desired direction d where the phase ends; None = off
    "contact_force": 2.0,  # N, |F_m| from here on counts as contact
    "contact_torque": 0.2,  # N m, |T_m| from here on counts as contact
    "stall_speed": 0.003,  # m/s
    "stall_angular_speed": 0.03,  # rad/s
    "stall_time": 0.5,  # s the stall must last
    "taut_fraction": 0.5,  # of the leash
    "max_dt": 0.05,  # s, longer steps (late ticks) are clipped so the equilibrium never jumps
}
"""Execution settings and their defaults (units in the comments)."""

REASONS = ("goal", "stalled", "timeout")
"""Why a phase ended; ``goal`` and ``stalled`` end it normally, ``timeout`` is a failure."""


# ------------------------------------------------------------------------------------------- functions
def execution_params(phase, **overrides):
    """Execution settings of one phase: defaults < ``phase['execution']`` < ``overrides``.

    Parameters
    ----------
    phase : dict
        One entry of ``policy['phases']`` (lmc-policy/1).
    **overrides
        Any key of :data:`DEFAULT_EXECUTION`; ``None`` values are ignored (= "not set").

    Returns
    -------
    params : dict
        ValueError on an unknown key or a non-numeric value, naming it.
    """
    params = dict(DEFAULT_EXECUTION)
    for where, source in (("execution", phase.get("execution") or {}), ("override", overrides)):
        for key, value in source.items():
            if key not in DEFAULT_EXECUTION:
                raise ValueError(f"{where}.{key}: unknown execution setting; valid: {sorted(DEFAULT_EXECUTION)}")
            if value is None:
                continue
            if key == "goal_along":
                if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
                    raise ValueError(f"{where}.goal_along: expected a finite number (m), got {value!r}")
                value = float(value)
            elif key == "goal_position":
                value = np.asarray(value, dtype=float)
                if value.shape != (3,) or not np.all(np.isfinite(value)):
                    raise ValueError(f"{where}.goal_position: expected 3 finite numbers, got {value.tolist()}")
            else:
                if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) \
                        or value < 0:
                    raise ValueError(f"{where}.{key}: expected a finite number >= 0, got {value!r}")
                value = float(value)
            params[key] = value
    return params


def motion_gains(block, where="motion"):
    """Arrays of one ``translation`` or ``rotation`` block of a phase.

    Returns
    -------
    gains : dict
        ``direction`` (unit, shape (3,), or None), ``speed`` (m/s or rad/s), ``compliant`` (shape (k, 3)),
        ``stiffness`` and ``damping`` (3x3 symmetric PSD).
    """
    d = block.get("desired_direction")
    if d is not None:
        d = np.asarray(d, dtype=float)
        d = d / np.linalg.norm(d)
    return {"direction": d,
            "speed": float(block.get("speed") or 0.0),
            "compliant": np.asarray(block.get("compliant_axes") or [], dtype=float).reshape(-1, 3),
            "stiffness": check_gain(block["stiffness"], f"{where}.stiffness"),
            "damping": check_gain(block["damping"], f"{where}.damping")}


def admitted_fraction(ahead, step, leash):
    """Fraction in [0, 1] of a nominal ``step`` that keeps the equilibrium at most ``leash`` ahead.

    Parameters
    ----------
    ahead : float
        How far the equilibrium is ahead of the TCP now (m or rad, along/about the desired direction).
    step : float
        Nominal advance this tick, ``speed * dt``.
    leash : float
    """
    if step <= 0.0:
        return 1.0
    return float(np.clip((leash - ahead) / step, 0.0, 1.0))


def advance_position(position_d_world, position_world, direction, speed, dt, leash, fraction=1.0,
                     compliant_projector=None):
    """One step of eq. 4.3 (translation) with the leash.

    Parameters
    ----------
    position_d_world, position_world : array, shape (3,)
        Equilibrium and TCP position, world frame, m.
    direction : array, shape (3,) or None
        Unit desired direction; None = no desired direction (the equilibrium does not advance).
    speed : float
        m/s.
    dt : float
        s.
    leash : float
        m.
    fraction : float
        Part of the nominal step to take (pitch coupling), in [0, 1].
    compliant_projector : array, shape (3, 3), optional
        Projector onto the compliant axes; the equilibrium takes the TCP's position along them.

    Returns
    -------
    position_d_world : array, shape (3,)
    ahead : float
        ``direction . (x_d - x)`` after the step, m (0 without a direction).
    """
    x_d = np.array(position_d_world, dtype=float)
    x = np.asarray(position_world, dtype=float)
    if compliant_projector is not None:
        x_d += compliant_projector @ (x - x_d)
    if direction is None:
        return x_d, 0.0
    x_d += (fraction * speed * dt) * direction
    ahead = float(direction @ (x_d - x))
    if ahead > leash:
        x_d -= (ahead - leash) * direction
        ahead = leash
    return x_d, ahead


def advance_orientation(quat_d_xyzw, quat_xyzw, direction, speed, dt, leash_angle, fraction=1.0):
    """One step of eq. 4.3 (rotation, ``b_d (+) lambda dt w*_d`` about a world axis) with the leash.

    Parameters
    ----------
    quat_d_xyzw, quat_xyzw : array, shape (4,)
        Equilibrium and TCP orientation, world frame, (x, y, z, w).
    direction : array, shape (3,) or None
        Unit rotation axis (world); None = no desired direction.
    speed : float
        rad/s.
    dt, leash_angle, fraction : float
        s, rad, [0, 1].

    Returns
    -------
    quat_d_xyzw : array, shape (4,)
    ahead : float
        ``direction . e_R`` after the step, rad (0 without a direction).
    """
    q_d = quat_normalize(quat_d_xyzw)
    if direction is None:
        return q_d, 0.0
    q_d = rotate_world(q_d, (fraction * speed * dt) * direction)
    ahead = float(direction @ orientation_error(q_d, quat_xyzw))
    if ahead > leash_angle:
        q_d = rotate_world(q_d, -(ahead - leash_angle) * direction)
        ahead = float(direction @ orientation_error(q_d, quat_xyzw))
    return q_d, ahead


def is_stall_sample(linear_speed, angular_speed, force_norm, torque_norm, taut, params):
    """True if this sample looks stalled in contact (see the module doc); ``params`` from :func:`execution_params`."""
    in_contact = force_norm >= params["contact_force"] or torque_norm >= params["contact_torque"]
    still = linear_speed < params["stall_speed"] and angular_speed < params["stall_angular_speed"]
    return bool(in_contact and still and taut)


def goal_reached(position_world, progress, params, direction=None):
    """True if an optional goal test of ``params`` passes (``goal_position`` / ``goal_distance`` / ``goal_along``).

    ``progress`` is the TCP's displacement along the desired direction since the phase start, m;
    ``direction`` the unit desired direction (world), needed by ``goal_along`` (the TCP has crossed the
    plane ``direction . p = goal_along``).
    """
    g = params["goal_position"]
    if g is not None and np.linalg.norm(np.asarray(position_world) - g) <= params["goal_tolerance"]:
        return True
    ga = params.get("goal_along")
    if ga is not None and direction is not None and float(np.asarray(direction) @ np.asarray(position_world)) >= ga:
        return True
    return params["goal_distance"] is not None and progress >= params["goal_distance"]


def saturate_wrench(wrench, force_limit, torque_limit):
    """Scale force and torque of a wrench (shape (6,)) to their limits; returns (wrench, saturated)."""
    f, sf = saturate(wrench[:3], force_limit)
    t, st = saturate(wrench[3:], torque_limit)
    return np.concatenate([f, t]), sf or st


# ---------------------------------------------------------------------------------------------- state
class LMCController:
    """Executes one LMC phase: holds the equilibrium pose and the termination state over the functions above.

    Parameters
    ----------
    policy_phase : dict
        ``policy['phases'][i]`` of lmc-policy/1 (stored unchanged as ``phase``).
    **overrides
        Keys of :data:`DEFAULT_EXECUTION` (node parameters); see :func:`execution_params`.

    Attributes
    ----------
    done : bool
    reason : str or None
        One of :data:`REASONS` once done.
    phase_time : float
        s since :meth:`reset`.
    position_d : array, shape (3,)
        Equilibrium position, world, m.
    quat_d_xyzw : array, shape (4,)
        Equilibrium orientation, world.
    saturated : bool
        The last wrench was saturated.
    progress : float
        TCP displacement along the desired direction since reset, m.
    """

    def __init__(self, policy_phase, **overrides):
        if policy_phase.get("kind", "lmc") != "lmc":
            raise ValueError(f"phase kind {policy_phase.get('kind')!r} is not executable by LMCController")
        self.phase = policy_phase
        self.overrides = overrides
        self.params = execution_params(policy_phase, **overrides)
        self.trans = motion_gains(policy_phase["translation"], "translation")
        self.rot = motion_gains(policy_phase["rotation"], "rotation")
        self._proj_f = nullspace_projector(self.trans["compliant"])
        self.coupled = (policy_phase.get("pitch") is not None and self.trans["direction"] is not None
                        and self.rot["direction"] is not None)
        self.done, self.reason, self.saturated = False, None, False
        self.position_d = self.quat_d_xyzw = None
        self.phase_time = self.progress = self.ahead_f = self.ahead_o = 0.0

    def reset(self, position, quat_xyzw, t):
        """Start the phase at the TCP pose (world, m, xyzw) at time ``t`` (s)."""
        self.position_d = np.array(position, dtype=float)
        self.quat_d_xyzw = quat_normalize(quat_xyzw)
        self._start = self.position_d.copy()
        self.t0 = self._t_last = float(t)
        self.phase_time = 0.0
        self._stall_since = None
        self.done, self.reason, self.saturated = False, None, False
        self.progress = self.ahead_f = self.ahead_o = 0.0

    def _advance(self, dt, position, quat_xyzw):
        tr, ro, p = self.trans, self.rot, self.params
        frac_f = admitted_fraction(self.ahead_f, tr["speed"] * dt, p["leash"])
        frac_o = admitted_fraction(self.ahead_o, ro["speed"] * dt, p["leash_angle"])
        if self.coupled:
            frac_f = frac_o = min(frac_f, frac_o)
        self.position_d, self.ahead_f = advance_position(self.position_d, position, tr["direction"], tr["speed"],
                                                         dt, p["leash"], frac_f, self._proj_f)
        self.quat_d_xyzw, self.ahead_o = advance_orientation(self.quat_d_xyzw, quat_xyzw, ro["direction"],
                                                             ro["speed"], dt, p["leash_angle"], frac_o)

    def _taut(self):
        parts = [(self.ahead_f, self.params["leash"]) if self.trans["direction"] is not None else None,
                 (self.ahead_o, self.params["leash_angle"]) if self.rot["direction"] is not None else None]
        parts = [x for x in parts if x is not None]
        return not parts or any(a >= self.params["taut_fraction"] * lim for a, lim in parts)

    def _check_done(self, t, position, linear_velocity, angular_velocity, force, torque):
        p = self.params
        if self.trans["direction"] is not None:
            self.progress = float(self.trans["direction"] @ (np.asarray(position) - self._start))
        if goal_reached(position, self.progress, p, self.trans["direction"]):
            return "goal"
        if is_stall_sample(np.linalg.norm(linear_velocity), np.linalg.norm(angular_velocity),
                           np.linalg.norm(force), np.linalg.norm(torque), self._taut(), p):
            if self._stall_since is None:
                self._stall_since = t
            if t - self._stall_since >= p["stall_time"]:
                return "stalled"
        else:
            self._stall_since = None
        if self.phase_time >= p["timeout"]:
            return "timeout"
        return None

    def update(self, t, position, quat_xyzw, linear_velocity, angular_velocity, force, torque,
               force_ff=None, torque_ff=None):
        """One control step.

        Parameters
        ----------
        t : float
            Time, s (same clock as :meth:`reset`).
        position : array, shape (3,)
            TCP position, world, m.
        quat_xyzw : array, shape (4,)
            TCP orientation, world.
        linear_velocity, angular_velocity : array, shape (3,)
            TCP twist, world, m/s and rad/s.
        force, torque : array, shape (3,)
            Measured F/T (environment on the tool), world, at the TCP, N and N m.
        force_ff, torque_ff : array, shape (3,), optional
            Feed-forward terms of eq. 2.3.

        Returns
        -------
        wrench : array, shape (6,)
            Commanded force and torque, world, at the TCP, saturated.
        """
        if self.position_d is None:
            raise RuntimeError("LMCController.update() before reset()")
        t = float(t)
        dt = min(max(t - self._t_last, 0.0), self.params["max_dt"])
        self._t_last = t
        self.phase_time = t - self.t0
        if not self.done:
            self._advance(dt, position, quat_xyzw)
            reason = self._check_done(t, position, linear_velocity, angular_velocity, force, torque)
            if reason is not None:
                self.done, self.reason = True, reason
        else:  # hold: no advance, compliant axes still track the TCP
            self.position_d, _ = advance_position(self.position_d, position, None, 0.0, 0.0, 0.0,
                                                  compliant_projector=self._proj_f)
        w = impedance_wrench(position, quat_xyzw, linear_velocity, angular_velocity, self.position_d,
                             self.quat_d_xyzw, self.trans["stiffness"], self.trans["damping"],
                             self.rot["stiffness"], self.rot["damping"], force_ff, torque_ff)
        w, self.saturated = saturate_wrench(w, self.params["force_limit"], self.params["torque_limit"])
        return w


class PolicyRunner:
    """Runs the phases of a policy: one after the other, or chosen online by the phase filter.

    **Sequential** (no ``hmm:`` block): phase 0 first; the next starts when one ends by goal or stall; the run
    is done when the last phase ends, or any phase times out.

    **Online switching** (the policy has an ``hmm:`` block, issue 5): every update first feeds the pose and
    wrench to a :class:`lmc_control.phase_switch.PhaseSwitcher`; its choice (``phase_to_policy[argmax α]``) is
    the active phase. On a change the new phase's controller is reset at the current TCP pose (its equilibrium
    starts there, its phase time from 0), and the switch is recorded (:attr:`switches`). Policy phases are
    numbered in the teacher's order (the learner numbers them by first appearance), so:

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

    Parameters
    ----------
    policy : dict
        A validated lmc-policy/1 dict.
    controller_factory : callable, optional
        ``factory(phase_dict, **overrides)``; default :class:`LMCController` (the ``stiff`` baseline passes
        its own).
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
        ``{"t", "from", "to", "source"}`` per phase change after :meth:`reset` (``source``: ``"filter"`` or
        ``"sequence"``); also sequential runs record their hand-overs here.
    """

    def __init__(self, policy, controller_factory=None, switching=None, **overrides):
        factory = controller_factory
        if factory is None:  # kind: search phases get the search controller (the executor node runs them too)
            if any(ph.get("kind", "lmc") == "search" for ph in policy["phases"]):
                from lmc_control.search_controller import search_controller_factory as factory
            else:
                factory = LMCController
        self.policy = policy
        self.controllers = []
        for i, ph in enumerate(policy["phases"]):
            try:
                self.controllers.append(factory(ph, **overrides))
            except ValueError as exc:
                raise ValueError(f"phases[{i}]: {exc}") from None
        from lmc_control.phase_switch import PhaseSwitcher, policy_has_hmm

        if switching is None:
            switching = policy_has_hmm(policy)
        self.switcher = PhaseSwitcher(policy) if switching else None
        self.phase, self.done, self.reason = 0, False, None
        self.switches = []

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
        if self.switcher is not None:
            self.switcher.reset()
            self.phase = self.switcher.phase
        self.current.reset(position, quat_xyzw, t)

    def _switch(self, new, t, position, quat_xyzw, source):
        self.switches.append({"t": float(t), "from": int(self.phase), "to": int(new), "source": source})
        self.phase = int(new)
        self.current.reset(position, quat_xyzw, t)

    def update(self, t, position, quat_xyzw, linear_velocity, angular_velocity, force, torque, **ff):
        """As :meth:`LMCController.update`; switches phases as described in the class docstring."""
        if self.switcher is not None and not self.done:
            n_before = len(self.switcher.switches)
            chosen = self.switcher.update(t, position, quat_xyzw, force, torque)
            if len(self.switcher.switches) > n_before and chosen != self.phase and not self.current.done:
                self._switch(chosen, t, position, quat_xyzw, "filter")
        w = self.current.update(t, position, quat_xyzw, linear_velocity, angular_velocity, force, torque, **ff)
        c = self.current
        if c.done and not self.done:
            if c.reason != "timeout" and self.phase + 1 < len(self.controllers):
                self._switch(self.phase + 1, t, position, quat_xyzw, "sequence")
            elif self.switcher is None or c.reason != "goal" or self._at_rest(c, linear_velocity, angular_velocity):
                self.done, self.reason = True, c.reason
        return w

    @staticmethod
    def _at_rest(c, linear_velocity, angular_velocity):
        """The TCP is slower than the phase's stall speeds (a goal-ended phase has reached its held pose)."""
        p = getattr(c, "params", None) or DEFAULT_EXECUTION
        return (float(np.linalg.norm(linear_velocity)) < p["stall_speed"]
                and float(np.linalg.norm(angular_velocity)) < p["stall_angular_speed"])
