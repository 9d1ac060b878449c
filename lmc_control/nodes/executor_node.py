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

Speed: the node runs on the EventsExecutor; feedback is read serialized (``raw=True``) and commands go out
serialized (``lmc_msgs_py.cdr``), the topics keeping their standard types; bytes that are no such message
are a latched fault naming the topic. ``realtime_priority`` (1-99) puts the process under SCHED_FIFO at
start, as a 1 kHz robot interface on a shared machine wants (docs/PERFORMANCE.md).
"""
from __future__ import annotations

import json
import os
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
from lmc_msgs_py import cdr, names
from lmc_msgs_py.diagnostics import DiagnosticsPublisher, executor_entry
from lmc_msgs_py.frames import frame_of_pose_topic
from lmc_msgs_py.params import declare_from_table, from_rows, help_rows
from lmc_msgs_py.ros_main import bytes_publish, run_node

_QOS_CMD = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)
_QOS_FB = {False: QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT),  # real time: newest wins
           True: QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)}  # lockstep: lose nothing

RANGES = {"rate": (1.0, 10000.0), "max_force": (0.0, 10000.0), "stale_timeout": (1e-4, 60.0),
          "startup_timeout": (1e-3, 3600.0), "realtime_priority": (0, 99)}
"""Closed bounds of the numeric settings (ExecutorCore refuses what is inside them but wrong, e.g. 0)."""
TABLE = from_rows([(k, d, t) for k, (d, t) in PARAMS.items()]
                  + [("realtime_priority", 0,
                      "SCHED_FIFO priority of the process, 1-99, set at start (0: the normal scheduler); a "
                      "1 kHz robot loop on a shared machine needs it, and the account must be allowed it "
                      "(else a warning)")],
                  RANGES, read_only=["realtime_priority"])
"""The parameters with their descriptors; all but realtime_priority are read again at each configure."""


def set_realtime_priority(priority):
    """Run this process under SCHED_FIFO at ``priority`` (1-99); 0 leaves the scheduler alone.

    Returns None when done (or not asked), else one line saying why not (no permission, no such policy)."""
    if not priority:
        return None
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
    except (OSError, AttributeError) as exc:
        why = exc.strerror if isinstance(exc, OSError) else exc
        return (f"realtime_priority {priority}: not set ({why}); running under the normal scheduler (allow it "
                f"with `ulimit -r` or CAP_SYS_NICE)")
    return None


_DOUBLES = {names.TCP_POSE: 7, names.TCP_TWIST: 6, names.FT_WRENCH: 6, names.FT_SENSOR_POSE: 7}
"""float64 fields of each feedback topic's message after its header (lmc_msgs_py.cdr)."""


class ExecutorNode(LifecycleNode):
    def __init__(self, node_name="executor", **kwargs):
        super().__init__(node_name, **kwargs)
        declare_from_table(self, TABLE)
        why = set_realtime_priority(self.get_parameter("realtime_priority").value)
        if why:
            self.get_logger().warning(why)
        self.core, self.active, self.last_fault, self.lockstep, self.run = None, False, None, False, 0
        self._io, self._control_timer, self._velocity = [], None, False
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
        cls, topic = ((TwistStamped, names.TWIST_COMMAND) if self._velocity
                      else (WrenchStamped, names.WRENCH_COMMAND))
        self._pub = self.create_publisher(cls, topic, _QOS_CMD)
        self._publish = bytes_publish(self._pub)  # every callback runs in the one spin thread
        qos = _QOS_FB[self.lockstep]
        self._enc = cdr.stamped_encoder(names.WORLD_FRAME, 6)  # a WrenchStamped or a TwistStamped
        # feedback comes in serialized (raw) and is read with lmc_msgs_py.cdr: no message objects per sample
        self._io = [self._pub] + [
            self.create_subscription(cls, topic, lambda m, t=topic: self._feedback(t, m), qos, raw=True)
            for cls, topic in ((PoseStamped, names.TCP_POSE), (TwistStamped, names.TCP_TWIST),
                               (WrenchStamped, names.FT_WRENCH))]
        sensor = frame_of_pose_topic(self.resolve_topic_name(names.FT_SENSOR_POSE))  # a wrench may be in it
        self._io.append(self.create_subscription(PoseStamped, names.FT_SENSOR_POSE,
                                                 lambda m: self._frame_pose(sensor, m), qos, raw=True))
        # the node's clock as float s; without sim time that is the system clock, read without rclpy's Time
        self._clock_s = ((lambda: self.get_clock().now().nanoseconds * 1e-9)
                         if self.get_parameter("use_sim_time").value else time.time)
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

    def _decode(self, topic, data):
        """(sec, nanosec, frame_id, values) of a serialized feedback message; None for bytes that are not one
        (a latched fault names the topic: a driver that sends such bytes cannot be trusted)."""
        try:
            return cdr.decode_stamped(data, _DOUBLES[topic])
        except ValueError as exc:
            self.core.refuse(topic, str(exc))
            return None

    def _feedback(self, topic, data):
        if self.core is None:
            return
        msg = self._decode(topic, data)
        if msg is None:
            return self._diag_check()
        sec, nsec, frame_id, v = msg
        a, b = v[:3], v[3:]
        # real time: stamps are judged against the node's clock (0 = no /clock heard yet under sim time)
        clock = None if self.lockstep else (self._clock_s() or None)
        self.core.feed(topic, time.monotonic(), frame_id, sec + nsec * 1e-9, a, b, clock=clock)
        if self.lockstep and self.active and self.core.set_complete():
            self._send(self.core.step(time.monotonic()), self.core.feedback[names.TCP_POSE][0])
        self._diag_check()

    def _frame_pose(self, frame, data):
        if self.core is not None:
            msg = self._decode(names.FT_SENSOR_POSE, data)
            if msg is None:
                return self._diag_check()
            sec, nsec, frame_id, v = msg
            self.core.feed_frame_pose(frame, sec + nsec * 1e-9, v[:3], v[3:], frame_id=frame_id)
            if self.lockstep and self.active and self.core.set_complete():  # it may complete a feedback set
                self._send(self.core.step(time.monotonic()), self.core.feedback[names.TCP_POSE][0])

    def _control_tick(self):
        if self.active:
            now = self._clock_s()
            self._send(self.core.step(time.monotonic(), now), now)
            self._diag_check()

    def _send(self, command, stamp):  # a wrench, or in velocity mode a twist; stamp s (None: now)
        ns = round((self._clock_s() if stamp is None else stamp) * 1e9)
        sec, nsec = divmod(ns, 1_000_000_000)
        self._publish(self._enc.encode(sec, nsec, [float(v) for v in command]))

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
    return run_node(ExecutorNode, "lmc-executor", __doc__.strip(), help_rows(TABLE), args=args,
                    executor="events")


if __name__ == "__main__":
    sys.exit(main())
