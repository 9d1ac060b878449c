"""Which BIC noise sigma gets the compliant-axis count right on valley, funnel and free space together?

``python benchmarks/sigma_lmc.py [--seeds N]``: prints, per sigma, the seeds with the right count per case
(teacher noise 3 deg and 7 deg). Benchmark, not a test.
"""
import argparse

from lmc_learning import synthetic
from lmc_learning.lmc import LMCLearner

CASES = {"valley": 1, "funnel": 2, "free_space": 0}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=5)
    args = ap.parse_args(argv)
    sigmas = [0.02, 0.05, 0.1, 0.2, 0.3, 0.4]
    for noise in (3.0, 7.0):
        demos = {c: [synthetic.CASES[c](seed=s, teacher_noise_deg=noise) for s in range(args.seeds)] for c in CASES}
        print(f"teacher noise {noise} deg: right axis count / {args.seeds} seeds")
        print("sigma  " + "  ".join(f"{c:>10s}" for c in CASES))
        for sg in sigmas:
            row = []
            for c, want in CASES.items():
                ok = sum(len(LMCLearner(sigma=sg).fit(d).translation_.compliant_axes_) == want for d in demos[c])
                row.append(f"{ok:>10d}")
            print(f"{sg:<6} " + "  ".join(row))


if __name__ == "__main__":
    main()
