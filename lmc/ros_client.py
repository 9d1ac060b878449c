"""The CLI's own small rclpy node: service calls, parameter sets and waits, from plain blocking code."""
from __future__ import annotations

import threading
import time

import rclpy
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from std_srvs.srv import Trigger

from lmc_msgs_py.ros_main import ensure_loopback_env

PARAM_RETRY_S = 5.0
"""s to wait for a parameter-set answer before sending the (idempotent) request again."""


class RosClient:
    """Owns a context, a node and a spinning thread; every call blocks with a timeout."""

    def __init__(self, name="lmc_cli"):
        ensure_loopback_env()
        self.context = rclpy.Context()
        # no rclpy signal handlers: Ctrl-C must raise KeyboardInterrupt in the CLI's main thread (which
        # then stops the nodes), not quietly shut this context down while the command goes on
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.context)
        from rclpy.executors import MultiThreadedExecutor

        self.executor = MultiThreadedExecutor(num_threads=2, context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()
        self._clients = {}
        self._latest = {}

    def _spin(self):
        try:
            self.executor.spin()
        except Exception:  # shutdown races
            pass

    def prepare(self, service, timeout=10.0):
        """The (cached) client of a std_srvs/Trigger service, once the service is there: calling this early
        takes its discovery (seconds on a loaded machine) out of the first call. RuntimeError after
        ``timeout`` s."""
        cli = self._clients.get(service)
        if cli is None:
            cli = self._clients[service] = self.node.create_client(Trigger, service)
        if not cli.wait_for_service(timeout_sec=timeout):
            raise RuntimeError(f"service {service} not available after {timeout} s")
        return cli

    def trigger(self, service, timeout=10.0):
        """Call a std_srvs/Trigger service; returns (success, message)."""
        cli = self.prepare(service, timeout)
        fut = cli.call_async(Trigger.Request())
        self._wait(fut, timeout, f"service {service}")
        res = fut.result()
        return res.success, res.message

    def set_params(self, node_name, params: dict, timeout=10.0):
        client = AsyncParameterClient(self.node, node_name)
        if not client.wait_for_services(timeout_sec=timeout):
            raise RuntimeError(f"node {node_name} has no parameter services after {timeout} s")
        request = [Parameter(k, value=v) for k, v in params.items()]
        deadline = time.monotonic() + timeout
        while True:
            # a response the server sends before it has discovered this client's response reader is lost
            # (rmw "failed to send response (timeout)", seen on a loaded machine); setting the same values
            # again is harmless, so ask again rather than wait out the whole timeout for a lost answer
            fut = client.set_parameters(request)
            left = deadline - time.monotonic()
            try:
                self._wait(fut, min(PARAM_RETRY_S, max(left, 0.0)), f"set parameters of {node_name}")
                break
            except TimeoutError:
                if time.monotonic() >= deadline:
                    raise TimeoutError(f"timed out after {timeout} s: set parameters of {node_name}") from None
        for r in fut.result().results:
            if not r.successful:
                raise RuntimeError(f"{node_name}: parameter refused: {r.reason}")

    def subscribe_latest(self, msg_type, topic, latched=False):
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
        self._latest[topic] = None

        def cb(msg):
            self._latest[topic] = msg
        self.node.create_subscription(msg_type, topic, cb, qos)

    def wait_recorder_matched(self, recorder, timeout, check=None):
        """Wait up to ``timeout`` s until the recorder node ``recorder`` (its full name, e.g.
        ``/lmc_recorder``) says on ``/diagnostics`` that every topic it records has a publisher (a bag started
        before that misses the first messages of the topics still unmatched). The recorder sends its entry
        every ``diagnostics_period`` s (1 s by default). Returns the topics still unmatched at the end, comma-
        separated ("" once all are; None when no entry came from it)."""
        from diagnostic_msgs.msg import DiagnosticArray

        state = {}

        def cb(msg):
            for st in msg.status:
                if st.name.startswith(recorder + ":"):
                    state["unmatched"] = next((kv.value for kv in st.values if kv.key == "unmatched"), "")
        sub = self.node.create_subscription(DiagnosticArray, "/diagnostics", cb, 50)
        try:
            self.wait_for(lambda: state.get("unmatched") == "", timeout, "", check=check)
        except TimeoutError:
            pass
        finally:
            self.node.destroy_subscription(sub)
        return state.get("unmatched")

    def clear(self, topic):
        self._latest[topic] = None

    def latest(self, topic):
        return self._latest.get(topic)

    def wait_for(self, predicate, timeout, what, check=None):
        """Poll ``predicate()`` until true; ``check()`` may raise (e.g. a node died)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return
            if check is not None:
                check()
            time.sleep(0.02)
        raise TimeoutError(f"timed out after {timeout:.0f} s waiting for {what}")

    @staticmethod
    def _wait(fut, timeout, what):
        deadline = time.monotonic() + timeout
        while not fut.done():
            if time.monotonic() > deadline:
                raise TimeoutError(f"timed out after {timeout} s: {what}")
            time.sleep(0.005)

    def close(self):
        try:
            self.executor.shutdown(timeout_sec=1.0)
        except Exception:
            pass
        self._thread.join(timeout=2.0)  # no callback may run on a node being destroyed
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
