"""Synthetic demonstrations with a known intention, for testing and measuring the LMC learner.

The physics is quasi-static Coulomb sliding of a point tool (the TCP) on planes, sampled at 500 Hz:
the teacher pushes with force ``F_t = f d`` along a noisy version ``d`` of the intention; the robot is in
gravity compensation with an apparent damping ``D`` (N s/m), so at every instant

    F_t + F_m = D v,        F_m = sum_i lambda_i n_i - mu (sum_i lambda_i) v_hat   (sliding)

with ``F_m`` the force the environment applies to the tool (what the wrist F/T sensor measures, METHODS
eq. 3.1), ``n_i`` the normals of the active planes and ``lambda_i >= 0`` their normal forces. The teacher
adjusts ``f`` to keep a target speed (near-constant speed: the thesis' quasi-static assumption). When the
tangential push cannot overcome friction the tool sticks and the sample is stationary. Every impact adds a
short decaying force spike along the plane normal (what real sensors show in the first ~20 ms).

Noise: the teacher's direction follows an Ornstein-Uhlenbeck process around the intention (RMS angle
``teacher_noise_deg``, correlation time 0.25 s: a human wobbles slowly, not white); the sensors add white
noise to position (m), orientation (rad), force (N) and torque (N m). ``teleop`` in [0, 1] adds what
teleoperated demonstrations show: a 2.5 Hz oscillation of the commanded direction (amplitude ``8 teleop``
degrees), stop-and-go speed and up to 5x the position noise and 4x the force noise.

Every case returns ``list[Demo]`` with ``intent_world`` filled with the nominal intention (zeros where the
teacher had no translational intention) and ``meta["truth"]`` holding the whole answer::

    {"translation": {"direction": [x, y, z] or None, "compliant_axes": [[...], ...], "three_dof": bool},
     "rotation":    {... same ...},
     "pitch": m/rad or None}

Cases: :func:`valley`, :func:`funnel`, :func:`free_space`, :func:`table_edge`, :func:`twist`.
"""
from __future__ import annotations

import itertools

import numpy as np
from scipy.spatial.transform import Rotation

from lmc_msgs_py.demo import Demo

RATE_HZ = 500.0
DT = 1.0 / RATE_HZ
Q_TOOL_DOWN = np.array([1.0, 0.0, 0.0, 0.0])  # xyzw: tool z axis pointing down (180 deg about x)


# --------------------------------------------------------------------------------------------- noise
def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _perp_basis(d):
    """Two unit vectors orthogonal to unit ``d`` (shape (3,)) and to each other."""
    e = np.eye(3)[np.argmin(np.abs(d))]
    a = _unit(np.cross(d, e))
    return a, np.cross(d, a)


def direction_noise(rng, n, sigma_deg, tau_s=0.25, teleop=0.0, dt=DT):
    """Angular perturbations of a commanded direction, rad, shape (n, 2).

    An Ornstein-Uhlenbeck process per component with RMS total angle ``sigma_deg`` and correlation time
    ``tau_s``, plus (teleoperation) a 2.5 Hz oscillation of amplitude ``8 * teleop`` degrees.
    """
    sig = np.deg2rad(sigma_deg) / np.sqrt(2.0)
    a = np.exp(-dt / tau_s)
    b = np.sqrt(1.0 - a * a) * sig
    out = np.empty((n, 2))
    x = rng.normal(0.0, sig, 2)
    xi = rng.normal(0.0, 1.0, (n, 2))
    for k in range(n):
        x = a * x + b * xi[k]
        out[k] = x
    if teleop > 0:
        t = np.arange(n) * dt
        ph = rng.uniform(0, 2 * np.pi, 2)
        out += np.deg2rad(8.0 * teleop) * np.sin(2 * np.pi * 2.5 * t[:, None] + ph[None, :])
    return out


def perturb(d, angles):
    """Tilt unit direction ``d`` (3,) by small angles (n, 2) rad about two perpendicular axes -> (n, 3)."""
    e1, e2 = _perp_basis(d)
    v = d[None, :] + np.tan(angles[:, :1]) * e1[None, :] + np.tan(angles[:, 1:2]) * e2[None, :]
    return _unit(v)


