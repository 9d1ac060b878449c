"""The recorder node as a real process over loopback DDS: nothing dropped at 500 Hz x 6 topics, no
overwrite, clean SIGTERM, and a SIGKILLed bag repaired with >= 99 % of what was published."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from _helpers import wait_until  # noqa: E402
from lmc_msgs_py import bag_repair, bags, convert  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

RATE_HZ = 500.0
TOPICS = ["tcp_pose", "tcp_twist", "ft_wrench", "joint_states", "teacher/intent", "teacher/phase"]


class Harness:
    """A test-side node (own Context) with one publisher per topic, service clients and a spinner."""

    def __init__(self, namespace):
        from geometry_msgs.msg import PoseStamped, TwistStamped, Vector3Stamped, WrenchStamped
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Int32
        self.ns = namespace
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("recorder_test", namespace=namespace, context=self.context)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2000, reliability=ReliabilityPolicy.RELIABLE)
        types = [PoseStamped, TwistStamped, WrenchStamped, JointState, Vector3Stamped, Int32]
        self.pubs = [self.node.create_publisher(t, name, qos) for t, name in zip(types, TOPICS)]
        self.msgs = [convert.new_pose_stamped(), convert.new_twist_stamped(), convert.new_wrench_stamped(),
                     convert.new_joint_state([f"j{i}" for i in range(7)]), convert.new_vector3_stamped(),
                     convert.new_int32()]
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.published = {name: 0 for name in TOPICS}
        self.stamps = []
        self.tick = 0

    def wait_matched(self, timeout=30.0):
        from std_srvs.srv import Trigger
        self.start_cli = self.node.create_client(Trigger, f"{self.ns}/recorder/start")
        self.stop_cli = self.node.create_client(Trigger, f"{self.ns}/recorder/stop")
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if (all(p.get_subscription_count() >= 1 for p in self.pubs) and self.start_cli.service_is_ready()
                    and self.stop_cli.service_is_ready()):
                return
            self.executor.spin_once(timeout_sec=0.1)
        raise AssertionError("recorder did not show up on the graph")

    def call(self, client, timeout=15.0):
        from std_srvs.srv import Trigger
        fut = client.call_async(Trigger.Request())
        self.executor.spin_until_future_complete(fut, timeout_sec=timeout)
        assert fut.done(), "service call timed out"
        return fut.result()

    def set_param(self, name, value, timeout=10.0):
        from rclpy.parameter import Parameter
        from rclpy.parameter_client import AsyncParameterClient
        cli = AsyncParameterClient(self.node, f"{self.ns}/recorder")
        assert cli.wait_for_services(timeout_sec=timeout)
        fut = cli.set_parameters([Parameter(name, value=value)])
        self.executor.spin_until_future_complete(fut, timeout_sec=timeout)
        assert fut.done() and fut.result().results[0].successful

    def publish_for(self, seconds):
        """Publish every topic at RATE_HZ (time-paced loop; stamps 2 ms apart from 100 s)."""
        n = int(round(seconds * RATE_HZ))
        t_next = time.perf_counter()
        for _ in range(n):
            self.tick += 1
            stamp = 100 * 10**9 + self.tick * 2_000_000
            self.stamps.append(stamp)
            x = self.tick * 1e-4
            convert.fill_pose(self.msgs[0], [x, 0.0, 0.1], [0.0, 0.0, 0.0, 1.0], stamp_ns=stamp)
            convert.fill_twist(self.msgs[1], [0.1, 0.0, 0.0], [0.0, 0.0, 0.0], stamp_ns=stamp)
            convert.fill_wrench(self.msgs[2], [0.0, 0.0, -2.0 * (self.tick % 2)], stamp_ns=stamp)
            convert.fill_joint_state(self.msgs[3], [x] * 7, [0.0] * 7, [0.0] * 7, stamp_ns=stamp)
            convert.fill_vector3(self.msgs[4], [0.0, 0.0, -1.0], stamp_ns=stamp)
            convert.fill_int32(self.msgs[5], self.tick)
            for pub, msg, name in zip(self.pubs, self.msgs, TOPICS):
                pub.publish(msg)
                self.published[name] += 1
            t_next += 1.0 / RATE_HZ
            delay = t_next - time.perf_counter()
            if delay > 0:
                time.sleep(delay)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def recorder_command(output_dir, *params, namespace=None):
    """The recorder node's command line with ``output_dir`` and ``-p`` for each of ``params``."""
    args = [sys.executable, "-m", "lmc_learning.nodes.recorder_node", "--ros-args"]
    if namespace is not None:
        args += ["-r", f"__ns:={namespace}"]
    args += ["-p", f"output_dir:={output_dir}"]
    for p in params:
        args += ["-p", p]
    return args


