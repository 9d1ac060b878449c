"""SIGINT / SIGTERM on a running executor process: time from the signal to the arrival of its zero wrench
(not a test; the test, tests/test_executor_signals.py, checks that the last command is zero and that nothing
but zeros follows it).

Run: ``python benchmarks/bench_signals.py [--trials N] [--json FILE]``. Per trial: an executor process
(``python -m lmc_control.nodes.executor_node``) runs a valley policy on the tests' FakeSim feedback (200 Hz,
this process) until it pushes with more than 5 N; then the signal (SIGINT and SIGTERM alternately), and the
time until the first zero wrench_command arrives here (one clock, ``time.monotonic``).

Prints p50 / max and the fraction within 10 ms with its 95 % Wilson interval. DDS stays on loopback and uses
a domain id of its own.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 80))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

WITHIN_S = 0.010


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)

    import numpy as np
    from test_executor_signals import _run_and_signal

    from lmc.bench.stats import rate_with_ci

    latencies = []
    for i in range(a.trials):
        signum = (signal.SIGINT, signal.SIGTERM)[i % 2]
        with tempfile.TemporaryDirectory() as tmp:
            code, out, t_signal, _, arrivals, commands = _run_and_signal(Path(tmp), signum)
        first_zero = next(j for j, t in enumerate(arrivals) if t >= t_signal and not commands[j].any())
        latencies.append(arrivals[first_zero] - t_signal)
        print(f"{i + 1}/{a.trials} {signal.Signals(signum).name}: exit {code}, zero after "
              f"{1e3 * latencies[-1]:.2f} ms", file=sys.stderr, flush=True)
    lat = np.asarray(latencies)
    k = int((lat <= WITHIN_S).sum())
    res = {"trials": a.trials, "p50_ms": float(1e3 * np.median(lat)), "max_ms": float(1e3 * lat.max()),
           "within_10ms": rate_with_ci(k, a.trials), "load_average_1min": os.getloadavg()[0]}
    ci = res["within_10ms"]["ci95"]
    print(f"signal -> zero wrench over {a.trials} trials: p50 {res['p50_ms']:.2f} ms, max {res['max_ms']:.2f} ms; "
          f"within 10 ms: {k}/{a.trials} (95 % Wilson {ci[0]:.3f}-{ci[1]:.3f}); load average "
          f"{res['load_average_1min']:.1f}")
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
