"""The teacher on ``floating_funnel`` with the air on (friction 0.005): what its demonstrations show, what the
funnel LMC learned from them is, and how the two controllers of ``lmc bench low-gravity`` run with it
(docs/LOW_GRAVITY.md).

The teacher is the world's own (:func:`lmc_sim_bridge.teacher.run_demo_inprocess`, the funnel scenario),
unchanged; only the table friction of its world differs. Per demonstration: whether the teacher's own end
test was met, its duration, the peak force, and how far the TCP ends from the hole's initial centre
(the funnel moves, the teacher's end test is at the funnel's initial pose). Then the LMC learned from them
(:class:`lmc_learning.lmc.LMCLearner`, the bench's settings) against the one learned with the air
off from the same seed, and, with ``--trials``, both controllers with each policy on the floating funnel
with the air on.

Run: ``python benchmarks/low_gravity_teach_air_on.py --seed 101 --trials 4 --mass 2``.
"""
from __future__ import annotations

import argparse
import math

import numpy as np


def teach(seed, n_demos, friction):
    """``n_demos`` teacher demonstrations of ``seed`` on ``floating_funnel`` at table ``friction``."""
    from lmc_sim_bridge.teacher import run_demo_inprocess

    return [run_demo_inprocess("floating_funnel", i, seed, world_overrides={"table_friction": float(friction)})
            for i in range(n_demos)]


def learn(demos):
    """The single-LMC policy of ``lmc bench low-gravity`` from ``demos``, and its learner summary."""
    from lmc.bench.convergence import BENCH_WHEN_UNSURE
    from lmc_learning.lmc import LMCLearner

    learner = LMCLearner(when_unsure=BENCH_WHEN_UNSURE).fit(demos)
    return learner.to_policy(name="floating_funnel"), learner.summary()


def describe_demo(demo):
    """``{"done", "duration", "peak_force", "end_offset_mm"}`` of one demonstration (the TCP's lateral offset
    at the end from the hole's initial centre, mm)."""
    g = demo.meta["geometry"]
    rel = np.asarray(demo.position_world[-1], float) - np.asarray(g["hole_center"], float)
    return {"done": bool(demo.meta["done"]), "duration": round(float(demo.t[-1]), 2),
            "peak_force": round(float(np.linalg.norm(demo.force_world, axis=1).max()), 2),
            "end_offset_mm": round(1e3 * math.hypot(rel[0], rel[1]), 1)}


def tilt_deg(policy):
    """Angle of the policy's desired direction from -z, degrees."""
    d = np.asarray(policy["phases"][0]["translation"]["desired_direction"], float)
    return math.degrees(math.acos(float(np.clip(-d[2] / np.linalg.norm(d), -1.0, 1.0))))


def main(argv=None):
    from lmc.bench import low_gravity as lg
    from lmc_sim_bridge.worlds.floating import AIR_OFF, AIR_ON

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=101)
    ap.add_argument("--demos", type=int, default=lg.N_DEMOS)
    ap.add_argument("--trials", type=int, default=0, help="bench trials per controller and policy (default 0)")
    ap.add_argument("--mass", type=float, default=2.0, help="funnel mass of the bench trials, kg (default 2)")
    a = ap.parse_args(argv)
    if a.seed in (0, 1):
        ap.error("--seed: expected a seed other than the benchmark's 0 and 1")
    policies = {}
    for label, friction in (("air off", AIR_OFF),
                            ("air on", AIR_ON)):
        demos = teach(a.seed, a.demos, friction)
        for i, d in enumerate(demos):
            print(f"{label} demo {i}: {describe_demo(d)}")
        policy, _ = learn(demos)
        tr = policy["phases"][0]["translation"]
        print(f"{label} LMC: desired direction {np.round(tr['desired_direction'], 3).tolist()} "
              f"({tilt_deg(policy):.1f} deg from -z), speed {tr['speed']:.4f} m/s, "
              f"{len(tr['compliant_axes'])} compliant axes")
        policies[label] = policy
    if a.trials:
        for label, policy in policies.items():
            r = lg.bench_low_gravity(policy, (0.005,), (a.mass,), trials=a.trials, seed=a.seed, workers=1,
                                     say=lambda _: None)
            print(f"policy taught with the {label}, run with the air on, {a.mass:g} kg:")
            print(lg.format_table(r))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
