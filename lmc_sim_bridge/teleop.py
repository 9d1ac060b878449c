"""Scripted teleoperated teaching: the operator moves a master device, the robot follows through a relative
pose mapping under a low impedance, without force feedback; the wrench is estimated from joint torques.

Thesis §3.2 (its Publication VII): a Panda teleoperated by moving a gravity-compensated Baxter arm, "programmed
in a relative way, such that the end-effector pose of Panda was changed similarly as the end-effector pose of
the Baxter changed", unidirectional (no force feedback), "the impedance of the Panda low enough", the
environment's wrench from the Panda's joint torque sensors instead of a wrist F/T sensor. Here:

* the operator (:class:`TeleopOperator`) takes the scenario of the world's kinesthetic teacher
  (:class:`~lmc_sim_bridge.teacher.Teacher`: start pose, intention, phases, goal) and moves the master
  along the intention at a stop-and-go speed, its direction wandering (Ornstein-Uhlenbeck). It sees the robot
  but feels nothing: when the robot lags the master by more than ``leash`` along the intention (stuck in
  contact, visible) it waits, and across the intention it keeps the master over the robot it sees;
* the relative mapping (:func:`relative_target`) puts the robot's equilibrium at its start pose plus the
  master's displacement (and rotation), and a Cartesian impedance (:func:`impedance_wrench`) drives the robot
  there: the robot's wrench command, not a hand on its handle;
* the recorded wrench is :class:`JointTorqueWrenchEstimator`'s: ``J^T w = tau_ext``,
  ``tau_ext = tau_model(q, qdot, qddot) - tau_measured`` solved in least squares (:func:`wrench_from_joint_torques`),
  with the joint torque sensors' white noise and a model error (each joint's gravity torque off by a fixed
  relative amount drawn per demonstration, which a tare at the start removes only at the start pose).

:func:`run_teleop_demo` runs one demonstration in-process (World + operator, 1 kHz physics, 500 Hz samples) and
returns a :class:`~lmc_msgs_py.demo.Demo` with the estimated wrench (the F/T sensor's reading in ``meta``);
``lmc record-demos --teacher teleop`` writes such demonstrations as bags. Pure Python besides PyBullet (no rclpy).
"""
from __future__ import annotations

import math

import numpy as np

from lmc_msgs_py.demo import Demo
from lmc_msgs_py.rotations import cross
from lmc_sim_bridge.teacher import Teacher, _perp_basis
from lmc_sim_bridge.teaching import demo_rng, rotation_matrix
from lmc_sim_bridge.worlds import get_world, goal_test

TELEOP_WORLDS = ("valley", "funnel", "free", "table")
"""Worlds whose scenario the teleoperator can drive (translational intentions; the others turn or twist the
tool on purpose, which this operator does not do)."""


# ------------------------------------------------------------------------------------------ pure math
def wrench_from_joint_torques(jacobian, tau_ext, damping=1e-6):
    """The TCP wrench whose joint torques ``J^T w`` are closest to ``tau_ext`` (damped least squares).

    Parameters
    ----------
    jacobian : array, shape (6, n)
        TCP Jacobian, world axes (rows: linear velocity m/s, angular velocity rad/s per joint rate rad/s).
    tau_ext : array, shape (n,)
        Joint torques the environment causes, N m.
    damping : float
        Tikhonov term on ``J J^T`` (m^2, dimensionally mixed like the Jacobian), keeps the solve finite near a
        singularity.

    Returns
    -------
    wrench : array, shape (6,)
        Force (N, world axes) and torque (N m, world axes, about the TCP) the environment applies to the tool.
    """
    J = np.asarray(jacobian, float)
    return np.linalg.solve(J @ J.T + damping * np.eye(6), J @ np.asarray(tau_ext, float))


def relative_target(p_master, R_master, p_master0, R_master0, p_robot0, R_robot0):
    """The robot's equilibrium pose under a relative pose mapping: its start pose moved as the master moved.

    Parameters
    ----------
    p_master, p_master0 : array, shape (3,)
        Master position now and when teleoperation began, m (master base frame, aligned with the world).
    R_master, R_master0 : array, shape (3, 3)
        Master orientation now and at the beginning (maps master tool to base coordinates).
    p_robot0, R_robot0 : array, shape (3,), (3, 3)
        Robot TCP pose at the beginning, world frame.

    Returns
    -------
    p_ref : array, shape (3,)
        ``p_robot0 + (p_master - p_master0)``, world, m.
    R_ref : array, shape (3, 3)
        ``(R_master R_master0^T) R_robot0``: the master's rotation since the beginning, in world axes, applied to
        the robot's start orientation.
    """
    p_ref = np.asarray(p_robot0, float) + (np.asarray(p_master, float) - np.asarray(p_master0, float))
    R_ref = np.asarray(R_master, float) @ np.asarray(R_master0, float).T @ np.asarray(R_robot0, float)
    return p_ref, R_ref


