"""PyBullet physics of a torque-controlled KUKA iiwa with a wrist F/T sensor (FRI-like, zero stiffness).

One :class:`World` = one ``BulletClient`` (passed explicitly, no global client), the static bodies of a
:class:`~lmc_sim_bridge.worlds.WorldSpec` and one or more :class:`Robot`. Every 1 ms step each robot gets

    tau = J_tcp^T (w_cmd + w_teacher moved to the TCP - D_rot omega) + ID(q, qdot, 0) + N^T (-D_null qdot)

(METHODS eq. 2.5): ``ID`` is PyBullet's inverse dynamics (gravity + Coriolis of arm and tool), ``N^T`` the
dynamically consistent null-space projector (refreshed every ``null_refresh`` steps). The teacher's wrench
acts at the handle (the flange, wrist side of the sensor), so the F/T sensor does not see it (METHODS eq. 3.1).

A robot with ``command_interface="velocity"`` takes a twist instead (a velocity-controlled arm, eq. 2.4): the
twist command, delayed by ``command_delay`` and passed through a first-order lag of time constant
``velocity_lag``, becomes joint velocities ``qdot_ref = J^+ [v; w]`` (damped least squares) that PyBullet's
joint velocity motors track, each limited to ``servo_torque_limit``, on top of ``ID(q, qdot, 0)``. With no
lag and no delay that is an ideal inner loop (the motors reach the reference within a step unless a limit or a
contact stops them). The F/T sensor can carry a noise model (:mod:`lmc_sim_bridge.sensor_noise`), and the
world's static bodies a soft contact (``contact_stiffness``, ``contact_damping``).

The hot loop avoids numpy on tiny arrays (numpy's per-call overhead on 3- and 4-vectors costs more than the
arithmetic): plain floats and tuples, one PyBullet call per quantity, bound to the client id.
"""
from __future__ import annotations

import collections
import contextlib
import functools
import math
import os
import sys
import tempfile
from dataclasses import dataclass, field

import numpy as np
import pybullet
from pybullet_utils import bullet_client

from lmc_msgs_py.rotations import cross_tuple, quat_to_matrix_tuple
from lmc_sim_bridge.moving_bodies import add_moving_body, body_pose
from lmc_sim_bridge.robots import ARM_MODELS, arm_urdf_text, get_arm_model
from lmc_sim_bridge.sensor_noise import FTNoise, NoiseSpec
from lmc_sim_bridge.worlds import ToolSpec, WorldSpec, get_world, perturbed

GRAVITY = (0.0, 0.0, -9.81)
FLANGE_Z = 0.045  # lbr_iiwa_link_7 frame -> flange face (link_7.stl ends at z = 0.0450)
ARM_JOINT_NAMES = [f"lbr_iiwa_joint_{i}" for i in range(1, 8)]
_EYE7 = np.eye(7)
_EPS_EYE6 = 1e-9 * np.eye(6)
REST_Q = ARM_MODELS["iiwa"].rest_q  # elbow up, tool pointing down in front of the base
MAX_REACH = 2.0  # m from the base: beyond every TCP pose of the iiwa (0.8 m flange reach) with any tool
MAX_TOOL_MASS = 20.0  # kg: beyond the iiwa 14's payload (14 kg)
MAX_TCP_OFFSET = 1.0  # m from the flange
MAX_DT = 0.01  # s, the longest physics step (the control and the F/T sensor assume ~1 ms)
IIWA14_TORQUE_LIMITS = ARM_MODELS["iiwa"].torque_limits  # N m, KUKA LBR iiwa 14 R820 data sheet
COMMAND_INTERFACES = ("wrench", "velocity")
SERVO_ZETA = 1.0  # damping ratio of the joint velocity servo (critically damped: no overshoot)


