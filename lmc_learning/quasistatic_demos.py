"""Valley-slide demonstrations from a quasi-static point tool with Coulomb friction, written from the physics.

A second source of demonstrations with known phases, independent of the simulator and of
:mod:`lmc_learning.synthetic_phases` (it shares no code with either; only the :class:`~lmc_msgs_py.demo.Demo`
container). Use it to check that the segmentation is not tuned to one data source.

World and contact model
-----------------------
A V-groove along world +y: two planes through the line ``x = 0, z = 0``, each inclined by ``θ`` (``plate_deg``)
from the horizontal. Their unit normals, pointing into free space, are::

    n_L = ( sin θ, 0, cos θ)   (left plate, x < 0)        n_R = (-sin θ, 0, cos θ)   (right plate, x > 0)

and free space is ``n_L · p >= 0 and n_R · p >= 0``. The tool is a point held by a gravity-compensated arm
with translational admittance ``g`` (m s⁻¹ N⁻¹), quasi-static (no inertia; thesis eq. 3.1). With the
teacher's force ``f`` (N) and the set ``C`` of active contacts (planes touched and pushed into):

* free space (``C`` empty): ``v = g f`` and the contact force is zero;
* contact: the normal forces ``λ = -(N_Cᵀ N_C)⁻¹ N_Cᵀ f >= 0`` (``N_C`` the active normals as columns) cancel
  the normal part of ``f``; the tangential part ``f_T = P_T f`` (``P_T`` the projector onto the directions the
  constraints leave free: the plate's plane, or the groove's line ``e_y`` with both plates) slides the tool
  only when it beats Coulomb friction::

      |f_T| >  μ Σλ :  v = g (1 - μ Σλ / |f_T|) f_T,   f_fric = -μ Σλ f_T / |f_T|     (sliding)
      |f_T| <= μ Σλ :  v = 0,                           f_fric = -f_T                  (sticking)

  The contact force on the tool is ``f_c = N_C λ + f_fric``, so in every state ``v = g (f + f_c)``: one
  linear force-to-motion law, whatever the contact, in terms of the force an F/T sensor between arm and
  tool measures. The active set is the smallest subset of the touched planes with ``λ >= 0`` whose motion
  does not enter the other touched plane.

Steps are exact in the contact events: a step that would cross a plane stops on it and the rest of the
step is taken with the new contact (at most 3 pieces per step).

Teacher
-------
Intention (``intent_world``, unit) and true phase (``phase``):

0. ``free_descent``: push straight down, ``d = -e_z``, from a start above one plate;
1. ``plate_contact``: from the first contact (the tool lands on one plate and slides down it, if
   ``tan θ > μ``) until the teacher decides to move on, ``reaction_s`` after the tool reached the bottom
   line (it stands still there meanwhile, stuck in the V);
2. ``bottom_slide``: push along the groove while pressing into it, ``d = cos β e_y - sin β e_z``
   (``β`` = ``press_deg``), until the tool has travelled ``travel_m`` along the bottom; then it lets go.

The hand's push ``h(t)`` follows the intended push ``F d`` (``F`` = ``force_n``; 0 before the push starts,
after the idle lead ``idle_s``, and once the teacher lets go) with a first-order lag ``ramp_s``. The force
on the tool is the push with the teacher's fluctuations::

    f = |h| (1 + σ_m ξ_3) · unit(ĥ + σ_d (ξ_1 b_1 + ξ_2 b_2))

(``ĥ = h / |h|``, ``b_1, b_2`` perpendicular to it, ``σ_d`` in rad), with ``ξ_i`` independent
Ornstein-Uhlenbeck processes of unit variance and correlation time ``noise_tau_s`` (discretised exactly, so
the same process at every rate).

Sensors (white, per sample): force ``f_c + N(0, σ_f²)`` (N), torque ``N(0, (σ_f · 0.01 m)²)``, position
``p + N(0, σ_p²)`` (m); orientation constant (tool pointing down).

Functions
---------
* :func:`groove_normals` -- the two plate normals;
* :func:`contact_step` -- velocity and contact force for a teacher force, given the touched planes;
* :func:`quasistatic_valley_demo` -- one demonstration;
* :func:`quasistatic_valley_pair` -- one from each plate;
* :func:`valley_grid` -- the grid of teacher force, speed, friction, rate and noise.
"""
from __future__ import annotations