def impedance_wrench(p_ref, R_ref, p, R, v, w, stiffness, damping, rot_stiffness, rot_damping):
    """Cartesian impedance wrench (METHODS eq. 2.3) toward a reference pose, world frame at the TCP.

    Parameters
    ----------
    p_ref, p : array, shape (3,)
        Reference and actual TCP position, world, m.
    R_ref, R : array, shape (3, 3)
        Reference and actual TCP orientation (TCP to world).
    v, w : array, shape (3,)
        TCP linear (m/s) and angular (rad/s) velocity, world.
    stiffness, damping : float
        Isotropic translational K (N/m) and D (N s/m).
    rot_stiffness, rot_damping : float
        Isotropic rotational K_o (N m/rad) and D_o (N m s/rad).

    Returns
    -------
    wrench : array, shape (6,)
        ``[K (p_ref - p) - D v; K_o e_R - D_o w]``, ``e_R`` the small-angle rotation vector from ``R`` to ``R_ref``.
    """
    R, R_ref = np.asarray(R, float), np.asarray(R_ref, float)
    e_R = 0.5 * (cross(R[:, 0], R_ref[:, 0]) + cross(R[:, 1], R_ref[:, 1]) + cross(R[:, 2], R_ref[:, 2]))
    F = stiffness * (np.asarray(p_ref, float) - np.asarray(p, float)) - damping * np.asarray(v, float)
    T = rot_stiffness * e_R - rot_damping * np.asarray(w, float)
    return np.concatenate([F, T])


# ------------------------------------------------------------------------------------------ estimator
class JointTorqueWrenchEstimator:
    """External wrench from joint torques, as a robot without a wrist F/T sensor estimates it.

    ``tau_ext = ID(q, qdot, qddot) + eps (.) g(q) - (tau_applied + n)``, ``J^T w = tau_ext``: ``ID`` the
    inverse dynamics (PyBullet's, of the simulated arm and tool), ``qddot`` the finite difference of the joint
    velocities over the step, ``g(q)`` the gravity torque, ``eps`` per joint ~ N(0, ``gravity_error``^2) fixed
    for the estimator's life (the model's mass error), ``n`` ~ N(0, ``torque_noise``^2) per joint and sample
    (the torque sensors). :meth:`tare` zeroes the estimate at rest, as the robot's own reset does.

    Parameters
    ----------
    robot : lmc_sim_bridge.physics.Robot
    rng : numpy.random.Generator
    torque_noise : float
        Joint torque sensor noise, N m (standard deviation per joint and sample).
    gravity_error : float
        Relative error of the model's gravity torque per joint (standard deviation; 0.03 = 3 %).
    """

    def __init__(self, robot, rng, torque_noise=0.05, gravity_error=0.03):
        self.robot = robot
        self.rng = rng
        self.torque_noise = float(torque_noise)
        self.eps = float(gravity_error) * rng.standard_normal(7)
        c = robot.world.client
        self._id = lambda q, qd, qdd: np.array(c.calculateInverseDynamics(robot.body, list(q), list(qd), list(qdd)))
        self._bias = np.zeros(6)

    def raw(self, q, qd, qd_next, tau_applied, jacobian, dt):
        """Wrench estimate (6,) of one physics step: state ``q``, ``qd`` before it, ``qd_next`` after it,
        ``tau_applied`` during it (N m), ``jacobian`` (6, 7) at ``q``, ``dt`` s; before the tare."""
        q, qd = np.asarray(q, float), np.asarray(qd, float)
        qdd = (np.asarray(qd_next, float) - qd) / dt
        zeros = [0.0] * len(q)
        tau_model = self._id(q, qd, qdd) + self.eps * self._id(q, zeros, zeros)
        tau_meas = np.asarray(tau_applied, float) + self.torque_noise * self.rng.standard_normal(len(q))
        return wrench_from_joint_torques(jacobian, tau_model - tau_meas)

    def tare(self, wrench_at_rest):
        """Take ``wrench_at_rest`` (6,) as the estimator's zero from now on."""
        self._bias = np.asarray(wrench_at_rest, float).copy()

    def estimate(self, *args):
        """:meth:`raw` minus the tare."""
        return self.raw(*args) - self._bias


