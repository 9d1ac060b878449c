"""Services under the EventsExecutor (``run_node(executor="events")``; the executor node is tested on it here
and runs on the SingleThreadedExecutor by default, docs/PERFORMANCE.md).

The EventsExecutor of the Jazzy 7.1 wheels hands a coroutine callback's coroutine to ``send_response``;
``lmc_msgs_py.ros_main.serve_coroutines`` turns it into a task instead. Here, in one process over loopback
DDS: the served side has its own Context spun by an EventsExecutor (``spin_once`` polled on a thread, as
``run_node`` does), the calling side another Context with a SingleThreadedExecutor.
"""
import gc
import json
import os
import threading

import pytest

rclpy = pytest.importorskip("rclpy")
from lifecycle_msgs.msg import Transition  # noqa: E402
from lifecycle_msgs.srv import ChangeState, GetState  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.task import Future  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from _helpers import wait_until  # noqa: E402
from _lmc_pointmass import valley_policy  # noqa: E402
from lmc_msgs_py.policy import dump_policy  # noqa: E402
from lmc_msgs_py.ros_main import make_executor, serve_coroutines  # noqa: E402

pytestmark = pytest.mark.ros
assert os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == "LOCALHOST"


class Served:
    """A Context whose nodes an EventsExecutor spins on a thread until :meth:`close`."""

    def __init__(self):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.ex = make_executor("events", context=self.ctx)
        self.nodes, self.errors, self._stop = [], [], threading.Event()
        self.thread = None

    def add(self, node):
        self.nodes.append(node)
        self.ex.add_node(node)
        return node

    def start(self):
        def spin():
            try:
                while not self._stop.is_set():
                    self.ex.spin_once(timeout_sec=0.01)
            except Exception as exc:  # noqa: BLE001  (a callback that raised ends the spin: the test says so)
                self.errors.append(exc)
        self.thread = threading.Thread(target=spin, daemon=True)
        self.thread.start()

    def close(self):
        self._stop.set()
        self.thread.join(2.0)
        self.ex.shutdown(timeout_sec=1.0)
        for n in self.nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=self.ctx)
        self.nodes = []
        gc.collect()  # a LifecycleNode leaves the graph with its Python object


