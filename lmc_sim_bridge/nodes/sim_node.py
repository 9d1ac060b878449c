"""``lmc-sim``: one physics world, one or more robots (each under its own namespace), FRI-like interface.

Subscribes ``wrench_command`` and ``teacher_wrench`` (WrenchStamped, world), or with
``command_interface:=velocity`` ``twist_command`` (TwistStamped, world, at the TCP: a velocity-controlled
robot, optionally with a lag and a delay) instead of ``wrench_command``; publishes ``tcp_pose``,
``tcp_twist``, ``ft_wrench``, ``joint_states`` at ``publish_rate``, ``sim_status`` (JSON) at 10 Hz and
``/clock``. With ``ft_frame:=sensor`` (the default, ``sim_core.DEFAULT_FT_FRAME``) ``ft_wrench`` is in
the robot's ``<ns>ft_sensor`` frame (torque about its origin, as an F/T driver publishes it) and the frame's
world pose goes on ``ft_sensor_pose`` (PoseStamped, same stamp; docs/FRAMES.md); ``ft_frame:=world``: world
axes, about the TCP. Real time by default; ``lockstep:=true`` advances ``steps_per_command`` physics steps per
received ``wrench_command`` and publishes the new state at once (deterministic, faster than real time).
"""
from __future__ import annotations

import json
import math
import sys
import time

import rclpy
from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from lmc_msgs_py import cdr, names
from lmc_msgs_py.diagnostics import DiagnosticsPublisher, rate_entry
from lmc_msgs_py.frames import FT_SENSOR, robot_frame
from lmc_msgs_py.params import declare_from_table, from_rows, help_rows
from lmc_msgs_py.ros_main import bytes_publish, run_node, stream_qos
from lmc_sim_bridge.physics import RobotSpec, World
from lmc_sim_bridge.sensor_noise import parse_noise
from lmc_sim_bridge.sim_core import (DEFAULT_FT_FRAME, SimCore, ft_sensor_frame, lockstep_indices,
                                     parse_ft_frame, parse_ft_sensor_offset, parse_robot_bases,
                                     parse_start_poses)
from lmc_sim_bridge.worlds import arm_options, get_world
from lmc_sim_bridge.worlds.floating import moving_overrides