# ------------------------------------------------------------------------------------------ operator
class TeleopOperator:
    """The scripted operator at the master device for one demonstration of ``spec``'s scenario.

    Parameters
    ----------
    spec : WorldSpec or str
        The world (one of :data:`TELEOP_WORLDS`).
    demo_index : int
        As the kinesthetic teacher's (start above one plate or the other ...).
    rng : numpy.random.Generator
    speed : float
        Nominal master speed, m/s.
    speed_var : float
        Relative standard deviation of the stop-and-go speed (slowly varying; clipped at 0).
    noise_deg, noise_tau : float
        Direction wander of the master's motion: standard deviation, deg, and correlation time, s.
    leash : float
        m; the operator waits while the master's mapped position leads the robot along the intention by more
        than this (it sees the robot stop; it feels no force).
    track_gain : float
        1/s; across the intention the operator moves the master toward the robot it sees (visual tracking), so
        the robot's slide along a surface does not stretch the impedance sideways.
    teacher_params : dict
        Given to the kinesthetic :class:`~lmc_sim_bridge.teacher.Teacher` whose scenario is driven.
    """

    def __init__(self, spec, demo_index, rng, *, speed=0.03, speed_var=0.4, noise_deg=5.0, noise_tau=0.4,
                 leash=0.015, track_gain=2.0, **teacher_params):
        spec = get_world(spec)
        if spec.geometry["kind"] not in TELEOP_WORLDS:
            raise ValueError(f"teleop teacher: world {spec.name!r} is not supported; teleop worlds: "
                             f"{', '.join(TELEOP_WORLDS)}")
        self.scenario = Teacher(spec, demo_index, rng, **teacher_params)
        self.spec = spec
        self.rng = rng
        self.start_pose = self.scenario.start_pose
        self.speed, self.speed_var = float(speed), float(speed_var)
        self.noise_sigma = math.tan(math.radians(noise_deg))
        self.noise_tau, self.leash, self.track_gain = float(noise_tau), float(leash), float(track_gain)
        self.p_master = np.asarray(self.start_pose[0], float).copy()  # master base = world axes, poses matched
        self._noise = np.zeros(2)
        self._snoise = 0.0
        self._t_prev = None
        self._goal_time = 0.0
        self.done = False

    def step(self, t, state):
        """Advance the master to time ``t`` (s) seeing ``state`` (a RobotState); returns (p_master (3,), intent
        (3,), phase int, done bool)."""
        dt = 0.0 if self._t_prev is None else max(0.0, t - self._t_prev)
        self._t_prev = t
        p = np.asarray(state.position_world, float)
        # the scenario's phase logic (it watches the robot as the operator does); scale < 1 where the
        # kinesthetic teacher eases off near its goal, so the master slows there too
        scale = self.scenario._update_phase(p, state.linear_velocity_world, state.force_world, dt)
        d = self.scenario.intent
        if dt > 0:
            a = dt / self.noise_tau
            k = math.sqrt(2 * a)
            self._noise += -a * self._noise + self.noise_sigma * k * self.rng.standard_normal(2)
            self._snoise += -a * self._snoise + self.speed_var * k * self.rng.standard_normal()
        e1, e2 = _perp_basis(d)
        d_noisy = d + self._noise[0] * e1 + self._noise[1] * e2
        d_noisy /= np.linalg.norm(d_noisy)
        speed = float(np.linalg.norm(state.linear_velocity_world))
        if goal_test(self.spec, p, speed, state.quat_xyzw, float(np.linalg.norm(state.angular_velocity_world))):
            self._goal_time += dt
        else:
            self._goal_time = 0.0
        self.done = self._goal_time >= self.scenario.settle_time
        # mapped master position vs robot (the poses were matched at the start: one frame)
        gap = p - self.p_master
        if not self.done:
            lead = -float(gap @ d)
            step = scale * self.speed * max(0.0, 1.0 + self._snoise) * d_noisy if lead < self.leash else 0.0
            # the operator watches the robot and keeps the master over it across the intention (visual tracking)
            self.p_master = self.p_master + dt * (step + self.track_gain * (gap - (gap @ d) * d))
        return self.p_master.copy(), d.copy(), int(self.scenario.phase), bool(self.done)


# ------------------------------------------------------------------------------------------ demo loop
TELEOP_IMPEDANCE = {"stiffness": 300.0, "damping": 40.0, "rot_stiffness": 20.0, "rot_damping": 1.5}
"""The robot's impedance while teleoperated (N/m, N s/m, N m/rad, N m s/rad): low, as the thesis set the
Panda's, so that contact without force feedback stays gentle (300 N/m x the 15 mm leash = 4.5 N)."""