@dataclass
class RobotSpec:
    """One robot in a world.

    namespace : ROS namespace of its topics ("" = none).
    base_position, base_quat_xyzw : base pose, world frame.
    tcp_offset : flange -> TCP along the tool, m; None = the world's tool default.
    tool_mass : kg, COM half-way along the tool.
    tool : tool shape; None = the world's (ball tool; the capsule peg in peg_hole).
    null_damping : null-space joint damping D_null, N m s/rad. 1.0 stops the null-space motion left after a
        release (TCP drift ~0.5 mm / 5 s measured; 0 leaves it drifting).
    rot_damping : damping on the TCP angular velocity, N m s/rad (robot side, the sensor does not see it);
        keeps the free tool from slowly turning.
    lin_damping : damping on the TCP velocity, N s/m (robot side); 0 = pure FRI-like zero stiffness.
    model : the arm, ``"iiwa"`` or ``"panda"`` (:mod:`lmc_sim_bridge.robots`).
    rest_q : seed and null-space target of the IK in :meth:`Robot.reset`, rad; None = the model's.
    hold_stiffness, hold_damping : (translational N/m, rotational N m/rad), (N s/m, N m s/rad) of hold().
    max_command_force, max_command_torque : the largest force norm (N) and torque norm (N m) of a wrench
        command and of a teacher wrench; a larger one is scaled down to it, direction kept
        (:func:`clamp_wrench`). 200 N / 30 N m: far above what a controller asks in a valid run (the executor
        saturates at 30 N / 3 N m by default, a teacher pushes ~10 N), low enough that a wrong command
        (1e9 N) cannot throw the arm.
    command_interface : "wrench" (FRI-like torque robot, wrench_command) or "velocity" (twist_command tracked
        by joint velocity motors; see the module doc).
    velocity_lag : s, time constant of the first-order lag between the twist command and the joint velocity
        reference (velocity mode; 0 = none, e.g. 0.1 for a hydraulic-like arm).
    command_delay : s a twist command waits before it takes effect (velocity mode; 0 = none).
    servo_torque_limit : N m per joint, the most the joint velocity servo may apply (velocity mode); None = the
        model's torque limits.
    servo_bandwidth : rad/s, natural frequency of the joint velocity servo (critically damped PD on the
        integrated reference through the mass matrix); 0 = PyBullet's joint velocity motors instead (rigid:
        against a rigid contact eq. 2.4 then chatters, docs/VELOCITY.md).
    max_command_speed, max_command_angular_speed : m/s and rad/s, the largest twist command norms; a larger
        one is scaled down to them like a wrench command.
    ft_noise : :class:`~lmc_sim_bridge.sensor_noise.NoiseSpec` of the F/T sensor, or None (noise-free).
    joint_static_friction : N m, static (Coulomb) friction of joints 1..7, one number for all or 7; 0 = none
        (the default). Modelled by PyBullet's joint velocity motors with target 0 and this as their force
        limit: a joint stays still until the torque on it exceeds the limit (wrench robots only: a velocity
        robot uses the motors to track its reference).
    joint_viscous_friction : N m s/rad, viscous friction of joints 1..7 (one number or 7), -b qdot in the
        torque; 0 = none (the default).
    rotor_inertia : kg m^2 added about the joint axis of joints 1..7 (the motors' reflected inertia, which
        the URDF leaves out). The wrist matters: without it the last link and tool have ~3e-4 kg m^2 about
        the tool axis, so a 500 Hz controller's rotational damping of 2 N m s/rad (critical for 20 N m/rad at
        0.05 kg m^2) is unstable there (D T / I > 2) and spun the tool at 3 rad/s in the executor.
    """

    namespace: str = ""
    base_position: tuple = (0.0, 0.0, 0.0)
    base_quat_xyzw: tuple = (0.0, 0.0, 0.0, 1.0)
    tcp_offset: float | None = None
    tool_mass: float = 0.6
    tool: ToolSpec | None = None
    null_damping: float = 1.0
    rot_damping: float = 0.2
    lin_damping: float = 0.0
    model: str = "iiwa"
    rest_q: tuple | None = None
    hold_stiffness: tuple = (3000.0, 60.0)
    hold_damping: tuple = (150.0, 3.0)
    rotor_inertia: tuple = (0.0, 0.0, 0.0, 0.0, 0.02, 0.02, 0.02)
    max_command_force: float = 200.0
    max_command_torque: float = 30.0
    command_interface: str = "wrench"
    velocity_lag: float = 0.0
    command_delay: float = 0.0
    servo_torque_limit: tuple | None = None
    servo_bandwidth: float = 30.0
    max_command_speed: float = 0.5
    max_command_angular_speed: float = 2.0
    ft_noise: NoiseSpec | None = None
    joint_static_friction: float | tuple = 0.0
    joint_viscous_friction: float | tuple = 0.0

    def __post_init__(self):
        """ValueError naming a setting no robot can have (refused in one line by the sim node)."""
        arm = get_arm_model(self.model)
        self.rest_q = tuple(arm.rest_q if self.rest_q is None else self.rest_q)
        if self.servo_torque_limit is None:
            self.servo_torque_limit = arm.torque_limits
        if self.command_interface not in COMMAND_INTERFACES:
            raise ValueError(f"command_interface: expected one of {', '.join(COMMAND_INTERFACES)}, got "
                             f"{self.command_interface!r}")
        for name, v, most, unit in (("velocity_lag", self.velocity_lag, 10.0, "s"),
                                    ("command_delay", self.command_delay, 10.0, "s"),
                                    ("servo_bandwidth", self.servo_bandwidth, 500.0, "rad/s")):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 <= v <= most):
                raise ValueError(f"{name}: expected a number in [0, {most:g}] ({unit}), got {v!r}")
        lim = tuple(self.servo_torque_limit)
        if len(lim) != 7 or not all(isinstance(v, (int, float)) and math.isfinite(v) and v > 0 for v in lim):
            raise ValueError(f"servo_torque_limit: expected 7 numbers > 0 (N m), got {lim!r}")
        for name in ("joint_static_friction", "joint_viscous_friction"):
            joint_friction(getattr(self, name), name)
        if self.command_interface == "velocity" and any(joint_friction(self.joint_static_friction)):
            raise ValueError("joint_static_friction: only for a wrench robot (a velocity robot's joint motors "
                             "track its reference), got a velocity robot with static friction")
        if self.ft_noise is not None and not isinstance(self.ft_noise, NoiseSpec):
            raise ValueError(f"ft_noise: expected a NoiseSpec or None, got {type(self.ft_noise).__name__}")
        checks = [("max_command_force", self.max_command_force, math.inf, "N"),
                  ("max_command_torque", self.max_command_torque, math.inf, "N m"),
                  ("max_command_speed", self.max_command_speed, math.inf, "m/s"),
                  ("max_command_angular_speed", self.max_command_angular_speed, math.inf, "rad/s"),
                  ("tool_mass", self.tool_mass, MAX_TOOL_MASS, "kg")]
        if self.tcp_offset is not None:
            checks.append(("tcp_offset", self.tcp_offset, MAX_TCP_OFFSET, "m"))
        for name, v, most, unit in checks:
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 < v <= most):
                limit = f" and at most {most:g} {unit}" if most < math.inf else f" ({unit})"
                raise ValueError(f"{name}: expected a number > 0{limit}, got {v!r}")


def joint_friction(value, name="joint friction"):
    """A joint friction setting as 7 floats >= 0: one number for every joint, or 7.

    ValueError naming ``name`` for anything else (negative, not finite, the wrong count)."""
    vals = [value] * 7 if isinstance(value, (int, float)) else list(value)
    if len(vals) != 7 or not all(isinstance(v, (int, float)) and math.isfinite(v) and v >= 0 for v in vals):
        raise ValueError(f"{name}: expected one number or 7 numbers >= 0 (per joint), got {value!r}")
    return [float(v) for v in vals]


@dataclass
class RobotState:
    """Robot state after the latest step (world frame; wrench = environment -> tool at the TCP, tool gravity
    and inertia removed, sensor bias subtracted)."""

    t: float
    position_world: np.ndarray
    quat_xyzw: np.ndarray
    linear_velocity_world: np.ndarray
    angular_velocity_world: np.ndarray
    force_world: np.ndarray
    torque_world: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    joint_names: list = field(default_factory=lambda: list(ARM_JOINT_NAMES))  # the iiwa's unless given

    @property
    def wrench_world(self) -> np.ndarray:
        return np.concatenate([self.force_world, self.torque_world])


def _clamp3(v, limit):
    """``v`` (3 floats) scaled down to norm ``limit`` if longer; (vector, clamped?). Exact for any finite
    input: the norm is taken of ``v`` divided by its largest component (1e308 would overflow)."""
    m = max(abs(v[0]), abs(v[1]), abs(v[2]))
    if m == 0.0:
        return v, False
    u = (v[0] / m, v[1] / m, v[2] / m)
    n = math.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
    if m * n <= limit:
        return v, False
    k = limit / n
    return [u[0] * k, u[1] * k, u[2] * k], True


def clamp_wrench(w6, max_force, max_torque):
    """A wrench (6 finite floats) with its force scaled down to norm ``max_force`` and its torque to
    ``max_torque`` where longer (directions kept); returns (list of 6, clamped?)."""
    f, cf = _clamp3(w6[:3], max_force)
    t, ct = _clamp3(w6[3:], max_torque)
    return list(f) + list(t), cf or ct


