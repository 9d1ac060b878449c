"""The demonstration-bias study: 30 valley demonstrations, the naive -F_m direction against the LMC learner,
next to the thesis' 4.6 deg / 1.3 (§3.4). Benchmark, not a test (harness: :mod:`lmc.bench.bias`).

    python benchmarks/bias_study.py --demos 30 --seed 0 --json docs/bias_study.json
    python benchmarks/bias_study.py --teacher teleop --sources pybullet --json docs/bias_study_teleop.json

Prints the markdown table (docs/LEARNING.md, "The demonstration-bias study").
"""
import argparse
import json
import sys
from pathlib import Path

from lmc.bench.bias import SOURCES, bench_bias, format_table


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--demos", type=int, default=30, help="demonstrations per source (default 30, the thesis')")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sources", default=",".join(SOURCES), help=f"comma-separated: {', '.join(SOURCES)}")
    ap.add_argument("--teacher", default="kinesthetic", choices=("kinesthetic", "teleop"),
                    help="the PyBullet source's teacher")
    ap.add_argument("--json", default=None, help="write the full result (per demonstration) here")
    a = ap.parse_args(argv)
    try:
        res = bench_bias([s for s in a.sources.split(",") if s], a.demos, a.seed, a.teacher)
    except ValueError as e:
        print(f"bias_study: {e}", file=sys.stderr)
        return 2
    print(format_table(res))
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
