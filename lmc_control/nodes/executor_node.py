"""lmc-executor: a lifecycle node that runs an LMC policy through Cartesian impedance control.

configure: load + validate ``policy`` on a thread (status ``configuring``: ``~/stop`` and the status answer
meanwhile); a refusal names the file in ``last_fault`` of the status, the node stays unconfigured. activate:
publish ``wrench_command`` (zero until ``~/start``); deactivate: zero wrench. A transition not possible from
the state is refused (success=false, why in ``refused`` of the status; ``lifecycle_guard``). ``~/start`` /
``~/stop`` (std_srvs/Trigger) begin and end a run; ``~/start`` during one is refused, an accepted one counts
``run`` up (in the status; the answer is ``{"run": n}``). Status on ``executor/status`` (std_msgs/String,
JSON) at 10 Hz. SIGINT / SIGTERM (``run_node``): a zero wrench, then exit 0. ``command_interface:=velocity``:
all of it on ``twist_command`` (TwistStamped, eq. 2.4; zero = a zero twist). The logic is
``lmc_control.executor_core.ExecutorCore``; this is the shell.

Real time: a timer at ``rate`` commands the latest wrench; feedback stamps are judged against the node's
clock (``lmc_control.safety``; under ``use_sim_time`` that is ``/clock``). ``lockstep``: every complete
feedback set (one new message on each of tcp_pose, tcp_twist, ft_wrench) triggers exactly one update and one
wrench_command, stamped with the tcp_pose stamp, so a simulator waiting for the command advances
deterministically (``~/stop`` then sends nothing extra; deactivate and shutdown still send one zero wrench).
"""
from __future__ import annotations

import json
import sys
import time

from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
from rclpy.duration import Duration
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from std_srvs.srv import Trigger

from lmc_control.executor_core import SETTINGS as PARAMS, ExecutorCore
from lmc_control.nodes.lifecycle_guard import attempt, guard_transitions
from lmc_msgs_py import convert as cv
from lmc_msgs_py import names
from lmc_msgs_py.diagnostics import DiagnosticsPublisher, executor_entry
from lmc_msgs_py.frames import frame_of_pose_topic
from lmc_msgs_py.params import declare_from_table, from_rows, help_rows
from lmc_msgs_py.ros_main import run_node

_QOS_CMD = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)
_QOS_FB = {False: QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT),  # real time: newest wins
           True: QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)}  # lockstep: lose nothing

RANGES = {"rate": (1.0, 10000.0), "max_force": (0.0, 10000.0), "stale_timeout": (1e-4, 60.0),
          "startup_timeout": (1e-3, 3600.0)}
"""Closed bounds of the numeric settings (ExecutorCore refuses what is inside them but wrong, e.g. 0)."""
TABLE = from_rows([(k, d, t) for k, (d, t) in PARAMS.items()], RANGES)
"""The parameters with their descriptors; none read-only: every one is read again at each configure."""


def _unpack(topic, msg):
    """(a, b) of a feedback message as ExecutorCore.feed takes them."""
    if topic == names.TCP_POSE:
        return cv.pose_to_numpy(msg)
    w = cv.twist_to_numpy(msg) if topic == names.TCP_TWIST else cv.wrench_to_numpy(msg)
    return w[:3], w[3:]


