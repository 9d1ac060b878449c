"""``lmc-demo-driver``: records ``count`` demonstrations by driving the sim, teacher and recorder nodes, then
exits (a launch file ends with it: ``on_exit: shutdown``).

Per demonstration it does what ``lmc record-demos`` does from the command line: set the sim's
``start_pose`` to the teacher's start pose and call the sim's ``~/reset``; name the bag
(``<world>_<index>``), wait until the recorder reports on ``/diagnostics`` a publisher matched on every topic
it records, and call the recorder's ``~/start``; record ``settle`` s at rest; set the teacher's
``demo_index`` and ``seed`` and call its ``~/start``; wait for ``teacher/done``; call the recorder's
``~/stop``. The start pose comes from the same call the teacher makes (``make_teacher`` with
``demo_rng(seed, index)``), so both agree. Node names are resolved in the driver's namespace.

Exit code 0 when every demonstration was recorded; 1 (after the teacher was told to let go and the open
bag was closed) when a node did not answer or a demonstration did not finish within ``timeout``.
"""
from __future__ import annotations

import threading
import time

import rclpy
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from lmc_msgs_py import names
from lmc_msgs_py.params import Param, declare_from_table, help_rows
from lmc_msgs_py.ros_main import run_node
from lmc_sim_bridge.teacher import make_teacher
from lmc_sim_bridge.teaching import demo_rng
from lmc_sim_bridge.worlds import get_world

PARAMS = [
    Param("world", "valley", "world to demonstrate (the teacher's and the sim's must be the same)",
          read_only=True),
    Param("count", 1, "number of demonstrations", (1, 100000), read_only=True),
    Param("first_index", 0, "demo_index of the first demonstration", (0, 2**31 - 1), read_only=True),
    Param("seed", 0, "teacher seed; (seed, demo_index) fixes a demonstration", (0, 2**31 - 1),
          read_only=True),
    Param("timeout", 60.0, "wall s allowed per demonstration", (0.1, 86400.0), read_only=True),
    Param("settle", 0.3, "wall s recorded at rest before the teacher pushes", (0.0, 60.0), read_only=True),
    Param("sim_node", "lmc_sim", "name of the sim node", read_only=True),
    Param("teacher_node", "lmc_teacher", "name of the teacher node", read_only=True),
    Param("recorder_node", "lmc_recorder", "name of the recorder node", read_only=True),
    Param("service_timeout", 30.0, "s a node may take to offer its services or answer (the sim loads its "
                                   "world first)", (0.1, 86400.0), read_only=True),
]