# ------------------------------------------------------------------------------------------- URDF
def tool_urdf_xml(tool: ToolSpec, tcp_offset: float, mass: float, parent="lbr_iiwa_link_7", flange_z=FLANGE_Z) -> str:
    """The F/T sensor joint and the tool link, to append to an arm's URDF (the iiwa's by default: ``parent``
    link, flange ``flange_z`` m along its z). Tool frame = flange frame."""
    if tool.kind == "ball":
        r, rs = tool.radius, tool.shaft_radius
        shapes = (f'<collision><origin xyz="0 0 {tcp_offset / 2}"/><geometry><cylinder radius="{rs}" '
                  f'length="{tcp_offset}"/></geometry></collision>'
                  f'<collision><origin xyz="0 0 {tcp_offset}"/><geometry><sphere radius="{r}"/></geometry>'
                  f'</collision>')
        visual = (f'<visual><origin xyz="0 0 {tcp_offset / 2}"/><geometry><cylinder radius="{rs}" '
                  f'length="{tcp_offset}"/></geometry></visual>'
                  f'<visual><origin xyz="0 0 {tcp_offset}"/><geometry><sphere radius="{r}"/></geometry>'
                  f'</visual>')
        rad = rs
    elif tool.kind == "peg":
        r = tool.radius
        lc = tcp_offset - r  # straight part from the flange; hemispherical tip ends at tcp_offset
        shapes = (f'<collision><origin xyz="0 0 {lc / 2}"/><geometry><capsule radius="{r}" length="{lc}"/>'
                  f'</geometry></collision>')
        visual = (f'<visual><origin xyz="0 0 {lc / 2}"/><geometry><capsule radius="{r}" length="{lc}"/>'
                  f'</geometry></visual>')
        rad = r
    elif tool.kind == "flat_peg":  # a plain cylinder with a flat end face (no rounding); TCP = end face centre
        r = tool.radius
        shapes = (f'<collision><origin xyz="0 0 {tcp_offset / 2}"/><geometry><cylinder radius="{r}" '
                  f'length="{tcp_offset}"/></geometry></collision>')
        visual = (f'<visual><origin xyz="0 0 {tcp_offset / 2}"/><geometry><cylinder radius="{r}" '
                  f'length="{tcp_offset}"/></geometry></visual>')
        rad = r
    elif tool.kind == "lug_peg":  # capsule peg + one box lug along the tool's +x (coupler world)
        r = tool.radius
        lc = tcp_offset - r
        lx = r - 0.001 + 0.5 * (tool.lug_length + 0.001)  # lug from 1 mm inside the peg to lug_length out
        lug = (f'<origin xyz="{lx} 0 {tcp_offset - tool.lug_height}"/><geometry><box size="'
               f'{tool.lug_length + 0.001} {2 * tool.lug_half_width} {2 * tool.lug_half_height}"/></geometry>')
        shapes = (f'<collision><origin xyz="0 0 {lc / 2}"/><geometry><capsule radius="{r}" length="{lc}"/>'
                  f'</geometry></collision><collision>{lug}</collision>')
        visual = (f'<visual><origin xyz="0 0 {lc / 2}"/><geometry><capsule radius="{r}" length="{lc}"/>'
                  f'</geometry></visual><visual>{lug}</visual>')
        rad = r
    elif tool.kind == "keyed_peg":  # flat_peg + one box key along the tool's +x (plug_socket world)
        r = tool.radius
        kx = r - 0.001 + 0.5 * (tool.key_length + 0.001)  # key from 1 mm inside the peg to key_length out
        kz = tcp_offset - tool.key_low - tool.key_half_height
        key = (f'<origin xyz="{kx} 0 {kz}"/><geometry><box size="{tool.key_length + 0.001} '
               f'{2 * tool.key_half_width} {2 * tool.key_half_height}"/></geometry>')
        shapes = (f'<collision><origin xyz="0 0 {tcp_offset / 2}"/><geometry><cylinder radius="{r}" '
                  f'length="{tcp_offset}"/></geometry></collision><collision>{key}</collision>')
        visual = (f'<visual><origin xyz="0 0 {tcp_offset / 2}"/><geometry><cylinder radius="{r}" '
                  f'length="{tcp_offset}"/></geometry></visual><visual>{key}</visual>')
        rad = r
    elif tool.kind == "compound":  # boxes in the tool frame (worlds/dual_arm.py's bore part)
        parts = [f'<origin xyz="{b.xyz[0]} {b.xyz[1]} {b.xyz[2]}" rpy="{b.rpy[0]} {b.rpy[1]} {b.rpy[2]}"/>'
                 f'<geometry><box size="{2 * b.half_extents[0]} {2 * b.half_extents[1]} '
                 f'{2 * b.half_extents[2]}"/></geometry>' for b in tool.boxes]
        shapes = "".join(f"<collision>{part}</collision>" for part in parts)
        visual = "".join(f"<visual>{part}</visual>" for part in parts)
        rad = tool.radius
    else:
        raise ValueError(f"tool kind {tool.kind!r}: expected 'ball', 'peg', 'flat_peg', 'lug_peg', "
                         f"'keyed_peg' or 'compound'")
    L = tcp_offset
    ixx = mass * (L * L / 12 + rad * rad / 4)
    izz = mass * rad * rad / 2
    return f"""
  <joint name="ft_sensor_joint" type="fixed">
    <parent link="{parent}"/>
    <child link="tool_link"/>
    <origin rpy="0 0 0" xyz="0 0 {flange_z}"/>
  </joint>
  <link name="tool_link">
    <inertial><origin rpy="0 0 0" xyz="0 0 {L / 2}"/><mass value="{mass}"/>
      <inertia ixx="{ixx}" ixy="0" ixz="0" iyy="{ixx}" iyz="0" izz="{izz}"/></inertial>
    {visual}
    {shapes}
  </link>
"""


def write_robot_urdf(tool: ToolSpec, tcp_offset: float, mass: float, directory: str, model="iiwa") -> str:
    """The arm's URDF from pybullet_data (:func:`lmc_sim_bridge.robots.arm_urdf_text`: mesh paths absolute,
    joint damping zeroed, cut after the arm) + sensor joint + tool; returns its path in ``directory``."""
    arm = get_arm_model(model)
    text = (arm_urdf_text(arm) + tool_urdf_xml(tool, tcp_offset, mass, parent=arm.flange_link,
                                               flange_z=arm.flange_z) + "</robot>\n")
    path = os.path.join(directory, f"{arm.name}_{tool.kind}_{tcp_offset:.4f}_{mass:.3f}.urdf")
    with open(path, "w") as f:
        f.write(text)
    return path


# ------------------------------------------------------------------------------------ small float math
def rotation_error(R_desired, R):
    """Rotation vector (approx., exact direction, |.| = sin(angle)) taking R to R_desired, world frame."""
    e = [0.0, 0.0, 0.0]
    for i in range(3):
        c = cross_tuple((R[0][i], R[1][i], R[2][i]), (R_desired[0][i], R_desired[1][i], R_desired[2][i]))
        e[0] += 0.5 * c[0]
        e[1] += 0.5 * c[1]
        e[2] += 0.5 * c[2]
    return e


