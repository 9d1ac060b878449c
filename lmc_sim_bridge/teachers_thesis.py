"""Scripted kinesthetic teachers of the thesis' wrist-centred worlds (:mod:`lmc_sim_bridge.worlds.thesis`).

Both hold the tool at the flange, as a person holding a coupler or a peg by the robot's wrist does, and act
only there (the teacher wrench acts on the wrist side of the F/T sensor, which does not see it):

* :class:`HoseCouplerTeacher` pushes the flange down the bore axis, ``F = f d - D_hand v_flange``, with no
  orientation stiffness across the tool from the first contact on: the chamfer and the bore turn the
  coupler upright about its nose, and the flange follows sideways (what the learner must see at the wrist);
* :class:`TableEdgeTeacher` only turns the peg about the edge (world +y), ``T = tau d - D_o omega``, with a
  light press along the tool and the hand's resistance against the flange's motion, which the edge makes
  a circle about the tip (thesis Fig. 4.6).

``d`` is the intention turned by slowly varying direction noise (Ornstein-Uhlenbeck, ``noise_deg``
standard deviation, ``noise_tau`` correlation time); the push or torque magnitude varies by ``force_var``
(relative, OU) and eases off above the target speed. No rclpy, no pybullet.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from lmc_msgs_py.rotations import cross
from lmc_sim_bridge.teaching import TeacherOutput, rotation_matrix, step_inputs
from lmc_sim_bridge.teaching import perp_basis as _perp_basis
from lmc_sim_bridge.teaching import unit as _unit
from lmc_sim_bridge.worlds import TOOL_DOWN, get_world, goal_test
from lmc_sim_bridge.worlds.thesis import edge_tilt

THESIS_KINDS = ("hose_coupler", "table_edge")
"""World kinds whose teacher is in this module."""


def rotation_error(R, R_ref):
    """Small-angle rotation vector (world, rad, shape (3,)) that turns ``R`` toward ``R_ref`` (both (3, 3),
    tool -> world): the simulator's own (:func:`lmc_sim_bridge.physics.rotation_error`)."""
    from lmc_sim_bridge.physics import rotation_error as turn_toward

    return np.asarray(turn_toward(R_ref, R))


class _WristTeacher:
    """What both teachers share: the OU noise of the intention and of the magnitude, the settle rule."""

    def __init__(self, spec, demo_index, rng, *, noise_deg=3.0, noise_tau=0.4, force_var=0.15, settle_time=0.2,
                 contact_force=1.0):
        self.spec = get_world(spec) if isinstance(spec, str) else spec
        self.demo_index = int(demo_index)
        self.rng = rng
        self.geometry = self.spec.geometry
        self.kind = self.geometry["kind"]
        self.noise_sigma = math.tan(math.radians(noise_deg))
        self.noise_tau, self.force_var = float(noise_tau), float(force_var)
        self.settle_time, self.contact_force = float(settle_time), float(contact_force)
        self.tcp_offset = self.spec.tool.tcp_offset
        self._noise = np.zeros(2)
        self._fnoise = 0.0
        self._t_prev = None
        self._goal_time = 0.0
        self.phase = 0
        self.done = False

    def _noisy(self, d, dt):
        """``d`` turned by the direction noise, and the magnitude factor, advanced by ``dt`` s."""
        if dt > 0:
            a = dt / self.noise_tau
            k = math.sqrt(2 * a)
            self._noise += -a * self._noise + self.noise_sigma * k * self.rng.standard_normal(2)
            self._fnoise += -a * self._fnoise + self.force_var * k * self.rng.standard_normal()
        e1, e2 = _perp_basis(d)
        return _unit(d + self._noise[0] * e1 + self._noise[1] * e2), max(0.3, 1.0 + self._fnoise)

    def _settled(self, state, p, speed, w, dt):
        if goal_test(self.spec, p, speed, state.quat_xyzw, float(np.linalg.norm(w))):
            self._goal_time += dt
        else:
            self._goal_time = 0.0
        self.done = self.done or self._goal_time >= self.settle_time
        return self.done


