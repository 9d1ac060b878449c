"""Per-message cost of the message <-> numpy conversions on the control path.

    python benchmarks/bench_convert.py [--calls 20000]

Refilling one WrenchStamped (what the nodes do at 500 Hz) against constructing a new message each time, the
baseline from the same run; and reading a wrench back into numpy.
"""
import argparse
import time

from lmc_msgs_py import convert


def _per_call(fn, n):
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=20000)
    n = ap.parse_args(argv).calls
    msg = convert.new_wrench_stamped()
    w = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    fill = _per_call(lambda: convert.fill_wrench(msg, w), n)
    new = _per_call(lambda: convert.fill_wrench(convert.new_wrench_stamped(), w), n)
    read = _per_call(lambda: convert.wrench_to_numpy(msg), n)
    print(f"fill_wrench (refill)        {fill:6.2f} us")
    print(f"new message + fill (baseline) {new:6.2f} us   refill / new = {fill / new:.2f}")
    print(f"wrench_to_numpy             {read:6.2f} us")


if __name__ == "__main__":
    main()
