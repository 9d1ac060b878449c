"""``lmc-sim``: one physics world, one or more robots (each under its own namespace), FRI-like interface.

Subscribes ``wrench_command`` and ``teacher_wrench`` (WrenchStamped, world); publishes ``tcp_pose``,
``tcp_twist``, ``ft_wrench``, ``joint_states`` at ``publish_rate``, ``sim_status`` (JSON) at 10 Hz and
``/clock``. Real time by default; ``lockstep:=true`` advances ``steps_per_command`` physics steps per
received ``wrench_command`` and publishes the new state at once (deterministic, faster than real time).
"""
from __future__ import annotations

import json
import math
import queue
import threading
import time

import rclpy
from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from lmc_msgs_py import convert, names
from lmc_msgs_py.ros_main import run_node
from lmc_sim_bridge.physics import RobotSpec, World
from lmc_sim_bridge.worlds import get_world

PARAMS = [
    ("world", "valley", "world name (unknown -> error listing the worlds)"),
    ("robots", [""], "robot namespaces, one robot each"),
    ("gui", False, "open the PyBullet GUI"),
    ("dt", 0.001, "physics step, s"),
    ("publish_rate", 500.0, "feedback rate, Hz (real-time mode)"),
    ("real_time_factor", 1.0, "sim seconds per wall second in real-time mode; 0 = as fast as possible"),
    ("lockstep", False, "advance only when a wrench_command arrives"),
    ("steps_per_command", 2, "physics steps per wrench_command in lockstep"),
    ("lockstep_topic", "wrench_command", "in lockstep, which input advances the world: wrench_command "
                                         "(a controller) or teacher_wrench (the teacher, for recording)"),
    ("command_timeout", 0.1, "s without wrench_command (while a controller was active) before holding"),
    ("tcp_offset", 0.0, "TCP offset from the flange along the tool, m (0 = the world's tool default)"),
    ("tool_mass", 0.0, "tool mass, kg (0 = the world's tool default)"),
    ("start_pose", [0.0] * 7, "x y z qx qy qz qw for ~/reset (all zeros = the world's default start)"),
    ("object_offset", [0.0, 0.0, 0.0], "task object shift dx dy (m) and turn dyaw (rad)"),
    ("joint_states_every", 5, "publish joint_states with every N-th feedback set (5: 100 Hz at 500 Hz)"),
    ("control_period", 1, "physics steps per FRI torque update (1: 1 kHz; 2: 500 Hz, ~2x faster, F/T "
                          "accuracy measured at 1)"),
]