import itertools

import numpy as np
from scipy.signal import lfilter

from lmc_msgs_py.demo import Demo

__all__ = ["QS_PHASES", "GRID", "groove_normals", "contact_step", "quasistatic_valley_demo",
           "quasistatic_valley_pair", "valley_grid"]

QS_PHASES = ("free_descent", "plate_contact", "bottom_slide")

#: the grid of :func:`valley_grid` (full product), values per axis
GRID = {
    "force_n": (5.0, 10.0, 20.0),     # N, teacher push F
    "speed_mps": (0.03, 0.08),        # m/s, free-space speed g F (sets the admittance g)
    "mu": (0.1, 0.4),                 # Coulomb friction coefficient
    "rate_hz": (100.0, 500.0, 1000.0),  # sample rate of pose and wrench
    "noise": (1.0, 3.0),              # scale of the F/T and position noise
}

# a point this close to a plane (m) is on it; steps along a plane round off far less than this
_ON_PLANE = 1e-9
# tool pointing down: 180 deg about world x, (x, y, z, w)
_TOOL_DOWN = np.array([1.0, 0.0, 0.0, 0.0])


def groove_normals(plate_deg=45.0):
    """Unit normals of the left and right plate, pointing into free space.

    Parameters
    ----------
    plate_deg : float
        Inclination ``θ`` of each plate from the horizontal, deg (0 < θ < 90).

    Returns
    -------
    normals : array, shape (2, 3)
        Row 0: left plate (x < 0), ``(sin θ, 0, cos θ)``; row 1: right plate (x > 0), ``(-sin θ, 0, cos θ)``.
    """
    th = np.deg2rad(float(plate_deg))
    return np.array([[np.sin(th), 0.0, np.cos(th)], [-np.sin(th), 0.0, np.cos(th)]])


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _active_solution(f, normals, active, mu, admittance):
    """Velocity and contact force (3-tuples) with the planes ``active`` holding; None if a normal force < 0.

    Plain floats: the demo generator calls this once or twice per sample, and numpy's per-call overhead on
    3-vectors would dominate its run time.
    """
    if not active:
        return tuple(admittance * c for c in f), (0.0, 0.0, 0.0)
    if len(active) == 1:
        n = normals[active[0]]
        lam = (-_dot(n, f),)
        f_normal = tuple(lam[0] * c for c in n)
    else:  # two planes: the 2x2 normal equations (N^T N) lam = -N^T f
        n1, n2 = normals[active[0]], normals[active[1]]
        g11, g12, g22 = _dot(n1, n1), _dot(n1, n2), _dot(n2, n2)
        r1, r2 = -_dot(n1, f), -_dot(n2, f)
        det = g11 * g22 - g12 * g12
        lam = ((g22 * r1 - g12 * r2) / det, (g11 * r2 - g12 * r1) / det)
        f_normal = tuple(lam[0] * a + lam[1] * b for a, b in zip(n1, n2))
    if min(lam) < 0.0:
        return None
    f_tan = tuple(a + b for a, b in zip(f, f_normal))  # what the constraints leave free
    mag = _dot(f_tan, f_tan) ** 0.5
    limit = mu * sum(lam)
    scale = limit / mag if mag > limit else 1.0       # sliding: friction mu*sum(lam); sticking: all of f_tan
    f_c = tuple(a - scale * b for a, b in zip(f_normal, f_tan))
    return tuple(admittance * (a + b) for a, b in zip(f, f_c)), f_c


def _contact(f, touching, normals, mu, admittance):
    """:func:`contact_step` on tuples: ``(v, f_c, active)``."""
    # smallest active set first: a plane the teacher pulls away from carries no load
    for size in range(len(touching) + 1):
        for active in itertools.combinations(touching, size):
            sol = _active_solution(f, normals, active, mu, admittance)
            if sol is None:
                continue
            v, f_c = sol
            if all(_dot(normals[j], v) >= -1e-12 for j in touching if j not in active):
                return v, f_c, active
    # degenerate (a push exactly into the groove's corner with both normals at 0): stand still
    return (0.0, 0.0, 0.0), tuple(-c for c in f), tuple(touching)


