"""The executor lifecycle node over loopback DDS: configure checks, start/stop, fail-safe rules, lockstep.

In-process: each test has its own rclpy Context and executor (spun on a thread) holding the executor node
and a fake simulator node that publishes feedback and records the commands. The domain comes from
conftest.py (per session), discovery stays on localhost.
"""
import gc
import json
import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import yaml

rclpy = pytest.importorskip("rclpy")
from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped  # noqa: E402
from lifecycle_msgs.msg import Transition  # noqa: E402
from lifecycle_msgs.srv import ChangeState, GetState  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from _helpers import wait_until  # noqa: E402
from _lmc_pointmass import valley_policy  # noqa: E402
from lmc_control.nodes.executor_node import ExecutorNode  # noqa: E402
from lmc_msgs_py import names  # noqa: E402
from lmc_msgs_py.policy import dump_policy  # noqa: E402

pytestmark = pytest.mark.ros
assert os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == "LOCALHOST"


class FakeSim:
    """Publishes tcp_pose / tcp_twist / ft_wrench (a still TCP) at 200 Hz or in lockstep; records commands."""

    def __init__(self, node, lockstep=False):
        self.node, self.lockstep = node, lockstep
        self.lock = threading.Lock()
        self.publish = {names.TCP_POSE, names.TCP_TWIST, names.FT_WRENCH}
        self.frame, self.nan, self.force = "world", False, (0.0, 0.0, 0.0)
        self.quat, self.z_offset = (0.0, 0.0, 0.0, 1.0), 0.0  # orientation sent, m added to z
        self.stamp_offset, self.freeze = 0.0, False  # real time: s added to the clock stamp; repeat a stamp
        self.commands, self.arrivals, self.status = [], [], None  # arrivals: time.monotonic() of each command
        self.pubs = {t: node.create_publisher(c, t, 10) for t, c in
                     ((names.TCP_POSE, PoseStamped), (names.TCP_TWIST, TwistStamped), (names.FT_WRENCH, WrenchStamped))}
        self.cmd_sub = node.create_subscription(WrenchStamped, names.WRENCH_COMMAND, self._on_cmd, 100)
        node.create_subscription(String, names.EXECUTOR_STATUS, self._on_status, 10)
        self.step, self.stamp = 0, None
        if not lockstep:
            node.create_timer(0.005, self.send)

    def _on_cmd(self, msg):
        f, t = msg.wrench.force, msg.wrench.torque
        with self.lock:
            self.arrivals.append(time.monotonic())
            self.commands.append((msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec,
                                  np.array([f.x, f.y, f.z, t.x, t.y, t.z])))
        if self.lockstep and self.step < self.lockstep_steps:
            self.send()

    def _on_status(self, msg):
        self.status = json.loads(msg.data)

    def send(self):
        self.step += 1
        if self.lockstep:  # sim time, 2 ms steps
            stamp = rclpy.time.Time(nanoseconds=self.step * 2_000_000).to_msg()
        elif self.freeze and self.stamp is not None:
            stamp = self.stamp
        else:  # real time: stamped when measured, by the same clock as the executor's
            now = self.node.get_clock().now().nanoseconds + int(self.stamp_offset * 1e9)
            stamp = rclpy.time.Time(nanoseconds=now).to_msg()
        self.stamp = stamp
        nan = float("nan") if self.nan else 0.0
        msgs = {names.TCP_POSE: PoseStamped(), names.TCP_TWIST: TwistStamped(), names.FT_WRENCH: WrenchStamped()}
        msgs[names.TCP_POSE].pose.position.z = 0.1 + nan + self.z_offset
        o = msgs[names.TCP_POSE].pose.orientation
        o.x, o.y, o.z, o.w = self.quat
        fz = msgs[names.FT_WRENCH].wrench.force
        fz.x, fz.y, fz.z = self.force
        for topic, msg in msgs.items():
            msg.header.stamp, msg.header.frame_id = stamp, self.frame
            if topic in self.publish:
                self.pubs[topic].publish(msg)

    def last_command(self):
        with self.lock:
            return self.commands[-1][1] if self.commands else None


