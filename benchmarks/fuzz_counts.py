"""The in-process fuzz of tests/test_fuzz_bags.py and tests/test_fuzz_policies.py at larger counts, with a
table of the outcomes per corruption kind / mutation kind and command.

    python benchmarks/fuzz_counts.py                       # 200 corruptions per bag kind, 5000 mutations
    python benchmarks/fuzz_counts.py --bags-per-kind 1000 --policies 20000 --workers 2 --json out.json

The cases are the tests' own (same seeds, same rules); the tests run the first N_PER_KIND / N_MUTATIONS of
them, this runs more (the first ones are the tests' cases). Exit code 1 if any case broke a rule; the failures
are listed grouped by what happened. No ROS needed (the node fuzz is tests/test_fuzz_nodes.py).
"""
from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
os.environ.setdefault("MPLBACKEND", "Agg")

import _fuzz  # noqa: E402


def bag_fuzz(per_kind, workers, root):
    import test_fuzz_bags as B

    tally = _fuzz.Tally(f"bag fuzz: {per_kind} corruptions x {len(_fuzz.BAG_KINDS)} kinds, seed {B.SEED}")
    jobs = [(kind, list(range(w, per_kind, workers))) for kind in _fuzz.BAG_KINDS for w in range(workers)]
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=B._warm) as ex:
        futures = [ex.submit(B.run_cases, kind, idx, str(root)) for kind, idx in jobs]
        for fut in futures:
            tally.merge(fut.result())
    return tally


def _policy_chunk(lo, hi, root):
    import test_fuzz_policies as P

    bases = P.learn_bases(Path(root) / f"bases_{lo}")
    tally = _fuzz.Tally("")
    for index in range(lo, hi):
        P.check_case(bases, index, Path(root), tally)
    return {k: dict(v) for k, v in tally.counts.items()}, tally.failures


def policy_fuzz(n, workers, root):
    import test_fuzz_policies as P

    tally = _fuzz.Tally(f"policy fuzz: {n} mutations, seed {P.SEED}")
    step = -(-n // workers)
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=ctx) as ex:
        futures = [ex.submit(_policy_chunk, lo, min(n, lo + step), str(root)) for lo in range(0, n, step)]
        for fut in futures:
            counts, failures = fut.result()
            for (k, c), d in counts.items():
                for outcome, m in d.items():
                    tally.counts[(k, c)][outcome] += m
            tally.failures += failures
    return tally


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bags-per-kind", type=int, default=200, help="corruptions per bag corruption kind")
    ap.add_argument("--policies", type=int, default=5000, help="policy mutations")
    ap.add_argument("--workers", type=int, default=max(1, min(4, os.cpu_count() or 1)))
    ap.add_argument("--json", default=None, help="write the counts and failures here")
    a = ap.parse_args(argv)
    out, bad = {}, 0
    with tempfile.TemporaryDirectory(prefix="lmc_fuzz_") as tmp:
        for name, run, n in (("bags", bag_fuzz, a.bags_per_kind), ("policies", policy_fuzz, a.policies)):
            if n <= 0:
                continue
            root = Path(tmp) / name
            root.mkdir()
            t0 = time.perf_counter()
            tally = run(n, a.workers, root)
            print(tally.table())
            print(f"{time.perf_counter() - t0:.1f} s with {a.workers} worker(s)")
            if tally.failures:
                print(_fuzz.failure_report(tally.failures, 40))
            print()
            out[name] = tally.as_dict()
            bad += len(tally.failures)
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1, default=str))
        print(f"wrote {a.json}")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
