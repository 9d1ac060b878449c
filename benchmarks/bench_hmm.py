"""Benchmark: EM and model selection with K <= 6 (K = 6 fitted, then merged down by the information
criterion) over 10 valley_slide demos x 10 s at 500 Hz (goal < 30 s), and the online phase filter's step
time (goal < 50 µs): the thesis' filter and the executor's (contact evidence, left-to-right, mean
transitions). ``--start bic`` fits K = 1..6 first (the sweep) and merges from the best.

    /work/venv/bin/python benchmarks/bench_hmm.py [--k-max 6] [--demos 10] [--steps 20000]
        [--input-gain shared|phase] [--ridge 0.1]      (defaults: the segmentation's, multiphase.DEFAULTS)

Prints wall and CPU (process) times: on a shared machine the wall time includes other people's load.
"""
import argparse
import os

# the arrays are small: a multi-threaded BLAS only adds contention (3x slower on a loaded 2-core machine)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

from lmc_learning import hmm  # noqa: E402
from lmc_learning.hmm.online import left_to_right  # noqa: E402
from lmc_learning.multiphase import execution_blocks  # noqa: E402
from lmc_learning.synthetic_phases import valley_slide_demos  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--k-max", type=int, default=6)
    ap.add_argument("--demos", type=int, default=10)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--input-gain", choices=("phase", "shared"), default="shared",
                    help="force gain per phase (the core's default) or shared (the segmentation's default)")
    ap.add_argument("--ridge", type=float, default=0.1)
    ap.add_argument("--start", choices=("k_max", "bic"), default="k_max",
                    help="merge down from K = k_max (default) or from the best of a sweep K = 1..k_max")
    args = ap.parse_args(argv)

    demos = valley_slide_demos(args.demos, seed=0, duration=args.duration)
    n = sum(len(d) for d in demos)
    wall, cpu = time.perf_counter(), time.process_time()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", hmm.HMMConvergenceWarning)
        model = hmm.select_n_phases(demos, k_max=args.k_max, random_state=0, input_gain=args.input_gain,
                                    ridge=args.ridge, start=args.start)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    sel = model.selection_
    print(f"EM + selection K<={args.k_max} (start {args.start}): {args.demos} demos x {args.duration:g} s at 500 Hz "
          f"({n} samples, {model.n_samples_} at {model.rate_hz:g} Hz): wall {wall:.2f} s, cpu {cpu:.2f} s "
          f"(goal < 30 s) -> start K={sel['k_start']}, after {len(sel['merged'])} merge(s) K={model.n_phases_} "
          f"(tau {sel['tau']:.1f}, n_eff {sel['n_eff']:.0f} of {sel['n_samples']} transitions)")

    contact, online = execution_blocks(model, demos, sel["tau"], list(range(model.n_phases_)))
    filters = {"thesis (motion, eq. 6.2)": hmm.OnlinePhaseFilter(model),
               "execution (contact, left-to-right, mean transitions)": hmm.OnlinePhaseFilter(
                   model, evidence="contact", contact=contact, allowed=left_to_right(online["phase_to_policy"]),
                   weight=1.0 / contact["tau"], transition_matrix=online["transition_matrix"])}
    s, a, _ = model.features(demos[0])
    m = len(s) - 1
    for name, filt in filters.items():
        for t in range(min(100, m)):  # warm-up
            filt.update(s[t], s[t + 1], a[t])
        filt.reset()
        times = np.empty(args.steps)
        cpu = []
        c0 = time.process_time()
        for i in range(args.steps):
            t = i % m
            if t == 0:
                filt.reset()
            t0 = time.perf_counter()
            filt.update(s[t], s[t + 1], a[t])
            times[i] = time.perf_counter() - t0
            if i % 100 == 99:  # CPU time per step over batches of 100 (the wall time includes others' load)
                c1 = time.process_time()
                cpu.append((c1 - c0) / 100)
                c0 = c1
        print(f"online filter step, {name} (K={model.n_phases_}): median {np.median(times) * 1e6:.1f} µs wall, "
              f"p99 {np.percentile(times, 99) * 1e6:.1f} µs, median CPU {np.median(cpu) * 1e6:.1f} µs per step "
              f"over {args.steps} steps (goal < 50 µs)")


if __name__ == "__main__":
    main()