def start_recorder(namespace, output_dir, *params):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen(recorder_command(output_dir, *params, namespace=namespace), env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def run_recorder(output_dir, *params, timeout=60):
    """Run the recorder node to its exit (a bad parameter ends it at start-up); the CompletedProcess."""
    return subprocess.run(recorder_command(output_dir, *params), capture_output=True, text=True, timeout=timeout,
                          env=dict(os.environ))


def stop_process(proc, sig=signal.SIGTERM, timeout=15.0):
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
        raise AssertionError(f"recorder did not exit on {sig!r}:\n{out}")
    return proc.returncode, out


def bag_counts(bag):
    from rosbags.rosbag2 import Reader
    counts = {}
    with Reader(bag) as reader:
        for conn, _, _ in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
    return counts


@pytest.fixture
def namespace():
    return f"/rec{os.getpid()}_{int(time.monotonic() * 1000) % 100000}"


def test_no_drops_then_sigterm_finalises(tmp_path, namespace):
    proc = start_recorder(namespace, tmp_path)
    h = Harness(namespace)
    try:
        h.wait_matched()
        res = h.call(h.start_cli)
        assert res.success, res.message
        bag1 = Path(res.message)
        assert bag1.parent == tmp_path.resolve()
        assert not h.call(h.start_cli).success  # already recording
        t0 = time.perf_counter()
        h.publish_for(2.0)
        elapsed = time.perf_counter() - t0
        time.sleep(0.5)
        res = h.call(h.stop_cli)
        assert res.success, res.message
        result = json.loads(res.message)
        want = {f"{namespace}/{t}": n for t, n in h.published.items()}
        assert sum(want.values()) == 6 * 1000
        print(f"published {sum(want.values())} msgs in {elapsed:.2f} s "
              f"({sum(want.values()) / elapsed:.0f} msg/s); recorder counts {result['counts']}")
        assert {t: n for t, n in result["counts"].items() if n} == want
        assert bag_counts(bag1) == want
        # stamps: log time = header stamp; the headerless Int32 got receive time instead
        demo = bags.read_demo(bag1)
        assert len(demo) == 1000
        np.testing.assert_allclose(demo.t, (np.array(h.stamps) - h.stamps[0]) / 1e9, atol=1e-9)
        assert demo.phase is not None and demo.meta["dropped_nan"] == 0
        assert not h.call(h.stop_cli).success  # not recording

        # a second bag, then SIGTERM while recording: the bag is finalised
        res = h.call(h.start_cli)
        assert res.success and Path(res.message) != bag1
        bag2 = Path(res.message)
        before = dict(h.published)
        h.publish_for(0.5)
        time.sleep(0.5)
        rc, out = stop_process(proc, signal.SIGTERM)
        assert rc == 0, out
        assert (bag2 / "metadata.yaml").exists(), out
        assert bag_counts(bag2) == {f"{namespace}/{t}": h.published[t] - before[t] for t in TOPICS}
    finally:
        h.close()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


def test_refuses_overwrite_and_repairs_after_sigkill(tmp_path, namespace):
    (tmp_path / "taken").mkdir()
    topics = "[" + ", ".join(f"'{t}'" for t in TOPICS + ["chatter"]) + "]"
    proc = start_recorder(namespace, tmp_path, "bag_name:=taken", f"topics:={topics}")
    h = Harness(namespace)
    try:
        h.wait_matched()
        # a topic outside our table: its type comes from the graph once a publisher shows up
        from std_msgs.msg import String
        chatter = h.node.create_publisher(String, "chatter", 10)
        wait_until(lambda: chatter.get_subscription_count() >= 1, 10.0,
                   "the recorder subscribing to chatter (its type comes from the graph)")
        res = h.call(h.start_cli)
        assert not res.success and "exists" in res.message, res.message
        assert list((tmp_path / "taken").iterdir()) == []  # untouched
        h.set_param("bag_name", "killed")
        res = h.call(h.start_cli)
        assert res.success, res.message
        bag = Path(res.message)
        for i in range(10):
            chatter.publish(String(data=f"hello {i}"))
        h.publish_for(2.0)
        proc.send_signal(signal.SIGKILL)  # mid-stream: the recorder is still receiving
        proc.communicate(timeout=10)
        assert not (bag / "metadata.yaml").exists()
        with pytest.raises(bags.BagError, match="repair"):
            bags.bag_info(bag)
        result = bag_repair.repair_bag(bag)
        assert result["repaired"]
        got = bag_counts(bag)
        published = sum(h.published.values()) + 10
        print(f"after SIGKILL: {sum(got.values())} of {published} published messages recovered; {result}")
        assert sum(got.values()) >= 0.99 * published
        for t in TOPICS:
            assert got[f"{namespace}/{t}"] >= 0.99 * h.published[t]
        assert got[f"{namespace}/chatter"] == 10
        info = bags.bag_info(bag)
        assert info["message_count"] == sum(got.values())
        assert bags.read_demo(bag).meta["n_wrench"] == got[f"{namespace}/ft_wrench"]
    finally:
        h.close()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
