"""The low-gravity controller (METHODS §1, eq. 2.6) and PI force control as phase controllers.

In the thesis' notation ``F* = W (K_p (F_d - F_c) + K_i ∫ (F_d - F_c) dt) + (I - W) K_RI F_c``. Here the
sensor reads ``F_m``, the environment's force on the tool (world frame, at the TCP), and the sign trap of a
single ``F_c`` is resolved as follows:

* the PI term regulates the force the tool applies, ``F_c = -F_m``: error ``e = F_d + F_m``
  (:func:`lmc_control.force_control.force_error`);
* the positive feedback adds the environment's force on the tool to itself: ``(I - W) K_RI F_m``. A force
  ``F`` on a tool of (Cartesian) mass ``Λ`` then accelerates it by ``(1 + K_RI) F / Λ``: the tool's apparent
  inertia in the directions ``I - W`` is ``Λ / (1 + K_RI)`` (:func:`apparent_inertia`), so a light, free
  object pushes the tool aside instead of being pushed away. With ``F_c`` in that term the feedback would be
  negative: the apparent inertia would grow.

The law written here, with damping so that it is defined in free space too::

    F* = W (K_p e + K_i ∫ e - D_W v) + (I - W) (K_RI F_m - D_⊥ v)          (low_gravity)
    F* = W (K_p e + K_i ∫ e - D_W v) + (I - W) (K_f (x_d - x) - D_f v)       (force: eq. 2.2 along W,
                                                                              the phase's impedance across)

and the phase's rotational impedance for the torque. In the feedback term ``F_m`` may leave out a fraction
``reaction_excluded`` of the static reaction to the tool's own push, ``F_d`` along the measured contact
normal (:func:`feedback_force`): with ``W`` at an angle ``θ`` to a surface's normal that reaction has the
component ``|F_m| sin θ`` across ``W``, and fed back it drives the tool, and a free object it rests in,
sideways at about ``F_d sin θ (1 + K_RI) / D_⊥`` -- on the floor of a hole too, where there is nothing left
to align. What is left is what the object does to the tool beyond answering the push (an impact, the object
pressing on it), the force the apparent-inertia reduction is for. On a surface whose normal is far from
``-W`` (the funnel's 45° side) that reaction is what slides the tool toward the hole, so the part left out
fades to none at ``reaction_angle`` (:func:`reaction_weight`). A change of the force along the normal
passes in full, as without it; the bound below is that of the full feedback, not re-derived for the turn of
the measured normal.

``F_m`` in the law is the component-wise median of the last ``force_median`` samples (:func:`median_force`;
1 = the sample itself): the approach's impact on a rigid contact reads as one sample many times the contact
force, which through ``K_p`` would pull the tool back along ``W`` and through ``K_RI`` throw it sideways, off
a free object the impact has just pushed away; a median of 3 does not pass one such sample and follows a
lasting force one sample late. The integral grows only in contact (``|F_m|`` at least ``engage_force``)
and while the command is not saturated (:class:`~lmc_control.force_control.PIForce`).

**Stability.** The force measured responds to the command through the contact. Sampled at the loop period
``T`` with the command held, one orthogonal axis is a tool of mass ``Λ`` on a contact spring ``k_c`` (damping
``c_c``) to an object of mass ``m`` (or the fixed world). :func:`closed_loop_radius` is the spectral radius of
that sampled loop; :func:`k_ri_bound` the largest stable ``K_RI``. For a rigid contact (``k_c`` unknown or
stiffer than the loop can see) the command and the force it causes are linked without dynamics, the force
on the tool is ``-m u / (Λ + m)``, and the loop gain per sample is ``K_RI m / (Λ + m)``: stable only for
``K_RI < 1 + Λ / m`` (``K_RI < 1`` against a fixed environment). A phase asking for more is refused when its
controller is built, naming the bound. For a lasting force the median is a delay of
``d = force_median // 2`` samples; against a rigid contact the loop is then ``z^(d+1) = -K_RI m / (Λ + m)``,
stable for the same bound (with slower decay); the spring model of :func:`closed_loop_radius` does not
include the delay.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np
from scipy.linalg import expm

from lmc_control.execution import execution_params
from lmc_control.force_control import PIForce, force_error, selection_matrix
from lmc_control.impedance import check_gain, impedance_torque, saturate
from lmc_control.lmc_controller import goal_reached, stall_or_timeout
from lmc_msgs_py.rotations import quat_normalize

__all__ = ["CONTROLLER_TYPES", "DEFAULT_FORCE_GAINS", "ContactForceController", "apparent_inertia",
           "closed_loop_radius", "feedback_force", "force_gains", "k_ri_bound", "low_gravity_force",
           "own_push_reaction", "reaction_weight", "rigid_k_ri_bound"]

CONTROLLER_TYPES = ("impedance", "force", "low_gravity")
"""The values of a phase's ``controller:`` (``impedance``: the LMC, the default)."""