class SimNode(Node):
    def __init__(self):
        super().__init__("lmc_sim")
        p = {name: self.declare_parameter(name, default).value for name, default, _ in PARAMS}
        spec = get_world(p["world"])
        robot_kw = {}
        if p["tcp_offset"] > 0:
            robot_kw["tcp_offset"] = p["tcp_offset"]
        if p["tool_mass"] > 0:
            robot_kw["tool_mass"] = p["tool_mass"]
        namespaces = list(p["robots"]) or [""]
        self.world = World(spec, robots=[RobotSpec(namespace=ns, **robot_kw) for ns in namespaces],
                           gui=p["gui"], dt=p["dt"], object_offset=tuple(p["object_offset"]),
                           control_period=int(p["control_period"]))
        self.p = p
        self.jobs = queue.Queue()  # real time: work the physics thread does between steps
        reliable = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        self.ports = []
        for i, ns in enumerate(namespaces):
            pre = f"{ns}/" if ns else ""
            port = _RobotPort(self, i, pre, reliable)
            self.ports.append(port)
        self.clock_pub = self.create_publisher(Clock, names.CLOCK, 10)
        self.clock_msg = Clock()
        self.status_pub = self.create_publisher(String, names.SIM_STATUS, 10)
        self.create_service(Trigger, names.SRV_RESET, self.on_reset)
        self.create_timer(0.1, self.publish_status)
        self.running = True
        self.publish_all()
        if p["lockstep"]:
            self.create_timer(0.2, self.idle_publish)  # lets a controller start: state without a command
        else:
            self.thread = threading.Thread(target=self.real_time_loop, daemon=True)
            self.thread.start()
        self.get_logger().info(f"world {spec.name!r}, robots {namespaces}, "
                               f"{'lockstep' if p['lockstep'] else 'real time'}")

    # --- stepping -------------------------------------------------------------------------------------
    def real_time_loop(self):
        """The physics thread (real-time mode): it alone touches the world; callbacks leave it work."""
        dt, rtf = self.world.dt, self.p["real_time_factor"]
        pub_every = max(1, round(1.0 / (self.p["publish_rate"] * dt)))
        wall0, sim0, k = time.perf_counter(), self.world.t, 0
        while self.running and rclpy.ok():
            while not self.jobs.empty():
                self.jobs.get_nowait()()
            if rtf > 0:
                ahead = (self.world.t - sim0) / rtf - (time.perf_counter() - wall0)
                if ahead > 0:
                    time.sleep(min(ahead, 0.005))
                    continue
                if ahead < -0.2:  # cannot keep up: forget the backlog beyond 0.2 s instead of racing
                    wall0 += -0.2 - ahead
            self.check_command_timeouts()
            self.world.step(1)
            k += 1
            if k % pub_every == 0:
                self.publish_all()
                time.sleep(0)  # let the executor thread take the GIL

    def in_physics(self, fn, timeout=30.0):
        """Run ``fn()`` where the world may be touched: at once in lockstep, else in the physics thread."""
        if self.p["lockstep"]:
            return fn()
        done, box = threading.Event(), {}

        def job():
            try:
                box["value"] = fn()
            except Exception as exc:  # handed back to the caller
                box["error"] = exc
            done.set()
        self.jobs.put(job)
        if not done.wait(timeout):
            raise TimeoutError("physics thread did not answer")
        if "error" in box:
            raise box["error"]
        return box.get("value")

    def on_command(self, port, msg):
        if not (convert.is_finite_wrench(msg) and convert.has_frame(msg, names.WORLD_FRAME)):
            port.count_drop(msg)
            return
        port.robot.set_wrench_command(convert.wrench_to_numpy(msg))  # held until the next one
        port.last_cmd_wall = time.perf_counter()
        port.active = True
        if port.holding:
            self.in_physics(lambda: port.robot.hold(False))
            port.holding = False
        self.lockstep_tick(names.WRENCH_COMMAND, msg)

    def on_teacher(self, port, msg):
        if not (convert.is_finite_wrench(msg) and convert.has_frame(msg, names.WORLD_FRAME)):
            port.count_drop(msg)
            return
        port.robot.set_teacher_wrench(convert.wrench_to_numpy(msg))
        port.last_cmd_wall = time.perf_counter()
        self.lockstep_tick(names.TEACHER_WRENCH, msg)

    def lockstep_tick(self, topic, msg):
        """Lockstep: advance once per answer to the *newest* published state (the answer carries that state's
        stamp). Answers to an older or repeated state (e.g. after an idle re-publish) set the wrench but do
        not step, so exactly one step cycle circulates and a run is deterministic."""
        if (self.p["lockstep"] and topic == self.p["lockstep_topic"]
                and convert.stamp_to_ns(msg.header.stamp) == self.last_pub_ns):
            self.world.step(int(self.p["steps_per_command"]))
            self.publish_all()

    def check_command_timeouts(self):
        now = time.perf_counter()
        for port in self.ports:
            if port.active and not port.holding and now - port.last_cmd_wall > self.p["command_timeout"]:
                port.robot.set_wrench_command([0.0] * 6)
                port.robot.hold(True)
                port.holding = True
                port.active = False
                self.get_logger().warn(f"{port.pre}wrench_command silent for > {self.p['command_timeout']} s: "
                                       "holding the pose")

    def idle_publish(self):
        now = time.perf_counter()
        if all(now - port.last_cmd_wall > 0.2 for port in self.ports):
            self.publish_all()

    # --- publishing -----------------------------------------------------------------------------------
    def publish_all(self):
        t = self.world.t
        sec = int(t)
        nsec = int(round((t - sec) * 1e9))
        if nsec >= 1_000_000_000:
            sec, nsec = sec + 1, nsec - 1_000_000_000
        self.clock_msg.clock.sec, self.clock_msg.clock.nanosec = sec, nsec
        self.last_pub_ns = sec * 1_000_000_000 + nsec
        self.clock_pub.publish(self.clock_msg)
        for port in self.ports:
            port.publish(port.robot.state(), sec, nsec)

    def publish_status(self):
        status = {"t": self.world.t, "world": self.world.spec.name,
                  "robots": {port.pre.rstrip("/") or "/": {"controller_active": port.active,
                                                           "holding": port.holding,
                                                           "dropped_messages": port.dropped,
                                                           "peak_force": port.peak_force,
                                                           "tcp_position": port.last_position,
                                                           "tcp_quat_xyzw": port.last_quat}
                             for port in self.ports}}
        self.status_pub.publish(String(data=json.dumps(status)))

    def on_reset(self, request, response):
        pose = list(self.get_parameter("start_pose").value)
        custom = any(abs(v) > 0 for v in pose)
        if custom:
            n = math.sqrt(sum(q * q for q in pose[3:]))
            if not all(math.isfinite(v) for v in pose) or n < 1e-6:
                response.success = False
                response.message = f"start_pose: expected x y z qx qy qz qw (finite, quaternion norm > 0), got {pose}"
                return response
            pose = pose[:3] + [q / n for q in pose[3:]]

        def reset_all():
            for port in self.ports:
                position, quat = (pose[:3], pose[3:]) if custom else port.robot.default_start_pose()
                port.robot.set_wrench_command([0.0] * 6)
                port.robot.set_teacher_wrench([0.0] * 6)
                port.robot.hold(False)
                port.active = port.holding = False
                port.peak_force = 0.0
                port.robot.reset(position, quat)
            self.publish_all()
            return self.world.t
        try:
            t = self.in_physics(reset_all)
        except (ValueError, RuntimeError, TimeoutError) as exc:
            response.success, response.message = False, f"reset failed: {exc}"
            return response
        response.success = True
        response.message = json.dumps({"t": t})
        return response

    def close(self):
        self.running = False
        if getattr(self, "thread", None) is not None:
            self.thread.join(timeout=1.0)
        self.world.close()


