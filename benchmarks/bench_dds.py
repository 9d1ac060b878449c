"""DDS-side figures of the simulator and executor nodes (not a test).

Run: ``python benchmarks/bench_dds.py [--seconds S] [--json PATH]``; prints one JSON object.

1. ``sim_node_publishing``: the sim node's step rate while publishing (real_time_factor 0: as fast as it can,
   500 Hz feedback, 5 topics), as a ratio of the raw ``stepSimulation`` rate measured in the same run.
2. ``lockstep_sim_loop``: lockstep closed loop over loopback DDS: a dummy controller node here answers every
   ``ft_wrench`` with a ``wrench_command`` (zero wrench) and the sim node advances 2 ms per command; loop
   rate and p50/p99 round trip (from the command sent to the next ``ft_wrench``).
3. ``bare_ping_pong`` (SingleThreadedExecutor on both sides) and ``events_ping_pong`` (EventsExecutor on
   both sides): a WrenchStamped bounced between this process and another, the floor rclpy sets for (2);
   ``lockstep_bound``: the rate (2) could reach by a serial model, the ping-pong's period plus the sim node's
   extra CPU per loop (:func:`lockstep_bound`).
4. ``executor_realtime``: a sim node in real time and an executor node running a policy at ``rate`` 500 and
   1000 Hz; the period between consecutive ``wrench_command`` stamps (the executor's timer ticks as it ran
   them), its mean / p99 / max, and the gaps over 3 ms per 10 s; ``arrival_period_*``: the same from the
   arrival times here (what a robot would see, DDS delivery included). ``--executor-without-sim``: the
   executor alone (configured, active, no run), its timer without feedback traffic.
   ``--executor-priority P``: section 4 once more with the executor node under SCHED_FIFO at P (its
   ``realtime_priority`` parameter), as ``executor_realtime_fifo``: what the scheduler of a shared machine
   costs a 1 kHz loop.

The dummy controller of (2) and the subscriber of (4) run on an EventsExecutor (``--bench-executor``), as
the executor node does. DDS stays on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) on a domain id of
its own (ROS_DOMAIN_ID when set). ``load_average`` is ``os.getloadavg()`` at the start and at the end: on a
shared machine the figures are only comparable within one run, and the CPU each node process used
(``peer_cpu_ms_per_loop``, ``cpu_us_per_step``, ``*_cpu_cores``; from /proc) is the figure that load
disturbs least.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))

PONG = r"""
import sys, time
import rclpy
from geometry_msgs.msg import WrenchStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
rclpy.init()
n = rclpy.create_node('pong')
q = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
pub = n.create_publisher(WrenchStamped, '/pong', q)
n.create_subscription(WrenchStamped, '/ping', lambda m: pub.publish(m), q)
ex = EventsExecutor() if sys.argv[1] == 'events' else SingleThreadedExecutor()
ex.add_node(n)
try:
    while rclpy.ok():
        ex.spin_once(timeout_sec=0.05)
except BaseException:
    pass
"""

GAP = 3e-3
"""s: a period longer than this is a gap (a 1 kHz robot interface misses a cycle at ~2 periods)."""


def make_executor(kind):
    """An EventsExecutor (``events``) or a SingleThreadedExecutor (``single``); defined here rather than
    taken from lmc_msgs_py so that the script also measures a tree without it."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.experimental import EventsExecutor

    return EventsExecutor() if kind == "events" else SingleThreadedExecutor()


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


