"""Scripted *blindfolded* search teacher for the search worlds: presses down and wanders until the
peg drops in.

Pure Python (no rclpy). Like :class:`lmc_sim_bridge.teacher.Teacher` it pushes the handle of the
gravity-compensated robot; unlike it, it does not use where the hole is. Per demonstration:

* **belief**: the teacher believes the hole is at ``nominal - e``, ``e`` drawn from the world's hole-offset
  distribution (:func:`lmc_sim_bridge.worlds.draw_search_offset`); so the true hole is at ``belief + e``,
  the same relation as between the executor's start and a bench trial's hole;
* **descend** (phase 0): from 8-12 mm above the belief straight down, pushing ~``force`` N, until the
  contact force passes ``contact_force``;
* **search** (phase 1): presses down with ``press`` N (varying ~15 %, slowly) while the hand follows a
  wandering target: underdamped Langevin dynamics whose stationary distribution is ``N(belief, Σ)``
  (Σ = the covariance of the world's ``prior``, about the belief plus its mean), RMS speed ``speed_rms`` -- a person sweeping back and forth over the
  region they believe holds the hole. Hand lateral force ``K_h (x_target - x) - D_h v``;
* **insert** (phase 2): once the tool has sunk ``drop_depth`` below the contact height, the target stops
  moving and the press goes on until the world's success test holds for ``settle_time`` (``done``).

The orientation is held (tool down) by a weak torque as in the kinesthetic teacher.

``plug_socket`` (the 3-D search: x, y, yaw) -- translation first, rotation after a pin touches, as the thesis
observed: the belief error includes the socket's yaw (:func:`lmc_sim_bridge.worlds.draw_plug_offset`), the
teacher starts with the key turned to its believed keyway yaw and holds that yaw while it wanders in x, y;
once the end face has sunk ``drop_depth`` (the bore is found, the key stands on the top face) it holds
x, y where they are and wanders the yaw instead (1-D Langevin about where it was, std ``yaw_std``, RMS
rate ``yaw_rate_rms``) with a stiffer torque about the tool axis (``yaw_stiffness``), until the plug sinks
``key_low + 1.5 mm`` below the contact height: the key is in the keyway (phase 2, insert).
"""
from __future__ import annotations

import math

import numpy as np

from lmc_msgs_py.rotations import cross, quat_multiply_tuple
from lmc_sim_bridge.teaching import TeacherOutput, rotation_matrix, run_demo, step_inputs
from lmc_sim_bridge.worlds import (TOOL_DOWN, WorldSpec, draw_plug_offset, draw_search_offset, get_world,
                                   search_offset_cov, search_offset_mean)

SEARCH_KINDS = ("peg_hole_search", "plug_socket")


def is_search_world(spec) -> bool:
    """True if ``spec`` (WorldSpec or name) is a search world (its scenario is a :class:`SearchTeacher`)."""
    try:
        spec = get_world(spec) if isinstance(spec, str) else spec
        return spec.geometry.get("kind") in SEARCH_KINDS
    except (ValueError, AttributeError):
        return False


