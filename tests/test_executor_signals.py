"""SIGINT / SIGTERM on a running executor process: the last command is a zero wrench, sent at once; exit 0.

The executor runs as its own process (``python -m lmc_control.nodes.executor_node``) in real time; this
process is the simulator: a FakeSim (test_executor_node) publishes feedback at 200 Hz and records every
wrench_command with its arrival time (time.monotonic(), the same clock the signal time is read from).
"""
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from lifecycle_msgs.msg import Transition  # noqa: E402
from lifecycle_msgs.srv import ChangeState, GetState  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from _helpers import wait_until  # noqa: E402
from _lmc_pointmass import valley_policy  # noqa: E402
from lmc_msgs_py.policy import dump_policy  # noqa: E402
from test_executor_node import FakeSim  # noqa: E402

pytestmark = pytest.mark.ros



class ProcRig:
    """An executor process and, in this process, the fake simulator and a client for its services."""

    def __init__(self, tmp_path, name):
        path = tmp_path / "policy.yaml"
        path.write_text(dump_policy(valley_policy()))
        self.name = name
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "lmc_control.nodes.executor_node", "--ros-args", "-r", f"__node:={name}",
             "-p", f"policy:={path}"], env=dict(os.environ), stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("fake_sim_" + name, context=self.ctx)
        self.sim = FakeSim(self.node)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.thread = threading.Thread(target=self.ex.spin, daemon=True)
        self.thread.start()

    def call(self, srv_type, service, request, timeout=15.0):
        cli = self.node.create_client(srv_type, f"/{self.name}/{service}")
        assert cli.wait_for_service(timeout_sec=timeout), service
        done = threading.Event()
        fut = cli.call_async(request)
        fut.add_done_callback(lambda _: done.set())
        assert done.wait(timeout), f"no answer from {service}"
        return fut.result()

    def transition(self, tid):
        return self.call(ChangeState, "change_state", ChangeState.Request(transition=Transition(id=tid))).success

    def output(self, timeout=10.0):
        try:
            return self.proc.communicate(timeout=timeout)[0].decode()
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.communicate()[0].decode() + "\n[killed: did not exit]"

    def close(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate()
        self.ex.shutdown()
        self.thread.join(2.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def _run_and_signal(tmp_path, signum):
    rig = ProcRig(tmp_path, f"executor_sig{signum}")
    try:
        assert rig.transition(Transition.TRANSITION_CONFIGURE)
        assert rig.transition(Transition.TRANSITION_ACTIVATE)
        assert rig.call(Trigger, "start", Trigger.Request()).success
        wait_until(lambda: (rig.sim.last_command() is not None and rig.sim.last_command()[2] < -5.0), 10.0,
                   lambda: f"the executor pushing (> 5 N), last command {rig.sim.last_command()}")
        t_signal = time.monotonic()
        rig.proc.send_signal(signum)
        out = rig.output()
        t_exit = time.monotonic() - t_signal

        def zero_after_signal():
            with rig.sim.lock:
                return any(t >= t_signal and not w.any() for t, (_, w) in zip(rig.sim.arrivals, rig.sim.commands))
        # the node waited for the zero to be acknowledged; its callback here may still be on its way
        wait_until(zero_after_signal, 2.0, lambda: f"a zero wrench after the signal; output:\n{out}")
        with rig.sim.lock:
            arrivals, commands = list(rig.sim.arrivals), [w for _, w in rig.sim.commands]
        return rig.proc.returncode, out, t_signal, t_exit, arrivals, commands
    finally:
        rig.close()


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_sends_a_final_zero_wrench_and_exits_cleanly(tmp_path, signum):
    code, out, t_signal, t_exit, arrivals, commands = _run_and_signal(tmp_path, signum)
    assert code == 0, out
    assert "Traceback" not in out, out
    assert not commands[-1].any(), f"last command {commands[-1]}: a force stays applied"
    after = [i for i, t in enumerate(arrivals) if t >= t_signal]
    first_zero = next(i for i in after if not commands[i].any())
    assert all(not commands[i].any() for i in after if i >= first_zero)  # nothing non-zero after the zero
    latency = arrivals[first_zero] - t_signal
    print(f"{signal.Signals(signum).name}: zero wrench {1000 * latency:.2f} ms after the signal, "
          f"exit after {1000 * t_exit:.0f} ms")
    # how soon is printed (0.5-6 ms on a quiet machine), not asserted: a bound in ms would time the machine's
    # load; what must hold is above and below -- a zero, and nothing but zeros after it
    assert first_zero > 0 and np.abs(commands[first_zero - 1]).max() > 5.0  # it was pushing until then


def test_invalid_transition_does_not_kill_the_process(tmp_path):
    rig = ProcRig(tmp_path, "executor_badtr")
    try:
        assert not rig.transition(Transition.TRANSITION_ACTIVATE)  # not configured
        assert rig.transition(Transition.TRANSITION_CONFIGURE)
        assert not rig.transition(Transition.TRANSITION_CONFIGURE)  # configured already
        assert rig.call(GetState, "get_state", GetState.Request()).current_state.label == "inactive"
        assert rig.proc.poll() is None
        rig.proc.send_signal(signal.SIGINT)
        out = rig.output()
        assert rig.proc.returncode == 0 and "Traceback" not in out, out
    finally:
        rig.close()