def _rows_rotated(R, J3):
    """``R @ J3`` for a rotation R (3 rows of 3 floats) and a 3 x n Jacobian block (3 rows), as 3 lists."""
    return [[R[i][0] * a + R[i][1] * b + R[i][2] * c for a, b, c in zip(*J3)] for i in range(3)]


@contextlib.contextmanager
def _quiet_stdout():
    """Silence the C library's stdout (file descriptor 1) for the duration."""
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError):
        yield
        return
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


# ---------------------------------------------------------------------------------------------- robot
class Robot:
    """One iiwa in a :class:`World`. Commands are held until changed; the state is refreshed every step."""

    def __init__(self, world: "World", spec: RobotSpec, index: int, urdf_dir: str):
        self.world = world
        self.spec = spec
        self.index = index
        c = world.client
        arm = getattr(world.spec, "arms", {}).get(spec.namespace)  # a multi-robot world's own tool per arm
        self.tool = spec.tool or (arm.tool if arm is not None else world.spec.tool)
        self.tcp_offset = float(spec.tcp_offset if spec.tcp_offset is not None else self.tool.tcp_offset)
        self.tool_mass = float(spec.tool_mass)
        self.arm = get_arm_model(spec.model)
        urdf = write_robot_urdf(self.tool, self.tcp_offset, self.tool_mass, urdf_dir, model=self.arm)
        flags = pybullet.URDF_USE_INERTIA_FROM_FILE
        if self.tool.kind in ("flat_peg", "keyed_peg"):  # an exact cylinder, not a convex hull with a ~1 mm margin
            flags |= pybullet.URDF_USE_IMPLICIT_CYLINDER
        self.body = c.loadURDF(urdf, spec.base_position, spec.base_quat_xyzw, useFixedBase=True, flags=flags)
        self.n = 7
        self.joints = list(range(7))
        self.ft_joint = 7
        self.tool_link = 7
        assert c.getJointInfo(self.body, self.ft_joint)[1].decode() == "ft_sensor_joint"
        # trap 1: default velocity motors; trap 4: hidden joint and link damping
        # static joint friction = those motors kept at target 0 with the friction as their force limit
        self._static_friction = joint_friction(spec.joint_static_friction)
        self._viscous = joint_friction(spec.joint_viscous_friction)
        c.setJointMotorControlArray(self.body, self.joints, pybullet.VELOCITY_CONTROL,
                                    targetVelocities=[0.0] * 7, forces=self._static_friction)
        for j in range(-1, 8):
            c.changeDynamics(self.body, j, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0)
        for j, extra in enumerate(spec.rotor_inertia):
            if extra:  # added on all three principal axes: z alone would break I_xx + I_yy >= I_zz
                ixx, iyy, izz = c.getDynamicsInfo(self.body, j)[2]
                e = float(extra)
                c.changeDynamics(self.body, j, localInertiaDiagonal=(ixx + e, iyy + e, izz + e))
        c.changeDynamics(self.body, self.tool_link, lateralFriction=getattr(self.tool, "friction", 1.0),
                         spinningFriction=0.0,
                         rollingFriction=0.0, restitution=0.0)
        c.enableJointForceTorqueSensor(self.body, self.ft_joint, True)
        # tool inertia (body frame, about the COM) and COM offset in the tool (= flange) frame
        L = self.tcp_offset
        rad = self.tool.shaft_radius if self.tool.kind == "ball" else self.tool.radius
        m = self.tool_mass
        self._I_body = (m * (L * L / 12 + rad * rad / 4),) * 2 + (m * rad * rad / 2,)
        self._com_local = (0.0, 0.0, L / 2)
        self._tcp_local = [0.0, 0.0, L]
        self._zeros7 = [0.0] * 7
        self._w_cmd = [0.0] * 6
        self._w_teacher = [0.0] * 6
        self._hold = False
        self._hold_pose = None
        self._bias = [0.0] * 6
        self._nullT = None
        self._null_count = 0
        self._tau = [0.0] * 7
        self._state = self._measured = None
        # hot-loop calls bound to this world's client id: BulletClient.__getattr__ costs ~5 us per call
        cid = c._client
        # the arm's joints and the F/T joint in one query (its reaction wrench is the sensor reading)
        self._getJointStates = functools.partial(pybullet.getJointStates, self.body,
                                                 self.joints + [self.ft_joint], physicsClientId=cid)
        self._getLinkState = functools.partial(pybullet.getLinkState, self.body, self.tool_link, 1, 1,
                                               physicsClientId=cid)
        # PyBullet's Jacobian is in the base frame (measured: a base turned 180 deg about z flips its x and y
        # rows); the control law and the IK need it in the world frame
        qb = [float(v) for v in spec.base_quat_xyzw]
        nb = math.sqrt(sum(v * v for v in qb))
        self._base_R = None if qb[:3] == [0.0, 0.0, 0.0] else quat_to_matrix_tuple(tuple(v / nb for v in qb))
        self._calculateJacobian = functools.partial(pybullet.calculateJacobian, self.body, self.tool_link,
                                                    physicsClientId=cid)
        self._calculateInverseDynamics = functools.partial(pybullet.calculateInverseDynamics, self.body,
                                                           physicsClientId=cid)
        self._setTorques = functools.partial(pybullet.setJointMotorControlArray, self.body, self.joints,
                                             pybullet.TORQUE_CONTROL, physicsClientId=cid)
        # velocity mode: joint velocity motors (trap 1 used on purpose), the twist's delay line and lag state
        self.velocity_mode = spec.command_interface == "velocity"
        self._setVelocities = functools.partial(pybullet.setJointMotorControlArray, self.body, self.joints,
                                                pybullet.VELOCITY_CONTROL, physicsClientId=cid)
        self._servo_limits = [float(v) for v in spec.servo_torque_limit]
        self._servo_lim_arr = np.array(self._servo_limits)
        self._M = self._q_ref = None  # the servo's mass matrix (refreshed) and integrated joint reference
        self._twist_queue = collections.deque()  # (sim time received, twist)
        self._twist_cmd = [0.0] * 6
        self._twist_ref = [0.0] * 6
        dt_ctrl = world.dt * world.control_period
        self._lag_alpha = 1.0 - math.exp(-dt_ctrl / spec.velocity_lag) if spec.velocity_lag > 0 else 1.0
        self.noise = FTNoise(spec.ft_noise) if spec.ft_noise is not None else None
        q0 = list(spec.rest_q)
        for j in range(7):
            c.resetJointState(self.body, j, q0[j], 0.0)
        self._read(first=True)

    # -------------------------------------------------------------------------------- commands
    def _limited(self, w6, what):
        w = [float(v) for v in w6]
        if len(w) != 6 or not all(math.isfinite(v) for v in w):
            raise ValueError(f"{what}: expected 6 finite numbers, got {w6!r}")
        return clamp_wrench(w, self.spec.max_command_force, self.spec.max_command_torque)

    def set_wrench_command(self, w6) -> bool:
        """Wrench to apply at the TCP, world frame (force N, torque N m), held until changed; force and torque
        clamped to ``spec.max_command_force`` / ``max_command_torque``. Returns True when it was clamped."""
        self._w_cmd, clamped = self._limited(w6, "wrench command")
        return clamped

    def set_teacher_wrench(self, w6) -> bool:
        """Teacher's hand wrench, world frame: force N at the handle (flange, wrist side of the sensor), torque
        N m; held until changed, clamped like :meth:`set_wrench_command` (True when it was). The F/T sensor
        does not see it."""
        self._w_teacher, clamped = self._limited(w6, "teacher wrench")
        return clamped

    def set_twist_command(self, twist6) -> bool:
        """Twist to track at the TCP, world frame (m/s, rad/s), velocity mode; held until changed, delayed by
        ``spec.command_delay``; linear and angular parts clamped to ``spec.max_command_speed`` /
        ``max_command_angular_speed``. Returns True when it was clamped. ValueError if not 6 finite numbers."""
        w = [float(v) for v in twist6]
        if len(w) != 6 or not all(math.isfinite(v) for v in w):
            raise ValueError(f"twist command: expected 6 finite numbers, got {twist6!r}")
        tw, clamped = clamp_wrench(w, self.spec.max_command_speed, self.spec.max_command_angular_speed)
        self._twist_queue.append((self.world.t, tw))
        return clamped

    def _clear_twist(self):
        self._q_ref = None  # the servo's reference restarts at the measured joints
        self._twist_queue.clear()
        self._twist_cmd = [0.0] * 6
        self._twist_ref = [0.0] * 6

    def hold(self, on: bool):
        """Hold the current TCP pose with a stiff Cartesian spring-damper (replaces the wrench command)."""
        on = bool(on)
        if on and not self._hold:
            self._hold_pose = (tuple(self._p), quat_to_matrix_tuple(self._quat))
        self._hold = on

    @property
    def holding(self) -> bool:
        return self._hold

    def default_start_pose(self):
        """(position3, quat_xyzw4): the centre of the world's start region."""
        arm = getattr(self.world.spec, "arms", {}).get(self.spec.namespace)
        s = arm.start if arm is not None else self.world.spec.start
        return np.array(s.center, float), np.array(s.quat_xyzw, float)

    # ------------------------------------------------------------------------------ hot loop
    def _apply_velocity(self):
        """Velocity mode: delay line, lag, ``qdot_ref = J^+ twist`` to the joint servo (or PyBullet's joint
        motors for ``servo_bandwidth`` 0), ``ID`` as torque. Holding = a zero reference at once (the arm brakes;
        the lag state is cleared)."""
        if self._hold:
            self._clear_twist()
        else:
            q, t_due = self._twist_queue, self.world.t - self.spec.command_delay + 1e-9
            while q and q[0][0] <= t_due:
                self._twist_cmd = q.popleft()[1]
            a, ref, cmd = self._lag_alpha, self._twist_ref, self._twist_cmd
            self._twist_ref = [r + a * (c - r) for r, c in zip(ref, cmd)]
        J = np.array(self._Jl + self._Ja)
        qd_ref = J.T @ np.linalg.solve(J @ J.T + _EPS_EYE6, np.array(self._twist_ref))
        wn = self.spec.servo_bandwidth
        if wn > 0:  # PI velocity loop = PD on the integrated reference, through the mass matrix, torque-limited
            if self._null_count <= 0 or self._M is None:
                self._M = np.array(self.world.client.calculateMassMatrix(self.body, self._q))
                self._null_count = self.world.null_refresh
            self._null_count -= 1
            q = np.array(self._q)
            if self._q_ref is None:
                self._q_ref = q.copy()
            self._q_ref += qd_ref * (self.world.dt * self.world.control_period)
            # damping on the measured joint velocity only: a feed-forward of qdot_ref would push into a rigid
            # contact at once with 2 zeta wn Lambda (more than a policy's damping) and make eq. 2.4 chatter
            damp = 2.0 * SERVO_ZETA * wn * np.array(self._qd)
            tau_s = self._M @ (wn * wn * (self._q_ref - q) - damp)
            lim = self._servo_lim_arr
            if (np.abs(tau_s) > lim).any():  # force limit with anti-windup: the reference stops where it holds
                tau_s = np.clip(tau_s, -lim, lim)
                self._q_ref = q + (np.linalg.solve(self._M, tau_s) + damp) / (wn * wn)
            self._tau = (np.array(self._gc) + tau_s).tolist()
        else:
            self._setVelocities(targetVelocities=qd_ref.tolist(), forces=self._servo_limits)
            self._tau = list(self._gc)
        self._setTorques(forces=self._tau)

    def _apply(self):
        """Compute and set the joint torques from the cached state (plain floats: this is the hot loop)."""
        if self.velocity_mode:
            return self._apply_velocity()
        v, w = self._v, self._w
        if self._hold:
            (ph, Rh) = self._hold_pose
            (kp, ko), (dp, do) = self.spec.hold_stiffness, self.spec.hold_damping
            e = rotation_error(Rh, self._R)
            p = self._p
            F0, F1, F2 = (kp * (ph[i] - p[i]) - dp * v[i] for i in range(3))
            T0, T1, T2 = (ko * e[i] - do * w[i] for i in range(3))
        else:
            F0, F1, F2, T0, T1, T2 = self._w_cmd
        wt = self._w_teacher
        if wt[0] or wt[1] or wt[2] or wt[3] or wt[4] or wt[5]:
            # force at the handle (flange) = the same force at the TCP + (flange - tcp) x force
            fx, fy, fz = wt[0], wt[1], wt[2]
            fl, p = self._flange, self._p
            rx, ry, rz = fl[0] - p[0], fl[1] - p[1], fl[2] - p[2]
            F0 += fx
            F1 += fy
            F2 += fz
            T0 += wt[3] + ry * fz - rz * fy
            T1 += wt[4] + rz * fx - rx * fz
            T2 += wt[5] + rx * fy - ry * fx
        dr = self.spec.rot_damping
        if dr:
            T0 -= dr * w[0]
            T1 -= dr * w[1]
            T2 -= dr * w[2]
        dl = self.spec.lin_damping
        if dl:
            F0 -= dl * v[0]
            F1 -= dl * v[1]
            F2 -= dl * v[2]
        Jl0, Jl1, Jl2 = self._Jl
        Ja0, Ja1, Ja2 = self._Ja
        if self.spec.null_damping:  # tau = g + J^T F - D_null N^T qdot, one pass over the joints
            if self._null_count <= 0:
                self._refresh_null()
            self._null_count -= 1
            q0, q1, q2, q3, q4, q5, q6 = self._qd
            tau = [g + a0 * F0 + a1 * F1 + a2 * F2 + b0 * T0 + b1 * T1 + b2 * T2
                   - (r0 * q0 + r1 * q1 + r2 * q2 + r3 * q3 + r4 * q4 + r5 * q5 + r6 * q6)
                   for g, a0, a1, a2, b0, b1, b2, (r0, r1, r2, r3, r4, r5, r6)
                   in zip(self._gc, Jl0, Jl1, Jl2, Ja0, Ja1, Ja2, self._nullT)]
        else:
            tau = [g + a0 * F0 + a1 * F1 + a2 * F2 + b0 * T0 + b1 * T1 + b2 * T2
                   for g, a0, a1, a2, b0, b1, b2 in zip(self._gc, Jl0, Jl1, Jl2, Ja0, Ja1, Ja2)]
        if self.spec.joint_viscous_friction:
            tau = [t - b * qd for t, b, qd in zip(tau, self._viscous, self._qd)]
        self._tau = tau
        self._setTorques(forces=tau)

    def _reapply(self):
        self._setTorques(forces=self._tau)

    def _refresh_null(self):
        """D_null N^T with N^T = I - J^T Lambda J M^-1 (dynamically consistent) for the current q; numpy,
        every ``World.null_refresh`` control steps (the configuration hardly changes in between)."""
        c = self.world.client
        M = np.array(c.calculateMassMatrix(self.body, self._q))
        J = np.array(self._Jl + self._Ja)
        Minv = np.linalg.inv(M)
        JMinv = J @ Minv
        NT = _EYE7 - J.T @ np.linalg.solve(JMinv @ J.T + _EPS_EYE6, JMinv)
        self._nullT = (self.spec.null_damping * NT).tolist()
        self._null_count = self.world.null_refresh

    def jacobian(self) -> np.ndarray:
        """array, shape (6, 7): the TCP Jacobian used for control at the latest step (linear; angular)."""
        return np.array(self._Jl + self._Ja)

    def applied_torques(self) -> np.ndarray:
        """array, shape (7,): the joint torques (N m) set for the latest step (what joint torque sensors read)."""
        return np.array(self._tau)

    def _read(self, first=False):
        """Read joint states, kinematics and the F/T sensor after a step; compute the environment wrench.

        Environment wrench on the tool (Newton-Euler of the tool; the sensor reads the flange's wrench on the
        tool in the tool frame, moment about the tool COM): F_env = m (a_com - g) - F_s,
        T_env,com = I alpha + w x I w - T_s, moved to the TCP, minus the bias taken at reset.
        """
        js = self._getJointStates()
        ft = js[7][2]
        js = js[:7]
        q = [s[0] for s in js]
        qd = [s[1] for s in js]
        com, _, _, _, flange, quat, vc, w = self._getLinkState()
        R = quat_to_matrix_tuple(quat)
        zx, zy, zz_ = R[0][2], R[1][2], R[2][2]  # tool axis, world
        L = self.tcp_offset
        p = (flange[0] + L * zx, flange[1] + L * zy, flange[2] + L * zz_)
        w0, w1, w2 = w
        # TCP velocity from the COM velocity: v = v_com + w x (p - com)
        rx, ry, rz = p[0] - com[0], p[1] - com[1], p[2] - com[2]
        v = (vc[0] + w1 * rz - w2 * ry, vc[1] + w2 * rx - w0 * rz, vc[2] + w0 * ry - w1 * rx)
        Jl, Ja = self._calculateJacobian(self._tcp_local, q, self._zeros7, self._zeros7)
        if self._base_R is not None:
            Jl, Ja = _rows_rotated(self._base_R, Jl), _rows_rotated(self._base_R, Ja)
        gc = self._calculateInverseDynamics(q, qd, self._zeros7)
        if first:
            self._v_com_prev, self._w_prev = vc, w
        inv_dt = 1.0 / (self.world.dt * self._read_stride)
        vp, wp = self._v_com_prev, self._w_prev
        m = self.tool_mass
        fs0, fs1, fs2, ts0, ts1, ts2 = ft
        # force: m (a - g) - R F_s
        F0 = m * ((vc[0] - vp[0]) * inv_dt) - (R[0][0] * fs0 + R[0][1] * fs1 + R[0][2] * fs2)
        F1 = m * ((vc[1] - vp[1]) * inv_dt) - (R[1][0] * fs0 + R[1][1] * fs1 + R[1][2] * fs2)
        F2 = m * ((vc[2] - vp[2]) * inv_dt + 9.81) - (R[2][0] * fs0 + R[2][1] * fs1 + R[2][2] * fs2)
        # torque about the COM: I alpha + w x I w - R T_s, with I = Ixx 1 + (Izz - Ixx) z z^T (axisymmetric)
        ixx, _, izz = self._I_body
        dI = izz - ixx
        a0, a1, a2 = (w0 - wp[0]) * inv_dt, (w1 - wp[1]) * inv_dt, (w2 - wp[2]) * inv_dt
        za = dI * (zx * a0 + zy * a1 + zz_ * a2)
        zw = dI * (zx * w0 + zy * w1 + zz_ * w2)
        T0 = ixx * a0 + za * zx + zw * (w1 * zz_ - w2 * zy) - (R[0][0] * ts0 + R[0][1] * ts1 + R[0][2] * ts2)
        T1 = ixx * a1 + za * zy + zw * (w2 * zx - w0 * zz_) - (R[1][0] * ts0 + R[1][1] * ts1 + R[1][2] * ts2)
        T2 = ixx * a2 + za * zz_ + zw * (w0 * zy - w1 * zx) - (R[2][0] * ts0 + R[2][1] * ts1 + R[2][2] * ts2)
        # about the TCP: T_tcp = T_com + (com - p) x F
        cx, cy, cz = -rx, -ry, -rz
        b = self._bias
        self._wrench = [F0 - b[0], F1 - b[1], F2 - b[2],
                        T0 + cy * F2 - cz * F1 - b[3], T1 + cz * F0 - cx * F2 - b[4],
                        T2 + cx * F1 - cy * F0 - b[5]]
        self._v_com_prev, self._w_prev = vc, w
        self._q, self._qd, self._p, self._quat, self._R = q, qd, p, quat, R
        self._flange = flange
        self._v, self._w = v, w
        self._Jl, self._Ja, self._gc = Jl, Ja, gc
        self._state = self._measured = None

    _read_stride = 1

    # ------------------------------------------------------------------------------ state
    def measured_wrench(self):
        """tuple of 6 float: the F/T reading after the latest step (force N, torque N m about the TCP, world
        axes), the sensor noise drawn once per step (built on demand)."""
        if self._measured is None:
            w = self._wrench if self.noise is None else self.noise.apply(self._wrench, self.world.t).tolist()
            self._measured = tuple(w)
        return self._measured

    def feedback(self):
        """The latest step's state in plain floats, for a publisher: position (3), quat_xyzw (4), linear and
        angular velocity (3 each; world frame, at the TCP), :meth:`measured_wrench` (6), q and qdot (7 each).
        The numbers of :meth:`state`, without building its arrays."""
        return self._p, self._quat, self._v, self._w, self.measured_wrench(), self._q, self._qd

    def state(self) -> RobotState:
        """State after the latest step (built once per step, on demand)."""
        if self._state is None:
            w = self.measured_wrench()
            self._state = RobotState(
                t=self.world.t,
                position_world=np.array(self._p), quat_xyzw=np.array(self._quat),
                linear_velocity_world=np.array(self._v), angular_velocity_world=np.array(self._w),
                force_world=np.array(w[:3]), torque_world=np.array(w[3:]),
                q=np.array(self._q), qdot=np.array(self._qd), joint_names=list(self.arm.joint_names))
        return self._state

    @property
    def tcp_position(self):
        return self._p

    # ------------------------------------------------------------------------------ reset
    def solve_ik(self, position_world, quat_xyzw, q_seed=None, tol=1e-7, max_iter=300):
        """Joint angles putting the TCP at the pose (damped least squares, null-space pull to rest_q).

        Leaves the robot at the solution with zero velocity. Returns (q (7,), position error m).
        """
        c = self.world.client
        q = np.array(q_seed if q_seed is not None else self.spec.rest_q, float)
        target = np.asarray(position_world, float)
        Rt = quat_to_matrix_tuple(tuple(float(v) for v in quat_xyzw))
        rest = np.array(self.spec.rest_q)
        err = np.inf
        for _ in range(max_iter):
            for j in range(7):
                c.resetJointState(self.body, j, float(q[j]), 0.0)
            ls = c.getLinkState(self.body, self.tool_link, computeForwardKinematics=1)
            R = quat_to_matrix_tuple(ls[5])
            p = np.array(ls[4]) + self.tcp_offset * np.array([R[0][2], R[1][2], R[2][2]])
            e = np.concatenate([target - p, rotation_error(Rt, R)])
            err = float(np.linalg.norm(e[:3]))
            if err < tol and np.linalg.norm(e[3:]) < 1e-6:
                break
            Jl, Ja = c.calculateJacobian(self.body, self.tool_link, self._tcp_local, q.tolist(),
                                         self._zeros7, self._zeros7)
            if self._base_R is not None:
                Jl, Ja = _rows_rotated(self._base_R, Jl), _rows_rotated(self._base_R, Ja)
            J = np.array(Jl + Ja)
            JJt = J @ J.T + 1e-6 * np.eye(6)
            Jpinv = J.T @ np.linalg.inv(JJt)
            dq = Jpinv @ e + (np.eye(7) - Jpinv @ J) @ (0.2 * (rest - q))
            n = np.linalg.norm(dq)
            if n > 0.2:
                dq *= 0.2 / n
            q = q + dq
        return q, err

    def reset(self, position_world, quat_xyzw, settle_steps=20):
        """Move to the pose (IK), zero velocities, settle for ``settle_steps`` steps holding the pose, zero the
        sensor bias. Clears the wrench command and the teacher wrench. The whole world steps while settling.

        ValueError, with the robot left as it was, for a pose that is not 3 + 4 finite numbers with a non-zero
        quaternion or that the IK cannot reach."""
        position = np.asarray(position_world, float)
        quat = np.asarray(quat_xyzw, float)
        if position.shape != (3,) or quat.shape != (4,) or not (np.isfinite(position).all()
                                                                and np.isfinite(quat).all()):
            raise ValueError(f"reset: expected a position (3) and a quaternion (4) of finite numbers, got "
                             f"{list(position_world)}, {list(quat_xyzw)}")
        big = float(np.abs(quat).max())
        if big == 0.0:
            raise ValueError("reset: the quaternion is zero; expected a rotation (norm > 0)")
        d = position - np.asarray(self.spec.base_position, float)
        # no IK for a far target, it only overflows the iteration (the max first: the norm of 1e308 overflows)
        if np.abs(d).max() > MAX_REACH or np.linalg.norm(d) > MAX_REACH:
            raise ValueError(f"reset: pose {list(position_world)} unreachable (more than {MAX_REACH:g} m "
                             f"from the robot's base)")
        quat = quat / big  # first: the norm of a 1e308 quaternion would overflow
        quat = quat / np.linalg.norm(quat)
        q_was, qd_was = list(self._q), list(self._qd)
        q, err = self.solve_ik(position, quat)
        if not err <= 1e-4:  # NaN (a far target overflows the IK) counts as unreachable
            for j in range(7):  # the IK moved the joints: back to the state the robot was in
                self.world.client.resetJointState(self.body, j, q_was[j], qd_was[j])
            raise ValueError(f"reset: pose {list(position_world)} unreachable (IK error {err * 1e3:.2f} mm)")
        self._w_cmd = [0.0] * 6
        self._w_teacher = [0.0] * 6
        self._clear_twist()
        if self.noise is not None:
            self.noise.reset()
        self._bias = [0.0] * 6
        self._read(first=True)
        self._null_count = 0
        was_holding = self._hold
        self._hold = False
        self.hold(True)
        self.world.step(settle_steps)
        q_now = self._q
        for j in range(7):
            self.world.client.resetJointState(self.body, j, q_now[j], 0.0)
        # one step at rest in pure gravity compensation: what the sensor then reads is its bias
        self._read(first=True)
        self._hold = False
        self.world.step(1)
        self._bias = list(self._wrench)
        for j in range(7):
            self.world.client.resetJointState(self.body, j, self._q[j], 0.0)
        self._read(first=True)
        self._wrench = [0.0] * 6
        self._hold = was_holding
        if was_holding:
            self._hold = False
            self.hold(True)
        return self.state()

    # ------------------------------------------------------------------------------ ground truth
    def contact_wrench_truth(self):
        """Summed contact force on the tool and its torque about the TCP, world frame (not in the hot loop)."""
        F = [0.0, 0.0, 0.0]
        T = [0.0, 0.0, 0.0]
        p = self._p
        for cp in self.world.client.getContactPoints(bodyA=self.body, linkIndexA=self.tool_link):
            n, fn = cp[7], cp[9]
            f1, d1, f2, d2 = cp[10], cp[11], cp[12], cp[13]
            f = [fn * n[i] + f1 * d1[i] + f2 * d2[i] for i in range(3)]
            r = [cp[5][i] - p[i] for i in range(3)]
            rxf = cross_tuple(r, f)
            for i in range(3):
                F[i] += f[i]
                T[i] += rxf[i]
        return np.array(F), np.array(T)