def speed_profile(rng, n, teleop=0.0, dt=DT):
    """Speed factor (n,) around 1: a slow human variation, plus stop-and-go for teleoperation."""
    t = np.arange(n) * dt
    f = 1.0 + 0.1 * np.sin(2 * np.pi * 0.3 * t + rng.uniform(0, 2 * np.pi))
    if teleop > 0:
        f = f + 0.6 * teleop * np.sin(2 * np.pi * 0.8 * t + rng.uniform(0, 2 * np.pi))
    return np.clip(f, 0.25, None)


class _Sensors:
    def __init__(self, rng, teleop):
        self.rng = rng
        self.pos = 5e-5 * (1 + 4 * teleop)
        self.ori = 3e-4 * (1 + 2 * teleop)
        self.force = 0.2 * (1 + 3 * teleop)
        self.torque = 0.01 * (1 + 3 * teleop)

    def apply(self, x, q, f, tq):
        r = self.rng
        n = len(x)
        xq = Rotation.from_rotvec(r.normal(0, self.ori, (n, 3))) * Rotation.from_quat(q)
        return (x + r.normal(0, self.pos, (n, 3)), xq.as_quat(), f + r.normal(0, self.force, (n, 3)),
                tq + r.normal(0, self.torque, (n, 3)))


# --------------------------------------------------------------------------------- sliding on planes
def _contact_solve(planes, near, d):
    """Active set, normal forces per unit push, and tangent push for a push along unit ``d`` (3,).

    Returns (active tuple, lambdas (k,), tangent (3,)) or None when no valid active set (wedged).
    """
    cands = [()] + [(i,) for i in near] + list(itertools.combinations(near, 2))
    for act in cands:
        if act:
            N = np.array([planes[i][0] for i in act])
            G = N @ N.T
            try:
                mult = np.linalg.solve(G, N @ d)
            except np.linalg.LinAlgError:
                continue
            lam = -mult
            if np.any(lam < -1e-12):
                continue
            t = d - N.T @ mult
        else:
            lam = np.zeros(0)
            t = d
        if all(t @ planes[i][0] >= -1e-9 for i in near if i not in act):
            return act, lam, t
    return None


def simulate_sliding(planes, start, intent, rng, *, mu=0.2, speed=0.03, damping=200.0, f_max=60.0,
                     f_hold=10.0, pre_s=0.2, hold_s=0.3, travel_m=None, max_s=20.0,
                     teacher_noise_deg=3.0, teleop=0.0, spike_n=10.0, stop_radius=None, name="sliding"):
    """Quasi-static Coulomb sliding of a point tool on half-spaces ``n . x >= c``.

    Parameters
    ----------
    planes : list of (array shape (3,), float)
        Unit normals (pointing into free space) and offsets, world frame, m.
    start : array, shape (3,)
        Start position of the TCP, world frame, m; must satisfy every half-space.
    intent : array, shape (3,)
        The teacher's intended push direction (normalised here), world frame.
    mu : float
        Coulomb friction coefficient of every plane.
    speed : float
        Target speed, m/s.
    damping : float
        Apparent translational damping of the gravity-compensated robot, N s/m.
    pre_s, hold_s : float
        Still time before the push starts; time stuck before the teacher stops, s.
    travel_m : float or None
        Stop after this path length (free-space cases).
    stop_radius : float or None
        Stop once the TCP is this close (m) to the world z axis (the funnel's hole).

    Returns
    -------
    Demo
        500 Hz, constant orientation (tool down), zero torque plus noise, ``intent_world`` nominal.
    """
    intent = _unit(intent)
    max_n = int(max_s * RATE_HZ)
    ang = direction_noise(rng, max_n, teacher_noise_deg, teleop=teleop)
    dirs = perturb(intent, ang)
    sp = speed * speed_profile(rng, max_n, teleop)
    x = np.array(start, dtype=float)
    for nrm, c in planes:
        if nrm @ x < c - 1e-9:
            raise ValueError(f"start {x} violates plane {nrm}, {c}")
    X, F = np.zeros((max_n, 3)), np.zeros((max_n, 3))
    prev_act, impacts, stuck_t, path = set(), [], 0.0, 0.0
    last_active = {}
    n_pre = int(pre_s * RATE_HZ)
    k = 0
    for k in range(max_n):
        X[k] = x
        if k < n_pre:
            continue
        d = dirs[k]
        near = [i for i, (nrm, c) in enumerate(planes) if nrm @ x - c < 1e-7]
        sol = _contact_solve(planes, near, d)
        v = np.zeros(3)
        if sol is None:
            F[k] = -f_hold * d
            act = tuple(near)
        else:
            act, lam, t = sol
            if not act:
                v = sp[k] * d
            else:
                tn = np.linalg.norm(t)
                denom = tn - mu * lam.sum()
                if tn < 1e-9 or denom <= 0.02:
                    F[k] = -f_hold * d
                else:
                    f = min(damping * sp[k] / denom, f_max)
                    th = t / tn
                    v = (f * denom / damping) * th
                    N = np.array([planes[i][0] for i in act])
                    F[k] = f * (N.T @ lam - mu * lam.sum() * th)
        for i in act:
            if i not in prev_act and k - last_active.get(i, -10**9) > 0.05 * RATE_HZ:
                impacts.append((k, planes[i][0]))
            last_active[i] = k
        prev_act = set(act)
        if stop_radius is not None and np.hypot(x[0], x[1]) < stop_radius:
            travel_m = path  # the teacher sees the goal reached and stops
        sv = np.linalg.norm(v)
        if sv == 0.0:
            stuck_t += DT
            if stuck_t >= hold_s:
                break
        else:
            stuck_t = 0.0
        x = x + v * DT
        path += sv * DT
        for _ in range(5):
            for nrm, c in planes:
                gap = nrm @ x - c
                if gap < 0:
                    x = x - gap * nrm
        if travel_m is not None and path >= travel_m:
            # the teacher stops: a short still tail
            n_end = min(max_n, k + 1 + int(hold_s * RATE_HZ))
            X[k + 1:n_end] = x
            k = n_end - 1
            break
    n = k + 1
    X, F = X[:n], F[:n]
    tt = np.arange(n) * DT
    for k0, nrm in impacts:
        amp = spike_n * rng.uniform(0.5, 1.5)
        dtk = tt[k0:] - tt[k0]
        F[k0:] += amp * np.exp(-dtk / 0.004)[:, None] * nrm[None, :]
    sens = _Sensors(rng, teleop)
    q = np.tile(Q_TOOL_DOWN, (n, 1))
    Xm, Qm, Fm, Tm = sens.apply(X, q, F, np.zeros((n, 3)))
    return Demo(t=tt, position_world=Xm, quat_xyzw=Qm, force_world=Fm, torque_world=Tm,
                intent_world=np.tile(intent, (n, 1)), phase=np.zeros(n, dtype=int), name=name,
                meta={"synthetic": True, "impacts_s": [float(tt[k0]) for k0, _ in impacts]})