class DemoDriverNode(Node):
    def __init__(self):
        super().__init__("lmc_demo_driver")
        self.p = declare_from_table(self, PARAMS)
        get_world(self.p["world"])  # unknown world -> one line at start
        self.failed = None  # why the run failed, or None
        self._group = ReentrantCallbackGroup()
        self._callers = {}  # service or node name -> its client, made at the first call
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._done = None
        self._recorder_entry = None  # the recorder's latest /diagnostics entry: {key: value}
        self.create_subscription(Bool, names.TEACHER_DONE, self._on_done, latched)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 10)
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _on_done(self, msg):
        self._done = bool(msg.data)

    def _on_diagnostics(self, msg):
        want = f"{self._name('recorder_node')}: bag"
        for st in msg.status:
            if st.name == want:
                self._recorder_entry = {kv.key: kv.value for kv in st.values}

    def _wait_recorder_matched(self):
        """Until the recorder has a publisher matched on every topic it records (its /diagnostics entry has
        no ``unmatched``): a bag opened before would miss the first messages of a late-matched topic."""
        deadline = time.monotonic() + self.p["service_timeout"]
        while self._recorder_entry is None or "unmatched" in self._recorder_entry:
            if time.monotonic() > deadline or not rclpy.ok():
                missing = (self._recorder_entry or {}).get("unmatched", "(no /diagnostics entry)")
                self.get_logger().warn(f"recording although the recorder has no publisher for {missing}")
                return
            time.sleep(0.01)

    def _name(self, key):
        """A node name resolved in the driver's namespace (an absolute one stays as given)."""
        n = self.p[key]
        if n.startswith("/"):
            return n
        ns = self.get_namespace().rstrip("/")
        return f"{ns}/{n}"

    def _wait(self, fut, timeout, what):
        deadline = time.monotonic() + timeout
        while not fut.done():
            if time.monotonic() > deadline or not rclpy.ok():
                raise TimeoutError(f"no answer from {what} within {timeout:g} s")
            time.sleep(0.005)
        return fut.result()

    def _trigger(self, service, timeout=None):
        timeout = self.p["service_timeout"] if timeout is None else timeout
        cli = self._callers.get(service) or self._callers.setdefault(
            service, self.create_client(Trigger, service, callback_group=self._group))
        if not cli.wait_for_service(timeout_sec=timeout):
            raise TimeoutError(f"service {service} not available after {timeout:g} s")
        res = self._wait(cli.call_async(Trigger.Request()), timeout, service)
        if not res.success:
            raise RuntimeError(f"{service} refused: {res.message}")
        return res.message

    def _set(self, node, params):
        timeout = self.p["service_timeout"]
        client = self._callers.get(node) or self._callers.setdefault(
            node, AsyncParameterClient(self, node, callback_group=self._group))
        if not client.wait_for_services(timeout_sec=timeout):
            raise TimeoutError(f"node {node} has no parameter services after {timeout:g} s")
        res = self._wait(client.set_parameters([Parameter(k, value=v) for k, v in params.items()]),
                         timeout, f"parameters of {node}")
        for r in res.results:
            if not r.successful:
                raise RuntimeError(f"{node}: parameter refused: {r.reason}")

    def _run(self):
        sim, teacher, recorder = (self._name(k) for k in ("sim_node", "teacher_node", "recorder_node"))
        recording = False
        log = self.get_logger()
        try:
            for k in range(self.p["count"]):
                index = self.p["first_index"] + k
                t = make_teacher(self.p["world"], index, demo_rng(self.p["seed"], index))
                position, quat = t.start_pose
                self._set(sim, {"start_pose": [float(v) for v in (*position, *quat)]})
                self._trigger(f"{sim}/reset")
                self._set(recorder, {"bag_name": f"{self.p['world']}_{index}"})
                self._wait_recorder_matched()
                log.info(f"demonstration {index}: recording to {self._trigger(f'{recorder}/start')}")
                recording = True
                time.sleep(self.p["settle"])  # free-space samples at rest, as lmc record-demos takes them
                self._set(teacher, {"demo_index": index, "seed": self.p["seed"]})
                self._done = None
                self._trigger(f"{teacher}/start")
                deadline = time.monotonic() + self.p["timeout"]
                while self._done is not True:
                    if time.monotonic() > deadline or not rclpy.ok():
                        raise TimeoutError(f"demonstration {index} did not finish within "
                                           f"{self.p['timeout']:g} s")
                    time.sleep(0.01)
                time.sleep(0.2)  # the last samples reach the recorder
                log.info(f"demonstration {index}: {self._trigger(f'{recorder}/stop')}")
                recording = False
        except (TimeoutError, RuntimeError) as exc:
            self.failed = str(exc)
            log.error(f"stopped: {exc}")
            for service, needed in ((f"{teacher}/stop", True), (f"{recorder}/stop", recording)):
                if needed:
                    try:
                        self._trigger(service, timeout=5.0)
                    except (TimeoutError, RuntimeError) as exc2:
                        log.error(str(exc2))
        except Exception as exc:  # noqa: BLE001 -- e.g. the context shut down under a call (Ctrl-C)
            if rclpy.ok():
                self.failed = f"{type(exc).__name__}: {exc}"
                log.error(f"stopped: {self.failed}")
        rclpy.try_shutdown()  # ends run_node's spin loop: the launch shuts down with this node


def main(args=None):
    made = []

    def factory():
        made.append(DemoDriverNode())
        return made[-1]
    code = run_node(factory, "lmc-demo-driver", __doc__.strip(), help_rows(PARAMS), args=args,
                    executor="multi")
    return code or (1 if made and made[0].failed else 0)


if __name__ == "__main__":
    raise SystemExit(main())
