"""Where a free-running sim node's step goes (not a test).

Run: ``python benchmarks/bench_sim_node_parts.py [--steps N] [--repeat R] [--json PATH]``.

A real ``SimNode`` (valley world, ``real_time_factor`` 0, 500 Hz feedback) whose physics loop is run here
instead of on its own thread, each part timed with ``perf_counter`` in the same iterations: ``World.step``,
the feedback set (``publish_all``, every second step) and the rest (the job queue, the command timeouts),
while the main thread spins the node on an EventsExecutor as ``run_node`` does. Then one feedback set
published through ``Publisher.publish`` and through ``bytes_publish`` (the C publisher's ``publish_raw``)
in turn between physics steps. DDS stays on loopback; use a domain of your own (ROS_DOMAIN_ID).
"""
from __future__ import annotations

import argparse
import json
import statistics
import threading
import time
from pathlib import Path

import rclpy

from lmc_msgs_py.ros_main import bytes_publish, ensure_loopback_env, make_executor
from lmc_sim_bridge.nodes.sim_node import SimNode
from lmc_sim_bridge.sim_core import SimCore


def _node():
    """A SimNode that publishes its first state but starts no physics thread (the loop runs here)."""
    start = SimCore.start
    SimCore.start = lambda self, ok=lambda: True: (setattr(self, "running", True), self.publish_all())
    try:
        return SimNode()
    finally:
        SimCore.start = start


def loop_parts(node, ex, steps):
    """µs per step in World.step, publishing and the rest, and the steps/s, over ``steps`` steps."""
    core, w, clock = node.core, node.core.world, time.perf_counter
    part = {"world_step_us": 0.0, "publish_us": 0.0, "rest_us": 0.0}

    def run():
        k = 0
        while k < steps:
            t0 = clock()
            while not core.jobs.empty():
                core.jobs.get_nowait()()
            core._check_command_timeouts()
            t1 = clock()
            w.step(1)
            t2 = clock()
            k += 1
            if k % 2 == 0:
                core.publish_all()
            t3 = clock()
            part["rest_us"] += t1 - t0
            part["world_step_us"] += t2 - t1
            part["publish_us"] += t3 - t2

    t0 = clock()
    th = threading.Thread(target=run, daemon=True)
    th.start()
    while th.is_alive():
        ex.spin_once(timeout_sec=0.01)
    wall = clock() - t0
    out = {k: 1e6 * v / steps for k, v in part.items()}
    out["steps_per_s"] = steps / wall
    return out


def _set_publish(node, raw):
    pick = bytes_publish if raw else (lambda pub: pub.publish)
    node._publish_clock = pick(node.clock_pub)
    for port in node.ports:
        port._pose, port._twist, port._ft, port._js = map(pick, (port.pose_pub, port.twist_pub, port.ft_pub,
                                                                 port.js_pub))
        if port.sensor is not None:
            port._sensor_pose = pick(port.sensor_pose_pub)


def feedback_set_us(node, sets=2000, repeat=10):
    """Median µs of one feedback set through ``Publisher.publish`` and through ``bytes_publish``, the two in
    turn ``repeat`` times, two physics steps before each set."""
    core, res = node.core, {"publisher_publish": [], "bytes_publish": []}
    for _ in range(repeat):
        for raw, key in ((False, "publisher_publish"), (True, "bytes_publish")):
            _set_publish(node, raw)
            total = 0.0
            for _ in range(sets):
                core.world.step(2)
                t0 = time.perf_counter()
                core.publish_all()
                total += time.perf_counter() - t0
            res[key].append(1e6 * total / sets)
    _set_publish(node, True)
    return {k: statistics.median(v) for k, v in res.items()}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=3, help="loop runs (each reported)")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    ensure_loopback_env()
    rclpy.init(args=["bench_sim_node_parts", "--ros-args", "-p", "world:=valley", "-p",
                     "real_time_factor:=0.0"])
    node = _node()
    ex = make_executor("events")
    ex.add_node(node)
    try:
        runs = []
        for _ in range(a.repeat):
            r = loop_parts(node, ex, a.steps)
            runs.append(r)
            print(f"{r['steps_per_s']:7.0f} steps/s ({r['steps_per_s'] / 1000:4.2f}x): World.step "
                  f"{r['world_step_us']:6.1f} us, publishing {r['publish_us']:5.1f} us, the rest "
                  f"{r['rest_us']:4.1f} us per step")
        fb = feedback_set_us(node)
        print(f"one feedback set: Publisher.publish {fb['publisher_publish']:.1f} us, bytes_publish "
              f"{fb['bytes_publish']:.1f} us (medians)")
    finally:
        ex.shutdown(timeout_sec=1.0)
        node.close()
        node.destroy_node()
        rclpy.try_shutdown()
    if a.json:
        Path(a.json).write_text(json.dumps({"loop": runs, "feedback_set_us": fb}, indent=1) + "\n")


if __name__ == "__main__":
    main()