def run_teleop_demo(world_name, demo_index, seed, max_time=15.0, *, sample_rate=500.0, torque_noise=0.05,
                    gravity_error=0.03, impedance=None, robot_spec=None, **operator_params):
    """One teleoperated demonstration without ROS: World + :class:`TeleopOperator`, 1 kHz physics, samples
    (and impedance updates) at ``sample_rate`` Hz.

    Parameters
    ----------
    world_name : str
        One of :data:`TELEOP_WORLDS`.
    demo_index, seed : int
        The demonstration (its random generator: :func:`~lmc_sim_bridge.teaching.demo_rng`).
    max_time : float
        Sim seconds at most.
    torque_noise, gravity_error : float
        :class:`JointTorqueWrenchEstimator` settings.
    impedance : dict, optional
        Overrides of :data:`TELEOP_IMPEDANCE`.
    robot_spec : RobotSpec, optional
    operator_params : dict
        :class:`TeleopOperator` keywords (speed, noise_deg, leash, and the kinesthetic teacher's).

    Returns
    -------
    Demo
        ``force_world`` / ``torque_world``: the joint-torque estimate (environment -> tool, world, at the TCP);
        ``intent_world`` / ``phase`` the operator's; ``meta``: world, demo_index, seed, done, duration,
        ``teacher: "teleop"``, ``ft_wrench_truth`` (n, 6) the wrist F/T sensor's reading for comparison,
        ``master_position`` (n, 3), ``geometry``.
    """
    from lmc_sim_bridge.physics import RobotSpec, World

    spec = get_world(world_name)
    imp = {**TELEOP_IMPEDANCE, **(impedance or {})}
    rng = demo_rng(seed, demo_index)
    operator = TeleopOperator(spec, demo_index, rng, **operator_params)
    world = World(spec, robots=(robot_spec or RobotSpec(),))
    try:
        robot = world.robots[0]
        p0, q0 = operator.start_pose
        robot.reset(p0, q0)
        est = JointTorqueWrenchEstimator(robot, np.random.default_rng([int(seed), int(demo_index), 7]),
                                         torque_noise=torque_noise, gravity_error=gravity_error)
        steps = max(1, int(round(1.0 / (sample_rate * world.dt))))
        s = robot.state()
        R0 = rotation_matrix(s.quat_xyzw)
        p_robot0, p_master0 = np.asarray(s.position_world, float), operator.p_master.copy()
        robot.set_wrench_command(impedance_wrench(p_robot0, R0, s.position_world, R0, s.linear_velocity_world,
                                                  s.angular_velocity_world, **imp))

        est.tare(np.mean([est.raw(*_step_args(robot, world)) for _ in range(20)], axis=0))  # at rest, holding
        t0 = world.t
        rows = []
        w_est = np.zeros(6)
        while True:
            s = robot.state()
            p_m, intent, phase, done = operator.step(world.t - t0, s)
            rows.append((world.t - t0, s.position_world, s.quat_xyzw, w_est[:3].copy(), w_est[3:].copy(), intent,
                         phase, np.concatenate([s.force_world, s.torque_world]), p_m))
            if done or world.t - t0 >= max_time:
                break
            p_ref, R_ref = relative_target(p_m, np.eye(3), p_master0, np.eye(3), p_robot0, R0)
            robot.set_wrench_command(impedance_wrench(p_ref, R_ref, s.position_world, rotation_matrix(s.quat_xyzw),
                                                      s.linear_velocity_world, s.angular_velocity_world, **imp))
            for _ in range(steps):
                w_est = est.estimate(*_step_args(robot, world))
        cols = list(zip(*rows))
        return Demo(t=np.array(cols[0]), position_world=np.array(cols[1]), quat_xyzw=np.array(cols[2]),
                    force_world=np.array(cols[3]), torque_world=np.array(cols[4]), intent_world=np.array(cols[5]),
                    phase=np.array(cols[6], dtype=int), name=f"{spec.name}_{demo_index}_seed{seed}_teleop",
                    meta={"world": spec.name, "demo_index": int(demo_index), "seed": int(seed), "teacher": "teleop",
                          "done": bool(operator.done), "duration": float(cols[0][-1]),
                          "ft_wrench_truth": np.array(cols[7]), "master_position": np.array(cols[8]),
                          "torque_noise": float(torque_noise), "gravity_error": float(gravity_error),
                          "geometry": world.task_geometry()})
    finally:
        world.close()


def _step_args(robot, world):
    """One physics step; the arguments of :meth:`JointTorqueWrenchEstimator.raw` that describe it."""
    st = robot.state()
    q, qd, J = st.q, st.qdot, robot.jacobian()
    world.step(1)
    return q, qd, robot.state().qdot, robot.applied_torques(), J, world.dt