PARAMS = [
    ("world", "valley", "world name (unknown -> error listing the worlds)"),
    ("robots", [""], "robot namespaces, one robot each"),
    ("gui", False, "open the PyBullet GUI"),
    ("dt", 0.001, "physics step, s"),
    ("publish_rate", 500.0, "feedback rate, Hz (real-time mode)"),
    ("real_time_factor", 1.0, "sim seconds per wall second in real-time mode; 0 = as fast as possible"),
    ("lockstep", False, "advance only when a wrench_command arrives"),
    ("steps_per_command", 2, "physics steps per wrench_command in lockstep"),
    ("lockstep_wait", [""], "in lockstep, robot namespaces whose controller the world waits for from the start "
                            "(one executor per arm: the first step does not depend on which starts first)"),
    ("lockstep_topic", "wrench_command", "in lockstep, which input advances the world: wrench_command "
                                         "(a controller) or teacher_wrench (the teacher, for recording)"),
    ("command_timeout", 0.1, "s without wrench_command (while a controller was active) before holding, "
                             "and without teacher_wrench before letting go of it (real time)"),
    ("tcp_offset", 0.0, "TCP offset from the flange along the tool, m (0 = the world's tool default)"),
    ("tool_mass", 0.0, "tool mass, kg (0 = the world's tool default)"),
    ("start_pose", [0.0] * 7, "x y z qx qy qz qw for ~/reset, one for every robot or 7 per robot (all zeros = "
                              "the world's default start)"),
    ("idle_republish", 0.2, "lockstep: s without any input after which the newest state is published again (a "
                            "controller that missed it can start; a copy arriving while a controller is busy "
                            "may mix with the next state in its feedback, so a deterministic run sets it long)"),
    ("reset_on_start", False, "reset every robot to its start pose before the first state is published (in "
                              "lockstep: controllers started beforehand begin exactly there)"),
    ("object_offset", [0.0, 0.0, 0.0], "task object shift dx dy (m) and turn dyaw (rad)"),
    ("object_mass", 0.0, "kg, mass of the world's moving object (floating_funnel; 0 = the world's default)"),
    ("table_friction", -1.0, "friction coefficient of the moving object on the table (floating_funnel; -1 = "
                             "the world's default)"),
    ("joint_states_every", 5, "publish joint_states with every N-th feedback set (5: 100 Hz at 500 Hz)"),
    ("control_period", 1, "physics steps per FRI torque update (1: 1 kHz; 2: 500 Hz, ~2x faster, F/T "
                          "accuracy measured at 1)"),
    ("max_command_force", 200.0, "N; a wrench_command or teacher_wrench force beyond it is scaled down to it "
                                 "(counted in sim_status, warned)"),
    ("max_command_torque", 30.0, "N m; the same for the torque"),
    # the robot's command interface, the sensor and the contact (lmc_sim_bridge.physics, docs/VELOCITY.md)
    ("command_interface", "wrench", "wrench (torque robot) or velocity (twist_command, joint velocity servo)"),
    ("velocity_lag", 0.0, "velocity robot: first-order lag time constant, s (0 = none)"),
    ("command_delay", 0.0, "velocity robot: delay of a twist_command, s (0 = none)"),
    ("servo_bandwidth", 30.0, "velocity robot: joint servo natural frequency, rad/s (0 = rigid joint motors)"),
    ("max_command_speed", 0.5, "m/s; a twist_command's linear speed beyond it is scaled down to it"),
    ("max_command_angular_speed", 2.0, "rad/s; the same for the angular speed"),
    ("ft_noise", "off", "F/T sensor noise: off or '<white>N+<drift>%', e.g. 1N+4% (white N, drift % of load)"),
    ("noise_seed", 0, "seed of the F/T noise"),
    ("contact_stiffness", 0.0, "N/m, soft contact of the world's bodies (0 with contact_damping 0 = rigid)"),
    ("contact_damping", 0.0, "N s/m, soft contact damping (with contact_stiffness)"),
    # frames (lmc_msgs_py.frames, docs/FRAMES.md)
    ("ft_frame", DEFAULT_FT_FRAME, "ft_wrench in: world (world axes, torque about the TCP) or sensor (<ns>ft_sensor, torque "
                          "about its origin, its pose on ft_sensor_pose)"),
    ("ft_sensor_offset", [0.0] * 7, "F/T sensor frame in the TCP frame, x y z qx qy qz qw (all zeros = at the "
                                    "flange, TCP axes)"),
    ("robot_bases", [0.0] * 7, "base pose per robot, x y z qx qy qz qw each, 7 per robot (all zeros = every base "
                               "at the origin; a multi-robot world, e.g. dual_arm: its own); bases closer "
                               "than 0.3 m are refused"),
    ("joint_static_friction", 0.0, "static joint friction, N m, every joint (0 = none)"),
    ("robot_model", "iiwa", "arm model of every robot: iiwa or panda (lmc_sim_bridge.robots)"),
    ("joint_viscous_friction", 0.0, "viscous joint friction, N m s/rad, every joint (0 = none)"),
]
ROBOT_PARAMS = ("max_command_force", "max_command_torque", "command_interface", "velocity_lag", "command_delay",
                "servo_bandwidth", "max_command_speed", "max_command_angular_speed", "joint_static_friction",
                "joint_viscous_friction")  # to RobotSpec as they are

GIL_SWITCH_INTERVAL = 5e-4
"""s a thread holding the GIL keeps it while another waits (``sys.setswitchinterval``): the longest a command
callback waits for the physics thread when that one cannot keep up with the real-time factor."""

