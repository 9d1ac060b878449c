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

The settings and their defaults (:data:`DEFAULT_EXECUTION`, :func:`execution_params`) are in
:mod:`lmc_control.execution`, re-exported here; a phase's optional ``execution:`` mapping overrides them, and
keyword overrides (node parameters) override both. Running the phases of a policy one after the other (or
switched online) is :class:`lmc_control.runner.PolicyRunner`.
"""
from __future__ import annotations

import numpy as np

from lmc_control.execution import DEFAULT_EXECUTION, REASONS, execution_params
from lmc_control.impedance import check_gain, impedance_wrench, nullspace_projector, saturate
from lmc_msgs_py.rotations import orientation_error, quat_normalize, rotate_world

__all__ = ["DEFAULT_EXECUTION", "REASONS", "LMCController", "admitted_fraction", "advance_orientation",
           "advance_position", "execution_params", "goal_reached", "is_stall_sample", "motion_gains",
           "saturate_wrench", "stall_or_timeout"]


# ------------------------------------------------------------------------------------------- functions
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


def stall_or_timeout(t, stalled_now, stall_since, phase_time, params):
    """Why a phase ends short of its goal: ``stalled`` once stall samples have lasted ``params["stall_time"]``
    s without a break, ``timeout`` once ``phase_time`` reaches ``params["timeout"]``.

    Parameters
    ----------
    t : float
        Now, s.
    stalled_now : bool
        This sample looks stalled.
    stall_since : float or None
        When the current run of stall samples began (None: not stalled at the previous sample).
    phase_time : float
        s in the phase.
    params : dict
        :func:`execution_params`.

    Returns
    -------
    reason : str or None
    stall_since : float or None
        To pass in at the next sample.
    """
    since = (t if stall_since is None else stall_since) if stalled_now else None
    if since is not None and t - since >= params["stall_time"]:
        return "stalled", since
    return ("timeout" if phase_time >= params["timeout"] else None), since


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
        stalled = is_stall_sample(np.linalg.norm(linear_velocity), np.linalg.norm(angular_velocity),
                                  np.linalg.norm(force), np.linalg.norm(torque), self._taut(), p)
        reason, self._stall_since = stall_or_timeout(t, stalled, self._stall_since, self.phase_time, p)
        return reason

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