class ExecutorNode(LifecycleNode):
    def __init__(self, node_name="executor", **kwargs):
        super().__init__(node_name, **kwargs)
        declare_from_table(self, TABLE)
        self.core, self.active, self.last_fault, self.lockstep, self.run = None, False, None, False, 0
        self._io, self._control_timer, self._velocity, self._cmd = [], None, False, None
        self._status_pub = self.create_publisher(String, names.EXECUTOR_STATUS, 10)
        self.create_timer(0.1, self._status_tick)
        self._diag, self._diag_key = DiagnosticsPublisher(self, self.get_fully_qualified_name()), None
        self.create_service(Trigger, names.SRV_START, self._srv_start)
        self.create_service(Trigger, names.SRV_STOP, self._srv_stop)
        guard_transitions(self, self._load)  # configure loads on a thread; invalid transitions are refused

    def _load(self):
        return ExecutorCore.from_settings({key: self.get_parameter(key).value for key in PARAMS},
                                          warn=self.get_logger().warn)

    def on_configure(self, state):
        core, exc = self.prepared or attempt(self._load)  # prepared on the guard's thread, if it came that way
        if exc is not None:  # always a new text: it names the file of this attempt
            self.last_fault = f"configure refused: {exc}"
            self.get_logger().error(self.last_fault)
            return TransitionCallbackReturn.FAILURE
        self.core, self.lockstep, self._velocity = core, core.lockstep, core.command_interface == "velocity"
        new, cls, topic = ((cv.new_twist_stamped, TwistStamped, names.TWIST_COMMAND) if self._velocity
                           else (cv.new_wrench_stamped, WrenchStamped, names.WRENCH_COMMAND))
        self._cmd, self._pub = new(names.WORLD_FRAME), self.create_publisher(cls, topic, _QOS_CMD)
        qos = _QOS_FB[self.lockstep]
        self._io = [self._pub] + [
            self.create_subscription(cls, topic, lambda m, t=topic: self._feedback(t, m), qos)
            for cls, topic in ((PoseStamped, names.TCP_POSE), (TwistStamped, names.TCP_TWIST),
                               (WrenchStamped, names.FT_WRENCH))]
        sensor = frame_of_pose_topic(self.resolve_topic_name(names.FT_SENSOR_POSE))  # a wrench may be in it
        self._io.append(self.create_subscription(PoseStamped, names.FT_SENSOR_POSE,
                                                 lambda m: self._frame_pose(sensor, m), qos))
        rate = self.get_parameter("rate").value
        self._control_timer = None if self.lockstep else self.create_timer(1.0 / rate, self._control_tick)
        self.last_fault = None
        self.get_logger().info(f"configured: {self.get_parameter('policy').value} "
                               f"({len(core.runner.controllers)} phase(s))")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state):
        self.active = True
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state):
        self._halt()
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state):
        self._halt()
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    on_shutdown = on_cleanup

    def on_signal(self):
        """SIGINT / SIGTERM (run_node, the context still valid): zero wrench now, delivered before the exit."""
        if self.core is not None:
            self._halt()
            self._pub.wait_for_all_acked(Duration(seconds=0.2))  # reliable: the subscribers have it

    def close(self):
        """Called by run_node before destroy_node: leave the robot with a zero wrench."""
        if self.active:
            self._halt()

    def _halt(self):
        if self.core is not None:
            if self.core.state in ("waiting", "running", "done"):
                self.core.stop()
            self._send((0.0,) * 6, None)
        self.active = False

    def _teardown(self):
        if self._control_timer is not None:
            self.destroy_timer(self._control_timer)
        for ent in self._io[1:]:
            self.destroy_subscription(ent)
        if self._io:
            self.destroy_publisher(self._io[0])
        self._io, self._control_timer, self.core = [], None, None

    def _feedback(self, topic, msg):
        if self.core is None:
            return
        a, b = _unpack(topic, msg)
        # real time: stamps are judged against the node's clock (0 = no /clock heard yet under sim time)
        clock = None if self.lockstep else (self.get_clock().now().nanoseconds * 1e-9 or None)
        self.core.feed(topic, time.monotonic(), msg.header.frame_id, cv.stamp_to_sec(msg.header.stamp), a, b,
                       clock=clock)
        if self.lockstep and self.active and self.core.set_complete():
            self._send(self.core.step(time.monotonic()), self.core.feedback[names.TCP_POSE][0])
        self._diag_check()

    def _frame_pose(self, frame, msg):
        if self.core is not None:
            self.core.feed_frame_pose(frame, cv.stamp_to_sec(msg.header.stamp), *cv.pose_to_numpy(msg),
                                      frame_id=msg.header.frame_id)
            if self.lockstep and self.active and self.core.set_complete():  # it may complete a feedback set
                self._send(self.core.step(time.monotonic()), self.core.feedback[names.TCP_POSE][0])

    def _control_tick(self):
        if self.active:
            now = self.get_clock().now().nanoseconds * 1e-9
            self._send(self.core.step(time.monotonic(), now), now)
            self._diag_check()

    def _send(self, command, stamp):  # a wrench, or in velocity mode a twist; stamp s (None: now)
        msg = self._cmd
        if stamp is None:
            msg.header.stamp = self.get_clock().now().to_msg()
        else:
            cv.fill_stamp_sec(msg.header.stamp, stamp)
        self._pub.publish(cv.fill_twist(msg, command[:3], command[3:]) if self._velocity
                          else cv.fill_wrench(msg, command))

    def _diag_check(self):
        """A fault, a stop or a hold goes to /diagnostics at once, not at the next status tick."""
        c = self.core
        key = None if c is None else (c.state, c.last_fault, c.holding)
        if key != self._diag_key:
            self._diag_key = key
            self._status_tick()

    def _srv_start(self, request, response):
        if not self.active:
            self.refused = "start refused: not active (configure and activate first)"
        elif self.core.state in ("waiting", "running"):
            self.refused = (f"start refused: run {self.run} already running (state {self.core.state}, phase "
                            f"{self.core.runner.phase}); call ~/stop first")
        else:
            self.run += 1
            self.core.start(time.monotonic())
            response.success, response.message = True, json.dumps({"run": self.run})
            return response
        self.get_logger().warning(self.refused)
        response.success, response.message = False, self.refused
        return response

    def _srv_stop(self, request, response):
        if self.core is not None:
            self.core.stop()
            if self.active and not self.lockstep:  # lockstep: the next feedback set gets the zero
                self._send((0.0,) * 6, None)
        response.success, response.message = True, "stopped"
        return response

    def _status_tick(self):
        if self.core is None:
            state = "configuring" if self.transition_busy == "configure" else "unconfigured"
            status = {"state": state, "phase": None, "time_in_phase": 0.0, "last_fault": self.last_fault}
        else:
            self.core.supervise(time.monotonic())
            status = self.core.status()
            if not self.active:
                status["state"] = "inactive"
        status.update(run=self.run, refused=self.refused)  # refused: the last refused request, with why
        self._status_pub.publish(String(data=json.dumps(status)))
        self._diag.update("run", executor_entry(status))


def main(args=None):
    """``lmc-executor`` / ``python -m lmc_control.nodes.executor_node``: spin until Ctrl-C (Jazzy form)."""
    return run_node(ExecutorNode, "lmc-executor", __doc__.strip(), help_rows(TABLE), args=args)


if __name__ == "__main__":
    sys.exit(main())
