"""What every scripted teacher shares: its output, what its ``step`` reads, the random generator of a
demonstration and the in-process demonstration loop (World + teacher, no ROS).

A teacher is any object built as ``cls(spec, demo_index, rng, **params)`` with a ``start_pose``
(position (3,), quat_xyzw (4,)), a ``done`` flag and ``step(t, state) -> TeacherOutput``: the kinesthetic
:class:`~lmc_sim_bridge.teacher.Teacher` and the blindfolded
:class:`~lmc_sim_bridge.search_teacher.SearchTeacher`; :func:`lmc_sim_bridge.teacher.make_teacher` picks
the one of a world.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lmc_msgs_py.bag_checks import PLAUSIBLE
from lmc_msgs_py.demo import Demo
from lmc_msgs_py.frames import is_world, wrench_to_tcp_world
from lmc_msgs_py.names import WORLD_FRAME
from lmc_msgs_py.rotations import cross, quat_to_matrix_tuple
from lmc_sim_bridge.worlds import get_world


@dataclass
class TeacherOutput:
    """wrench6: hand wrench, world frame (force at the handle N, torque N m); intent3: unit intention,
    world frame; phase: scenario phase id; done: the scenario's goal is reached (and settled)."""

    wrench6: np.ndarray
    intent3: np.ndarray
    phase: int
    done: bool


