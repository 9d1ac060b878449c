"""Scripted kinesthetic teacher: pushes the handle of the gravity-compensated robot toward its intention.

Pure Python (no rclpy). The robot runs no wrench command; the teacher's hand wrench acts at the handle
(flange, wrist side of the F/T sensor, so the sensor does not see it) and is, at every call,

    F_hand = f(t) d(t) - D_hand v_handle,        T_hand = K_o e_R - D_o omega

* ``d(t)``: the phase's intention (unit, world) turned by slowly varying direction noise (an
  Ornstein-Uhlenbeck process, ``noise_deg`` standard deviation, ``noise_tau`` correlation time);
* ``f(t)``: about ``force`` N, varying (OU, ``force_var`` relative), eased off when the speed exceeds
  ``speed`` (that is how the speed is regulated near constant) and near the end of a scenario;
* ``D_hand``: the hand's viscous resistance, isotropic, N s/m. A hand that only pushed along ``d`` could
  not keep a constant speed on a 45 deg plate at 10 N (nothing would balance 0.57 f along the slope on a
  zero-stiffness robot); the isotropic resistance also is the gentle free-space correction that makes the
  steady motion follow ``d`` despite the arm's anisotropic inertia. In contact the push f d stays along the
  intention, and the resistance points along -v, so -F_m = f d - D v (quasi-static) and d lies in the
  sector between v and -F_m: the learner's sector test holds.
* ``K_o e_R - D_o omega``: a small torque holding the tool orientation (``R_goal``), weak about the tool
  axis (joint 7 plus the tool have ~1e-3 kg m^2: explicit damping there must stay below ~I/dt).

One scenario per world (see :class:`Teacher`; the search worlds have the blindfolded
:class:`~lmc_sim_bridge.search_teacher.SearchTeacher`). :func:`make_teacher` builds the teacher of a
world; :func:`run_demo_inprocess` drives World + that teacher without ROS at 1 kHz physics and records at
500 Hz.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from lmc_msgs_py.rotations import cross
from lmc_sim_bridge.search_teacher import SearchTeacher, is_search_world
from lmc_sim_bridge.teachers_thesis import thesis_teacher_class
from lmc_sim_bridge.teaching import TeacherOutput, rotation_matrix, run_demo, step_inputs
from lmc_sim_bridge.teaching import perp_basis as _perp_basis
from lmc_sim_bridge.teaching import unit as _unit
from lmc_sim_bridge.worlds import TOOL_DOWN, WorldSpec, get_world, goal_test


PEG_START_TILT_DEG = (8.0, 12.0)
"""peg_hole demonstrations start with the peg tilted by this much (deg, uniform) off the hole axis."""

COUPLER_TWIST = {"torque": 0.5, "speed": 0.6, "damping": 0.4, "press": 3.0}
"""coupler phase 1: twist torque about +z (N m, eased off above ``speed`` rad/s), the hand's rotational
resistance (N m s/rad) and the light push on the bore floor (N) while twisting."""


def _tilted(d, angle, azimuth):
    """Unit vector ``d`` turned by ``angle`` toward the azimuth ``azimuth`` (rad) of its perpendicular plane."""
    e1, e2 = _perp_basis(d)
    return _unit(math.cos(angle) * d + math.sin(angle) * (math.cos(azimuth) * e1 + math.sin(azimuth) * e2))


class Teacher:
    """Scripted demonstrator for one demonstration of ``spec``'s scenario.

    Parameters
    ----------
    spec : WorldSpec
        The (possibly perturbed) world; the teacher knows its task geometry.
    demo_index : int
        Varies the start (valley / valley_slide: even above the +across plate, odd above the other; funnel:
        even above the +x side, odd above the +y side).
    rng : numpy.random.Generator
        Start pose, tilt and noise.
    force : float
        Nominal push, N (10).
    speed : float
        Target speed, m/s; the push eases off above it.
    hand_damping : float
        The hand's viscous resistance D_hand, N s/m.
    noise_deg, noise_tau : float
        Direction noise standard deviation (deg) and correlation time (s).
    force_var : float
        Relative standard deviation of the push magnitude (slowly varying, ``noise_tau``).
    tilt_deg : float
        Maximum tilt of a "straight down" intention, deg (drawn per demonstration).
    rot_stiffness, rot_damping : float
        Orientation-holding torque K_o (N m/rad), D_o (N m s/rad) about axes across the tool.
    axis_stiffness, axis_damping : float
        The same about the tool axis (kept small, see the module docstring).
    settle_time : float
        The goal test must hold this long (s) before ``done``.
    contact_force : float
        |F| (N) above which the teacher feels contact.
    """

    def __init__(self, spec: WorldSpec, demo_index: int, rng: np.random.Generator, *, force=10.0, speed=0.04,
                 hand_damping=150.0, noise_deg=3.0, noise_tau=0.4, force_var=0.15, tilt_deg=4.0,
                 rot_stiffness=20.0, rot_damping=2.0, axis_stiffness=1.0, axis_damping=0.05,
                 settle_time=0.2, contact_force=1.0):
        if isinstance(spec, str):
            spec = get_world(spec)
        self.spec = spec
        self.demo_index = int(demo_index)
        self.rng = rng
        self.force, self.speed, self.hand_damping = float(force), float(speed), float(hand_damping)
        self.noise_sigma = math.tan(math.radians(noise_deg))
        self.noise_tau, self.force_var = float(noise_tau), float(force_var)
        self.tilt = math.radians(tilt_deg)
        self.k_rot, self.d_rot = float(rot_stiffness), float(rot_damping)
        self.k_axis, self.d_axis = float(axis_stiffness), float(axis_damping)
        self.settle_time, self.contact_force = float(settle_time), float(contact_force)
        self.tcp_offset = spec.tool.tcp_offset
        self.geometry = spec.geometry
        self.kind = spec.geometry["kind"]
        self._noise = np.zeros(2)
        self._fnoise = 0.0
        self._t_prev = None
        self.phase = 0
        self._contact_time = 0.0
        self._goal_time = 0.0
        self.done = False
        setup = getattr(self, f"_setup_{self.kind}")
        start_position, self.R_goal = setup()
        # scipy's conversion on purpose: lmc_msgs_py.rotations.matrix_to_quat (Shepperd's method) differs from
        # it in the last bit for some start orientations (coupler), and every demonstration would change
        q_start = Rotation.from_matrix(self.R_goal).as_quat()
        if self.kind == "peg_hole":  # start tilted; the hole, not the teacher, aligns the peg (see step)
            ang, az = self._start_tilt
            q_start = (Rotation.from_rotvec(ang * np.array([math.cos(az), math.sin(az), 0.0]))
                       * Rotation.from_quat(q_start)).as_quat()
            self._R_hold = rotation_matrix(q_start)  # free space: the teacher keeps the peg as grasped
            self._touched = False
        self.start_pose = (np.asarray(start_position, float), np.asarray(q_start, float))
        self.intent = _unit(self.intents[0])

    # ---------------------------------------------------------------------------- scenarios
    def _down_tilted(self):
        return _tilted(np.array([0, 0, -1.0]), self.rng.uniform(0, self.tilt), self.rng.uniform(-math.pi, math.pi))

    def _setup_valley(self):
        g = self.geometry
        side = 1.0 if self.demo_index % 2 == 0 else -1.0
        across = np.array(g["across_dir"], float)
        along = np.array(g["bottom_dir"], float)
        off = self.rng.uniform(0.045, 0.06)
        start = (np.array(g["bottom_point"]) + side * off * across + self.rng.uniform(-0.03, 0.03) * along
                 + np.array([0, 0, off + self.rng.uniform(0.03, 0.045)]))
        self.intents = [self._down_tilted()]
        return start, rotation_matrix(TOOL_DOWN)

    def _setup_valley_slide(self):
        g = self.geometry
        side = 1.0 if self.demo_index % 2 == 0 else -1.0
        across = np.array(g["across_dir"], float)
        along = np.array(g["bottom_dir"], float)
        off = self.rng.uniform(0.045, 0.055)
        start = (np.array(g["bottom_point"]) + side * off * across
                 + (-0.5 * g["slide"] + self.rng.uniform(-0.01, 0.01)) * along
                 + np.array([0, 0, off + self.rng.uniform(0.03, 0.04)]))
        down = self._down_tilted()
        slide_angle = math.radians(25.0)  # pressing into the V while sliding along it
        slide = _tilted(_unit(math.cos(slide_angle) * along - math.sin(slide_angle) * np.array([0, 0, 1.0])),
                        self.rng.uniform(0, 0.5 * self.tilt), self.rng.uniform(-math.pi, math.pi))
        self.intents = [down, down, slide]
        return start, rotation_matrix(TOOL_DOWN)

    def _setup_funnel(self):
        g = self.geometry
        c = np.array(g["hole_center"], float)
        n = np.array(g["side_normals"][0 if self.demo_index % 2 == 0 else 1], float)
        outward = _unit([-n[0], -n[1], 0.0])
        lateral = cross([0, 0, 1.0], outward)
        off = self.rng.uniform(0.045, 0.055)
        surface = (off - g["hole_half"]) * math.tan(math.radians(g["slope_deg"]))
        start = c + off * outward + self.rng.uniform(-0.006, 0.006) * lateral + np.array(
            [0, 0, surface + self.rng.uniform(0.03, 0.04)])
        self.intents = [self._down_tilted()]
        return start, rotation_matrix(TOOL_DOWN)

    # the floating funnel has the static funnel's geometry at its initial pose; with the air off (friction
    # 0.3) it stands while taught, as a person would teach it
    _setup_floating_funnel = _setup_funnel

    def _setup_peg_hole(self):
        g = self.geometry
        c = np.array(g["hole_center"], float)
        axis = np.array(g["hole_axis"], float)
        lat = self.rng.uniform(0.5e-3, 2.5e-3)
        az = self.rng.uniform(-math.pi, math.pi)
        e1, e2 = _perp_basis(axis)
        start = c - axis * self.rng.uniform(0.010, 0.015) + lat * (math.cos(az) * e1 + math.sin(az) * e2)
        # tool +z along the hole axis (pointing into the hole)
        zt = axis
        xt = _unit(cross([0, 1.0, 0], zt)) if abs(zt[1]) < 0.9 else _unit(cross([1.0, 0, 0], zt))
        R_goal = np.column_stack([xt, cross(zt, xt), zt])
        # start tilt: PEG_START_TILT_DEG, about a horizontal axis that differs by ~90 deg between even and
        # odd demonstrations, so two demos show the hole turning the peg about both horizontal axes
        lo, hi = (math.radians(v) for v in PEG_START_TILT_DEG)
        tilt_az = (self.demo_index % 2) * 0.5 * math.pi + self.rng.uniform(-math.pi / 8, math.pi / 8)
        self._start_tilt = (self.rng.uniform(lo, hi), tilt_az)
        self.intents = [_unit(c - start), axis]
        self._peg_start = start
        return start, R_goal

    def _setup_table(self):
        g = self.geometry
        goal = np.array(g["goal_point"], float)
        start = goal + np.array([-g["slide"] - self.rng.uniform(0.0, 0.01), self.rng.uniform(-0.01, 0.01),
                                 self.rng.uniform(0.025, 0.035)])
        ang = math.radians(35.0)
        self.intents = [self._down_tilted(), _unit([math.cos(ang), 0.0, -math.sin(ang)])]
        return start, rotation_matrix(TOOL_DOWN)

    def _setup_free(self):
        g = self.geometry
        goal = np.array(g["goal_point"], float)
        s = self.spec.start
        start = np.array(s.center) + self.rng.uniform(-1, 1, 3) * np.array(s.half_size)
        self.intents = [_unit(goal - start)]
        return start, rotation_matrix(TOOL_DOWN)

    def _setup_coupler(self):
        """Coupler: above the socket (tip 10-15 mm over the top, 0.5-2 mm off the axis, lug yaw
        +-8 deg off the slot); phase 0 pushes down (the chamfer centres the peg, the lug runs down the slot),
        phase 1 (tip at the bore floor) twists about world +z with :data:`COUPLER_TWIST` until locked (yaw
        relative to the slot, ``geometry["slot_yaw"]``)."""
        g = self.geometry
        c = np.array(g["hole_center"], float)
        lat, az = self.rng.uniform(0.5e-3, 2e-3), self.rng.uniform(-math.pi, math.pi)
        start = c + np.array([lat * math.cos(az), lat * math.sin(az), self.rng.uniform(0.010, 0.015)])
        yaw = g["slot_yaw"] + self.spec.object_offset[2] + math.radians(self.rng.uniform(-8.0, 8.0))
        Rz = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1.0]])
        self.intents = [self._down_tilted(), np.array([0, 0, -1.0])]
        return start, Rz @ rotation_matrix(TOOL_DOWN)

    # ---------------------------------------------------------------------------- phases
    def _update_phase(self, p, v, F, dt):
        g = self.geometry
        in_contact = np.linalg.norm(F) > self.contact_force
        self._contact_time = self._contact_time + dt if in_contact else 0.0
        scale = 1.0  # push scale for ending a scenario
        if self.kind == "valley_slide":
            rel = p - np.array(g["bottom_point"])
            at_bottom = abs(rel @ np.array(g["across_dir"])) < 0.003 and rel[2] < g["rest_height"] + 0.003
            if self.phase == 0 and in_contact:
                self.phase = 1
            elif self.phase == 1 and at_bottom:
                self.phase = 2
            if self.phase == 2:
                remaining = (np.array(g["goal_point"]) - p) @ np.array(g["bottom_dir"])
                scale = 0.0 if remaining < 0 else 1.0
        elif self.kind == "table":
            if self.phase == 0 and in_contact:
                self.phase = 1
            if self.phase == 1:
                remaining = (np.array(g["goal_point"]) - p) @ np.array(g["slide_dir"])
                scale = 0.0 if remaining < 0 else 1.0
        elif self.kind == "peg_hole":
            depth = (p - np.array(g["hole_center"])) @ np.array(g["hole_axis"])
            if self.phase == 0 and depth > 0.002:
                self.phase = 1
        elif self.kind == "coupler":
            depth = (p - np.array(g["hole_center"])) @ np.array(g["hole_axis"])
            if self.phase == 0 and depth > g["depth"] - 0.002:
                self.phase = 1
            if self.phase == 1:
                scale = COUPLER_TWIST["press"] / self.force  # press lightly on the floor while twisting
        elif self.kind == "free":
            remaining = (np.array(g["goal_point"]) - p) @ self.intents[0]
            scale = min(1.0, max(0.0, remaining / 0.03))
        self.intent = _unit(self.intents[self.phase])
        return scale

    # ---------------------------------------------------------------------------- step
    def step(self, t, state) -> TeacherOutput:
        """Hand wrench for the robot state at sim time ``t`` (s).

        ``state`` needs position_world (3,), quat_xyzw (4,), linear_velocity_world (3,),
        angular_velocity_world (3,) and force_world (3,) (environment -> tool, world frame, at the TCP).
        """
        dt, p, v, w, F, R = step_inputs(self, t, state)
        z_tool = R[:, 2]
        scale = self._update_phase(p, v, F, dt)
        # slowly varying noise (Ornstein-Uhlenbeck), direction and magnitude
        if dt > 0:
            a = dt / self.noise_tau
            k = math.sqrt(2 * a)
            self._noise += -a * self._noise + self.noise_sigma * k * self.rng.standard_normal(2)
            self._fnoise += -a * self._fnoise + self.force_var * k * self.rng.standard_normal()
        d = self.intent
        e1, e2 = _perp_basis(d)
        d_noisy = _unit(d + self._noise[0] * e1 + self._noise[1] * e2)
        # handle (flange) velocity for the collocated hand resistance
        r_handle = -self.tcp_offset * z_tool
        v_handle = v + cross(w, r_handle)
        speed = float(np.linalg.norm(v))
        ease = min(1.0, max(0.0, 1.0 - 2.0 * (speed - self.speed) / self.speed))
        f = self.force * max(0.3, 1.0 + self._fnoise) * ease * scale
        force = f * d_noisy - self.hand_damping * v_handle
        # orientation holding torque (weak about the tool axis)
        e_R = 0.5 * (cross(R[:, 0], self.R_goal[:, 0]) + cross(R[:, 1], self.R_goal[:, 1])
                     + cross(R[:, 2], self.R_goal[:, 2]))
        w_ax = (w @ z_tool) * z_tool
        e_ax = (e_R @ z_tool) * z_tool
        k_rot = self.k_rot
        if self.kind == "peg_hole":
            # peg: a loose grip centred at the tip. In free space it keeps the start (tilted) orientation;
            # from the first contact on there is no orientation stiffness across the peg (damping only) and
            # the push acts through the tip (the lever (flange - tip) x F of a push at the handle would tip
            # a tilted peg over: METHODS sec. 6, rotational compliance aligns only with the CoC at the
            # tooltip), so the chamfer and the hole walls turn the peg upright -- the environment does
            # the rotational work and the learner sees rotational compliance.
            self._touched = self._touched or bool(np.linalg.norm(F) > self.contact_force)
            R_ref = self._R_hold
            e_R = 0.5 * (cross(R[:, 0], R_ref[:, 0]) + cross(R[:, 1], R_ref[:, 1])
                         + cross(R[:, 2], R_ref[:, 2]))
            e_ax = (e_R @ z_tool) * z_tool
            if self._touched:
                k_rot = 0.0
                force_torque = cross(-r_handle, force)
        torque = (k_rot * (e_R - e_ax) + self.k_axis * e_ax - self.d_rot * (w - w_ax) - self.d_axis * w_ax)
        if self.kind == "peg_hole" and self._touched:
            torque = torque + force_torque
        if self.kind == "coupler" and self.phase == 1:  # twist about world +z instead of holding the yaw
            tw = COUPLER_TWIST
            wz = float(w[2])
            ease_r = min(1.0, max(0.0, 1.0 - 2.0 * (wz - tw["speed"]) / tw["speed"]))
            tz = tw["torque"] * max(0.3, 1.0 + self._fnoise) * ease_r - tw["damping"] * wz
            torque = torque - self.k_axis * e_ax + np.array([0.0, 0.0, tz])
        # goal
        if goal_test(self.spec, p, speed, state.quat_xyzw, float(np.linalg.norm(w))):
            self._goal_time += dt
        else:
            self._goal_time = 0.0
        if self._goal_time >= self.settle_time:
            self.done = True
        return TeacherOutput(np.concatenate([force, torque]), d.copy(), int(self.phase), bool(self.done))


def make_teacher(spec, demo_index, rng, **params):
    """The scripted teacher of one demonstration of ``spec`` (WorldSpec or name): the blindfolded
    :class:`~lmc_sim_bridge.search_teacher.SearchTeacher` in a search world, else the kinesthetic
    :class:`Teacher` (the wrist-held teachers of :mod:`~lmc_sim_bridge.teachers_thesis` in their worlds).
    ``rng``: its random generator (:func:`~lmc_sim_bridge.teaching.demo_rng` of a seed and ``demo_index``);
    ``params`` go to its constructor."""
    cls = SearchTeacher if is_search_world(spec) else (thesis_teacher_class(spec) or Teacher)
    return cls(spec, demo_index, rng, **params)


def run_demo_inprocess(world_name, demo_index, seed, max_time=15.0, **kwargs):
    """One demonstration without ROS by the world's teacher (:func:`make_teacher`): World + teacher at 1 kHz
    physics, samples at 500 Hz; arguments and the returned Demo as
    :func:`lmc_sim_bridge.teaching.run_demo`."""
    return run_demo(make_teacher, world_name, demo_index, seed, max_time, **kwargs)
