"""Synthetic multi-phase demonstrations with known phases, for testing and benchmarking segmentation.

``valley_slide``: a V-shaped valley along the world y axis, two 45° plates meeting at x = 0, z = 0 (the free
space is ``z > |x|``). A teacher guides a gravity-compensated arm, modelled first order (quasi-static
admittance)::

    v = g (f_teacher + f_contact) + noise,      f_contact = k_c Σ_p max(0, -n_p · x) n_p

(``g`` in m/(s N), ``n_p`` the plate normals, a stiff penalty contact). Phases (the teacher's truth):

0. free descent — the teacher pushes straight down;
1. slide down the plate it lands on (left or right) — same push, the plate's normal force turns the motion
   along the plate;
2. slide along the valley bottom — once the tool sits in the bottom the teacher (after a short reaction
   delay) changes intention to +y while still pressing down; both plates push back.

A limit of the method, on purpose: phases 0 and 1 obey the same linear force-to-motion law, so their
dynamics (eq. 6.1) are identical; only the contact force tells them apart.

The measured force is the one the environment applies to the tool (contact only, as an F/T sensor between
the arm and the tool sees it when the teacher pushes the arm), plus sensor noise.
"""
from __future__ import annotations

import numpy as np

from lmc_msgs_py.demo import Demo

__all__ = ["VALLEY_PHASES", "valley_slide_demo", "valley_slide_demos"]

VALLEY_PHASES = ("free_descent", "plate_slide", "bottom_slide")
_SQ = 1.0 / np.sqrt(2.0)
# plate normals (pointing into free space): left plate (x < 0) and right plate (x > 0)
_NORMALS = np.array([[_SQ, 0.0, _SQ], [-_SQ, 0.0, _SQ]])


def valley_slide_demo(side="left", seed=0, rate_hz=500.0, duration=None, gain=0.005, contact_stiffness=2e4,
                      push_n=8.0, along_n=8.0, press_n=4.0, force_noise_n=0.2, teacher_noise_n=0.5,
                      velocity_noise=1e-3, position_noise=2e-5, reaction_delay_s=(0.05, 0.15),
                      bottom_travel_m=0.1):
    """One valley_slide demonstration at ``rate_hz``, with the true phase in ``Demo.phase``.

    Parameters
    ----------
    side : {'left', 'right'}
        The plate the tool lands on (start above x < 0 or x > 0).
    seed : int
        Seeds start pose, force magnitudes (±10 %), delays and all noise.
    rate_hz : float
        Sample and integration rate, Hz.
    duration : float or None
        Total length, s; None ends once the tool has travelled ``bottom_travel_m`` along the bottom. With a
        duration the bottom slide simply lasts until then.
    gain : float
        Admittance ``g``, m/(s N).
    contact_stiffness : float
        Penalty contact stiffness ``k_c``, N/m.
    push_n, along_n, press_n : float
        Teacher force: down push in phases 0-1; push along +y and down press in phase 2, N.
    force_noise_n, teacher_noise_n : float
        F/T sensor noise (white) and teacher force fluctuation (Ornstein-Uhlenbeck, 0.1 s), std, N.
    velocity_noise : float
        Std of white velocity noise, m/s.
    position_noise : float
        Std of position measurement noise, m.
    reaction_delay_s : (float, float)
        Range of the teacher's delay between reaching the bottom and changing intention, s.
    bottom_travel_m : float
        Length of the bottom slide when ``duration`` is None, m.

    Returns
    -------
    Demo
        ``force_world`` is the contact force on the tool (N), ``intent_world`` the unit direction of the
        teacher's force, ``meta["t_switch"]`` the true phase-change times (s).
    """
    if side not in ("left", "right"):
        raise ValueError(f"side must be 'left' or 'right', got {side!r}")
    rng = np.random.default_rng(seed)
    sgn = -1.0 if side == "left" else 1.0
    dt = 1.0 / rate_hz
    scale = lambda v: v * rng.uniform(0.9, 1.1)  # noqa: E731
    push, along, press = scale(push_n), scale(along_n), scale(press_n)
    x0 = sgn * rng.uniform(0.05, 0.07)
    p = np.array([x0, rng.uniform(-0.02, 0.02), abs(x0) + rng.uniform(0.04, 0.06)])
    delay = rng.uniform(*reaction_delay_s)
    tau = 0.1
    ou = np.zeros(3)
    ou_a = np.exp(-dt / tau)
    ou_b = teacher_noise_n * np.sqrt(1.0 - ou_a ** 2)
    max_steps = int(round((duration if duration is not None else 60.0) * rate_hz))

    P, F, I, PH = [], [], [], []
    phase = 0
    t_bottom = None
    t_switch = []
    y_start = None
    for step in range(max_steps):
        t = step * dt
        phi = _NORMALS @ p
        pen = np.maximum(0.0, -phi)
        f_c = contact_stiffness * (pen @ _NORMALS)
        in_contact = pen > 0.0
        if phase == 0 and in_contact.any():
            phase = 1
            t_switch.append(t)
        if phase == 1 and t_bottom is None and (in_contact.all() or abs(p[0]) < 5e-4):
            t_bottom = t
        if phase == 1 and t_bottom is not None and t >= t_bottom + delay:
            phase = 2
            t_switch.append(t)
            y_start = p[1]
        f_nom = np.array([0.0, 0.0, -push]) if phase < 2 else np.array([0.0, along, -press])
        ou = ou_a * ou + ou_b * rng.standard_normal(3)
        f_teacher = f_nom + ou
        P.append(p.copy())
        F.append(f_c + force_noise_n * rng.standard_normal(3))
        I.append(f_nom / np.linalg.norm(f_nom))
        PH.append(phase)
        if duration is None and phase == 2 and p[1] - y_start >= bottom_travel_m:
            break
        v = gain * (f_teacher + f_c) + velocity_noise * rng.standard_normal(3)
        p = p + v * dt
    n = len(P)
    t = np.arange(n) * dt
    pos = np.array(P) + position_noise * rng.standard_normal((n, 3))
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    torque = 0.01 * rng.standard_normal((n, 3))
    return Demo(t=t, position_world=pos, quat_xyzw=quat, force_world=np.array(F), torque_world=torque,
                intent_world=np.array(I), phase=np.array(PH, dtype=int),
                name=f"valley_slide/{side}/seed{seed}",
                meta={"t_switch": t_switch, "side": side, "phase_names": list(VALLEY_PHASES),
                      "rate_hz": rate_hz})


def valley_slide_demos(n=2, seed=0, **kwargs):
    """``n`` demos alternating left, right, left ...; demo i uses seed ``1000 * seed + i``."""
    return [valley_slide_demo(side=("left", "right")[i % 2], seed=1000 * seed + i, **kwargs)
            for i in range(n)]
