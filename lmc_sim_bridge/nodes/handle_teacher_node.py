"""``lmc-handle-teacher``: a person's hand on the simulated robot's handle, moved from outside (a web page).

It holds the handle at the newest pose on ``teacher/handle`` (geometry_msgs/PoseStamped, frame ``world``:
where the person wants the handle, the flange) through the force-limited spring-damper of
:class:`lmc_sim_bridge.handle_teacher.HandleTeacher`, and answers every ``tcp_twist`` of the simulator with
one ``teacher_wrench`` at the handle (zero while it holds nothing). ``~/stop`` lets go (zero wrench from the
next state on); a new ``teacher/handle`` pose takes hold again. On shutdown it lets go and says so with a
last zero wrench, and the simulator zeroes a teacher_wrench that stays silent, so no push is left on the arm.

Inputs it cannot use (not finite, not in frame ``world``, implausible, a quaternion that is not a unit one)
are skipped, counted and named in a warning at most once a second.
"""
from __future__ import annotations

import math
import time

import numpy as np
from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

from lmc_msgs_py import convert, names
from lmc_msgs_py.params import Param, declare_from_table, help_rows
from lmc_msgs_py.ros_main import run_node, stream_qos
from lmc_sim_bridge.handle_teacher import HandGains, HandleTeacher
from lmc_sim_bridge.teaching import unusable_sample
from lmc_sim_bridge.worlds import get_world

_G = HandGains()
PARAMS = [
    Param("world", "valley", "world whose tool the hand holds (its TCP offset)", read_only=True),
    Param("k_p", _G.k_p, "hand stiffness, N/m", (0.0, 1e5), read_only=True),
    Param("d_p", _G.d_p, "hand damping, N s/m", (0.0, 1e4), read_only=True),
    Param("f_spring_max", _G.f_spring_max, "largest pull of the hand's spring, N", (0.0, 200.0),
          read_only=True),
    Param("f_max", _G.f_max, "largest hand force in all, N", (0.0, 200.0), read_only=True),
    Param("k_o", _G.k_o, "orientation stiffness, N m/rad", (0.0, 1e3), read_only=True),
    Param("d_o", _G.d_o, "orientation damping, N m s/rad", (0.0, 1e2), read_only=True),
    Param("t_max", _G.t_max, "largest orientation torque, N m", (0.0, 50.0), read_only=True),
]


class HandleTeacherNode(Node):
    def __init__(self):
        super().__init__("lmc_handle_teacher")
        self.p = declare_from_table(self, PARAMS)
        spec = get_world(self.p["world"])  # unknown world -> error at start
        gains = HandGains(**{k: float(self.p[k])
                             for k in ("k_p", "d_p", "f_spring_max", "f_max", "k_o", "d_o", "t_max")})
        self.hand = HandleTeacher(spec.tool.tcp_offset, gains)
        qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        self.wrench_pub = self.create_publisher(WrenchStamped, names.TEACHER_WRENCH, stream_qos())  # recorded
        self.create_subscription(PoseStamped, names.TCP_POSE, self.on_pose, qos)
        self.create_subscription(TwistStamped, names.TCP_TWIST, self.on_twist, qos)
        self.create_subscription(PoseStamped, names.TEACHER_HANDLE, self.on_handle, 10)
        self.create_service(Trigger, names.SRV_STOP, self.on_stop)
        self.pose = None
        self.skipped, self._warned = 0, -math.inf
        self.wmsg = WrenchStamped()
        self.wmsg.header.frame_id = names.WORLD_FRAME

    def skip(self, why):
        self.skipped += 1
        if time.monotonic() - self._warned >= 1.0:
            self._warned = time.monotonic()
            self.get_logger().warn(f"skipped {self.skipped} input(s) so far, the last: {why}")

    def on_handle(self, msg):
        position, quat = convert.pose_to_numpy(msg)
        why = unusable_sample("tcp_pose", np.concatenate([position, quat]), msg.header.frame_id)
        if why is not None:
            return self.skip(why.replace("tcp_pose", names.TEACHER_HANDLE))
        self.hand.hold(position, quat)

    def on_pose(self, msg):
        position, quat = convert.pose_to_numpy(msg)
        why = unusable_sample("tcp_pose", np.concatenate([position, quat]), msg.header.frame_id)
        if why is not None:
            return self.skip(why)
        self.pose = (position, quat)

    def on_twist(self, msg):
        tw = convert.twist_to_numpy(msg)
        why = unusable_sample("tcp_twist", tw, msg.header.frame_id)
        if why is not None or self.pose is None:
            return self.skip(why) if why else None
        w = self.hand.wrench(self.pose[0], self.pose[1], tw[:3], tw[3:])
        self.wmsg.header.stamp = msg.header.stamp
        convert.fill_wrench(self.wmsg, w[:3], w[3:])
        self.wrench_pub.publish(self.wmsg)

    def on_stop(self, request, response):
        was = self.hand.holding
        self.hand.release()
        response.success, response.message = True, "let go" if was else "was not holding"
        return response

    def close(self):
        """Let go on the way out, with a zero teacher_wrench."""
        self.hand.release()
        convert.fill_wrench(self.wmsg, np.zeros(3), np.zeros(3))
        self.wrench_pub.publish(self.wmsg)


def main(args=None):
    return run_node(HandleTeacherNode, "lmc-handle-teacher", __doc__.strip(), help_rows(PARAMS), args=args)


if __name__ == "__main__":
    raise SystemExit(main())