def _truth(t_dir=None, t_axes=(), t_3dof=False, r_dir=None, r_axes=(), r_3dof=False, pitch=None):
    def blk(d, axes, three):
        return {"direction": None if d is None else [float(v) for v in _unit(d)],
                "compliant_axes": [[float(v) for v in a] for a in axes], "three_dof": bool(three)}
    return {"translation": blk(t_dir, t_axes, t_3dof), "rotation": blk(r_dir, r_axes, r_3dof), "pitch": pitch}


# ------------------------------------------------------------------------------------------- cases
def valley(seed=0, n_demos=2, teacher_noise_deg=3.0, teleop=0.0, mu=0.2, angle_deg=45.0, speed=0.03,
           intent=(0.0, 0.0, -1.0), hold_s=0.3):
    """A V-shaped valley, bottom along the world y axis, plates at +-``angle_deg`` (normals in x-z).

    Demonstration j starts above plate ``j % 2`` (x < 0, then x > 0), descends through free space along
    the intention, touches the plate, slides down it to the bottom and stays there ``hold_s``.
    Truth: translation direction = ``intent``, one compliant axis (world x, across the valley);
    rotation: no motion.
    """
    rng = np.random.default_rng(seed)
    a = np.deg2rad(angle_deg)
    planes = [(np.array([np.sin(a), 0.0, np.cos(a)]), 0.0), (np.array([-np.sin(a), 0.0, np.cos(a)]), 0.0)]
    demos = []
    for j in range(n_demos):
        side = -1.0 if j % 2 == 0 else 1.0
        r0 = rng.uniform(0.04, 0.06)
        h = rng.uniform(0.02, 0.04)
        start = np.array([side * r0, rng.uniform(-0.05, 0.05), r0 * np.tan(a) + h])
        d = simulate_sliding(planes, start, intent, rng, mu=mu, speed=speed, teacher_noise_deg=teacher_noise_deg,
                             teleop=teleop, hold_s=hold_s, name=f"valley-{j}")
        d.meta["truth"] = _truth(t_dir=intent, t_axes=[[1.0, 0.0, 0.0]])
        demos.append(d)
    return demos