DEFAULT_FORCE_GAINS = {
    "direction": None,  # W direction, world; None = the phase's translation.desired_direction
    "force": 3.0,  # N, |F_d|: the tool presses along `direction` with this force
    "kp": 0.9,  # N/N; < 1: against a rigid contact the sampled force loop has the gain kp per sample
    "ki": 5.0,  # 1/s
    "integral_limit": 5.0,  # N, bound on |K_i ∫ e| (anti-windup)
    "damping": 10.0,  # N s/m along W
    "k_ri": 0.5,  # positive force feedback across W (low_gravity only); below the fixed-environment bound 1
    "damping_orthogonal": 10.0,  # N s/m across W (low_gravity only)
    "engage_force": 1.0,  # N: the phase's LMC runs until |F_m| exceeds it (first contact); 0 = from the start
    "loop_rate": 500.0,  # Hz, the rate the controller runs at (the stability bound depends on it)
    "apparent_mass": 3.0,  # kg, the arm's Cartesian mass at the TCP across W (Λ)
    "object_mass": None,  # kg, the free object the tool touches; None = a fixed environment
    "contact_stiffness": None,  # N/m of the tool-object contact; None = rigid
    "contact_damping": 0.0,  # N s/m of the contact
    "force_median": 1,  # samples: the law acts on the running median of the last this many F_m (1 = raw)
    # 0-1: the fraction of the reaction to the own push left out of the feedback (0 = eq. 2.6 as written) ...
    "reaction_excluded": 0.0,
    "reaction_angle": 180.0,  # deg: ... where the measured normal is within half this of -W, none beyond it
}
"""Gains of a ``controller: force`` or ``low_gravity`` phase (its ``force_gains:`` mapping overrides them)."""


# ------------------------------------------------------------------------------------------- the law
def own_push_reaction(force_measured_world, force_desired_world):
    """The part of the measured force that is the static reaction to the tool's own push: ``F_d`` along the
    measured contact normal.

    A frictionless surface of normal ``n`` answers a push ``F_d`` with ``-(F_d · n) n``; the measured
    normal is ``n = F_m / |F_m|``. The reaction is at most ``|F_m|`` and none where the push does not point
    into the surface (``F_d · n >= 0``).

    Parameters
    ----------
    force_measured_world : array, shape (3,)
        ``F_m``, the environment's force on the tool, world frame, N.
    force_desired_world : array, shape (3,)
        ``F_d``, the force the tool is to apply, world frame, N.

    Returns
    -------
    reaction : array, shape (3,)
        World frame, N; along ``F_m``, zero for ``F_m = 0``.
    """
    f = np.asarray(force_measured_world, float)
    size = float(np.linalg.norm(f))
    if size == 0.0:
        return np.zeros(3)
    n = f / size
    return min(max(-float(np.dot(force_desired_world, n)), 0.0), size) * n


def reaction_weight(force_measured_world, force_desired_world, reaction_angle_deg):
    """How much of the reaction to the own push :func:`feedback_force` leaves out, by the angle ``φ`` between
    the measured normal ``F_m / |F_m|`` and ``-F_d``: 1 for ``φ`` up to half of ``reaction_angle_deg``, then
    linearly to 0 at ``reaction_angle_deg`` (degrees; 180 = wherever the push points into the surface).

    Returns
    -------
    weight : float
        In [0, 1]; 0 for ``F_m = 0`` or ``F_d = 0``.
    """
    f = np.asarray(force_measured_world, float)
    d = -np.asarray(force_desired_world, float)
    nf, nd = float(np.linalg.norm(f)), float(np.linalg.norm(d))
    if nf == 0.0 or nd == 0.0:
        return 0.0
    phi = math.degrees(math.acos(float(np.clip(np.dot(f, d) / (nf * nd), -1.0, 1.0))))
    half = 0.5 * float(reaction_angle_deg)
    return float(np.clip((float(reaction_angle_deg) - phi) / half, 0.0, 1.0))