def contact_step(f, touching, normals, mu, admittance):
    """Quasi-static velocity and contact force of a point tool for one teacher force (thesis eq. 3.1).

    Parameters
    ----------
    f : array, shape (3,)
        Teacher's force on the tool, N, world frame.
    touching : sequence of int
        Indices of the planes the tool lies on (``n · p = 0``), at most 2.
    normals : array, shape (P, 3)
        Unit plane normals pointing into free space.
    mu : float
        Coulomb friction coefficient (static = kinetic).
    admittance : float
        ``g``, m/(s N).

    Returns
    -------
    v : array, shape (3,)
        m/s; ``v = g (f + f_c)``.
    f_c : array, shape (3,)
        Force of the environment on the tool (normal + friction), N.
    active : tuple of int
        The planes that carry load.
    """
    nt = [tuple(float(c) for c in n) for n in np.asarray(normals, float)]
    touching = tuple(int(i) for i in touching)
    if len(touching) > 2:
        raise ValueError(f"at most 2 touched planes are supported, got {len(touching)}")
    v, f_c, active = _contact(tuple(float(c) for c in f), touching, nt, float(mu), float(admittance))
    return np.array(v), np.array(f_c), tuple(active)


def _perp(d):
    """Two unit vectors perpendicular to unit ``d`` and to each other (tuples)."""
    h = (1.0, 0.0, 0.0) if abs(d[0]) < 0.9 else (0.0, 1.0, 0.0)
    b1 = (d[1] * h[2] - d[2] * h[1], d[2] * h[0] - d[0] * h[2], d[0] * h[1] - d[1] * h[0])
    m = _dot(b1, b1) ** 0.5
    b1 = (b1[0] / m, b1[1] / m, b1[2] / m)
    return b1, (d[1] * b1[2] - d[2] * b1[1], d[2] * b1[0] - d[0] * b1[2], d[0] * b1[1] - d[1] * b1[0])


def _advance(p, f, normals, mu, admittance, dt):
    """Move the tool for ``dt`` s under force ``f``, stopping on every plane it reaches (<= 3 pieces).

    Returns the new position (on a plane exactly when it lies on one) and the contact force of the first
    piece (what the sensor sees at the start of the step).
    """
    f_c0 = None
    left = dt
    for _ in range(3):
        dist = [_dot(n, p) for n in normals]
        touching = tuple(i for i, d in enumerate(dist) if d <= _ON_PLANE)
        v, f_c, _ = _contact(f, touching, normals, mu, admittance)
        if f_c0 is None:
            f_c0 = f_c
        # first plane (not touched yet) the straight step would cross
        hit, frac = None, 1.0
        for i, n in enumerate(normals):
            rate = _dot(n, v)
            if i in touching or rate >= 0.0:
                continue
            s = -dist[i] / (rate * left)
            if s < frac:
                hit, frac = i, max(0.0, s)
        p = tuple(a + frac * left * b for a, b in zip(p, v))
        for i in touching + (() if hit is None else (hit,)):  # exactly on the planes that hold / were reached
            d = _dot(normals[i], p)
            if d < 0.0 or i == hit:
                p = tuple(a - d * b for a, b in zip(p, normals[i]))
        if hit is None:
            break
        left *= 1.0 - frac
        if left <= 0.0:
            break
    return p, f_c0