# ---------------------------------------------------------------------------------------------- world
def check_soft_contact(stiffness, damping):
    """(stiffness N/m, damping N s/m) of a soft contact, or None (rigid) when both are None or 0.

    ValueError naming the setting when only one is given or one is not a finite number > 0."""
    if not stiffness and not damping:
        return None
    out = []
    for name, v in (("contact_stiffness", stiffness), ("contact_damping", damping)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ValueError(f"{name}: expected a number > 0 with the other contact setting (both 0 = rigid "
                             f"contact), got {v!r}")
        out.append(float(v))
    return tuple(out)


class World:
    """A physics world: one BulletClient, the spec's static bodies, robots; :meth:`step` advances it.

    ``contact_stiffness`` (N/m) and ``contact_damping`` (N s/m), both given, make every static body's contact
    a spring-damper (PyBullet's soft contact; a compliant surface); both None/0: rigid.
    ``control_period`` > 1 computes the control (and reads the state) only every that many steps and
    re-applies the same torques in between (faster; the sensor's inertia compensation then uses a
    finite difference over the period).
    """

    def __init__(self, spec: WorldSpec | str, robots=(RobotSpec(),), *, gui=False, dt=1e-3, object_offset=None,
                 control_period=1, null_refresh=10, solver_iterations=50, contact_stiffness=None,
                 contact_damping=None):
        spec = get_world(spec) if isinstance(spec, str) else spec
        self.soft_contact = check_soft_contact(contact_stiffness, contact_damping)
        if not (math.isfinite(float(dt)) and 0 < float(dt) <= MAX_DT):
            raise ValueError(f"dt: expected a physics step > 0 and at most {MAX_DT:g} s, got {dt!r}")
        if int(control_period) < 1:
            raise ValueError(f"control_period: expected an integer >= 1 (physics steps), got "
                             f"{control_period!r}")
        namespaces = [r.namespace for r in robots]
        if not namespaces or len(set(namespaces)) != len(namespaces):
            raise ValueError(f"robots: expected one or more distinct namespaces, got {namespaces}")
        if object_offset is not None:
            offset = [float(v) for v in object_offset]
            if len(offset) != 3 or not all(math.isfinite(v) for v in offset):
                raise ValueError(f"object_offset: expected 3 finite numbers dx dy (m) dyaw (rad), got "
                                 f"{offset}")
            spec = perturbed(spec, offset)
        self.spec = spec
        self.dt = float(dt)
        self.t = 0.0
        self.steps = 0
        self.control_period = int(control_period)
        self.null_refresh = int(null_refresh)
        with _quiet_stdout():  # PyBullet prints "argv[0]=" on every connect
            self.client = bullet_client.BulletClient(connection_mode=pybullet.GUI if gui else pybullet.DIRECT)
        c = self.client
        c.setGravity(*GRAVITY)
        c.setTimeStep(self.dt)
        c.setPhysicsEngineParameter(numSolverIterations=solver_iterations)
        if gui:
            c.configureDebugVisualizer(pybullet.COV_ENABLE_GUI, 0)
            c.resetDebugVisualizerCamera(0.6, 60, -25, (0.6, 0.0, 0.15))
        self._stepSimulation = functools.partial(pybullet.stepSimulation, physicsClientId=c._client)
        self.body_ids = [self._add_body(b, gui) for b in spec.bodies]
        # bodies with a mass (worlds/floating.py): free objects whose pose is ground truth (object_pose)
        self.moving_ids = [add_moving_body(c, m, self.soft_contact) for m in getattr(spec, "moving", ())]
        self._tmp = tempfile.TemporaryDirectory(prefix="lmc_urdf_")
        self.robots: list[Robot] = []
        for i, rs in enumerate(robots):
            r = Robot(self, rs, i, self._tmp.name)
            r._read_stride = self.control_period
            self.robots.append(r)
        self._phase = 0

    def _add_body(self, b, gui):
        c = self.client
        if b.shape == "box":
            kw = {"halfExtents": list(b.size)}
        elif b.shape == "sphere":
            kw = {"radius": b.size[0]}
        elif b.shape in ("cylinder", "capsule"):
            kw = {"radius": b.size[0], "height": b.size[1]}
        else:
            raise ValueError(f"body shape {b.shape!r}: expected box, sphere, cylinder or capsule")
        geom = {"box": pybullet.GEOM_BOX, "sphere": pybullet.GEOM_SPHERE, "cylinder": pybullet.GEOM_CYLINDER,
                "capsule": pybullet.GEOM_CAPSULE}[b.shape]
        col = c.createCollisionShape(geom, **kw)
        vis = -1
        if gui:
            vkw = dict(kw)
            if "height" in vkw:
                vkw["length"] = vkw.pop("height")
            vis = c.createVisualShape(geom, rgbaColor=list(b.rgba), **vkw)
        bid = c.createMultiBody(0.0, col, vis, list(b.position), list(b.quat_xyzw))
        mu = self.spec.mu if b.friction is None else b.friction
        c.changeDynamics(bid, -1, lateralFriction=mu, spinningFriction=0.0, rollingFriction=0.0, restitution=0.0)
        if self.soft_contact is not None:  # a spring-damper per contact point instead of a rigid constraint
            c.changeDynamics(bid, -1, contactStiffness=self.soft_contact[0], contactDamping=self.soft_contact[1])
        return bid

    def step(self, n=1):
        """Advance ``n`` physics steps of ``dt`` each (control computed every ``control_period`` steps)."""
        step_sim = self._stepSimulation
        robots = self.robots
        cp = self.control_period
        for _ in range(n):
            if self._phase == 0:
                for r in robots:
                    r._apply()
            else:
                for r in robots:
                    r._reapply()
            step_sim()
            self.steps += 1
            self.t = self.steps * self.dt
            self._phase += 1
            if self._phase >= cp:
                self._phase = 0
                for r in robots:
                    r._read()

    def close(self):
        """Disconnect the client and remove the generated URDFs."""
        if self.client is not None:
            try:
                self.client.disconnect()
            except pybullet.error:
                pass
            self.client = None
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def contact_wrench_truth(self, i=0):
        """(force3, torque3): summed contact forces on robot i's tool, world frame, torque about the TCP."""
        return self.robots[i].contact_wrench_truth()

    def object_pose(self, i=0):
        """Pose of moving body ``i``'s frame, world: (position (3,), quat_xyzw (4,)); None without one."""
        if i >= len(self.moving_ids):
            return None
        return body_pose(self.client, self.moving_ids[i], self.spec.moving[i])

    def task_geometry(self) -> dict:
        """The actual (possibly perturbed) task geometry of the spec, world frame."""
        return dict(self.spec.geometry)