class HoseCouplerTeacher(_WristTeacher):
    """Pushes a tilted hose coupler into its socket by the flange (``hose_coupler`` world; any bore world
    with ``hole_center`` and ``hole_axis`` when ``start_tilt_deg`` and ``tilt_axis`` are given, e.g. a peg
    taught at the wrist in ``peg_hole``).

    Start: the nose 8-12 mm above the socket's top face, within 1 mm of its axis, the coupler tilted about
    ``tilt_axis`` (default: the world's, x) by ``start_tilt`` (default: the world's) x 0.75-1.25,
    positive for even ``demo_index``, negative for odd ones. Push:
    ``force`` N along the bore axis (tilted up to ``tilt_deg``), eased off above ``speed`` m/s, against the
    hand's resistance ``hand_damping`` N s/m at the flange. Orientation: held (``rot_stiffness`` N m/rad)
    until the first contact, then turned upright by ``align_torque`` N m, eased off above ``align_speed``
    rad/s and within 1 deg of upright, in proportion to the contact force above ``contact_force`` up to
    ``align_press`` N more; ``rot_damping`` N m s/rad across the tool throughout.
    """

    def __init__(self, spec, demo_index, rng, *, force=10.0, speed=0.03, hand_damping=60.0, tilt_deg=0.0,
                 rot_stiffness=20.0, align_torque=0.6, align_speed=0.25, rot_damping=0.8, axis_stiffness=1.0,
                 axis_damping=0.05, align_press=4.0, start_gap=(0.008, 0.012), start_offset=1e-3,
                 start_tilt_deg=None, tilt_axis=None, **common):
        super().__init__(spec, demo_index, rng, **common)
        self.force, self.speed, self.hand_damping = float(force), float(speed), float(hand_damping)
        self.k_rot, self.d_rot = float(rot_stiffness), float(rot_damping)
        self.align_torque, self.align_speed, self.align_press = (float(align_torque), float(align_speed),
                                                                 float(align_press))
        self.k_axis, self.d_axis = float(axis_stiffness), float(axis_damping)
        g = self.geometry
        c = np.array(g["hole_center"], float)
        axis = np.array(g["hole_axis"], float)
        sign = 1.0 if self.demo_index % 2 == 0 else -1.0
        tilt = g["start_tilt"] if start_tilt_deg is None else math.radians(start_tilt_deg)
        tilt_axis = np.asarray(g["tilt_axis"] if tilt_axis is None else tilt_axis, float)
        self.start_tilt = sign * tilt * self.rng.uniform(0.75, 1.25)
        lat, az = self.rng.uniform(0.0, start_offset), self.rng.uniform(-math.pi, math.pi)
        start = c + np.array([lat * math.cos(az), lat * math.sin(az), 0.0]) - axis * self.rng.uniform(*start_gap)
        q = (Rotation.from_rotvec(self.start_tilt * tilt_axis) * Rotation.from_quat(TOOL_DOWN)).as_quat()
        self.R_hold = rotation_matrix(q)
        self.R_aligned = rotation_matrix(TOOL_DOWN)
        ang, az = self.rng.uniform(0.0, math.radians(tilt_deg)), self.rng.uniform(-math.pi, math.pi)
        e1, e2 = _perp_basis(axis)
        self.intent = _unit(math.cos(ang) * axis + math.sin(ang) * (math.cos(az) * e1 + math.sin(az) * e2))
        self.start_pose = (start, q)
        self._touched = False

    def step(self, t, state) -> TeacherOutput:
        """Hand wrench (world: force at the flange N, torque N m) for the robot state at sim time ``t`` s."""
        dt, p, v, w, F, R = step_inputs(self, t, state)
        z_tool = R[:, 2]
        self._touched = self._touched or bool(np.linalg.norm(F) > self.contact_force)
        d, mag = self._noisy(self.intent, dt)
        v_flange = v + cross(w, -self.tcp_offset * z_tool)
        speed = float(np.linalg.norm(v_flange))
        ease = min(1.0, max(0.0, 1.0 - 2.0 * (speed - self.speed) / self.speed))
        force = self.force * mag * ease * d - self.hand_damping * v_flange
        # free space: the coupler held as grasped; in contact: turned toward the socket's axis at about
        # align_speed (the person aligns it; the socket's reaction resists the turn, so -T_m lies along it),
        # only while pressing it into the socket (the torque grows with the contact force over align_press)
        # and eased off within a degree of upright
        e_R = rotation_error(R, self.R_aligned if self._touched else self.R_hold)
        e_ax, w_ax = (e_R @ z_tool) * z_tool, (w @ z_tool) * z_tool
        e_perp = e_R - e_ax
        if self._touched:
            err = float(np.linalg.norm(e_perp))
            e_hat = e_perp / err if err > 1e-9 else np.zeros(3)
            w_along = float(w @ e_hat)
            ease_r = min(1.0, max(0.0, 1.0 - 2.0 * (w_along - self.align_speed) / self.align_speed))
            press = min(1.0, max(0.0, (float(np.linalg.norm(F)) - self.contact_force) / self.align_press))
            turn = self.align_torque * mag * ease_r * press * min(1.0, err / math.radians(1.0)) * e_hat
        else:
            turn = self.k_rot * e_perp
        torque = turn + self.k_axis * e_ax - self.d_rot * (w - w_ax) - self.d_axis * w_ax
        self._settled(state, p, float(np.linalg.norm(v)), w, dt)
        return TeacherOutput(np.concatenate([force, torque]), d.copy(), 0, bool(self.done))