RANGES = {  # closed bounds (rclpy ranges); the world and RobotSpec refuse what is inside them but wrong
    "object_mass": (0.0, 1e4), "table_friction": (-1.0, 10.0),
    "dt": (1e-5, 0.1), "publish_rate": (1.0, 1e5), "real_time_factor": (0.0, 1000.0),
    "steps_per_command": (1, 100000), "command_timeout": (1e-3, 3600.0), "tcp_offset": (0.0, 1.0),
    "tool_mass": (0.0, 100.0), "joint_states_every": (1, 100000), "control_period": (1, 1000),
    "max_command_force": (0.0, 1e5), "max_command_torque": (0.0, 1e4), "velocity_lag": (0.0, 10.0),
    "command_delay": (0.0, 10.0), "servo_bandwidth": (0.0, 1e4), "max_command_speed": (0.0, 10.0),
    "max_command_angular_speed": (0.0, 100.0), "noise_seed": (0, 2**31 - 1), "contact_stiffness": (0.0, 1e9),
    "contact_damping": (0.0, 1e7), "idle_republish": (0.01, 60.0), "joint_static_friction": (0.0, 100.0), "joint_viscous_friction": (0.0, 100.0),
}
TABLE = from_rows(PARAMS, {k: v for k, v in RANGES.items() if any(r[0] == k for r in PARAMS)},
                  read_only=[r[0] for r in PARAMS if r[0] != "start_pose"])  # start_pose: read at ~/reset
"""The parameters with their descriptors (``lmc_msgs_py.params``): all read once at start but start_pose."""