class Rig:
    def __init__(self, tmp_path, policy=None, lockstep=False, **params):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        path = tmp_path / "policy.yaml"
        path.write_text(dump_policy(valley_policy() if policy is None else policy))
        overrides = [Parameter("policy", value=str(path)), Parameter("lockstep", value=lockstep)]
        overrides += [Parameter(k, value=v) for k, v in params.items()]
        self.node = ExecutorNode(context=self.ctx, parameter_overrides=overrides)
        self.probe = rclpy.create_node("fake_sim", context=self.ctx)
        self.clients = {}
        self.sim = FakeSim(self.probe, lockstep)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.executor.add_node(self.probe)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def call(self, srv_type, name, request):
        # one client per service: a new one per call has to be discovered again each time
        cli = self.clients.get(name) or self.clients.setdefault(name, self.probe.create_client(srv_type, name))
        assert cli.wait_for_service(timeout_sec=15.0), (  # discovery: seconds on a loaded machine
            f"{name} not available; nodes {self.probe.get_node_names()}, executor services "
            f"{[n for n, _ in self.probe.get_service_names_and_types() if n.startswith('/executor')]}, "
            f"spin thread alive {self.thread.is_alive()}")
        done = threading.Event()
        fut = cli.call_async(request)
        fut.add_done_callback(lambda _: done.set())
        assert done.wait(10.0), f"no answer from {name}"
        return fut.result()

    def transition(self, tid):
        return self.call(ChangeState, "/executor/change_state", ChangeState.Request(transition=Transition(id=tid)))

    def bring_up(self):
        assert self.transition(Transition.TRANSITION_CONFIGURE).success
        assert self.transition(Transition.TRANSITION_ACTIVATE).success
        assert self.call(Trigger, "/executor/start", Trigger.Request()).success

    def wait_for(self, pred, timeout=3.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if pred():
                return True
            time.sleep(0.01)
        return False

    def status_is(self, state, fault_part=None):
        s = self.sim.status
        return s is not None and s["state"] == state and (fault_part is None or fault_part in (s["last_fault"] or ""))

    def close(self):
        self.executor.shutdown()
        self.thread.join(2.0)  # the spin thread ends before its context does (else: "context is not valid")
        self.node.destroy_node()
        self.probe.destroy_node()
        rclpy.try_shutdown(context=self.ctx)
        # a LifecycleNode's rcl node (and its lifecycle services) lives as long as its state machine, i.e. the
        # Python object: collected now, it leaves the DDS graph now, not as a ghost "executor" that confuses
        # the service discovery of the next rig's clients
        self.node = self.probe = self.sim = self.clients = self.executor = None
        gc.collect()


@pytest.fixture
def rig_factory(tmp_path):
    rigs = []

    def make(**kw):
        rigs.append(Rig(tmp_path, **kw))
        return rigs[-1]

    yield make
    for r in rigs:
        r.close()


def pushing(rig):
    w = rig.sim.last_command()
    return w is not None and w[2] < -1.0  # the equilibrium ran ahead along -z: the push builds up


def test_configure_refuses_non_psd_stiffness(rig_factory):
    pol = valley_policy()
    pol["phases"][0]["translation"]["stiffness"] = [[0.0, 0, 0], [0, 500.0, 0], [0, 0, -500.0]]
    rig = rig_factory(policy=pol)
    assert not rig.transition(Transition.TRANSITION_CONFIGURE).success
    assert rig.wait_for(lambda: rig.status_is("unconfigured", "phases[0].translation.stiffness"))
    assert "positive semi-definite" in rig.sim.status["last_fault"]
    assert rig.call(GetState, "/executor/get_state", GetState.Request()).current_state.label == "unconfigured"


def test_configure_refuses_other_schema(rig_factory):
    pol = valley_policy()
    pol["schema"] = "lmc-policy/2"
    rig = rig_factory(policy=pol)
    assert not rig.transition(Transition.TRANSITION_CONFIGURE).success
    assert rig.wait_for(lambda: rig.status_is("unconfigured", "schema: expected 'lmc-policy/1'"))


def test_run_stale_feedback_zero_wrench_and_recovery(rig_factory):
    rig = rig_factory()
    assert not rig.call(Trigger, "/executor/start", Trigger.Request()).success  # not active yet
    rig.bring_up()
    assert rig.wait_for(lambda: pushing(rig)) and rig.status_is("running")
    assert rig.sim.status["phase"] == 0 and rig.sim.status["time_in_phase"] > 0
    rig.sim.publish = set()  # the simulator goes silent
    assert rig.wait_for(lambda: not rig.sim.last_command().any() and rig.status_is("running", "stale feedback")
                        and rig.sim.status["holding"])
    rig.sim.publish = {names.TCP_POSE, names.TCP_TWIST, names.FT_WRENCH}
    assert rig.wait_for(lambda: pushing(rig))  # transient: control resumes
    assert rig.sim.status["stale_count"] >= 1
    assert rig.call(Trigger, "/executor/stop", Trigger.Request()).success
    assert rig.wait_for(lambda: not rig.sim.last_command().any() and rig.status_is("stopped"))


def test_nan_feedback_is_a_fault(rig_factory):
    rig = rig_factory()
    rig.bring_up()
    assert rig.wait_for(lambda: pushing(rig))
    rig.sim.nan = True
    assert rig.wait_for(lambda: rig.status_is("fault", "non-finite value on tcp_pose"))
    assert rig.wait_for(lambda: not rig.sim.last_command().any())
    rig.sim.nan = False
    time.sleep(0.2)
    assert rig.status_is("fault") and not rig.sim.last_command().any()  # latched until the next start


def test_wrong_frame_is_a_fault(rig_factory):
    rig = rig_factory()
    rig.sim.frame = "tool0"
    rig.bring_up()
    assert rig.wait_for(lambda: rig.status_is("fault", "wrong frame"))
    assert not rig.sim.last_command().any()


def test_force_above_max_force_stops(rig_factory):
    rig = rig_factory(max_force=20.0)
    rig.bring_up()
    assert rig.wait_for(lambda: pushing(rig))
    rig.sim.force = (0.0, 15.0, 20.0)
    assert rig.wait_for(lambda: rig.status_is("stopped", "above max_force 20.0 N"))
    assert rig.wait_for(lambda: not rig.sim.last_command().any())


def test_no_feedback_after_start_names_the_topic(rig_factory):
    rig = rig_factory()
    rig.sim.publish = {names.TCP_POSE, names.TCP_TWIST}
    rig.bring_up()
    time.sleep(0.5)
    assert rig.status_is("waiting") and not rig.sim.last_command().any()
    assert rig.wait_for(lambda: rig.status_is("fault", "no messages on ft_wrench"), timeout=2.0)


def test_deactivate_sends_zero_wrench(rig_factory):
    rig = rig_factory()
    rig.bring_up()
    assert rig.wait_for(lambda: pushing(rig))
    assert rig.transition(Transition.TRANSITION_DEACTIVATE).success
    assert rig.wait_for(lambda: not rig.sim.last_command().any())
    n = len(rig.sim.commands)
    time.sleep(0.2)
    assert len(rig.sim.commands) == n  # inactive: nothing more is commanded
    assert rig.wait_for(lambda: rig.status_is("inactive"))


def test_lockstep_one_command_per_feedback_set(rig_factory):
    rig = rig_factory(lockstep=True)
    rig.sim.lockstep_steps = 300
    rig.bring_up()
    # one feedback set starts the chain: the executor must hear it and the fake sim must hear the answer
    wait_until(lambda: all(p.get_subscription_count() >= 1 for p in rig.sim.pubs.values())
               and rig.sim.cmd_sub.get_publisher_count() >= 1, 10.0, "executor <-> fake sim topics matched")
    rig.sim.send()
    assert rig.wait_for(lambda: len(rig.sim.commands) >= 300, timeout=10.0)
    time.sleep(0.2)
    stamps = [s for s, _ in rig.sim.commands]
    assert len(stamps) == 300 and np.allclose(np.diff(stamps), 0.002)  # each answered once, in order
    assert rig.sim.commands[-1][1][2] < -1.0  # and the controller ran on sim time


def test_module_runs_as_a_process(tmp_path):
    """``python -m lmc_control.nodes.executor_node`` starts, reports status, and stops on SIGINT."""
    proc = subprocess.Popen([sys.executable, "-m", "lmc_control.nodes.executor_node", "--ros-args",
                             "-r", "__node:=executor_proc"], env=dict(os.environ),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("probe", context=ctx)
    got = []
    node.create_subscription(String, names.EXECUTOR_STATUS, lambda m: got.append(json.loads(m.data)), 10)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        end = time.monotonic() + 15.0
        while not got and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.1)
        assert got and got[-1]["state"] == "unconfigured"
    finally:
        proc.send_signal(2)
        out = proc.communicate(timeout=10)[0].decode()
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    assert proc.returncode == 0, out


def test_configure_refuses_unknown_execution_setting(rig_factory):
    rig = rig_factory(execution="{lesh: 0.01}")
    assert not rig.transition(Transition.TRANSITION_CONFIGURE).success
    assert rig.wait_for(lambda: rig.status_is("unconfigured", "execution: expected a YAML mapping of"))