class _RobotPort:
    """Publishers, subscriptions and reusable messages of one robot."""

    def __init__(self, node, index, pre, qos):
        self.node, self.pre, self.robot = node, pre, node.world.robots[index]
        self.active = self.holding = False
        self.last_cmd_wall = 0.0
        self.dropped = 0
        self.peak_force = 0.0  # N, largest |ft_wrench force| held for 2 samples since the last reset
        self._prev_force = 0.0
        self.last_position = self.last_quat = None
        self._last_drop_log = 0.0
        self.pose_pub = node.create_publisher(PoseStamped, pre + names.TCP_POSE, qos)
        self.twist_pub = node.create_publisher(TwistStamped, pre + names.TCP_TWIST, qos)
        self.ft_pub = node.create_publisher(WrenchStamped, pre + names.FT_WRENCH, qos)
        self.js_pub = node.create_publisher(JointState, pre + names.JOINT_STATES, qos)
        node.create_subscription(WrenchStamped, pre + names.WRENCH_COMMAND,
                                 lambda m: node.on_command(self, m), qos)
        node.create_subscription(WrenchStamped, pre + names.TEACHER_WRENCH,
                                 lambda m: node.on_teacher(self, m), qos)
        self.pose, self.twist, self.ft, self.js = PoseStamped(), TwistStamped(), WrenchStamped(), JointState()
        self.js_every = max(1, int(node.p["joint_states_every"]))
        self._n_pub = -1
        for m in (self.pose, self.twist, self.ft, self.js):
            m.header.frame_id = names.WORLD_FRAME

    def count_drop(self, msg):
        self.dropped += 1
        now = time.perf_counter()
        if now - self._last_drop_log > 1.0:
            self._last_drop_log = now
            self.node.get_logger().warn(
                f"{self.pre}: dropped {self.dropped} wrench message(s) so far (NaN/inf or frame "
                f"{msg.header.frame_id!r}; expected finite values in frame 'world')")

    def publish(self, s, sec, nsec):
        for m in (self.pose, self.twist, self.ft, self.js):
            m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
        convert.fill_pose(self.pose, s.position_world, s.quat_xyzw)
        convert.fill_twist(self.twist, s.linear_velocity_world, s.angular_velocity_world)
        convert.fill_wrench(self.ft, s.force_world, s.torque_world)
        f = s.force_world
        fn = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
        self.peak_force = max(self.peak_force, min(fn, self._prev_force))  # a one-sample impact spike is no load
        self._prev_force = fn
        self.last_position = [float(v) for v in s.position_world]
        self.last_quat = [float(v) for v in s.quat_xyzw]
        self.pose_pub.publish(self.pose)
        self.twist_pub.publish(self.twist)
        self.ft_pub.publish(self.ft)
        self._n_pub += 1
        if self._n_pub % self.js_every == 0:
            self.js.name = list(s.joint_names)
            self.js.position = [float(v) for v in s.q]
            self.js.velocity = [float(v) for v in s.qdot]
            self.js_pub.publish(self.js)


def main(args=None):
    return run_node(SimNode, "lmc-sim", __doc__.strip(), PARAMS, args=args)


if __name__ == "__main__":
    raise SystemExit(main())
