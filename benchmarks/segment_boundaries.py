"""Boundary accuracy of ``segment_demos(demos, "auto")`` on simulator and synthetic valley_slide demos.

For every demo pair (one from each plate) and EM seed: the segment boundary nearest the teacher's
plate -> bottom switch (the intention change), the number of segments, and whether both demos get the same
label sequence. Settings to compare are given as JSON overrides of ``lmc_learning.multiphase.DEFAULTS``::

    python benchmarks/segment_boundaries.py                                   # defaults
    python benchmarks/segment_boundaries.py '{"input_gain": "phase", "ridge": 0.001}'
    python benchmarks/segment_boundaries.py '{}' --synthetic-noise 4

Sim demos: ``run_demo_inprocess("valley_slide", i, seed)`` for i = 0, 1 and seeds 0..4 (~2 s CPU each),
EM seeds 0..2 (30 demos). Synthetic: ``valley_slide_demos(2, seed)`` for seeds 0..7, EM seeds 0..1 (32).
"""
import argparse
import json
import os
import sys
import time
import warnings

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from lmc_learning.multiphase import segment_demos  # noqa: E402
from lmc_learning.synthetic_phases import valley_slide_demos  # noqa: E402


def bottom_time(demo):
    ch = np.flatnonzero(np.diff(demo.phase) != 0) + 1
    return float(demo.t[ch[-1]])


def evaluate(pairs, em_seeds, params):
    errs, nseg, same, ks, misses = [], [], 0, [], []
    for name, demos in pairs:
        for em in em_seeds:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                r = segment_demos(demos, "auto", seed=em, **params)
            labels = []
            for d, sg in zip(demos, r["segments"]):
                starts = np.array([x["t_start"] for x in sg[1:]])
                e = float(np.min(np.abs(starts - bottom_time(d)))) if len(starts) else np.inf
                errs.append(e)
                nseg.append(len(sg))
                labels.append([x["phase"] for x in sg])
            same += labels[0] == labels[1]
            ks.append(r["n_phases"])
            if labels[0] != labels[1] or max(errs[-2:]) >= 0.1:
                misses.append({"demos": name, "em_seed": em, "labels": labels,
                               "errors_ms": [round(1e3 * e, 1) for e in errs[-2:]]})
    errs = np.array(errs)
    return {"within_0.1s": int(np.sum(errs < 0.1)), "demos": len(errs),
            "median_ms": round(1e3 * float(np.median(errs)), 1), "max_ms": round(1e3 * float(np.max(errs)), 1),
            "segments_per_demo": {str(k): int(v) for k, v in zip(*np.unique(nseg, return_counts=True))},
            "K": {str(k): int(v) for k, v in zip(*np.unique(ks, return_counts=True))},
            "same_labels": f"{same}/{len(ks)}", "misses": misses}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("params", nargs="?", default="{}", help="JSON overrides of multiphase.DEFAULTS")
    ap.add_argument("--synthetic-noise", type=float, default=1.0, help="noise scale of the synthetic demos")
    ap.add_argument("--skip-sim", action="store_true")
    a = ap.parse_args(argv)
    params = json.loads(a.params)
    out = {"params": params}
    t0 = time.perf_counter()
    if not a.skip_sim:
        # the simulator (pybullet) is loaded only when its demos are asked for
        from lmc_sim_bridge.teacher import run_demo_inprocess

        sim = [(f"sim seed {s}", [run_demo_inprocess("valley_slide", i, s) for i in (0, 1)]) for s in range(5)]
        out["sim"] = evaluate(sim, range(3), params)
    k = a.synthetic_noise
    kw = {} if k == 1 else dict(force_noise_n=0.2 * k, teacher_noise_n=0.5 * k, velocity_noise=1e-3 * k,
                                position_noise=2e-5 * k)
    syn = [(f"synthetic seed {s}", valley_slide_demos(2, seed=s, **kw)) for s in range(8)]
    out["synthetic"] = evaluate(syn, range(2), params)
    out["synthetic"]["noise_scale"] = k
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    json.dump(out, sys.stdout, indent=1)
    print()


if __name__ == "__main__":
    main()
