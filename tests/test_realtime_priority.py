"""The executor node's ``realtime_priority``: SCHED_FIFO when the account may have it, else one warning line
and the normal scheduler; a priority outside 0-99 refused at start. Each case runs in a process of its own (the
test process keeps its scheduler)."""
import subprocess
import sys

import pytest

pytest.importorskip("rclpy")

PROBE = r"""
import os, sys
from lmc_control.nodes.executor_node import set_realtime_priority
why = set_realtime_priority(int(sys.argv[1]))
policy = os.sched_getscheduler(0)
print("FIFO" if policy == os.SCHED_FIFO else "OTHER", os.sched_getparam(0).sched_priority, why or "")
"""


def _probe(priority):
    out = subprocess.run([sys.executable, "-c", PROBE, str(priority)], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr[-2000:]
    policy, level, why = (out.stdout.strip().split(" ", 2) + [""])[:3]
    return policy, int(level), why


def test_priority_zero_leaves_the_scheduler_alone():
    assert _probe(0) == ("OTHER", 0, "")


def test_a_priority_is_set_or_refused_in_one_line():
    policy, level, why = _probe(3)
    if policy == "FIFO":  # allowed here (root, or an rtprio limit)
        assert level == 3 and why == ""
    else:  # not allowed: the process runs on, and says why and what to do
        assert level == 0 and "realtime_priority 3: not set" in why and "ulimit -r" in why


def test_a_priority_out_of_range_is_refused_at_start():
    res = subprocess.run([sys.executable, "-m", "lmc_control.nodes.executor_node", "--ros-args", "-p",
                          "realtime_priority:=100"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2, res.stderr[-2000:]
    lines = [ln for ln in res.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and "realtime_priority" in lines[0], res.stderr[-2000:]
