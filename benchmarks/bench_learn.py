"""Benchmark (not a test): 10 demonstrations x 10 s at 500 Hz learned by LMCLearner in < 1 s.

The demonstrations are synthetic valley slides made long (slow speed + a still tail) so each is ~10 s.
Run: ``python benchmarks/bench_learn.py``. Writes them as rosbag2 MCAP bags (in a temporary folder), then
times reading the bags back and learning (median of 3 runs each), side by side.
"""
import tempfile
import time
from pathlib import Path

import numpy as np

from lmc_learning import synthetic
from lmc_learning.lmc import LMCLearner
from lmc_msgs_py.bags import read_demos, write_demo_bag


def make_demos():
    demos = synthetic.valley(seed=0, n_demos=10, speed=0.012, hold_s=0.3)
    out = []
    for d in demos:  # pad each to exactly 10 s with a still tail (the teacher holding at the bottom)
        n = 5000
        k = len(d)
        if k < n:
            pad = n - k
            t = np.concatenate([d.t, d.t[-1] + 0.002 * np.arange(1, pad + 1)])
            rep = lambda a: np.vstack([a, np.repeat(a[-1:], pad, axis=0)])  # noqa: E731
            d = type(d)(t=t, position_world=rep(d.position_world), quat_xyzw=rep(d.quat_xyzw),
                        force_world=rep(d.force_world), torque_world=rep(d.torque_world),
                        intent_world=rep(d.intent_world), name=d.name, meta=d.meta)
        else:
            d = type(d)(t=d.t[:n], position_world=d.position_world[:n], quat_xyzw=d.quat_xyzw[:n],
                        force_world=d.force_world[:n], torque_world=d.torque_world[:n],
                        intent_world=d.intent_world[:n], name=d.name, meta=d.meta)
        out.append(d)
    return out


def main():
    t0 = time.perf_counter()
    demos = make_demos()
    t_gen = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        paths = [write_demo_bag(d, Path(tmp) / f"valley_{i}") for i, d in enumerate(demos)]
        read_times = []
        for _ in range(3):
            t0 = time.perf_counter()
            demos = read_demos(paths)
            read_times.append(time.perf_counter() - t0)
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        L = LMCLearner().fit(demos)
        times.append(time.perf_counter() - t0)
    n = sum(len(d) for d in demos)
    dur = [d.t[-1] - d.t[0] for d in demos]
    print(f"{len(demos)} demonstrations, {n} samples, {min(dur):.1f}-{max(dur):.1f} s each at 500 Hz")
    print(f"making the demonstrations: {t_gen:.2f} s")
    print(f"reading the 10 bags (read_demos), median of 3: {np.median(read_times):.3f} s")
    print(f"learning (LMCLearner.fit), median of 3: {np.median(times):.3f} s  (goal < 1 s)"
          f"  [{', '.join(f'{t:.3f}' for t in times)}]")
    err = np.rad2deg(np.arccos(-L.translation_.desired_direction_[2]))
    print(f"result: {err:.2f} deg from -z, {len(L.translation_.compliant_axes_)} compliant axis/axes")


if __name__ == "__main__":
    main()
