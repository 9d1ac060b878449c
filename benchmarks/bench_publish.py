"""CPU the publishing process spends on one serialized WrenchStamped, with no subscriber and with one in
another process (best effort / reliable), over loopback DDS (not a test).

Run: ``python benchmarks/bench_publish.py [--messages N] [--json PATH]``; prints one JSON object
``{"no_subscriber": us, "best_effort": us, "reliable": us, "load_average": ...}`` (CPU us per publish,
``time.process_time``, less the same paced loop without the publish): what a message the control loop
delivers costs next to one nobody reads (docs/PERFORMANCE.md: fewer messages per loop).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))

SUBSCRIBER = r"""
import sys, rclpy
from geometry_msgs.msg import WrenchStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.experimental import EventsExecutor
rclpy.init()
n = rclpy.create_node('bench_publish_sub')
rel = ReliabilityPolicy.RELIABLE if sys.argv[1] == 'reliable' else ReliabilityPolicy.BEST_EFFORT
n.create_subscription(WrenchStamped, '/bench_publish', lambda m: None, QoSProfile(depth=1, reliability=rel),
                      raw=True)
ex = EventsExecutor()
ex.add_node(n)
try:
    while rclpy.ok():
        ex.spin_once(timeout_sec=0.05)
except BaseException:
    pass
"""


def _paced(n, fn):
    """CPU s of ``n`` calls of ``fn`` paced as a control loop is (a short sleep after every other one, so no
    queue builds up); the same loop with a no-op is the baseline subtracted."""
    c0 = time.process_time()
    for k in range(n):
        fn()
        if k % 2:
            time.sleep(2e-4)
    return time.process_time() - c0


def cpu_per_publish(node, kind, n_messages):
    """CPU us this process spends per publish of one serialized WrenchStamped; ``kind``: no_subscriber,
    best_effort or reliable (a subscriber process with that QoS)."""
    from geometry_msgs.msg import WrenchStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from lmc_msgs_py import cdr

    reliable = kind != "best_effort"
    pub = node.create_publisher(WrenchStamped, "/bench_publish", QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT))
    data = cdr.stamped_encoder("world", 6).encode(1, 2, [0.0] * 6)
    sub = None
    try:
        if kind != "no_subscriber":
            sub = subprocess.Popen([sys.executable, "-c", SUBSCRIBER, kind], stderr=subprocess.DEVNULL)
            deadline = time.monotonic() + 60
            while pub.get_subscription_count() < 1:
                if time.monotonic() > deadline:
                    raise RuntimeError("bench_publish: the subscriber was not matched within 60 s")
                time.sleep(0.05)
        spent = _paced(n_messages, lambda: pub.publish(data)) - _paced(n_messages, lambda: None)
        return 1e6 * spent / n_messages
    finally:
        if sub is not None:
            sub.terminate()
            sub.wait(10)
        node.destroy_publisher(pub)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--messages", type=int, default=5000, help="publishes per case (default 5000)")
    ap.add_argument("--json", default=None, help="also write the JSON object to this file")
    a = ap.parse_args()
    import rclpy

    rclpy.init()
    node = rclpy.create_node("bench_publish")
    out = {"load_average": {"start": os.getloadavg()[0]}}
    for kind in ("no_subscriber", "best_effort", "reliable"):
        out[kind] = cpu_per_publish(node, kind, a.messages)
    out["load_average"]["end"] = os.getloadavg()[0]
    node.destroy_node()
    rclpy.shutdown()
    text = json.dumps(out, indent=1)
    print(text)
    if a.json:
        Path(a.json).write_text(text + "\n")


if __name__ == "__main__":
    main()
