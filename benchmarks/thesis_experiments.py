"""The thesis' single-arm experiments with the centre of compliance at the wrist (not a test).

The measured figures and what they mean: docs/THESIS_EXPERIMENTS.md.

Run one experiment per call::

    python benchmarks/thesis_experiments.py hose_coupler --bags bags/hose_coupler_0 bags/hose_coupler_1 \
        --per-side 10 --workers 2 --json docs/thesis_hose_coupler.json
    python benchmarks/thesis_experiments.py table_edge --bags bags/table_edge_0 bags/table_edge_1 \
        --per-side 10 --workers 2 --json docs/thesis_table_edge.json
    python benchmarks/thesis_experiments.py peg_tilt --bags bags/peg_hole_0 bags/peg_hole_1 \
        --per-tilt 8 --workers 2 --json docs/thesis_peg_tilt.json

Without ``--bags`` the demonstrations are fresh teacher runs of ``--seed``.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("experiment", choices=("hose_coupler", "table_edge", "peg_tilt"))
    ap.add_argument("--bags", nargs="*", default=None)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--per-side", type=int, default=10, help="starts per tilted side (hose_coupler, table_edge)")
    ap.add_argument("--per-tilt", type=int, default=8, help="starts per tilt (peg_tilt)")
    ap.add_argument("--tilts", default="0,4,8,12,16,20,24", help="peg_tilt: start tilts, deg")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--when-unsure", default="bic", help="the learner's rule for an undetermined count")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)

    from lmc.bench import thesis

    if a.experiment == "peg_tilt":
        tilts = tuple(float(v) for v in a.tilts.split(",") if v)
        result = thesis.bench_peg_tilt(tilts=tilts, per_tilt=a.per_tilt, seed=a.seed, bags=a.bags,
                                       workers=a.workers, when_unsure=a.when_unsure)
        text = thesis.format_peg_tilt(result)
    else:
        result = thesis.bench_wrist_world(a.experiment, n_per_side=a.per_side, seed=a.seed, bags=a.bags,
                                          workers=a.workers, when_unsure=a.when_unsure)
        text = thesis.format_wrist(result)
    print(text)
    if a.json:
        Path(a.json).write_text(json.dumps(result, indent=1))
        print(f"wrote {a.json}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