def quasistatic_valley_demo(side="left", seed=0, rate_hz=500.0, force_n=10.0, speed_mps=0.05, mu=0.25,
                            plate_deg=45.0, press_deg=(20.0, 30.0), force_noise_n=0.2, pose_noise_m=3e-5,
                            noise=1.0, teacher_force_noise=0.1, teacher_direction_noise_rad=0.08,
                            noise_tau_s=0.2, ramp_s=0.04, reaction_s=(0.05, 0.15), idle_s=(0.2, 0.4),
                            start_offset_m=(0.025, 0.04), start_height_m=(0.02, 0.035),
                            travel_m=(0.05, 0.07), max_duration_s=30.0):
    """One valley-slide demonstration of the quasi-static point tool, with its true phase and intention.

    Parameters
    ----------
    side : {'left', 'right'}
        The plate the tool lands on: the start is above x < 0 (left) or x > 0 (right).
    seed : int
        Seeds everything random: start, press angle, delays, idle times, teacher and sensor noise.
    rate_hz : float
        Sample rate of pose and wrench (and the integration step), Hz.
    force_n : float
        Teacher's push ``F``, N.
    speed_mps : float
        Free-space speed under the nominal push, m/s; sets the admittance ``g = speed_mps / force_n``.
    mu : float
        Coulomb friction coefficient of both plates (the tool slides down a plate only if ``tan θ > μ``).
    plate_deg : float
        Plate inclination ``θ`` from the horizontal, deg.
    press_deg : (float, float)
        Range of ``β``, the angle the bottom-slide push points below the groove line, deg.
    force_noise_n, pose_noise_m : float
        Std of the white F/T force noise (N) and position noise (m) per sample, before ``noise``.
    noise : float
        Scale of the sensor noise (force, torque and position).
    teacher_force_noise : float
        ``σ_m``: std of the relative push-magnitude fluctuation.
    teacher_direction_noise_rad : float
        ``σ_d``: std of the push direction's wander, rad.
    noise_tau_s : float
        Correlation time of the teacher's fluctuations, s.
    ramp_s : float
        Time constant of the hand's first-order lag behind the intended push, s.
    reaction_s : (float, float)
        Range of the delay between reaching the bottom and changing the intention, s.
    idle_s : (float, float)
        Range of the idle time before the push starts and after it ends, s (each drawn separately).
    start_offset_m, start_height_m : (float, float)
        Ranges of the start's distance from the groove's plane of symmetry (m) and height above the plate
        below it (m).
    travel_m : (float, float)
        Range of the distance slid along the bottom before the teacher lets go, m.
    max_duration_s : float
        Safety limit on the demo's length, s (a push that never reaches the bottom, e.g. ``μ >= tan θ``).

    Returns
    -------
    Demo
        ``t`` s, ``position_world`` m, ``force_world`` / ``torque_world`` the environment's wrench on the tool
        (N, N m, with sensor noise), ``intent_world`` the true intention ``d`` (unit), ``phase`` the true
        phase (0, 1, 2, see :data:`QS_PHASES`); ``meta``: ``t_switch`` (true phase-change times, s),
        ``t_bottom`` (s, the tool reached the bottom line), ``t_push`` / ``t_release`` (s, the teacher starts
        pushing / lets go; None if it never does), ``side``, ``params`` (the arguments),
        ``rate_hz``, ``phase_names``.

    Raises
    ------
    ValueError
        ``side`` is neither 'left' nor 'right', or a rate, force or speed is not positive.
    """
    if side not in ("left", "right"):
        raise ValueError(f"side must be 'left' or 'right', got {side!r}")
    for name, val in (("rate_hz", rate_hz), ("force_n", force_n), ("speed_mps", speed_mps)):
        if not val > 0:
            raise ValueError(f"{name} must be positive, got {val!r}")
    params = {k: v for k, v in locals().items() if k not in ("name", "val")}
    rng = np.random.default_rng(seed)
    normals = groove_normals(plate_deg)
    th = np.deg2rad(plate_deg)
    sgn = -1.0 if side == "left" else 1.0
    g = speed_mps / force_n
    dt = 1.0 / float(rate_hz)

    off = rng.uniform(*start_offset_m)
    p = np.array([sgn * off, rng.uniform(-0.01, 0.01), off * np.tan(th) + rng.uniform(*start_height_m)])
    beta = np.deg2rad(rng.uniform(*press_deg))
    reaction = rng.uniform(*reaction_s)
    idle_lead, idle_tail = rng.uniform(*idle_s), rng.uniform(*idle_s)
    travel = rng.uniform(*travel_m)
    down = (0.0, 0.0, -1.0)
    slide = (0.0, float(np.cos(beta)), -float(np.sin(beta)))

    n_max = int(round(max_duration_s * rate_hz))
    # the teacher's three fluctuations for the longest demo, drawn at once (exact OU steps, stationary start)
    a_noise = np.exp(-dt / noise_tau_s)
    xi = lfilter([np.sqrt(1.0 - a_noise ** 2)], [1.0, -a_noise], rng.standard_normal((n_max, 3)), axis=0,
                 zi=rng.standard_normal((1, 3)) * a_noise)[0]
    a_ramp = np.exp(-dt / ramp_s)
    nt = [tuple(float(c) for c in n) for n in normals]
    p = tuple(float(c) for c in p)
    push = (0.0, 0.0, 0.0)  # the lag's output, N
    phase, intent = 0, down
    t_switch, t_bottom, t_release, y_bottom = [], None, None, None
    P, FC, I, PH = [], [], [], []
    sd, sm = float(teacher_direction_noise_rad), float(teacher_force_noise)
    for k in range(n_max):
        t = k * dt
        on = [_dot(n, p) <= _ON_PLANE for n in nt]
        if phase == 0 and any(on):
            phase = 1
            t_switch.append(t)
        if phase == 1 and t_bottom is None and all(on):
            t_bottom = t
        if phase == 1 and t_bottom is not None and t >= t_bottom + reaction:
            phase, intent = 2, slide
            t_switch.append(t)
            y_bottom = p[1]
        if phase == 2 and t_release is None and p[1] - y_bottom >= travel:
            t_release = t
        if t_release is not None and t >= t_release + idle_tail:
            break
        target = force_n if t >= idle_lead and t_release is None else 0.0
        push = tuple(a_ramp * c + (1.0 - a_ramp) * target * d for c, d in zip(push, intent))
        # the teacher's fluctuation acts on the push it is giving (none once the hand is off)
        mag = _dot(push, push) ** 0.5
        if mag > 0.0:
            u = tuple(c / mag for c in push)
            b1, b2 = _perp(u)
            x0, x1, x2 = xi[k]
            u = tuple(c + sd * (x0 * e1 + x1 * e2) for c, e1, e2 in zip(u, b1, b2))
            scale = mag * (1.0 + sm * x2) / _dot(u, u) ** 0.5
            f = tuple(scale * c for c in u)
        else:
            f = (0.0, 0.0, 0.0)
        p_next, f_c = _advance(p, f, nt, mu, g, dt)
        P.append(p)
        FC.append(f_c)
        I.append(intent)
        PH.append(phase)
        p = p_next
    n = len(P)
    sig_f, sig_p = force_noise_n * noise, pose_noise_m * noise
    pos = np.array(P) + sig_p * rng.standard_normal((n, 3))
    force = np.array(FC) + sig_f * rng.standard_normal((n, 3))
    torque = 0.01 * sig_f * rng.standard_normal((n, 3))
    return Demo(t=np.arange(n) * dt, position_world=pos, quat_xyzw=np.tile(_TOOL_DOWN, (n, 1)),
                force_world=force, torque_world=torque, intent_world=np.array(I), phase=np.array(PH, dtype=int),
                name=f"quasistatic_valley/{side}/seed{seed}",
                meta={"t_switch": t_switch, "t_bottom": t_bottom, "t_push": float(idle_lead),
                      "t_release": t_release, "side": side, "params": params,
                      "rate_hz": float(rate_hz), "phase_names": list(QS_PHASES)})


def quasistatic_valley_pair(seed=0, **params):
    """Two demos of one grid cell, from opposite plates: left (seed ``2 seed``), right (``2 seed + 1``).

    Parameters
    ----------
    seed : int
    **params
        Arguments of :func:`quasistatic_valley_demo`.

    Returns
    -------
    list of Demo
        ``[left, right]``.
    """
    return [quasistatic_valley_demo("left", seed=2 * seed, **params),
            quasistatic_valley_demo("right", seed=2 * seed + 1, **params)]


def valley_grid(grid=None):
    """The cells of a grid: every combination of the values per axis.

    Parameters
    ----------
    grid : dict of str to sequence, optional
        Axis name (an argument of :func:`quasistatic_valley_demo`) to values; default :data:`GRID`.

    Returns
    -------
    list of dict
        One dict of arguments per cell, in ``itertools.product`` order.
    """
    grid = GRID if grid is None else grid
    keys = list(grid)
    return [dict(zip(keys, vals)) for vals in itertools.product(*(grid[k] for k in keys))]