def unit(v):
    """``v`` (shape (3,)) scaled to norm 1."""
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def perp_basis(d):
    """Two unit vectors (each shape (3,)) that make a right-handed orthonormal basis with the unit ``d``."""
    a = np.array([1.0, 0, 0]) if abs(d[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = unit(cross(d, a))
    return e1, cross(d, e1)


def rotation_matrix(quat_xyzw):
    """Rotation matrix, array (3, 3), of a unit quaternion as given (not normalised again: the teachers'
    quaternions are unit already, and re-normalising would change the last bits of their arithmetic)."""
    return np.array(quat_to_matrix_tuple(quat_xyzw))


def step_inputs(teacher, t, state):
    """What a teacher's ``step`` reads: ``(dt, p, v, w, F, R)``; advances ``teacher._t_prev`` to ``t``.

    ``dt`` (s) since the previous step (0 on the first), position (m), linear and angular velocity (m/s,
    rad/s), force on the tool (N), all world frame, and the TCP rotation matrix (3, 3).
    """
    dt = 0.0 if teacher._t_prev is None else max(0.0, t - teacher._t_prev)
    teacher._t_prev = t
    return (dt, np.asarray(state.position_world, float), np.asarray(state.linear_velocity_world, float),
            np.asarray(state.angular_velocity_world, float), np.asarray(state.force_world, float),
            rotation_matrix(np.asarray(state.quat_xyzw, float)))


SAMPLE_LIMITS = {
    "tcp_pose": [(slice(0, 3), PLAUSIBLE["position_m"], "m")],
    "ft_sensor_pose": [(slice(0, 3), PLAUSIBLE["position_m"], "m")],
    "tcp_twist": [(slice(0, 3), 100.0, "m/s"), (slice(3, 6), 100.0, "rad/s")],  # no arm moves so fast
    "ft_wrench": [(slice(0, 3), PLAUSIBLE["force_N"], "N"), (slice(3, 6), PLAUSIBLE["torque_Nm"], "N m")],
}
"""Per input of a teacher, the largest plausible norm of each part (the bounds of a demonstration bag)."""


def unusable_sample(kind, values, frame_id, frame=WORLD_FRAME):
    """Why a teacher cannot use an input sample, or None: ``kind`` a key of :data:`SAMPLE_LIMITS`,
    ``values`` its numbers (a pose: position then quaternion, which must be a unit one), ``frame_id`` its
    header's frame (a leading '/' is ignored)."""
    values = np.asarray(values, float)
    if not np.all(np.isfinite(values)):
        return f"{kind} with a NaN/inf value"
    if frame_id.lstrip("/") != frame:
        return f"{kind} in frame {frame_id[:40]!r}, expected {frame!r}"
    for part, bound, unit in SAMPLE_LIMITS[kind]:
        v = values[part]
        if np.abs(v).max() > bound or np.linalg.norm(v) > bound:  # (the max first: a norm of 1e308 overflows)
            return f"{kind} beyond the plausible {bound:g} {unit}"
    if kind.endswith("_pose") and abs(float(np.dot(values[3:], values[3:])) - 1.0) > 1e-3:
        return f"{kind} with a quaternion of norm {np.linalg.norm(values[3:]):.3g}, expected 1"
    return None


def wrench_at_tcp(wrench, frame_id, stamp, poses, position_tcp):
    """An ``ft_wrench`` sample as a teacher reads it: world axes, torque about the TCP; or why it cannot be.

    Parameters
    ----------
    wrench : array, shape (6,)
        Force (N) and torque (N m) as received: in ``world`` about the TCP, or in ``frame_id`` about its
        origin (an F/T sensor's frame).
    frame_id : str
        The sample's header frame.
    stamp : float
        The sample's stamp, s: the frame's pose of that stamp is used when kept, else its newest.
    poses : lmc_msgs_py.frames.FramePoses
        World poses of the frames a wrench may come in (``ft_sensor_pose``).
    position_tcp : array, shape (3,)
        TCP position, world frame, m.

    Returns
    -------
    wrench_tcp_world : array, shape (6,), or None
        Force, world axes; torque about the TCP, world axes.
    why : str or None
        What is wrong with the sample (None when usable), in the words of :func:`unusable_sample`.
    """
    w = np.asarray(wrench, float)
    if not np.all(np.isfinite(w)):
        return None, "ft_wrench with a NaN/inf value"
    if not is_world(frame_id):
        pose = poses.pose(frame_id, stamp)
        if pose is None:
            return None, (f"ft_wrench in frame {frame_id[:40]!r}, expected {WORLD_FRAME!r} or a frame whose "
                          "pose arrives on ft_sensor_pose")
        w = wrench_to_tcp_world(w, pose[0], pose[1], position_tcp)
    why = unusable_sample("ft_wrench", w, WORLD_FRAME)
    return (None, why) if why is not None else (w, None)


def demo_rng(seed, demo_index):
    """The random generator of demonstration ``demo_index`` of ``seed``: (seed, demo_index) fixes a
    demonstration (start pose, noise), in-process and through the teacher node alike."""
    return np.random.default_rng([int(seed), int(demo_index)])


def run_demo(make_teacher, world_name, demo_index, seed, max_time=15.0, *, world_overrides=None,
             object_offset=None, sample_rate=500.0, control_period=1, robot_spec=None, **teacher_params):
    """One demonstration without ROS: World + teacher at 1 kHz physics, samples at ``sample_rate`` Hz.

    The teacher, ``make_teacher(spec, demo_index, rng, **teacher_params)``, acts on every sample (500 Hz).
    Stops when the teacher is done or after ``max_time`` sim s.

    Returns
    -------
    lmc_msgs_py.demo.Demo
        Samples from the reset pose on; ``intent_world`` and ``phase`` are the teacher's ground truth;
        ``meta`` holds world, demo_index, seed, done, duration and the teacher wrench (n, 6).
    """
    # imported here, not at the top: the teacher node and ``lmc record-demos`` use the teachers without a
    # physics world, and should not load PyBullet (it also prints its build time on every import)
    from lmc_sim_bridge.physics import RobotSpec, World

    spec = get_world(world_name, **(world_overrides or {}))
    world = World(spec, robots=(robot_spec or RobotSpec(),), object_offset=object_offset,
                  control_period=control_period)
    try:
        robot = world.robots[0]
        teacher = make_teacher(world.spec, demo_index, demo_rng(seed, demo_index), **teacher_params)
        position = teacher.start_pose[0]
        robot.reset(position, teacher.start_pose[1])
        steps = max(1, int(round(1.0 / (sample_rate * world.dt))))
        t0 = world.t
        rows = []
        while True:
            s = robot.state()
            out = teacher.step(world.t - t0, s)
            rows.append((world.t - t0, s.position_world, s.quat_xyzw, s.force_world, s.torque_world,
                         out.intent3, out.phase, out.wrench6))
            if out.done or world.t - t0 >= max_time:
                break
            robot.set_teacher_wrench(out.wrench6)
            world.step(steps)
        cols = list(zip(*rows))
        return Demo(t=np.array(cols[0]), position_world=np.array(cols[1]), quat_xyzw=np.array(cols[2]),
                    force_world=np.array(cols[3]), torque_world=np.array(cols[4]),
                    intent_world=np.array(cols[5]), phase=np.array(cols[6], dtype=int),
                    name=f"{spec.name}_{demo_index}_seed{seed}",
                    meta={"world": spec.name, "demo_index": int(demo_index), "seed": int(seed),
                          "done": bool(teacher.done), "duration": float(cols[0][-1]),
                          "object_offset": world.spec.object_offset, "teacher_wrench": np.array(cols[7]),
                          "geometry": world.task_geometry()})
    finally:
        world.close()