def funnel(seed=0, n_demos=4, teacher_noise_deg=3.0, teleop=0.0, mu=0.2, angle_deg=45.0, speed=0.03,
           intent=(0.0, 0.0, -1.0), hold_s=0.3):
    """A four-sided funnel (inverted pyramid, apex at the origin, sides facing +-x and +-y).

    Demonstration j starts above side ``j % 4`` (+x, +y, -x, -y), descends, slides down that side toward
    the apex. Truth: direction ``intent``, two compliant axes (world x and y); rotation: no motion.
    """
    rng = np.random.default_rng(seed)
    a = np.deg2rad(angle_deg)
    phis = np.deg2rad([0.0, 90.0, 180.0, 270.0])
    planes = [(np.array([-np.cos(p) * np.sin(a), -np.sin(p) * np.sin(a), np.cos(a)]), 0.0) for p in phis]
    demos = []
    for j in range(n_demos):
        p = phis[j % 4]
        r0 = rng.uniform(0.04, 0.06)
        lat = rng.uniform(-0.005, 0.005)
        start = np.array([r0 * np.cos(p) - lat * np.sin(p), r0 * np.sin(p) + lat * np.cos(p),
                          r0 * np.tan(a) + rng.uniform(0.02, 0.04)])
        d = simulate_sliding(planes, start, intent, rng, mu=mu, speed=speed, teacher_noise_deg=teacher_noise_deg,
                             teleop=teleop, hold_s=hold_s, stop_radius=0.006, name=f"funnel-{j}")
        d.meta["truth"] = _truth(t_dir=intent, t_axes=[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
        demos.append(d)
    return demos


def free_space(seed=0, n_demos=3, teacher_noise_deg=3.0, teleop=0.0, speed=0.03, travel_m=0.1,
               intent=(0.3, -0.2, -1.0)):
    """Straight pushes through free space along ``intent`` from random starts (no contact at all).

    Truth: direction ``intent``, no compliant axes; rotation: no motion.
    """
    rng = np.random.default_rng(seed)
    demos = []
    for j in range(n_demos):
        start = rng.uniform(-0.05, 0.05, 3) + np.array([0.0, 0.0, 0.3])
        d = simulate_sliding([], start, intent, rng, speed=speed, teacher_noise_deg=teacher_noise_deg,
                             teleop=teleop, travel_m=travel_m, hold_s=0.2, name=f"free-{j}")
        d.meta["truth"] = _truth(t_dir=intent)
        demos.append(d)
    return demos


def _rigid_demo(rng, n, x, q, f, tq, teleop, intent_t, name, truth):
    sens = _Sensors(rng, teleop)
    Xm, Qm, Fm, Tm = sens.apply(x, q, f, tq)
    it = np.zeros((n, 3)) if intent_t is None else np.tile(_unit(intent_t), (n, 1))
    return Demo(t=np.arange(n) * DT, position_world=Xm, quat_xyzw=Qm, force_world=Fm, torque_world=Tm,
                intent_world=it, phase=np.zeros(n, dtype=int), name=name,
                meta={"synthetic": True, "truth": truth})


def table_edge(seed=0, n_demos=2, teacher_noise_deg=3.0, teleop=0.0, rot_speed=0.35, lever_m=0.12,
               damping=100.0, press_n=4.0, sweep_deg=35.0):
    """Rotating a peg about its tip resting on a table edge (thesis Fig. 4.6).

    The teacher only rotates (about world +y, noisy); the tip is held by the edge, so the TCP (the wrist,
    ``lever_m`` above the tip) translates on a circle: that translation is caused by the contact force,
    which drives the robot against its damping (``F_m = D v + press``), so the environment does positive
    translational work. Truth: translation 3-DoF compliant, no translational direction; rotation
    direction +y, no rotational compliant axis. ``intent_world`` is zero (no translational intention);
    the rotational intention is in ``meta["intent_rot_world"]``.
    """
    rng = np.random.default_rng(seed)
    demos = []
    axis = np.array([0.0, 1.0, 0.0])
    for j in range(n_demos):
        p0 = np.array([rng.uniform(-0.02, 0.02), rng.uniform(-0.05, 0.05), 0.0])
        th0 = np.deg2rad(rng.uniform(-8.0, 2.0))
        n_pre = int(0.2 * RATE_HZ)
        n_mov = int(np.deg2rad(sweep_deg) / rot_speed * RATE_HZ)
        n = n_pre + n_mov + int(0.2 * RATE_HZ)
        dirs = perturb(axis, direction_noise(rng, n, teacher_noise_deg, teleop=teleop))
        sp = rot_speed * speed_profile(rng, n, teleop)
        R = Rotation.from_rotvec(th0 * axis) * Rotation.from_quat(Q_TOOL_DOWN)
        X, Q, F, T = np.zeros((n, 3)), np.zeros((n, 4)), np.zeros((n, 3)), np.zeros((n, 3))
        for k in range(n):
            r = R.apply([0.0, 0.0, -lever_m])  # tool z points down: tip -> TCP is -z_tool
            w = sp[k] * dirs[k] if n_pre <= k < n_pre + n_mov else np.zeros(3)
            v = np.cross(w, r)
            f = damping * v + press_n * r / lever_m
            X[k], Q[k], F[k], T[k] = p0 + r, R.as_quat(), f, -np.cross(r, f)
            R = Rotation.from_rotvec(w * DT) * R
        demos.append(_rigid_demo(rng, n, X, Q, F, T, teleop, None, f"table-edge-{j}",
                                 _truth(t_3dof=True, t_axes=np.eye(3).tolist(), r_dir=axis)))
        demos[-1].meta["intent_rot_world"] = axis.tolist()
    return demos


def twist(seed=0, n_demos=2, teacher_noise_deg=3.0, teleop=0.0, speed=0.01, rot_speed=0.4, duration_s=2.5,
          axial_friction_n=6.0, friction_torque_nm=0.5, damping=200.0, rot_damping=2.0):
    """Hose-coupler-like bayonet: push along world -z while rotating about +z, in a bore.

    The bore holds the tool laterally and against tilting (its wall forces/torques balance the teacher's
    lateral push), axial friction and a friction torque resist the motion. Truth: translation direction
    -z, rotation direction +z, no compliant axes, pitch = ``speed / rot_speed`` (m/rad).
    ``intent_world`` is -z; the rotational intention is in ``meta["intent_rot_world"]``.
    """
    rng = np.random.default_rng(seed)
    ez = np.array([0.0, 0.0, 1.0])
    demos = []
    for j in range(n_demos):
        n_pre = int(0.2 * RATE_HZ)
        n_mov = int(duration_s * RATE_HZ)
        n = n_pre + n_mov + int(0.2 * RATE_HZ)
        dt_ = perturb(-ez, direction_noise(rng, n, teacher_noise_deg, teleop=teleop))
        dr_ = perturb(ez, direction_noise(rng, n, teacher_noise_deg, teleop=teleop))
        fac = speed_profile(rng, n, teleop)
        moving = (np.arange(n) >= n_pre) & (np.arange(n) < n_pre + n_mov)
        v = np.where(moving[:, None], -speed * fac[:, None] * ez, 0.0)
        w = np.where(moving[:, None], rot_speed * fac[:, None] * ez, 0.0)
        x0 = np.array([rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.02), 0.1])
        X = x0 + np.cumsum(v, axis=0) * DT - v * DT
        ang = np.cumsum(w[:, 2]) * DT - w[:, 2] * DT + rng.uniform(-0.5, 0.5)
        Q = (Rotation.from_rotvec(ang[:, None] * ez) * Rotation.from_quat(Q_TOOL_DOWN)).as_quat()
        # teacher push and torque along the noisy intentions, sized to balance axial friction + damping
        ft = (axial_friction_n + damping * speed * fac) / np.clip(-dt_[:, 2], 0.2, None)
        tt = (friction_torque_nm + rot_damping * rot_speed * fac) / np.clip(dr_[:, 2], 0.2, None)
        F_lat = ft[:, None] * (dt_ - dt_[:, 2:3] * ez)
        T_lat = tt[:, None] * (dr_ - dr_[:, 2:3] * ez)
        F = np.where(moving[:, None], -F_lat + axial_friction_n * ez, 0.0)
        T = np.where(moving[:, None], -T_lat - friction_torque_nm * ez, 0.0)
        demos.append(_rigid_demo(rng, n, X, Q, F, T, teleop, -ez, f"twist-{j}",
                                 _truth(t_dir=-ez, r_dir=ez, pitch=speed / rot_speed)))
        demos[-1].meta["intent_rot_world"] = ez.tolist()
    return demos


CASES = {"valley": valley, "funnel": funnel, "free_space": free_space, "table_edge": table_edge, "twist": twist}