class SearchTeacher:
    """Blindfolded searcher for one demonstration of a search world (the interface of ``Teacher``).

    Parameters
    ----------
    spec : WorldSpec or str
    demo_index : int
    rng : numpy.random.Generator
        Belief error, start, wander and force noise.
    force : float
        Push while descending, N.
    press : float
        Downward press while searching, N (the thesis' teacher: about 10 N).
    speed_rms : float
        RMS speed of the wandering target, m/s.
    damping : float
        Langevin damping of the wander, 1/s.
    hand_stiffness, hand_damping : float
        Lateral hand spring K_h (N/m) to the target and viscous resistance D_h (N s/m).
    drop_depth : float
        Sinking below the contact height that tells the teacher the peg is in, m.
    give_up : float
        Search seconds after which the teacher stops wandering (``done`` stays False).
    settle_time : float
        s the success test must hold before ``done``.
    contact_force : float
        |F_z| (N) that counts as touching the plate.
    """

    def __init__(self, spec: WorldSpec, demo_index: int, rng: np.random.Generator, *, force=8.0, press=10.0,
                 speed_rms=0.008, damping=1.0, hand_stiffness=1500.0, hand_damping=120.0, drop_depth=0.002,
                 give_up=90.0, settle_time=0.2, contact_force=2.0, force_var=0.15, noise_tau=0.4,
                 rot_stiffness=20.0, rot_damping=2.0, axis_stiffness=1.0, axis_damping=0.05, yaw_stiffness=3.0,
                 yaw_damping=0.3, yaw_rate_rms=0.15, yaw_std=None, **_ignored):
        if isinstance(spec, str):
            spec = get_world(spec)
        if not is_search_world(spec):
            raise ValueError(f"world {spec.name!r} is not a search world ({', '.join(SEARCH_KINDS)})")
        self.spec = spec
        self.demo_index = int(demo_index)
        self.rng = rng
        self.force, self.press = float(force), float(press)
        self.speed_rms, self.damping = float(speed_rms), float(damping)
        self.k_hand, self.d_hand = float(hand_stiffness), float(hand_damping)
        self.drop_depth, self.give_up = float(drop_depth), float(give_up)
        self.settle_time, self.contact_force = float(settle_time), float(contact_force)
        self.force_var, self.noise_tau = float(force_var), float(noise_tau)
        self.k_rot, self.d_rot = float(rot_stiffness), float(rot_damping)
        self.k_axis, self.d_axis = float(axis_stiffness), float(axis_damping)
        self.tcp_offset = spec.tool.tcp_offset
        self.geometry = g = spec.geometry
        self.kind = g["kind"]
        nominal = np.asarray(g.get("nominal_hole", g["hole_center"]), float)
        self.plug = self.kind == "plug_socket"
        prior = g.get("prior", "default")
        e = np.asarray(draw_plug_offset(rng, prior=prior) if self.plug else draw_search_offset(rng, prior=prior))
        # the teacher's belief: the nominal hole minus the belief error (the sim puts the hole at nominal)
        self.belief = nominal[:2] - e[:2]
        self.rotating = False
        self.yaw_err0 = float(e[2]) if self.plug else 0.0  # believed keyway yaw = true - yaw_err0
        self.yaw_target = 0.0  # yaw about world z relative to the world's start orientation, rad
        self.yaw_std = float(yaw_std if yaw_std is not None else g.get("yaw_std", 0.2))
        self.k_yaw, self.d_yaw, self.yaw_rate_rms = float(yaw_stiffness), float(yaw_damping), float(yaw_rate_rms)
        self._yv = 0.0
        # a person sweeps the whole region they are unsure of: the prior's covariance, about its mean
        self.cov = np.asarray(search_offset_cov(prior), float)
        self.sweep_centre = self.belief + np.asarray(search_offset_mean(prior), float)
        self._chol = np.linalg.cholesky(self.cov)
        self._sigma = math.sqrt(np.trace(self.cov) / 2.0)
        self.q_start = np.asarray(spec.start.quat_xyzw if self.plug else TOOL_DOWN, float)
        self.yaw_target = -self.yaw_err0
        self.R_goal = self._R_at(self.yaw_target)
        top = float(g.get("top_z", nominal[2]))
        start = np.array([self.belief[0], self.belief[1], top + rng.uniform(0.008, 0.012)])
        self.start_pose = (start, self._quat_at(self.yaw_target))
        self.phase = 0
        self.done = False
        self.found = False
        self.intent = np.array([0.0, 0.0, -1.0])
        self._t_prev = None
        self._z_contact = None
        self._contact_t = None
        self._goal_time = 0.0
        self._fnoise = 0.0
        self._z = np.zeros(2)  # whitened wander position (stationary N(0, I))
        self._zv = rng.standard_normal(2) * (self.speed_rms / self._sigma)  # whitened velocity
        self.target = self.belief.copy()

    def _quat_at(self, yaw):
        """Start orientation turned by ``yaw`` about world z (quat_xyzw)."""
        q = (0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw))
        return np.asarray(quat_multiply_tuple(q, tuple(self.q_start)), float)

    def _R_at(self, yaw):
        return rotation_matrix(self._quat_at(yaw)) if self.plug else rotation_matrix(TOOL_DOWN)

    def _wander_yaw(self, dt):
        """Advance the yaw target (plug_socket): underdamped Langevin about ``_yaw_c``, std ``yaw_std``."""
        omega = self.yaw_rate_rms / self.yaw_std
        g = self.damping
        n = max(1, int(math.ceil(dt / 0.01)))
        h = dt / n
        for _ in range(n):
            y = self.yaw_target - self._yaw_c
            self._yv += (-omega * omega * y - g * self._yv) * h + math.sqrt(2 * g * h) * omega * \
                self.yaw_std * self.rng.standard_normal()
            self.yaw_target += self._yv * h
        self.R_goal = self._R_at(self.yaw_target)

    # ------------------------------------------------------------------------------------------ wander
    def _wander(self, dt):
        """Advance the target by underdamped Langevin dynamics with stationary N(belief + prior mean, cov)."""
        omega = self.speed_rms / self._sigma
        g = self.damping
        n = max(1, int(math.ceil(dt / 0.01)))
        h = dt / n
        for _ in range(n):
            self._zv += (-omega * omega * self._z - g * self._zv) * h + math.sqrt(2 * g * h) * omega * \
                self.rng.standard_normal(2)
            self._z += self._zv * h
        self.target = self.sweep_centre + self._chol @ self._z

    # ------------------------------------------------------------------------------------------ step
    def step(self, t, state) -> TeacherOutput:
        """Hand wrench for the robot state at sim time ``t`` (s); see ``Teacher.step``."""
        dt, p, v, w, F, R = step_inputs(self, t, state)
        z_tool = R[:, 2]
        if dt > 0:
            a = dt / self.noise_tau
            self._fnoise += -a * self._fnoise + self.force_var * math.sqrt(2 * a) * self.rng.standard_normal()
        in_contact = F[2] > self.contact_force
        if self.phase == 0 and in_contact:
            self.phase, self._z_contact, self._contact_t = 1, float(p[2]), t
            self.target = p[:2].copy()
            self.belief = p[:2].copy()  # the wander is about where it touched down
        if self.phase == 1 and self.plug:
            if not self.rotating and p[2] < self._z_contact - self.drop_depth:
                # the bore is found, the key stands on the top face: hold x, y, turn
                self.rotating = True
                self.target = p[:2].copy()
                self._yaw_c = self.yaw_target
            if p[2] < self._z_contact - (self.geometry["key_low"] + 0.0015):
                self.phase, self.found = 2, True
                self.target = p[:2].copy()
            elif t - self._contact_t < self.give_up:
                if self.rotating:
                    self._wander_yaw(dt)
                else:
                    self._wander(dt)
        elif self.phase == 1:
            if p[2] < self._z_contact - self.drop_depth:
                self.phase, self.found = 2, True
                self.target = p[:2].copy()
            elif t - self._contact_t < self.give_up:
                self._wander(dt)
        # hand force at the handle; the resistance is collocated (handle velocity)
        r_handle = -self.tcp_offset * z_tool
        v_handle = v + cross(w, r_handle)
        push = (self.force if self.phase == 0 else self.press) * max(0.3, 1.0 + self._fnoise)
        force = np.zeros(3)
        force[2] = -push - self.d_hand * v_handle[2] * (1.0 if self.phase == 0 else 0.3)
        if self.phase == 0:
            force[:2] = -self.d_hand * v_handle[:2] + self.k_hand * (self.belief - p[:2])
        else:
            force[:2] = self.k_hand * (self.target - p[:2]) - self.d_hand * v_handle[:2]
        n = np.linalg.norm(force)
        self.intent = force / n if n > 1e-9 else np.array([0.0, 0.0, -1.0])
        e_R = 0.5 * (cross(R[:, 0], self.R_goal[:, 0]) + cross(R[:, 1], self.R_goal[:, 1])
                     + cross(R[:, 2], self.R_goal[:, 2]))
        w_ax = (w @ z_tool) * z_tool
        e_ax = (e_R @ z_tool) * z_tool
        k_ax, d_ax = (self.k_yaw, self.d_yaw) if self.plug else (self.k_axis, self.d_axis)
        torque = (self.k_rot * (e_R - e_ax) + k_ax * e_ax - self.d_rot * (w - w_ax) - d_ax * w_ax)
        speed = float(np.linalg.norm(v))
        if self.phase == 2 and self.spec.goal_reached(p, speed):
            self._goal_time += dt
        else:
            self._goal_time = 0.0
        if self._goal_time >= self.settle_time:
            self.done = True
        return TeacherOutput(np.concatenate([force, torque]), self.intent.copy(), int(self.phase), bool(self.done))


def run_search_demo(world, demo_index, seed, max_time=120.0, **kw):
    """One search demonstration in-process (:func:`lmc_sim_bridge.teaching.run_demo` with the
    :class:`SearchTeacher` and a time limit that fits a search); ``meta["done"]`` tells whether the teacher
    found the hole. ``world`` must be a search world."""
    return run_demo(SearchTeacher, world, demo_index, seed, max_time=max_time, **kw)