class SimNode(Node):
    """The ROS shell of :class:`~lmc_sim_bridge.sim_core.SimCore`: parameters, topics, services."""

    def __init__(self):
        super().__init__("lmc_sim")
        # the physics thread runs without yielding (a yield per feedback set cost a third of the step rate);
        # a callback waiting for the GIL gets it within this interval (Python's default is 5 ms)
        sys.setswitchinterval(GIL_SWITCH_INTERVAL)
        p = declare_from_table(self, TABLE)
        spec = get_world(p["world"])
        moving = moving_overrides(spec, p["object_mass"], p["table_friction"])  # a free body's mass, friction
        if moving:
            spec = get_world(p["world"], **moving)
        robot_kw = {k: p[k] for k in ROBOT_PARAMS}
        robot_kw["model"] = p["robot_model"]  # RobotSpec refuses an unknown model in one line
        for k in ("tcp_offset", "tool_mass"):  # 0: the world's default; RobotSpec refuses a bad value
            if p[k] != 0:
                robot_kw[k] = p[k]
        namespaces = list(p["robots"]) or [""]
        noise = [parse_noise(p["ft_noise"], p["noise_seed"] + i) for i in range(len(namespaces))]
        sensor_frame = parse_ft_frame(p["ft_frame"]) == "sensor"
        arms = arm_options(spec, namespaces)  # a multi-robot world places its own arms
        bases = (parse_robot_bases(p["robot_bases"], len(namespaces))
                 or [(a.get("base_position", (0.0, 0.0, 0.0)), a.get("base_quat_xyzw", (0.0, 0.0, 0.0, 1.0)))
                     for a in arms])
        world = World(spec, robots=[RobotSpec(namespace=ns, ft_noise=nz,
                                              **{**a, **robot_kw, "base_position": b[0], "base_quat_xyzw": b[1]})
                                    for ns, nz, b, a in zip(namespaces, noise, bases, arms)],
                      gui=p["gui"], dt=p["dt"], object_offset=tuple(p["object_offset"]),
                      control_period=int(p["control_period"]), contact_stiffness=p["contact_stiffness"],
                      contact_damping=p["contact_damping"])
        self.core = SimCore(world, lockstep=p["lockstep"], steps_per_command=p["steps_per_command"],
                            lockstep_topic=p["lockstep_topic"], command_timeout=p["command_timeout"],
                            real_time_factor=p["real_time_factor"], publish_rate=p["publish_rate"],
                            on_publish=self.publish_all, warn=self.get_logger().warn,
                            lockstep_wait=lockstep_indices(p["lockstep_wait"], namespaces))
        reliable = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        js_every = int(p["joint_states_every"])
        streams = stream_qos()  # what a recorder records: kept for one that falls behind
        self.ports = [_RobotPort(self, ch, streams, reliable, js_every, parse_ft_sensor_offset(
            p["ft_sensor_offset"], ch.robot.tcp_offset) if sensor_frame else None) for ch in self.core.channels]
        self.clock_pub = self.create_publisher(Clock, names.CLOCK, 10)
        self.clock_enc = cdr.clock_encoder()
        self._publish_clock = bytes_publish(self.clock_pub)
        # a world with a moving task object: its pose, ground truth for benchmarks and bags
        self.object_pub = (self.create_publisher(PoseStamped, names.OBJECT_POSE, streams)
                           if world.moving_ids else None)
        self.object_enc = cdr.stamped_encoder(names.WORLD_FRAME, 7)
        self._publish_object = None if self.object_pub is None else bytes_publish(self.object_pub)
        self.status_pub = self.create_publisher(String, names.SIM_STATUS, 10)
        self.create_service(Trigger, names.SRV_RESET, self.on_reset)
        self.create_timer(0.1, self.publish_status)
        self.diag = DiagnosticsPublisher(self, self.get_fully_qualified_name())
        self._rate = (p["dt"], None if p["lockstep"] else (p["real_time_factor"] or None))
        self._rate_mark = (time.monotonic(), self.core.world.t)
        self.create_timer(1.0, self.publish_rate)
        if p["reset_on_start"]:  # refused in one line (exit 2) when a start pose cannot be reached
            self.core.reset_robots(parse_start_poses(p["start_pose"], len(namespaces)))
        self.core.start(ok=rclpy.ok)
        if p["lockstep"]:
            # a controller can start: the state again when nothing answered it for idle_republish s
            idle = float(p["idle_republish"])
            self.create_timer(idle, lambda: self.core.publish_if_idle(idle))
        self.get_logger().info(f"world {spec.name!r}, robots {namespaces}, "
                               f"{'lockstep' if p['lockstep'] else 'real time'}")

    def publish_all(self, sec, nsec):
        self._publish_clock(self.clock_enc.encode(sec, nsec))
        for port in self.ports:
            port.publish(sec, nsec)
        if self._publish_object is not None:
            position, quat = self.core.world.object_pose()
            self._publish_object(self.object_enc.encode(sec, nsec, (*position, *quat)))  # plain floats

    def publish_status(self):
        self.status_pub.publish(String(data=json.dumps(self.core.status())))

    def publish_rate(self):
        """The step-rate entry on /diagnostics over the last window (WARN when behind the asked real-time
        factor; lockstep: reported only)."""
        now, t = time.monotonic(), self.core.world.t
        (w0, t0), self._rate_mark = self._rate_mark, (now, t)
        dt, target = self._rate
        self.diag.update("step rate", rate_entry(t - t0, now - w0, round((t - t0) / dt), target))

    def on_reset(self, request, response):
        response.success = False
        try:
            t = self.core.reset(parse_start_poses(self.get_parameter("start_pose").value,
                                                  len(self.core.channels)))
        except (ValueError, RuntimeError, TimeoutError) as exc:  # the robot stays where it was
            response.message = f"reset refused: {exc}"
            self.get_logger().warn(response.message)
            return response
        response.success = True
        response.message = json.dumps({"t": t})
        return response

    def close(self):
        self.core.close()


