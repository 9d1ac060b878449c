"""``lmc-teacher``: a scripted person doing kinesthetic teaching on the simulated robot.

It answers every ``ft_wrench`` sample with one ``teacher_wrench`` (zero when idle), so a simulator in
lockstep on ``teacher_wrench`` runs the demonstration deterministically, free of DDS delays: a step waits
for the ``tcp_pose`` and ``tcp_twist`` of the sample's stamp (the topics arrive independently; until the next
sample at most), and the same state sent again (the simulator's idle re-publish on a slow machine) gets the
same answer again, the scenario not stepped twice.
On ``~/start`` it builds the scenario of ``world`` for demonstration ``demo_index`` (seeded by ``seed``)
and, at every ``ft_wrench`` sample, pushes the handle (``teacher_wrench``) toward its intention. It
publishes its ground truth, ``teacher/intent`` and ``teacher/phase``, and latches ``teacher/done`` when the
scenario's goal is reached (then it lets go). ``~/stop`` lets go at once; ``~/start`` while a demonstration
runs is refused.

``ft_wrench`` may come in ``world`` (world axes, torque about the TCP) or, as an F/T driver and the
simulator's ``ft_frame:=sensor`` publish it, in the sensor frame whose world pose arrives on
``ft_sensor_pose`` (``<ns>ft_sensor``): it is taken into world axes about the TCP
(:func:`lmc_sim_bridge.teaching.wrench_at_tcp`) with the pose of its stamp, or the newest pose when that
stamp's has not arrived yet (DDS does not order topics; the sensor moves less than a millimetre in 2 ms).

Inputs it cannot use (:func:`lmc_sim_bridge.teaching.unusable_sample`: not finite, in a frame that is not
``world`` and whose pose has not arrived, implausible, a quaternion that is not a unit one; or a sample
stamped before the previous one or more than ``MAX_STAMP_JUMP`` s after it) are skipped, counted and named
in a warning at most once a second. Every ``ft_wrench`` is answered all the same (the last wrench again): a
simulator in lockstep never waits.
"""
from __future__ import annotations

import math
import time
import types

import numpy as np
from geometry_msgs.msg import PoseStamped, TwistStamped, Vector3Stamped, WrenchStamped
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Bool, Int32
from std_srvs.srv import Trigger

from lmc_msgs_py import convert, names
from lmc_msgs_py.frames import FramePoses, frame_of_pose_topic
from lmc_msgs_py.params import Param, declare_from_table, help_rows
from lmc_msgs_py.ros_main import run_node, stream_qos
from lmc_sim_bridge.teacher import make_teacher
from lmc_sim_bridge.teaching import demo_rng, unusable_sample, wrench_at_tcp
from lmc_sim_bridge.worlds import get_world

PARAMS = [
    Param("world", "valley", "world whose scenario to demonstrate", read_only=True),
    Param("demo_index", 0, "which demonstration of the scenario (varies the start pose and side); read at "
                           "every ~/start", (0, 2**31 - 1)),
    Param("seed", 0, "seed of the teacher's noise; (seed, demo_index) fixes a demonstration; read at every "
                     "~/start", (0, 2**31 - 1)),
    Param("max_time", 30.0, "give up a demonstration after this many sim seconds (> 0)", (0.0, 1e9),
          read_only=True, expected="a finite number of seconds > 0"),
]
MAX_STAMP_JUMP = 1.0  # s between two ft_wrench samples of one demonstration (the simulator sends 2 ms)