class TableEdgeTeacher(_WristTeacher):
    """Turns a peg about a table edge by the flange (``table_edge`` world).

    Start: the ball on the edge line (+-10 mm along it), the peg leaning by ``start_tilt`` (a range) about
    +y. Torque: ``torque`` N m about +y (noisy), eased off above ``rot_speed`` rad/s, against the hand's
    rotational resistance ``rot_resistance`` N m s/rad; the lean across the edge (about x) and the spin are
    held (``hold_stiffness`` N m/rad, ``hold_damping`` N m s/rad). Force at the flange: a ``press`` N along
    the tool toward the tip and the hand's resistance ``hand_damping`` N s/m against the flange's motion.
    The push ends past the goal tilt + 2 deg (the shaft then rests against the edge's lip).
    """

    def __init__(self, spec, demo_index, rng, *, torque=0.6, rot_speed=0.3, rot_resistance=0.5,
                 hold_stiffness=10.0, hold_damping=0.6, axis_stiffness=1.0, axis_damping=0.05, press=2.0,
                 hand_damping=60.0, **common):
        super().__init__(spec, demo_index, rng, **common)
        self.torque, self.rot_speed, self.rot_resistance = float(torque), float(rot_speed), float(rot_resistance)
        self.k_hold, self.d_hold = float(hold_stiffness), float(hold_damping)
        self.k_axis, self.d_axis = float(axis_stiffness), float(axis_damping)
        self.press, self.hand_damping = float(press), float(hand_damping)
        g = self.geometry
        lo, hi = g["start_tilt"]
        tilt = self.rng.uniform(lo, hi)
        self.axis = np.asarray(g["bottom_dir"], float)
        start = np.asarray(g["pivot"], float) + self.rng.uniform(-0.01, 0.01) * self.axis
        q = (Rotation.from_rotvec(tilt * self.axis) * Rotation.from_quat(TOOL_DOWN)).as_quat()
        self.start_pose = (start, q)
        self.intent = self.axis.copy()

    def step(self, t, state) -> TeacherOutput:
        """Hand wrench (world: force at the flange N, torque N m) for the robot state at sim time ``t`` s."""
        dt, p, v, w, F, R = step_inputs(self, t, state)
        z_tool = R[:, 2]
        d, mag = self._noisy(self.axis, dt)
        tilt = edge_tilt(state.quat_xyzw)
        wy = float(w @ self.axis)
        ease = min(1.0, max(0.0, 1.0 - 2.0 * (wy - self.rot_speed) / self.rot_speed))
        scale = 0.0 if tilt > self.geometry["goal_tilt"] + math.radians(2.0) else 1.0
        # hold what is not the rotation about the edge: the reference is the tool turned about +y by its
        # current tilt alone (no lean across the edge, no spin)
        R_ref = rotation_matrix((Rotation.from_rotvec(tilt * self.axis) * Rotation.from_quat(TOOL_DOWN)).as_quat())
        e_R = rotation_error(R, R_ref)
        e_R = e_R - (e_R @ self.axis) * self.axis
        e_ax, w_ax = (e_R @ z_tool) * z_tool, (w @ z_tool) * z_tool
        w_turn = wy * self.axis
        w_rest = w - w_turn - w_ax
        torque = (self.torque * mag * ease * scale * d - self.rot_resistance * w_turn
                  + self.k_hold * (e_R - e_ax) - self.d_hold * w_rest + self.k_axis * e_ax - self.d_axis * w_ax)
        v_flange = v + cross(w, -self.tcp_offset * z_tool)
        force = self.press * z_tool - self.hand_damping * v_flange
        self._settled(state, p, float(np.linalg.norm(v)), w, dt)
        return TeacherOutput(np.concatenate([force, torque]), d.copy(), 0, bool(self.done))


TEACHERS = {"hose_coupler": HoseCouplerTeacher, "table_edge": TableEdgeTeacher}
"""World kind -> teacher class."""


def thesis_teacher_class(spec):
    """The teacher class of ``spec`` (WorldSpec or name) if its kind is in :data:`THESIS_KINDS`, else None."""
    spec = get_world(spec) if isinstance(spec, str) else spec
    return TEACHERS.get(spec.geometry.get("kind"))
