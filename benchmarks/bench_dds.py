"""DDS-side figures of the simulator node (not a test). Run: ``python benchmarks/bench_dds.py [--seconds S]``.

1. Sim node step rate while publishing (real_time_factor 0: as fast as it can, 500 Hz feedback, 5 topics),
   as a ratio of the raw ``stepSimulation`` rate measured in the same run.
2. Lockstep closed loop over loopback DDS: a dummy controller node answers every ``ft_wrench`` with a
   ``wrench_command`` (zero wrench) and the sim node advances 2 ms per command; loop rate and p50/p99 round
   trip, beside a bare rclpy ping-pong (WrenchStamped, two processes) run in the same session.

DDS stays on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) and uses a domain id of its own.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))

PONG = r"""
import rclpy, sys
from geometry_msgs.msg import WrenchStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
rclpy.init()
n = rclpy.create_node('pong')
q = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
pub = n.create_publisher(WrenchStamped, '/pong', q)
n.create_subscription(WrenchStamped, '/ping', lambda m: pub.publish(m), q)
try:
    rclpy.spin(n)
except BaseException:
    pass
"""


def raw_step_rate(seconds):
    import pybullet
    import pybullet_data
    from pybullet_utils.bullet_client import BulletClient

    c = BulletClient(pybullet.DIRECT)
    c.setAdditionalSearchPath(pybullet_data.getDataPath())
    c.setTimeStep(0.001)
    c.setGravity(0, 0, -9.81)
    c.loadURDF("kuka_iiwa/model.urdf", useFixedBase=True)
    c.loadURDF("plane.urdf")
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        c.stepSimulation()
        n += 1
    c.disconnect()
    return n / (time.perf_counter() - t0)


def loop_rate(node, topic_out, msg_type_out, topic_in, msg_type_in, seconds, stamp_key=None):
    """Answer every message on topic_in with one on topic_out; returns loops/s and round-trip times (s)."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    q = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(msg_type_out, topic_out, q)
    out = msg_type_out()
    out.header.frame_id = "world"
    state = {"n": 0, "sent": None, "rtt": []}

    def on_msg(m):
        now = time.perf_counter()
        if state["sent"] is not None:
            state["rtt"].append(now - state["sent"])
        state["n"] += 1
        out.header.stamp = m.header.stamp
        state["sent"] = time.perf_counter()
        pub.publish(out)
    node.create_subscription(msg_type_in, topic_in, on_msg, q)
    return state, pub, out


def spin_for(node, seconds):
    import rclpy

    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        rclpy.spin_once(node, timeout_sec=0.05)


def pct(xs, p):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(p / 100 * len(xs)))] if xs else float("nan")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=8.0)
    a = ap.parse_args()
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from std_msgs.msg import String

    results = {"raw_step_rate_hz": raw_step_rate(3.0)}
    env = dict(os.environ)
    rclpy.init()
    node = rclpy.create_node("bench_dds")

    # 1. free-running sim node while publishing
    status = {}
    node.create_subscription(String, "/sim_status", lambda m: status.update(json.loads(m.data)), 10)
    sim = subprocess.Popen([sys.executable, "-m", "lmc_sim_bridge.nodes.sim_node", "--ros-args", "-p",
                            "world:=valley", "-p", "real_time_factor:=0.0"], env=env,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        t_wait = time.perf_counter()
        while "t" not in status and time.perf_counter() - t_wait < 60:
            spin_for(node, 0.2)
        t_sim0, t0 = status["t"], time.perf_counter()
        spin_for(node, a.seconds)
        rtf = (status["t"] - t_sim0) / (time.perf_counter() - t0)
        results["sim_node_publishing"] = {"real_time_factor": rtf, "steps_per_s": rtf * 1000,
                                          "ratio_to_raw": rtf * 1000 / results["raw_step_rate_hz"]}
    finally:
        sim.terminate()
        sim.wait(10)

    # 2. lockstep loop: dummy controller <-> sim node
    sim = subprocess.Popen([sys.executable, "-m", "lmc_sim_bridge.nodes.sim_node", "--ros-args", "-p",
                            "world:=valley", "-p", "lockstep:=true"], env=env,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        state, _, _ = loop_rate(node, "/wrench_command", WrenchStamped, "/ft_wrench", WrenchStamped, a.seconds)
        t_wait = time.perf_counter()
        while state["n"] < 10 and time.perf_counter() - t_wait < 60:
            spin_for(node, 0.2)
        n0, state["rtt"], t0 = state["n"], [], time.perf_counter()
        spin_for(node, a.seconds)
        loops = (state["n"] - n0) / (time.perf_counter() - t0)
        results["lockstep_sim_loop"] = {"loops_per_s": loops, "real_time_factor": loops * 0.002,
                                        "rtt_p50_ms": 1e3 * pct(state["rtt"], 50),
                                        "rtt_p99_ms": 1e3 * pct(state["rtt"], 99)}
    finally:
        sim.terminate()
        sim.wait(10)

    # 3. bare rclpy ping-pong in the same session
    pong = subprocess.Popen([sys.executable, "-c", PONG], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        state, pub, msg = loop_rate(node, "/ping", WrenchStamped, "/pong", WrenchStamped, a.seconds)
        t_wait = time.perf_counter()
        while state["n"] < 10 and time.perf_counter() - t_wait < 60:
            pub.publish(msg)
            spin_for(node, 0.5)
        n0, state["rtt"], t0 = state["n"], [], time.perf_counter()
        spin_for(node, a.seconds)
        loops = (state["n"] - n0) / (time.perf_counter() - t0)
        results["bare_ping_pong"] = {"loops_per_s": loops, "rtt_p50_ms": 1e3 * pct(state["rtt"], 50),
                                     "rtt_p99_ms": 1e3 * pct(state["rtt"], 99)}
    finally:
        pong.terminate()
        pong.wait(10)
    results["lockstep_loop_vs_ping_pong"] = (results["lockstep_sim_loop"]["loops_per_s"]
                                             / results["bare_ping_pong"]["loops_per_s"])
    node.destroy_node()
    rclpy.shutdown()
    print(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
