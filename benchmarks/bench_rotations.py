"""Time the controller's hot-path rotation calls (goal: orientation error <= 30 us a call).

    python benchmarks/bench_rotations.py [--calls 20000]

Prints the median and 99th percentile of single calls, with scipy's Rotation doing the same work as the
baseline from the same run.
"""
import argparse
import time

import numpy as np
from scipy.spatial.transform import Rotation

from lmc_msgs_py import rotations as rot


def _time(fn, args, repeat):
    out = np.empty(repeat)
    for i in range(repeat):
        a = args[i % len(args)]
        t0 = time.perf_counter()
        fn(*a)
        out[i] = time.perf_counter() - t0
    return np.median(out) * 1e6, np.percentile(out, 99) * 1e6


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=20000)
    a = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    q = rng.normal(size=(256, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    pairs = [(q[i], q[(i + 1) % 256]) for i in range(256)]

    def scipy_error(qd, qc):
        return (Rotation.from_quat(qd) * Rotation.from_quat(qc).inv()).as_rotvec()

    rows = [("orientation_error", rot.orientation_error, pairs),
            ("orientation_error (scipy, baseline)", scipy_error, pairs),
            ("quat_to_matrix", rot.quat_to_matrix, [(x,) for x in q]),
            ("quat_multiply", rot.quat_multiply, pairs),
            ("quat_multiply_tuple", rot.quat_multiply_tuple, [(tuple(x), tuple(y)) for x, y in pairs])]
    base = None
    for name, fn, args in rows:
        med, p99 = _time(fn, args, a.calls)
        base = med if "baseline" in name else base
        print(f"{name:40s} median {med:6.1f} us   p99 {p99:6.1f} us")
    med, _ = _time(rot.orientation_error, pairs, a.calls)
    print(f"orientation_error / scipy: {med / base:.2f}x (goal: <= 30 us a call: "
          f"{'met' if med <= 30 else 'NOT met'})")


if __name__ == "__main__":
    main()