def feedback_force(force_measured_world, force_desired_world, reaction_excluded, reaction_angle_deg=180.0):
    """The force fed back across ``W``: ``F_m`` less the fraction ``reaction_excluded`` (0-1) of the reaction
    to the tool's own push (:func:`own_push_reaction`), weighted by the measured normal's angle to the push
    (:func:`reaction_weight`), world frame, N, shape (3,).

    With ``W`` at an angle ``θ`` to a surface's normal, the steady reaction to the push has the component
    ``|F_m| sin θ`` across ``W``; fed back with ``K_RI`` it drives the tool (and a free object it rests in)
    sideways at about ``F_d sin θ (1 + K_RI) / D_⊥``, on a floor too, where nothing is to be aligned. Left
    out, the feedback acts on what the object does to the tool beyond answering the push: an impact, the
    object pressing on the tool. On a surface far from normal to the push (the funnel's 45° side) that
    reaction is what slides the tool toward the hole; a ``reaction_angle_deg`` at most the side's angle
    keeps eq. 2.6 there.
    """
    f = np.asarray(force_measured_world, float)
    if reaction_excluded == 0.0:
        return f
    w = float(reaction_excluded) * reaction_weight(f, force_desired_world, reaction_angle_deg)
    return f - w * own_push_reaction(f, force_desired_world) if w > 0.0 else f


def low_gravity_force(force_measured_world, linear_velocity_world, selection, pi_term, k_ri, damping_w,
                      damping_orthogonal, force_feedback_world=None):
    """Eq. 2.6 in the sensor's convention, with damping (see the module doc).

    Parameters
    ----------
    force_measured_world : array, shape (3,)
        ``F_m``, the environment's force on the tool, world frame, N.
    linear_velocity_world : array, shape (3,)
        TCP velocity, world frame, m/s.
    selection : array, shape (3, 3)
        ``W``, projector onto the force-controlled directions.
    pi_term : array, shape (3,)
        ``W (K_p e + K_i ∫ e)``, N (:class:`lmc_control.force_control.PIForce`).
    k_ri : float
        Positive feedback gain across ``W``, dimensionless.
    damping_w, damping_orthogonal : float
        N s/m along and across ``W``.
    force_feedback_world : array, shape (3,), optional
        The force fed back across ``W`` (:func:`feedback_force`), N; None = ``F_m``.

    Returns
    -------
    force_world : array, shape (3,)
        Commanded force at the TCP, world frame, N.
    """
    W = np.asarray(selection, float)
    Q = np.eye(3) - W
    f = np.asarray(force_measured_world if force_feedback_world is None else force_feedback_world, float)
    v = np.asarray(linear_velocity_world, float)
    return np.asarray(pi_term, float) - damping_w * (W @ v) + Q @ (k_ri * f - damping_orthogonal * v)


def apparent_inertia(mass, k_ri):
    """The tool's apparent mass across ``W`` under positive feedback ``k_ri``: ``Λ / (1 + k_ri)`` (kg)."""
    return float(mass) / (1.0 + float(k_ri))


def median_force(samples):
    """The component-wise median of the last force samples, shape (n, 3) -> (3,), N.

    An impact on a rigid contact reads as one or two samples many times the contact force; a median over
    ``n`` samples passes fewer than ``n // 2 + 1`` such samples not at all, and a force that lasts follows
    with a delay of ``n // 2`` samples.
    """
    return np.median(np.asarray(samples, float).reshape(-1, 3), axis=0)


# ----------------------------------------------------------------------------------------- stability
def rigid_k_ri_bound(apparent_mass, object_mass=None):
    """Largest stable ``K_RI`` against a rigid contact: ``1 + Λ / m``, 1 for a fixed environment.

    Parameters
    ----------
    apparent_mass : float
        ``Λ``, the arm's Cartesian mass across ``W``, kg.
    object_mass : float or None
        ``m``, the free object's mass, kg; None = fixed.
    """
    if object_mass is None:
        return 1.0
    return 1.0 + float(apparent_mass) / float(object_mass)