class _RobotPort:
    """Publishers, subscriptions and message encoders of one robot (its RobotChannel in the core).

    The hot path skips rclpy's message objects: states go out as serialized bytes of their standard types
    (``lmc_msgs_py.cdr``) and commands come in raw (``raw=True``) and are read with ``cdr.decode_stamped``;
    any other node reads and writes the topics as usual."""

    def __init__(self, node, channel, qos, command_qos, js_every, sensor=None):
        self.node, self.ch, self.pre = node, channel, channel.prefix
        self.sensor = sensor  # (position, quat) of the F/T sensor frame in the TCP frame; None: world-frame F/T
        self._last_drop_log = 0.0
        pre = self.pre
        self.pose_pub = node.create_publisher(PoseStamped, pre + names.TCP_POSE, qos)
        self.twist_pub = node.create_publisher(TwistStamped, pre + names.TCP_TWIST, qos)
        self.ft_pub = node.create_publisher(WrenchStamped, pre + names.FT_WRENCH, qos)
        self.js_pub = node.create_publisher(JointState, pre + names.JOINT_STATES, qos)
        # the physics thread publishes alone and is joined before the node is destroyed (SimCore.close)
        self._pose, self._twist, self._ft, self._js = map(bytes_publish, (self.pose_pub, self.twist_pub,
                                                                          self.ft_pub, self.js_pub))
        if channel.robot.velocity_mode:  # a velocity robot takes twists, a torque robot wrenches
            node.create_subscription(TwistStamped, pre + names.TWIST_COMMAND,
                                     lambda m: self.on_command(m, node.core.twist, "twist"), command_qos,
                                     raw=True)
        else:
            node.create_subscription(WrenchStamped, pre + names.WRENCH_COMMAND,
                                     lambda m: self.on_command(m, node.core.command), command_qos, raw=True)
        node.create_subscription(WrenchStamped, pre + names.TEACHER_WRENCH,
                                 lambda m: self.on_command(m, node.core.teacher), command_qos, raw=True)
        world = names.WORLD_FRAME
        self.pose_enc = cdr.stamped_encoder(world, 7)
        self.twist_enc = cdr.stamped_encoder(world, 6)
        self.ft_enc = cdr.stamped_encoder(robot_frame(pre, FT_SENSOR) if sensor is not None else world, 6)
        self.js_enc = cdr.joint_state_encoder(world, list(channel.robot.arm.joint_names))
        self.js_every = max(1, js_every)
        self._n_pub = -1
        if sensor is not None:
            self.sensor_pose_enc = cdr.stamped_encoder(world, 7)
            self.sensor_pose_pub = node.create_publisher(PoseStamped, pre + names.FT_SENSOR_POSE, qos)
            self._sensor_pose = bytes_publish(self.sensor_pose_pub)

    def on_command(self, data, deliver, kind="wrench"):
        """A serialized wrench_command or teacher_wrench (or a twist_command, ``kind="twist"``): to the core
        (``deliver``) if it decodes, is finite and is in the world frame; else dropped, counted and told."""
        try:
            sec, nsec, frame, values = cdr.decode_stamped(data, 6)
        except ValueError as exc:
            return self.count_drop(f"bytes that are no {kind} message ({exc})", kind)
        if not all(math.isfinite(v) for v in values):
            return self.count_drop("a NaN/inf value", kind)
        if frame.lstrip("/") != names.WORLD_FRAME:
            return self.count_drop(f"frame {frame[:40]!r}" + (f" ({len(frame)} characters)" if len(frame) > 40
                                                              else ""), kind)
        deliver(self.ch.index, values, sec * 1_000_000_000 + nsec)

    def count_drop(self, why, kind="wrench"):
        self.ch.dropped += 1
        now = time.perf_counter()
        if now - self._last_drop_log > 1.0:
            self._last_drop_log = now
            self.node.get_logger().warn(f"{self.pre or '/'}: dropped {self.ch.dropped} {kind} message(s) so "
                                        f"far, the last for {why}; expected finite values in frame 'world'")

    def publish(self, sec, nsec):
        p, quat, v, w, wrench, q, qd = self.ch.robot.feedback()
        if self.sensor is not None:  # the sensor's pose first: a reader of the wrench finds it
            position_s, quat_s, wrench = ft_sensor_frame(p, quat, wrench, *self.sensor)
            self._sensor_pose(self.sensor_pose_enc.encode(sec, nsec, (*position_s, *quat_s)))
        self._pose(self.pose_enc.encode(sec, nsec, (*p, *quat)))
        self._twist(self.twist_enc.encode(sec, nsec, (*v, *w)))
        self._ft(self.ft_enc.encode(sec, nsec, wrench))
        self._n_pub += 1
        if self._n_pub % self.js_every == 0:
            self._js(self.js_enc.encode(sec, nsec, (*q, *qd)))


def main(args=None):
    # the EventsExecutor: the lockstep loop ran ~1.6x the loops/s of the SingleThreadedExecutor's
    # (docs/PERFORMANCE.md); every callback here is plain (no coroutine)
    return run_node(SimNode, "lmc-sim", __doc__.strip(), help_rows(TABLE), args=args, executor="events")


if __name__ == "__main__":
    raise SystemExit(main())
