"""Latency from a fault to its entry on /diagnostics (not a test).
Run: ``python benchmarks/bench_diagnostics.py [--node recorder|executor] [--trials N]``.

``recorder``: a recorder process records one topic; per trial this script opens a bag (``~/start``),
publishes one message the bag cannot hold (a pose stamped before 0), and takes the time from that publish
to the arrival of the recorder's WARN entry on /diagnostics (two deliveries over loopback DDS: script ->
recorder -> script; one clock, ``time.monotonic``), then closes the bag.

``executor``: an executor process runs a policy on feedback this script publishes at 500 Hz (a still TCP);
per trial it starts a run, waits for the OK "running" entry, then sets the measured force to 10x
``max_force`` and takes the time from that sample's publish to the ERROR entry. The watchdog stops on two
over-force samples in a row, so this includes one feedback period (2 ms) by design.

Prints p50 / p95 / max and the fraction under 100 ms with its 95 % Wilson interval; ``--json FILE`` writes
them.

DDS stays on loopback and uses a domain id of its own.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def wilson(k, n, z=1.96):
    """95 % Wilson score interval of k successes in n."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--node", choices=("recorder", "executor"), default="recorder")
    ap.add_argument("--trials", type=int, default=50)
    ap.add_argument("--json", default=None, help="write the figures to this file")
    a = ap.parse_args(argv)
    latencies = (bench_recorder if a.node == "recorder" else bench_executor)(a.trials)
    return report(a.node, latencies, a.json)


def bench_recorder(trials):
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from lmc.procs import NodeGroup

    ns = f"/bdiag{os.getpid()}"
    name = f"{ns}/recorder: bag"
    client, arrivals = diagnostics_listener("bench_diag", name)
    pub = client.node.create_publisher(PoseStamped, f"{ns}/tcp_pose",
                                       QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    bad = PoseStamped()
    bad.header.frame_id = "world"
    bad.pose.orientation.w = 1.0
    bad.header.stamp.sec = -7

    latencies = []
    with tempfile.TemporaryDirectory() as tmp, NodeGroup(log_dir=Path(tmp) / "logs") as group:
        group.start("rec", "recorder", {"output_dir": str(Path(tmp) / "bags"), "topics": ["tcp_pose"]},
                    namespace=ns)
        wait_level(arrivals, 0, 0.0, 60.0)
        for _ in range(trials):
            ok, msg = client.trigger(f"{ns}/recorder/start", 30)
            assert ok, msg
            while pub.get_subscription_count() < 1:
                time.sleep(0.01)
            time.sleep(0.05)  # the periodic OK entries do not overlap the measurement's start
            t0 = time.monotonic()
            pub.publish(bad)
            latencies.append(wait_level(arrivals, 1, t0) - t0)
            ok, msg = client.trigger(f"{ns}/recorder/stop", 30)
            assert ok, msg
    client.close()
    return latencies


def diagnostics_listener(node_name, status_name):
    """A RosClient whose list ``arrivals`` gets (monotonic s, level, message) for every ``/diagnostics`` entry
    named ``status_name``, as it arrives."""
    from diagnostic_msgs.msg import DiagnosticArray

    from lmc.ros_client import RosClient

    arrivals = []
    client = RosClient(node_name)
    client.node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: arrivals.extend(
        (time.monotonic(), st.level[0], st.message) for st in m.status if st.name == status_name), 100)
    return client, arrivals


def wait_level(arrivals, level, after, timeout=10.0, text=None):
    """The arrival time of the first entry of ``level`` (and, if given, with ``text`` in its message) after
    ``after``; TimeoutError after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        hit = next((e[0] for e in list(arrivals) if e[1] == level and e[0] >= after
                    and (text is None or text in e[2])), None)
        if hit is not None:
            return hit
        time.sleep(0.0005)
    raise TimeoutError(f"no level {level} entry within {timeout} s")


def bench_executor(trials):
    from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped

    from lmc.execute import ACTIVATE, CONFIGURE, change_state
    from lmc.procs import NodeGroup
    from lmc_msgs_py import convert
    from lmc_msgs_py.policy import dump_policy
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from _lmc_pointmass import valley_policy

    ns = f"/bxdiag{os.getpid()}"
    name = f"{ns}/executor: run"
    client, arrivals = diagnostics_listener("bench_exec_diag", name)
    pubs = {t: client.node.create_publisher(c, f"{ns}/{t}", 10) for t, c in
            (("tcp_pose", PoseStamped), ("tcp_twist", TwistStamped), ("ft_wrench", WrenchStamped))}
    msgs = {"tcp_pose": PoseStamped(), "tcp_twist": TwistStamped(), "ft_wrench": WrenchStamped()}
    state = {"force": 0.0, "t_bad": None}

    def feed():
        stamp = client.node.get_clock().now().nanoseconds
        convert.fill_pose(msgs["tcp_pose"], [0.0, 0.0, 0.1], [0.0, 0.0, 0.0, 1.0], stamp_ns=stamp)
        convert.fill_twist(msgs["tcp_twist"], [0.0] * 3, [0.0] * 3, stamp_ns=stamp)
        convert.fill_wrench(msgs["ft_wrench"], [0.0, 0.0, state["force"]], stamp_ns=stamp)
        for t, m in msgs.items():
            m.header.frame_id = "world"
            pubs[t].publish(m)
        if state["force"] and state["t_bad"] is None:
            state["t_bad"] = time.monotonic()  # the first over-force sample is out
    client.node.create_timer(0.002, feed)
    latencies = []
    with tempfile.TemporaryDirectory() as tmp, NodeGroup(log_dir=Path(tmp) / "logs") as group:
        policy = Path(tmp) / "policy.yaml"
        policy.write_text(dump_policy(valley_policy()))
        group.start("exec", "executor", {"policy": str(policy)}, namespace=ns)
        assert change_state(client, f"{ns}/executor", CONFIGURE, 60)
        assert change_state(client, f"{ns}/executor", ACTIVATE, 30)
        for _ in range(trials):
            state["force"], state["t_bad"] = 0.0, None
            t_start = time.monotonic()
            ok, msg = client.trigger(f"{ns}/executor/start", 30)
            assert ok, msg
            wait_level(arrivals, 0, t_start, 30.0, "running")
            state["force"] = 500.0  # 10x max_force
            t1 = wait_level(arrivals, 2, t_start)
            latencies.append(t1 - state["t_bad"])
            client.trigger(f"{ns}/executor/stop", 30)
    client.close()
    return latencies


def report(node, latencies, json_path):
    import numpy as np

    lat = np.array(latencies) * 1e3
    k = int((lat < 100.0).sum())
    lo, hi = wilson(k, len(lat))
    res = {"node": node, "trials": len(lat), "p50_ms": float(np.percentile(lat, 50)), "p95_ms": float(np.percentile(lat, 95)),
           "max_ms": float(lat.max()), "under_100ms": k, "under_100ms_wilson95": [lo, hi]}
    print(f"{node} fault -> /diagnostics over {len(lat)} trials: p50 {res['p50_ms']:.2f} ms, p95 {res['p95_ms']:.2f} ms, "
          f"max {res['max_ms']:.2f} ms; under 100 ms: {k}/{len(lat)} (95 % Wilson {lo:.3f}-{hi:.3f})")
    if json_path:
        Path(json_path).write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
