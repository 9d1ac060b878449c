"""A person's hand on the handle: a dragged handle target turned into a force-limited spring-damper wrench.

Pure Python (no rclpy). A person teaching kinesthetically holds the handle (the flange, wrist side of the F/T
sensor) and moves it; here the person moves a *target* for the handle (a gizmo dragged on a web page) and the
hand is the spring-damper between that target and the real handle:

    F_spring = sat(K_p (p_target - p_handle), F_spring_max)
    F_hand   = sat(F_spring - D_p v_handle, F_max)
    T_hand   = sat(K_o e_R - D_o omega, T_max) - (p_handle - p_tcp) x F_hand

so the demonstration is physical: the arm moves only as the hand's force, the environment's contact forces
and the arm's inertia allow, and the wrist F/T sensor sees the contact forces but not the hand (the
simulator applies ``teacher_wrench`` at the handle). ``sat`` keeps a vector's direction and limits its norm:
dragging the target far below a plate presses with at most ``F_spring_max`` (a firm hand, not a press).

The orientation spring acts through the *tool point* (TCP): the hand's torque cancels the lever
``(p_handle - p_tcp) x F_hand`` of a push at the handle, so a firm push into a plate does not tip the tool
over; the torque that remains is the orientation spring-damper (held at the target orientation).

A hand that is not holding the handle (no target, or after :meth:`HandleTeacher.release`) pushes with
nothing: a zero wrench.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lmc_msgs_py.rotations import cross, orientation_error, quat_to_matrix


def saturate(v, limit):
    """``v`` scaled down to norm ``limit`` when longer (direction kept).

    Parameters
    ----------
    v : array, shape (3,)
    limit : float
        Largest norm, same unit as ``v``; ``inf`` = no limit.

    Returns
    -------
    array, shape (3,)
    """
    v = np.asarray(v, float)
    n = float(np.linalg.norm(v))
    return v * (limit / n) if n > limit else v


def handle_point(position_tcp, R, tcp_offset):
    """The handle (flange) position, world frame, m: ``tcp_offset`` m back along the tool axis from the TCP.

    Parameters
    ----------
    position_tcp : array, shape (3,)
    R : array, shape (3, 3)
        Tool orientation (column 2: the tool axis, pointing out of the tool).
    tcp_offset : float
        m from the flange to the TCP.
    """
    return np.asarray(position_tcp, float) - float(tcp_offset) * R[:, 2]


def hand_wrench(p_target, q_target, p_tcp, q_tcp, v_tcp, w, *, tcp_offset, k_p, d_p, f_spring_max, f_max,
                k_o, d_o, t_max):
    """The hand's wrench at the handle for one robot state (see the module docstring).

    Parameters
    ----------
    p_target : array, shape (3,)
        Where the hand wants the handle, world frame, m.
    q_target : array, shape (4,)
        Orientation the hand holds the tool at, quat_xyzw, world frame.
    p_tcp, v_tcp : array, shape (3,)
        TCP position (m) and velocity (m/s), world frame.
    q_tcp : array, shape (4,)
        Tool orientation, quat_xyzw, world frame.
    w : array, shape (3,)
        Angular velocity, world frame, rad/s.
    tcp_offset : float
        m from the handle (flange) to the TCP along the tool axis.
    k_p, d_p : float
        Hand stiffness (N/m) and damping (N s/m).
    f_spring_max, f_max : float
        N: the spring's largest pull, the hand's largest force in all.
    k_o, d_o : float
        Orientation stiffness (N m/rad) and damping (N m s/rad).
    t_max : float
        N m: the largest orientation torque.

    Returns
    -------
    wrench6 : array, shape (6,)
        Force (N) at the handle and torque (N m), world frame: a ``teacher_wrench``.
    """
    p_h = handle_point(p_tcp, quat_to_matrix(q_tcp), tcp_offset)
    r = p_h - np.asarray(p_tcp, float)  # TCP -> handle
    v_h = np.asarray(v_tcp, float) + cross(w, r)
    spring = saturate(k_p * (np.asarray(p_target, float) - p_h), f_spring_max)
    force = saturate(spring - d_p * v_h, f_max)
    torque = saturate(k_o * orientation_error(q_target, q_tcp) - d_o * np.asarray(w, float), t_max)
    # the push acts through the TCP: cancel the lever of a force applied at the handle
    torque = torque - cross(r, force)
    return np.concatenate([force, torque])


def relative_handle_target(p_master, p_master0, p_handle0, scale=1.0):
    """Teleoperation's relative pose mapping for the position: the handle target moves as the master moved
    since the clutch (thesis §3.2: "the end-effector pose ... changed similarly as the master's changed").

    Parameters
    ----------
    p_master : array, shape (3,)
        The master device now, world frame, m.
    p_master0, p_handle0 : array, shape (3,)
        The master and the robot's handle at the clutch (when the mapping was engaged), world frame, m.
    scale : float
        Motion scaling, robot metres per master metre.

    Returns
    -------
    array, shape (3,)
        ``p_handle0 + scale (p_master - p_master0)``, world frame, m.
    """
    return np.asarray(p_handle0, float) + float(scale) * (np.asarray(p_master, float) - np.asarray(p_master0, float))


@dataclass
class HandGains:
    """Gains and limits of the hand (see :func:`hand_wrench`): N/m, N s/m, N, N, N m/rad, N m s/rad, N m."""

    k_p: float = 300.0
    d_p: float = 60.0
    f_spring_max: float = 12.0
    f_max: float = 20.0
    k_o: float = 20.0
    d_o: float = 2.0
    t_max: float = 3.0

    def __post_init__(self):
        for name in ("k_p", "d_p", "f_spring_max", "f_max", "k_o", "d_o", "t_max"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: expected a finite number >= 0, got {v!r}")


class HandleTeacher:
    """A hand that holds the handle at a target the person sets (:meth:`hold`) until :meth:`release`.

    Parameters
    ----------
    tcp_offset : float
        m from the handle (flange) to the TCP.
    gains : HandGains, optional
    """

    def __init__(self, tcp_offset, gains=None):
        self.tcp_offset = float(tcp_offset)
        self.gains = gains or HandGains()
        self.target = None  # (p (3,), quat_xyzw (4,)) or None: hands off

    def hold(self, position, quat_xyzw):
        """Hold the handle at ``position`` (world, m) with the tool at ``quat_xyzw``. ValueError when not
        finite or the quaternion is not a rotation; the previous target is kept then."""
        p = np.asarray(position, float).reshape(-1)
        q = np.asarray(quat_xyzw, float).reshape(-1)
        if p.shape != (3,) or q.shape != (4,) or not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
            raise ValueError(f"handle target: expected a finite position (3) and quaternion (4), "
                             f"got {p}, {q}")
        n = float(np.linalg.norm(q))
        if n < 1e-6:
            raise ValueError(f"handle target: the quaternion {q} is not a rotation (norm {n:.3g})")
        self.target = (p, q / n)

    def release(self):
        """Let go: the next wrenches are zero."""
        self.target = None

    @property
    def holding(self):
        return self.target is not None

    def handle_of(self, position_tcp, quat_xyzw):
        """Where the handle is for this TCP pose (world, m)."""
        return handle_point(position_tcp, quat_to_matrix(np.asarray(quat_xyzw, float)), self.tcp_offset)

    def wrench(self, position, quat_xyzw, linear_velocity, angular_velocity):
        """The hand's ``teacher_wrench`` (6,) for one robot state (world frame, TCP pose and twist)."""
        if self.target is None:
            return np.zeros(6)
        g = self.gains
        p_t, q_t = self.target
        return hand_wrench(p_t, q_t, position, np.asarray(quat_xyzw, float),
                           linear_velocity, angular_velocity, tcp_offset=self.tcp_offset, k_p=g.k_p,
                           d_p=g.d_p, f_spring_max=g.f_spring_max, f_max=g.f_max, k_o=g.k_o, d_o=g.d_o,
                           t_max=g.t_max)