class TeacherNode(Node):
    def __init__(self):
        super().__init__("lmc_teacher")
        self.p = declare_from_table(self, PARAMS)  # a value outside its range: refused here, one line
        get_world(self.p["world"])  # unknown world -> error at start
        if not self.p["max_time"] > 0:  # the range includes 0 (rclpy's ranges are closed)
            raise ValueError(f"max_time: expected a finite number of seconds > 0, got {self.p['max_time']!r}")
        qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        streams = stream_qos()  # recorded: kept for a recorder that falls behind
        self.wrench_pub = self.create_publisher(WrenchStamped, names.TEACHER_WRENCH, streams)
        self.intent_pub = self.create_publisher(Vector3Stamped, names.TEACHER_INTENT, streams)
        self.phase_pub = self.create_publisher(Int32, names.TEACHER_PHASE, streams)
        self.done_pub = self.create_publisher(Bool, names.TEACHER_DONE, latched)
        self.create_subscription(PoseStamped, names.TCP_POSE, self.on_pose, qos)
        self.create_subscription(TwistStamped, names.TCP_TWIST, self.on_twist, qos)
        # the sensor frame's name follows from its pose topic: <ns>ft_sensor on <ns>ft_sensor_pose;
        # subscribed before ft_wrench, as tcp_pose is: the executor serves ready subscriptions in that
        # order, so a pose and the wrench of its stamp that arrive together are read pose first
        self.sensor_frame = frame_of_pose_topic(self.resolve_topic_name(names.FT_SENSOR_POSE))
        self.frames = FramePoses()
        self.pending = None  # an ft_wrench waiting for the pose, twist (and sensor pose) of its stamp
        self.pose_t = self.twist_t = -math.inf  # stamps (s) of the newest tcp_pose and tcp_twist
        self.synced = False  # the last sample answered had its pose of the same stamp: a simulator's states
        self.create_subscription(PoseStamped, names.FT_SENSOR_POSE, self.on_sensor_pose, qos)
        self.create_subscription(WrenchStamped, names.FT_WRENCH, self.on_wrench, qos)
        self.create_service(Trigger, names.SRV_START, self.on_start)
        self.create_service(Trigger, names.SRV_STOP, self.on_stop)
        self.teacher = None
        self.t0 = self.t_last = None
        self.skipped, self._warned = 0, -math.inf
        self.state = types.SimpleNamespace(position_world=None, quat_xyzw=None, **{
            k: np.zeros(3) for k in ("linear_velocity_world", "angular_velocity_world", "force_world",
                                     "torque_world")})
        self.wmsg, self.imsg, self.phmsg = WrenchStamped(), Vector3Stamped(), Int32()
        self.wmsg.header.frame_id = self.imsg.header.frame_id = names.WORLD_FRAME
        self.done_pub.publish(Bool(data=False))

    def on_start(self, request, response):
        response.success = False
        if self.teacher is not None:
            response.message = f"already demonstrating {self.p['demo_index']}; call ~/stop first"
            return response
        index, seed = self.get_parameter("demo_index").value, self.get_parameter("seed").value
        try:  # the same call as the CLI's, which asks it for the start pose
            teacher = make_teacher(self.p["world"], int(index), demo_rng(seed, index))
        except (ValueError, TypeError) as exc:  # a negative seed or index
            response.message = (f"cannot start: demo_index {index}, seed {seed}: {exc} "
                                "(expected integers >= 0)")
            self.get_logger().warn(response.message)
            return response
        self.p["demo_index"], self.p["seed"], self.teacher = index, seed, teacher
        self.t0 = self.t_last = None
        self.done_pub.publish(Bool(data=False))
        response.success = True
        response.message = f"demonstration {self.p['demo_index']} of {self.p['world']!r} started"
        return response

    def on_stop(self, request, response):
        was = self.teacher is not None
        self.let_go(done=False)
        response.success, response.message = True, "stopped" if was else "was not demonstrating"
        return response

    def skip(self, why):
        """Count an input that cannot be used; warn at most once a second."""
        self.skipped += 1
        if time.monotonic() - self._warned >= 1.0:
            self._warned = time.monotonic()
            self.get_logger().warn(f"skipped {self.skipped} input(s) so far, the last: {why}")

    def usable(self, msg, values, kind):
        """True when the sample can be used, else it is counted as skipped."""
        why = unusable_sample(kind, values, msg.header.frame_id)
        if why is not None:
            self.skip(why)
        return why is None

    def on_pose(self, msg):
        position, quat = convert.pose_to_numpy(msg)
        self.pose_t = convert.stamp_to_sec(msg.header.stamp)  # arrived; an unusable one keeps the last pose
        if self.usable(msg, np.concatenate([position, quat]), "tcp_pose"):
            self.state.position_world, self.state.quat_xyzw = position, quat
        self._answer_held()

    def on_sensor_pose(self, msg):
        position, quat = convert.pose_to_numpy(msg)
        if self.usable(msg, np.concatenate([position, quat]), "ft_sensor_pose"):
            self.frames.update(self.sensor_frame, convert.stamp_to_sec(msg.header.stamp), position, quat)
            self._answer_held()

    def on_twist(self, msg):
        tw = convert.twist_to_numpy(msg)
        self.twist_t = convert.stamp_to_sec(msg.header.stamp)
        if self.usable(msg, tw, "tcp_twist"):
            self.state.linear_velocity_world, self.state.angular_velocity_world = tw[:3], tw[3:]
        self._answer_held()

    def _inputs_in(self, msg):
        """True when the pose and the twist (if one ever came) of the wrench sample's stamp, or later ones,
        have arrived, and the pose of its sensor frame when it is in one: DDS delivers the topics
        independently, and a step on the previous sample's pose would make the demonstration depend on the
        delivery order. Pose and twist are waited for only while their stamps keep up with the wrench's (a
        simulator's states); a source whose stamps differ is answered at once."""
        t = convert.stamp_to_sec(msg.header.stamp)
        if self.synced and (self.pose_t < t or -math.inf < self.twist_t < t):  # a twist only if one came
            return False
        frame = msg.header.frame_id.strip("/")
        return frame != self.sensor_frame or self.frames.has_stamp(self.sensor_frame, t)

    def _answer_held(self):
        held = self.pending
        if held is not None and self._inputs_in(held):
            self.pending = None
            self.answer(held)

    def on_wrench(self, msg):
        """Answer the sample; while demonstrating, one whose pose, twist or sensor pose of the same stamp has
        not arrived yet (the topics are delivered independently) waits for them, until the next sample
        comes."""
        if self.pending is not None:  # its inputs never came: answered with what there is, not left waiting
            held, self.pending = self.pending, None
            self.answer(held)
        if self.teacher is not None and not self._inputs_in(msg):
            self.pending = msg
            return
        self.answer(msg)

    def answer(self, msg):
        """One teacher step on an ``ft_wrench`` sample, or the last wrench again when it cannot be used."""
        self.wmsg.header.stamp = msg.header.stamp  # every sample is answered: lockstep goes on
        if self.teacher is None or self.state.position_world is None:  # hands off
            self.wrench_pub.publish(self.wmsg)
            return
        t = convert.stamp_to_sec(msg.header.stamp)
        self.synced = self.pose_t >= t
        if t == self.t_last:  # the same state again (the simulator's idle re-publish): the same answer
            self.wrench_pub.publish(self.wmsg)
            return
        w, why = wrench_at_tcp(convert.wrench_to_numpy(msg), msg.header.frame_id, t, self.frames,
                               self.state.position_world)
        if why is not None:
            self.skip(why)
        else:
            if self.t_last is not None and not 0.0 <= t - self.t_last <= MAX_STAMP_JUMP:
                self.skip(f"ft_wrench stamped {t - self.t_last:+.6g} s after the previous one "
                          f"(expected 0 to {MAX_STAMP_JUMP:g} s)")
            else:
                return self.step(w, t, msg.header.stamp)
        self.wrench_pub.publish(self.wmsg)

    def step(self, w, t, stamp):
        """One teacher step on the F/T sample ``w`` at ``t`` (s); publishes wrench, intent and phase."""
        self.state.force_world, self.state.torque_world = w[:3], w[3:]
        if self.t0 is None:
            self.t0 = t
        self.t_last = t
        try:
            out = self.teacher.step(t - self.t0, self.state)
            if not (np.all(np.isfinite(out.wrench6)) and np.all(np.isfinite(out.intent3))):
                raise FloatingPointError("its wrench or intent is not finite")
        except Exception as exc:  # noqa: BLE001 -- a scenario that cannot go on must not end the node
            self.get_logger().error(f"demonstration {self.p['demo_index']} stopped at t = "
                                    f"{t - self.t0:.3f} s: {exc}; letting go")
            self.let_go(done=False)
            self.wrench_pub.publish(self.wmsg)
            return
        self.imsg.header.stamp = stamp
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

    def close(self):
        """Let go on the way out: a zero teacher_wrench, so no push is left held by the simulator."""
        if self.teacher is not None:
            self.let_go(done=False)
            self.wrench_pub.publish(self.wmsg)

    def let_go(self, done):
        self.teacher = None
        convert.fill_wrench(self.wmsg, np.zeros(3), np.zeros(3))
        if done:
            self.done_pub.publish(Bool(data=True))


def main(args=None):
    return run_node(TeacherNode, "lmc-teacher", __doc__.strip(), help_rows(PARAMS), args=args)


if __name__ == "__main__":
    raise SystemExit(main())