def closed_loop_radius(k_ri, loop_rate, apparent_mass, contact_stiffness, object_mass=None, contact_damping=0.0,
                       damping=0.0):
    """Spectral radius of the sampled low-gravity loop on one axis across ``W`` (> 1: unstable).

    Model: tool of mass ``Λ`` at ``x``, contact spring-damper ``(k_c, c_c)`` to an object of mass ``m`` at
    ``x_o`` (or the fixed world, ``x_o = 0``), ``F_m = -k_c (x - x_o) - c_c (v - v_o)``; command ``u = K_RI F_m - D v``
    computed from the sample at the start of each period ``T = 1 / loop_rate`` and held (zero-order hold).

    Parameters
    ----------
    k_ri : float
    loop_rate : float
        Hz.
    apparent_mass : float
        kg.
    contact_stiffness : float
        N/m, > 0.
    object_mass : float or None
        kg; None = the fixed world.
    contact_damping, damping : float
        N s/m.

    Returns
    -------
    radius : float
        Largest eigenvalue modulus of the one-period state transition.
    """
    lam, k, c, d = float(apparent_mass), float(contact_stiffness), float(contact_damping), float(damping)
    T = 1.0 / float(loop_rate)
    if object_mass is None:  # state [x, v]
        A = np.array([[0.0, 1.0], [-k / lam, -c / lam]])
        B = np.array([[0.0], [1.0 / lam]])
        K = np.array([[-k_ri * k, -k_ri * c - d]])
    else:  # state [x - x_o, v, v_o]: where the pair is does not matter, and leaving it out keeps the free
        # drift of the pair a single eigenvalue 1 (a double one is numerically split by sqrt(eps |A|))
        m = float(object_mass)
        A = np.array([[0.0, 1.0, -1.0], [-k / lam, -c / lam, c / lam], [k / m, c / m, -c / m]])
        B = np.array([[0.0], [1.0 / lam], [0.0]])
        K = np.array([[-k_ri * k, -k_ri * c - d, k_ri * c]])
    n = A.shape[0]
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n], aug[:n, n:] = A * T, B * T
    E = expm(aug)
    Ad, Bd = E[:n, :n], E[:n, n:]
    closed = Ad + Bd @ K
    return float(np.abs(np.linalg.eigvals(closed)).max())


def k_ri_bound(loop_rate, apparent_mass, contact_stiffness=None, object_mass=None, contact_damping=0.0,
               damping=0.0, k_max=1000.0):
    """Largest ``K_RI`` for which the sampled loop of :func:`closed_loop_radius` is stable.

    ``contact_stiffness`` None = rigid contact: :func:`rigid_k_ri_bound`. Otherwise a bisection on the
    spectral radius (tolerance 1e-6 above 1: an undamped spring is marginally stable at ``K_RI = 0``).

    Returns
    -------
    bound : float
        ``k_max`` if the loop is stable up to it.
    """
    if contact_stiffness is None:
        return rigid_k_ri_bound(apparent_mass, object_mass)

    def stable(kr):
        return closed_loop_radius(kr, loop_rate, apparent_mass, contact_stiffness, object_mass, contact_damping,
                                  damping) <= 1.0 + 1e-6
    if not stable(0.0):
        return 0.0
    if stable(k_max):
        return float(k_max)
    lo, hi = 0.0, float(k_max)
    while hi - lo > 1e-4 * max(1.0, lo):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo


# ---------------------------------------------------------------------------------------------- gains
def force_gains(phase, loop_rate=None):
    """The gains of a ``controller: force | low_gravity`` phase, checked; ValueError naming the field.

    Parameters
    ----------
    phase : dict
        One entry of ``policy['phases']``; its ``force_gains`` mapping overrides :data:`DEFAULT_FORCE_GAINS`.
    loop_rate : float, optional
        Hz, the executor's rate; overrides ``force_gains.loop_rate``.

    Returns
    -------
    gains : dict
        The keys of :data:`DEFAULT_FORCE_GAINS`, plus ``W`` (3x3) and ``force_desired`` (shape (3,), N).

    Raises
    ------
    ValueError
        An unknown key, a bad value, no force-controlled direction, or (``low_gravity``) a ``k_ri`` at or
        beyond :func:`k_ri_bound` at the loop rate.
    """
    kind = phase.get("controller", "impedance")
    raw = phase.get("force_gains") or {}
    if not isinstance(raw, dict):
        raise ValueError(f"force_gains: expected a mapping, got {type(raw).__name__}")
    bad = sorted(set(raw) - set(DEFAULT_FORCE_GAINS))
    if bad:
        raise ValueError(f"force_gains.{bad[0]}: unknown gain; valid: {sorted(DEFAULT_FORCE_GAINS)}")
    g = {**DEFAULT_FORCE_GAINS, **{k: v for k, v in raw.items() if v is not None}}
    if loop_rate is not None:
        g["loop_rate"] = loop_rate
    for key, value in g.items():
        if key == "direction" or value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"force_gains.{key}: expected a finite number, got {value!r}")
        positive = key in ("loop_rate", "apparent_mass", "object_mass", "contact_stiffness")
        if value < 0 or (positive and value == 0):
            raise ValueError(f"force_gains.{key}: expected a number {'>' if positive else '>='} 0, got {value}")
    if g["force_median"] < 1 or g["force_median"] != int(g["force_median"]) or g["force_median"] % 2 == 0:
        raise ValueError(f"force_gains.force_median: expected an odd whole number of samples >= 1, got "
                         f"{g['force_median']!r}")
    g["force_median"] = int(g["force_median"])
    if not 0 < g["reaction_angle"] <= 180:
        raise ValueError(f"force_gains.reaction_angle: expected degrees in (0, 180], got "
                         f"{g['reaction_angle']!r}")
    if g["reaction_excluded"] > 1:
        raise ValueError(f"force_gains.reaction_excluded: expected a fraction from 0 to 1, got "
                         f"{g['reaction_excluded']!r}")
    direction = g["direction"]
    if direction is None:
        direction = (phase.get("translation") or {}).get("desired_direction")
    if direction is None:
        raise ValueError(f"controller {kind}: no force-controlled direction (W is empty); expected "
                         f"force_gains.direction or a translation.desired_direction")
    d = np.asarray(direction, dtype=float).reshape(-1)
    if d.shape != (3,) or not np.all(np.isfinite(d)) or np.linalg.norm(d) == 0.0:
        raise ValueError(f"force_gains.direction: expected 3 finite numbers, not all zero, got {direction!r}")
    d = d / np.linalg.norm(d)
    g["W"] = selection_matrix(d)
    g["force_desired"] = g["force"] * d
    if kind == "low_gravity":
        bound = k_ri_bound(g["loop_rate"], g["apparent_mass"], g["contact_stiffness"], g["object_mass"],
                           g["contact_damping"], g["damping_orthogonal"])
        if g["k_ri"] >= bound:
            env = ("a fixed environment" if g["object_mass"] is None else f"object_mass {g['object_mass']:g} kg")
            contact = ("rigid contact" if g["contact_stiffness"] is None
                       else f"contact_stiffness {g['contact_stiffness']:g} N/m")
            raise ValueError(f"force_gains.k_ri: {g['k_ri']:g} makes the loop unstable at {g['loop_rate']:g} Hz; "
                             f"expected k_ri < {bound:.4g} (apparent_mass {g['apparent_mass']:g} kg, {env}, "
                             f"{contact})")
    return g