def answer_loop(node, topic_out, msg_type_out, topic_in, msg_type_in):
    """Answer every message on topic_in with one on topic_out (stamp copied); returns the state dict (count
    ``n``, round trips ``rtt`` s), the publisher and the reused outgoing message."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    q = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(msg_type_out, topic_out, q)
    out = msg_type_out()
    out.header.frame_id = "world"
    state = {"n": 0, "sent": None, "rtt": []}
    clock = time.perf_counter

    def on_msg(m):
        now = clock()
        if state["sent"] is not None:
            state["rtt"].append(now - state["sent"])
        state["n"] += 1
        out.header.stamp = m.header.stamp
        state["sent"] = clock()
        pub.publish(out)
    node.create_subscription(msg_type_in, topic_in, on_msg, q)
    return state, pub, out


def spin_for(ex, seconds):
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        ex.spin_once(timeout_sec=0.05)


def spin_until(ex, cond, timeout, what):
    t0 = time.perf_counter()
    while not cond():
        if time.perf_counter() - t0 > timeout:
            raise RuntimeError(f"bench_dds: no {what} within {timeout} s")
        ex.spin_once(timeout_sec=0.05)


def cpu_s(pid):
    """CPU time (user + system, s) used so far by process ``pid`` (its threads included), from /proc: on a
    loaded machine the CPU per loop stays comparable where the loop rate does not."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def pct(xs, p):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(p / 100 * len(xs)))] if xs else float("nan")


def loop_figures(state, seconds, ex, peer=None):
    """Loops/s and round trips over ``seconds``; with ``peer`` (a pid) also the CPU it used per loop."""
    n0, t0 = state["n"], time.perf_counter()
    c0 = cpu_s(peer) if peer else None
    state["rtt"] = []
    spin_for(ex, seconds)
    n = state["n"] - n0
    out = {"loops_per_s": n / (time.perf_counter() - t0), "rtt_p50_ms": 1e3 * pct(state["rtt"], 50),
           "rtt_p99_ms": 1e3 * pct(state["rtt"], 99)}
    if peer:
        out["peer_cpu_ms_per_loop"] = 1e3 * (cpu_s(peer) - c0) / max(n, 1)
    return out