class Caller:
    """Another Context with one client node, spun by a SingleThreadedExecutor on a thread."""

    def __init__(self, name):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node(name, context=self.ctx)
        self.ex = make_executor("single", context=self.ctx)
        self.ex.add_node(self.node)
        self.thread = threading.Thread(target=self.ex.spin, daemon=True)
        self.thread.start()
        self.clients = {}

    def call(self, srv_type, name, request, timeout=15.0):
        cli = self.clients.get(name) or self.clients.setdefault(name, self.node.create_client(srv_type, name))
        assert cli.wait_for_service(timeout_sec=timeout), f"{name} not available"
        done = threading.Event()
        fut = cli.call_async(request)
        fut.add_done_callback(lambda _: done.set())
        assert done.wait(timeout), f"no answer from {name}"
        return fut.result()

    def close(self):
        self.ex.shutdown()
        self.thread.join(2.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


@pytest.fixture
def pair():
    served, caller = Served(), Caller("events_caller")
    yield served, caller
    caller.close()
    served.close()


def test_a_coroutine_service_is_answered_while_other_callbacks_run(pair):
    served, caller = pair
    node = served.add(rclpy.create_node("events_served", context=served.ctx))
    ticks = []

    async def slow(request, response):
        fut = Future(executor=node.executor)
        ticks_before = len(ticks)

        def work():  # answers once the timer ticked 5 times after the request, or after 10 s without that
            try:
                wait_until(lambda: len(ticks) - ticks_before >= 5, 10.0, "timer ticks")
            except AssertionError:
                pass
            fut.set_result(len(ticks) - ticks_before)
        threading.Thread(target=work, daemon=True).start()
        response.success, response.message = True, json.dumps({"ticks_while_waiting": await fut})
        return response

    def plain(request, response):
        response.success, response.message = True, "plain"
        return response
    serve_coroutines(node, node.create_service(Trigger, "/events_slow", slow))
    node.create_service(Trigger, "/events_plain", plain)
    node.create_timer(0.005, lambda: ticks.append(1))
    served.start()

    answer = caller.call(Trigger, "/events_slow", Trigger.Request())
    assert answer.success and json.loads(answer.message)["ticks_while_waiting"] >= 5  # the timer ran meanwhile
    assert caller.call(Trigger, "/events_plain", Trigger.Request()).message == "plain"
    assert caller.call(Trigger, "/events_slow", Trigger.Request()).success  # and again: the node lives
    assert served.errors == [] and served.thread.is_alive()


def test_the_executor_node_answers_lifecycle_and_run_services(pair, tmp_path):
    from lmc_control.nodes.executor_node import ExecutorNode

    served, caller = pair
    path = tmp_path / "policy.yaml"
    path.write_text(dump_policy(valley_policy()))
    served.add(ExecutorNode(node_name="executor_ev", context=served.ctx,
                            parameter_overrides=[Parameter("policy", value=str(path))]))
    served.start()

    def transition(tid):
        return caller.call(ChangeState, "/executor_ev/change_state",
                           ChangeState.Request(transition=Transition(id=tid))).success

    def state():
        return caller.call(GetState, "/executor_ev/get_state", GetState.Request()).current_state.label
    assert not caller.call(Trigger, "/executor_ev/start", Trigger.Request()).success  # not active yet
    assert transition(Transition.TRANSITION_CONFIGURE)  # the policy is read on a thread, awaited
    assert not transition(Transition.TRANSITION_CONFIGURE)  # refused, answered, the node lives
    assert transition(Transition.TRANSITION_ACTIVATE)
    assert state() == "active"
    start = caller.call(Trigger, "/executor_ev/start", Trigger.Request())
    assert start.success and json.loads(start.message) == {"run": 1}
    assert caller.call(Trigger, "/executor_ev/stop", Trigger.Request()).success
    assert transition(Transition.TRANSITION_DEACTIVATE)
    assert state() == "inactive"
    assert served.errors == [] and served.thread.is_alive()


def test_bytes_publish_delivers_the_message_and_falls_back():
    """``bytes_publish`` (the hot path's publish) sends serialized bytes another node reads as the message;
    an object without rclpy's C publisher gets its own ``publish``."""
    from geometry_msgs.msg import WrenchStamped

    from lmc_msgs_py import cdr
    from lmc_msgs_py.ros_main import bytes_publish

    served = Served()
    try:
        node = served.add(rclpy.create_node("bytes_publish_sub", context=served.ctx))
        got = []
        node.create_subscription(WrenchStamped, "/bytes_publish_test", got.append, 10)
        served.start()
        ctx = rclpy.Context()
        rclpy.init(context=ctx)
        pub_node = rclpy.create_node("bytes_publish_pub", context=ctx)
        try:
            pub = pub_node.create_publisher(WrenchStamped, "/bytes_publish_test", 10)
            send = bytes_publish(pub)
            assert send is not pub.publish
            wait_until(lambda: pub.get_subscription_count() > 0, 10, "a matched subscription")
            data = cdr.stamped_encoder("world", 6).encode(7, 250, (1.0, -2.0, 3.5, 0.25, 0.0, -0.5))
            wait_until(lambda: send(data) or got, 10, "the message")
            m = got[0]
            assert (m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id) == (7, 250, "world")
            assert (m.wrench.force.x, m.wrench.force.y, m.wrench.force.z) == (1.0, -2.0, 3.5)
            assert (m.wrench.torque.x, m.wrench.torque.z) == (0.25, -0.5)
        finally:
            pub_node.destroy_node()
            rclpy.try_shutdown(context=ctx)
    finally:
        served.close()
    assert not served.errors

    class Plain:
        def publish(self, data):
            return data
    plain = Plain()
    assert bytes_publish(plain) == plain.publish