# ---------------------------------------------------------------------------------------------- state
class ContactForceController:
    """One ``controller: force`` or ``low_gravity`` phase: the phase's approach until first contact, then the
    law of the module doc, holding the orientation of the moment it took over.

    Parameters
    ----------
    policy_phase : dict
        ``policy['phases'][i]`` (an ``lmc`` phase with ``controller:`` and optional ``force_gains:``).
    approach : controller, optional
        What runs until ``|F_m| > engage_force`` (the runner passes the phase's LMC); None or
        ``engage_force == 0``: the force law from the start.
    loop_rate : float, optional
        Hz, overrides ``force_gains.loop_rate``.
    **overrides
        Execution settings (:func:`lmc_control.execution.execution_params`): ``force_limit``, ``timeout``,
        the stall and goal tests.

    Attributes
    ----------
    done, reason, phase_time, params, phase
        As :class:`~lmc_control.lmc_controller.LMCController`.
    engaged_at : float or None
        Time the force law took over, s.
    saturated : bool
    """

    def __init__(self, policy_phase, approach=None, loop_rate=None, **overrides):
        self.phase = policy_phase
        self.kind = policy_phase.get("controller", "impedance")
        if self.kind not in ("force", "low_gravity"):
            raise ValueError(f"controller: expected force or low_gravity for ContactForceController, got "
                             f"{self.kind!r}")
        self.params = execution_params(policy_phase, **overrides)
        self.gains = force_gains(policy_phase, loop_rate)
        tr, ro = policy_phase["translation"], policy_phase["rotation"]
        self.K_f = check_gain(tr["stiffness"], "translation.stiffness")
        self.D_f = check_gain(tr["damping"], "translation.damping")
        self.K_o = check_gain(ro["stiffness"], "rotation.stiffness")
        self.D_o = check_gain(ro["damping"], "rotation.damping")
        self.D = self.D_f  # what a velocity-interface executor turns the wrench into a twist with (eq. 2.4)
        g = self.gains
        self.pi = PIForce(g["kp"], g["ki"], g["W"], g["integral_limit"])
        self.approach = approach if g["engage_force"] > 0 else None
        self.done, self.reason, self.saturated = False, None, False
        self.engaged_at = None
        self.phase_time = 0.0
        self.position_d = self.quat_d_xyzw = None
        self._forces = deque(maxlen=int(g["force_median"]))

    def reset(self, position, quat_xyzw, t):
        """Start the phase at the TCP pose (world, m, xyzw) at time ``t`` (s)."""
        self.t0 = self._t_last = float(t)
        self.phase_time = 0.0
        self.done, self.reason, self.saturated = False, None, False
        self.engaged_at = None
        self._stall_since = None
        self._start = np.array(position, dtype=float)
        self.pi.reset()
        self._forces.clear()
        if self.approach is not None:
            self.approach.reset(position, quat_xyzw, t)
        else:
            self._engage(position, quat_xyzw, t)

    def _engage(self, position, quat_xyzw, t):
        self.engaged_at = float(t)
        self.position_d = np.array(position, dtype=float)
        self.quat_d_xyzw = quat_normalize(quat_xyzw)
        self.pi.reset()

    def _check_done(self, t, position, linear_velocity, force):
        p = self.params
        W = self.gains["W"]
        progress = float(np.linalg.norm(W @ (np.asarray(position) - self._start)))
        if goal_reached(position, progress, p, self.gains["force_desired"] / max(self.gains["force"], 1e-12)):
            return "goal"
        stalled = (float(np.linalg.norm(force)) >= p["contact_force"]
                   and float(np.linalg.norm(linear_velocity)) < p["stall_speed"])
        reason, self._stall_since = stall_or_timeout(t, stalled, self._stall_since, self.phase_time, p)
        return reason

    def update(self, t, position, quat_xyzw, linear_velocity, angular_velocity, force, torque, **_ff):
        """One control step; arguments as :meth:`LMCController.update` (world frame, SI units).

        Returns
        -------
        wrench : array, shape (6,)
            Commanded force and torque at the TCP, world frame, saturated to ``force_limit`` /
            ``torque_limit``.
        """
        t = float(t)
        dt = min(max(t - self._t_last, 0.0), self.params["max_dt"])
        self._t_last = t
        self.phase_time = t - self.t0
        force = np.asarray(force, float)
        # the history runs through the approach too, so the sample that makes first contact is filtered
        # against the free-space samples before it; before the first sample, the history is that sample
        while len(self._forces) < self._forces.maxlen - 1:
            self._forces.append(force)
        self._forces.append(force)
        if self.engaged_at is None:
            if float(np.linalg.norm(force)) <= self.gains["engage_force"]:
                w = self.approach.update(t, position, quat_xyzw, linear_velocity, angular_velocity, force, torque)
                if self.approach.done and not self.done:  # it ended before any contact: so does the phase
                    self.done, self.reason = True, self.approach.reason
                return w
            self._engage(position, quat_xyzw, t)
        g = self.gains
        f_law = median_force(self._forces)
        # out of contact the integral cannot reduce the error, only store a push for the next impact: it is
        # held like a saturated one (it may shrink, not grow)
        touching = float(np.linalg.norm(force)) >= max(g["engage_force"], 1e-9)
        pi_term = self.pi.update(force_error(g["force_desired"], f_law), dt, self.saturated or not touching)
        if self.kind == "low_gravity":
            f = low_gravity_force(f_law, linear_velocity, g["W"], pi_term, g["k_ri"], g["damping"],
                                  g["damping_orthogonal"],
                                  feedback_force(f_law, g["force_desired"], g["reaction_excluded"],
                                                 g["reaction_angle"]))
        else:
            Q = np.eye(3) - g["W"]
            x, v = np.asarray(position, float), np.asarray(linear_velocity, float)
            f = pi_term - g["damping"] * (g["W"] @ v) + Q @ (self.K_f @ (self.position_d - x) - self.D_f @ v)
        tq = impedance_torque(quat_xyzw, angular_velocity, self.quat_d_xyzw, self.K_o, self.D_o)
        f, sf = saturate(f, self.params["force_limit"])
        tq, st = saturate(tq, self.params["torque_limit"])
        self.saturated = sf or st
        if not self.done:
            reason = self._check_done(t, position, linear_velocity, force)
            if reason is not None:
                self.done, self.reason = True, reason
        return np.concatenate([f, tq])