def ping_pong(kind, seconds, env):
    """Loops/s and round trips of a WrenchStamped between this process and a pong process, both spun by an
    executor of ``kind``."""
    import rclpy
    from geometry_msgs.msg import WrenchStamped

    node = rclpy.create_node(f"bench_ping_{kind}")
    ex = make_executor(kind)
    ex.add_node(node)
    pong = subprocess.Popen([sys.executable, "-c", PONG, kind], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        state, pub, msg = answer_loop(node, "/ping", WrenchStamped, "/pong", WrenchStamped)
        t_wait = time.perf_counter()
        while state["n"] < 10 and time.perf_counter() - t_wait < 60:
            pub.publish(msg)  # until discovery: a ping lost before the match is sent again
            spin_for(ex, 0.5)
        return loop_figures(state, seconds, ex, peer=pong.pid)
    finally:
        pong.terminate()
        pong.wait(10)
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()


def executor_realtime(rate, seconds, ex, node, with_sim=True, priority=0):
    """Period figures of an executor node at ``rate`` Hz against a real-time sim node (both processes);
    ``with_sim=False``: the executor alone, configured and active (it sends zero wrenches, no run)."""
    from geometry_msgs.msg import WrenchStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from lmc.execute import ACTIVATE, CONFIGURE, change_state
    from lmc.procs import NodeGroup
    from lmc.ros_client import RosClient
    from lmc_msgs_py.policy import dump_policy
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from _lmc_pointmass import valley_policy

    ns = f"/bxrt{os.getpid()}_{rate}"
    got = []  # (stamp s, arrival perf_counter s)

    def on_cmd(m):
        got.append((m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, time.perf_counter()))
    sub = node.create_subscription(WrenchStamped, f"{ns}/wrench_command", on_cmd,
                                   QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    client = RosClient(f"bench_rt_{rate}")
    try:
        with tempfile.TemporaryDirectory() as tmp, NodeGroup() as group:
            policy = Path(tmp) / "policy.yaml"
            policy.write_text(dump_policy(valley_policy()))
            if with_sim:
                group.start("sim", "sim", {"world": "valley"}, namespace=ns)
            params = {"policy": str(policy), "rate": float(rate)}
            if priority:
                params["realtime_priority"] = int(priority)
            group.start("exec", "executor", params, namespace=ns)
            if not (change_state(client, f"{ns}/executor", CONFIGURE, 60)
                    and change_state(client, f"{ns}/executor", ACTIVATE, 30)):
                raise RuntimeError("bench_dds: the executor refused configure / activate")
            ok, why = client.trigger(f"{ns}/executor/start", 30) if with_sim else (True, "")
            if not ok:
                raise RuntimeError(f"bench_dds: ~/start refused: {why}")
            spin_until(ex, lambda: len(got) > rate, 30, "wrench_command")
            spin_for(ex, 0.5)  # past the start-up transient
            got.clear()
            pids = {k: group.procs[k].pid for k in ("sim", "exec") if k in group.procs}
            c0, t0 = {k: cpu_s(p) for k, p in pids.items()}, time.perf_counter()
            spin_for(ex, seconds)
            recv = list(got)
            cpu = {k: (cpu_s(p) - c0[k]) / (time.perf_counter() - t0) for k, p in pids.items()}
    finally:
        client.close()
        node.destroy_subscription(sub)
    stamps = [s for s, _ in recv]
    arrivals = [a for _, a in recv]
    periods = [b - a for a, b in zip(stamps, stamps[1:])]
    arr = [b - a for a, b in zip(arrivals, arrivals[1:])]
    span = (arrivals[-1] - arrivals[0]) if len(arrivals) > 1 else float("nan")
    return {"commands_per_s": (len(recv) - 1) / span,
            "period_mean_ms": 1e3 * sum(periods) / len(periods), "period_p99_ms": 1e3 * pct(periods, 99),
            "period_max_ms": 1e3 * max(periods),
            "gaps_over_3ms_per_10s": sum(p > GAP for p in periods) * 10.0 / span,
            "arrival_period_p99_ms": 1e3 * pct(arr, 99), "arrival_period_max_ms": 1e3 * max(arr),
            "arrival_gaps_over_3ms_per_10s": sum(p > GAP for p in arr) * 10.0 / span,
            "executor_cpu_cores": cpu["exec"], "sim_cpu_cores": cpu.get("sim"), "with_sim": with_sim,
            "realtime_priority": int(priority)}


def lockstep_bound(loop, pp):
    """A serial model of the lockstep loop: the EventsExecutor ping-pong's period (one message each way,
    nothing done) plus the sim node's CPU per loop beyond the ping-pong peer's (the physics steps and the
    further messages, which no DDS delivery can overlap: the next state needs the command).

    Parameters
    ----------
    loop, pp : dict
        ``lockstep_sim_loop`` and ``events_ping_pong`` of the same run (``loops_per_s``,
        ``peer_cpu_ms_per_loop``).

    Returns
    -------
    dict
        ``sim_work_ms_per_loop`` (ms), ``loops_per_s`` (the model's rate) and ``measured_vs_model``.
    """
    extra = max(0.0, loop["peer_cpu_ms_per_loop"] - pp["peer_cpu_ms_per_loop"])
    rate = 1e3 / (1e3 / pp["loops_per_s"] + extra)
    return {"sim_work_ms_per_loop": extra, "loops_per_s": rate, "measured_vs_model": loop["loops_per_s"] / rate}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=8.0, help="s per measured figure (default 8)")
    ap.add_argument("--bench-executor", choices=("events", "single"), default="events",
                    help="executor of this process's dummy controller and subscribers (default events)")
    ap.add_argument("--skip", default="", help="comma-separated sections to leave out: sim, lockstep, "
                                               "ping_pong, executor")
    ap.add_argument("--executor-without-sim", action="store_true",
                    help="section 4 with the executor alone (no sim node, no run): its timer without feedback")
    ap.add_argument("--executor-priority", type=int, default=0,
                    help="section 4 also with the executor node at this SCHED_FIFO priority (its "
                         "realtime_priority parameter; 0: not): executor_realtime_fifo")
    ap.add_argument("--json", default=None, help="also write the JSON object to this file")
    a = ap.parse_args()
    skip = {s for s in a.skip.split(",") if s}
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from std_msgs.msg import String

    results = {"load_average": {"start": os.getloadavg()[0]}, "raw_step_rate_hz": raw_step_rate(3.0)}
    env = dict(os.environ)
    rclpy.init()
    node = rclpy.create_node("bench_dds")
    ex = make_executor(a.bench_executor)
    ex.add_node(node)

    if "sim" not in skip:  # 1. free-running sim node while publishing
        status = {}
        node.create_subscription(String, "/sim_status", lambda m: status.update(json.loads(m.data)), 10)
        sim = subprocess.Popen([sys.executable, "-m", "lmc_sim_bridge.nodes.sim_node", "--ros-args", "-p",
                                "world:=valley", "-p", "real_time_factor:=0.0"], env=env,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            spin_until(ex, lambda: "t" in status, 60, "sim_status")
            t_sim0, t0, c0 = status["t"], time.perf_counter(), cpu_s(sim.pid)
            spin_for(ex, a.seconds)
            rtf = (status["t"] - t_sim0) / (time.perf_counter() - t0)
            cpu_per_step = (cpu_s(sim.pid) - c0) / max(1.0, 1000 * (status["t"] - t_sim0))
            results["sim_node_publishing"] = {"real_time_factor": rtf, "steps_per_s": rtf * 1000,
                                              "ratio_to_raw": rtf * 1000 / results["raw_step_rate_hz"],
                                              "cpu_us_per_step": 1e6 * cpu_per_step}
        finally:
            sim.terminate()
            sim.wait(10)

    if "lockstep" not in skip:  # 2. lockstep loop: dummy controller <-> sim node
        sim = subprocess.Popen([sys.executable, "-m", "lmc_sim_bridge.nodes.sim_node", "--ros-args", "-p",
                                "world:=valley", "-p", "lockstep:=true"], env=env,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            state, _, _ = answer_loop(node, "/wrench_command", WrenchStamped, "/ft_wrench", WrenchStamped)
            spin_until(ex, lambda: state["n"] >= 10, 60, "lockstep ft_wrench")
            results["lockstep_sim_loop"] = loop = loop_figures(state, a.seconds, ex, peer=sim.pid)
            loop["real_time_factor"] = loop["loops_per_s"] * 0.002
        finally:
            sim.terminate()
            sim.wait(10)

    if "ping_pong" not in skip:  # 3. bare rclpy ping-pong in the same session, both executors
        results["bare_ping_pong"] = ping_pong("single", a.seconds, env)
        results["events_ping_pong"] = ping_pong("events", a.seconds, env)
        if "lockstep_sim_loop" in results:
            loops = results["lockstep_sim_loop"]["loops_per_s"]
            results["lockstep_loop_vs_ping_pong"] = loops / results["bare_ping_pong"]["loops_per_s"]
            results["lockstep_loop_vs_events_ping_pong"] = loops / results["events_ping_pong"]["loops_per_s"]
            results["lockstep_bound"] = lockstep_bound(results["lockstep_sim_loop"], results["events_ping_pong"])

    if "executor" not in skip:  # 4. executor node at 500 Hz and 1 kHz against a real-time sim node
        results["executor_realtime"] = {str(r): executor_realtime(r, a.seconds, ex, node,
                                                                  with_sim=not a.executor_without_sim)
                                        for r in (500, 1000)}
        if a.executor_priority:
            results["executor_realtime_fifo"] = {
                str(r): executor_realtime(r, a.seconds, ex, node, with_sim=not a.executor_without_sim,
                                          priority=a.executor_priority) for r in (500, 1000)}

    ex.shutdown(timeout_sec=1.0)
    node.destroy_node()
    rclpy.shutdown()
    results["load_average"]["end"] = os.getloadavg()[0]
    text = json.dumps(results, indent=1)
    print(text)
    if a.json:
        Path(a.json).write_text(text + "\n")


if __name__ == "__main__":
    main()
