"""``lmc-teacher``: a scripted person doing kinesthetic teaching on the simulated robot.

It answers every ``ft_wrench`` sample with one ``teacher_wrench`` (zero when idle), so a simulator in
lockstep on ``teacher_wrench`` runs the demonstration deterministically, free of DDS delays.
On ``~/start`` it builds the scenario of ``world`` for demonstration ``demo_index`` (seeded by ``seed``)
and, at every ``ft_wrench`` sample, pushes the handle (``teacher_wrench``) toward its intention. It
publishes its ground truth, ``teacher/intent`` and ``teacher/phase``, and latches ``teacher/done`` when the
scenario's goal is reached (then it lets go). ``~/stop`` lets go at once.
"""
from __future__ import annotations

import types

import numpy as np
from geometry_msgs.msg import PoseStamped, TwistStamped, Vector3Stamped, WrenchStamped
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Bool, Int32
from std_srvs.srv import Trigger

from lmc_msgs_py import convert, names
from lmc_msgs_py.ros_main import run_node
from lmc_sim_bridge.teacher import make_teacher
from lmc_sim_bridge.teaching import demo_rng
from lmc_sim_bridge.worlds import get_world

PARAMS = [
    ("world", "valley", "world whose scenario to demonstrate"),
    ("demo_index", 0, "which demonstration of the scenario (varies the start pose and side)"),
    ("seed", 0, "seed of the teacher's noise; (seed, demo_index) fixes a demonstration"),
    ("max_time", 30.0, "give up a demonstration after this many sim seconds"),
]


class TeacherNode(Node):
    def __init__(self):
        super().__init__("lmc_teacher")
        self.p = {name: self.declare_parameter(name, default).value for name, default, _ in PARAMS}
        get_world(self.p["world"])  # unknown world -> error at start
        qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.wrench_pub = self.create_publisher(WrenchStamped, names.TEACHER_WRENCH, qos)
        self.intent_pub = self.create_publisher(Vector3Stamped, names.TEACHER_INTENT, qos)
        self.phase_pub = self.create_publisher(Int32, names.TEACHER_PHASE, qos)
        self.done_pub = self.create_publisher(Bool, names.TEACHER_DONE, latched)
        self.create_subscription(PoseStamped, names.TCP_POSE, self.on_pose, qos)
        self.create_subscription(TwistStamped, names.TCP_TWIST, self.on_twist, qos)
        self.create_subscription(WrenchStamped, names.FT_WRENCH, self.on_wrench, qos)
        self.create_service(Trigger, names.SRV_START, self.on_start)
        self.create_service(Trigger, names.SRV_STOP, self.on_stop)
        self.teacher = None
        self.t0 = None
        self.state = types.SimpleNamespace(position_world=None, quat_xyzw=None,
                                           linear_velocity_world=np.zeros(3),
                                           angular_velocity_world=np.zeros(3),
                                           force_world=np.zeros(3), torque_world=np.zeros(3))
        self.wmsg, self.imsg, self.phmsg = WrenchStamped(), Vector3Stamped(), Int32()
        self.wmsg.header.frame_id = self.imsg.header.frame_id = names.WORLD_FRAME
        self.done_pub.publish(Bool(data=False))

    def on_start(self, request, response):
        self.p["demo_index"] = self.get_parameter("demo_index").value
        self.p["seed"] = self.get_parameter("seed").value
        # the same call as the CLI's, which asks it for the start pose
        self.teacher = make_teacher(self.p["world"], int(self.p["demo_index"]),
                                    demo_rng(self.p["seed"], self.p["demo_index"]))
        self.t0 = None
        self.done_pub.publish(Bool(data=False))
        response.success = True
        response.message = f"demonstration {self.p['demo_index']} of {self.p['world']!r} started"
        return response

    def on_stop(self, request, response):
        self.let_go(done=False)
        response.success, response.message = True, "stopped"
        return response

    def on_pose(self, msg):
        self.state.position_world, self.state.quat_xyzw = convert.pose_to_numpy(msg)

    def on_twist(self, msg):
        tw = convert.twist_to_numpy(msg)
        self.state.linear_velocity_world, self.state.angular_velocity_world = tw[:3], tw[3:]

    def on_wrench(self, msg):
        if self.teacher is None:
            # hands off, but answer every sample: a simulator in lockstep on teacher_wrench keeps running
            self.wmsg.header.stamp = msg.header.stamp
            self.wrench_pub.publish(self.wmsg)
            return
        if self.state.position_world is None:
            return
        w = convert.wrench_to_numpy(msg)
        if not np.all(np.isfinite(w)):
            return
        self.state.force_world, self.state.torque_world = w[:3], w[3:]
        t = convert.stamp_to_sec(msg.header.stamp)
        if self.t0 is None:
            self.t0 = t
        out = self.teacher.step(t - self.t0, self.state)
        for m in (self.wmsg, self.imsg):
            m.header.stamp = msg.header.stamp
        convert.fill_wrench(self.wmsg, out.wrench6[:3], out.wrench6[3:])
        convert.fill_vector3(self.imsg, out.intent3)
        self.phmsg.data = int(out.phase)
        self.wrench_pub.publish(self.wmsg)
        self.intent_pub.publish(self.imsg)
        self.phase_pub.publish(self.phmsg)
        if out.done or t - self.t0 > self.p["max_time"]:
            if not out.done:
                self.get_logger().warn(f"demonstration {self.p['demo_index']}: goal not reached in "
                                       f"{self.p['max_time']} s")
            self.let_go(done=True)

    def let_go(self, done):
        self.teacher = None
        convert.fill_wrench(self.wmsg, np.zeros(3), np.zeros(3))
        if done:
            self.done_pub.publish(Bool(data=True))


def main(args=None):
    return run_node(TeacherNode, "lmc-teacher", __doc__.strip(), PARAMS, args=args)


if __name__ == "__main__":
    raise SystemExit(main())
