"""What the learner's ``--when-unsure`` rules write, side by side (not a test): the compliant-axis counts of
the benchmark policies (PyBullet teacher demos, as ``lmc bench convergence`` learns them) and of policies
from demonstrations generated from the physics (``lmc_learning.synthetic`` / ``synthetic_phases``).

Run: ``python benchmarks/when_unsure_rules.py [--rules likely,bic] [--seeds 0,1,2,3] [--pybullet-seeds 0]``.
Prints one line per world and seed: the (translation, rotation) counts per phase under each rule, and
whether the rules agree.
"""
from __future__ import annotations

import argparse
import sys


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rules", default="likely,bic")
    ap.add_argument("--seeds", default="0,1,2,3", help="generated demonstrations")
    ap.add_argument("--pybullet-seeds", default="0")
    a = ap.parse_args(argv)
    rules = a.rules.split(",")

    from lmc.bench.convergence import learn_for_bench
    from lmc_learning import synthetic
    from lmc_learning.lmc import LMCLearner
    from lmc_learning.multiphase import learn_multiphase
    from lmc_learning.synthetic_phases import valley_slide_demos

    def counts(policy):
        return [(len(ph["translation"]["compliant_axes"]), len(ph["rotation"]["compliant_axes"]))
                for ph in policy["phases"] if ph.get("kind", "lmc") == "lmc"]

    def report(source, world, seed, learn):
        out = {r: learn(r) for r in rules}
        same = len({str(v) for v in out.values()}) == 1
        print(f"{source:<10} {world:<13} seed {seed}: {out} {'same' if same else 'DIFFERENT'}", flush=True)

    for seed in (int(s) for s in a.seeds.split(",") if s):
        report("generated", "valley_slide", seed, lambda r: counts(
            learn_multiphase(valley_slide_demos(2, seed=seed), "auto", seed=0, when_unsure=r)[0]))
        for world in ("valley", "funnel"):
            demos = getattr(synthetic, world)(seed=seed)
            report("generated", world, seed, lambda r: counts(
                LMCLearner(when_unsure=r).fit(demos).to_policy(name=world)))
    for seed in (int(s) for s in a.pybullet_seeds.split(",") if s):
        for world in ("valley", "funnel", "peg_hole", "coupler", "valley_slide"):
            report("pybullet", world, seed, lambda r: counts(learn_for_bench(world, seed, say=lambda m: None,
                                                                             when_unsure=r)[0]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
