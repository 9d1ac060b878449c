"""One trial of ``lmc bench low-gravity`` traced: the contact force, the TCP relative to the funnel and the
funnel's motion from first contact on, to see where a contact loss comes from (docs/LOW_GRAVITY.md).

The trial is the bench's (:func:`lmc.bench.low_gravity.run_floating_trial`'s setting: the policy learned on
``floating_funnel`` from 4 demonstrations of ``--seed``, start ``--start`` of that seed's offsets, lockstep at
500 Hz), with a state recorder in place of the bench's bookkeeping.

Run: ``python benchmarks/low_gravity_trace.py --seed 102 --start 0 --mass 2 --method low_gravity
[--gain damping_orthogonal=100] [--since 0] [--until 0.12] [--every 5]``; prints one line every ``--every``
control steps (5: 10 ms) and the contact losses by the bench's rule and its centre rule.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np


def trace(seed, start, mass, friction, method, gains, trials=4, max_time=6.0):
    """Rows ``[t, tcp (3), tcp velocity (3), F_m (3), funnel origin (3)]`` (s, m, m/s, N, m; world) of one
    trial, every control step, and the funnel axis at the start (3,)."""
    from lmc.bench import low_gravity as lg
    from lmc.bench.convergence import learn_for_bench
    from lmc.bench.trials import run_lockstep

    policy, _ = learn_for_bench("floating_funnel", seed=seed, n_demos=lg.N_DEMOS, say=lambda s: None)
    if method == "low_gravity":
        policy = lg.low_gravity_policy(policy, mass, None, gains)
    off = lg.start_offsets(trials, seed)[start]
    rows = []
    with lg.floating_trial(policy, friction, mass, off) as (spec, sim, robot, core, lock):
        axis = np.array(spec.geometry["hole_center"])

        def observe(k, s):
            rows.append([sim.t, *s.position_world, *s.linear_velocity_world, *s.force_world,
                         *sim.object_pose()[0]])
        run_lockstep(sim, robot, core, max_time=max_time, settle_time=0.3, observe=observe, sim_core=lock)
    return np.array(rows), axis


def loss_episodes(rows, clearance):
    """``[(begin, end), ...]`` s: the contact losses of the bench's rule
    (:class:`lmc.bench.low_gravity.ContactLossCounter`, the TCP ``clearance`` m above the rim) in ``rows`` of
    :func:`trace`."""
    from lmc.bench.low_gravity import ContactLossCounter

    counter = ContactLossCounter(clearance)
    for r in rows:
        counter.update(r[0], float(np.linalg.norm(r[7:10])), r[3] - r[12])
    return counter.episodes


def main(argv=None):
    from lmc.bench.low_gravity import parse_gains

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=102)
    ap.add_argument("--start", type=int, default=0, help="index of the start offset among --trials (default 0)")
    ap.add_argument("--trials", type=int, default=4, help="offsets drawn from the seed (default 4)")
    ap.add_argument("--mass", type=float, default=2.0)
    ap.add_argument("--friction", type=float, default=0.005)
    ap.add_argument("--method", choices=("impedance", "low_gravity"), default="low_gravity")
    ap.add_argument("--gain", action="append", default=[], metavar="KEY=NUMBER")
    ap.add_argument("--until", type=float, default=0.12, help="s after first contact to print (default 0.12)")
    ap.add_argument("--since", type=float, default=0.0, help="s after first contact to start printing (default 0)")
    ap.add_argument("--every", type=int, default=5, help="control steps (2 ms) per printed line (default 5)")
    a = ap.parse_args(argv)
    try:
        gains = parse_gains(a.gain)
    except ValueError as exc:
        print(f"low_gravity_trace: {exc}", file=sys.stderr)
        return 2
    R, axis = trace(a.seed, a.start, a.mass, a.friction, a.method, gains, a.trials)
    f = np.linalg.norm(R[:, 7:10], axis=1)
    if not (f > 1.0).any():
        print("no contact")
        return 0
    i0 = int(np.argmax(f > 1.0))
    print(f"first contact at t = {R[i0, 0]:.3f} s; every {2 * max(1, a.every)} ms: |F_m| N, F_m N, "
          f"TCP - funnel origin mm, "
          f"TCP velocity mm/s, funnel displacement mm")
    for i in range(i0, len(R), max(1, a.every)):
        r = R[i]
        if r[0] - R[i0, 0] > a.until + 1e-9:
            break
        if r[0] - R[i0, 0] < a.since - 1e-9:
            continue
        rel, d = 1e3 * (r[1:4] - r[10:13]), 1e3 * (r[10:13] - axis)
        print(f"{r[0] - R[i0, 0]:6.3f}  {f[i]:6.2f}  [{r[7]:6.2f} {r[8]:6.2f} {r[9]:6.2f}]  "
              f"[{rel[0]:6.1f} {rel[1]:6.1f} {rel[2]:6.1f}]  [{1e3 * r[4]:5.0f} {1e3 * r[5]:5.0f} {1e3 * r[6]:5.0f}]  "
              f"[{d[0]:5.1f} {d[1]:5.1f}]")
    from lmc.bench.low_gravity import LOSS_FORCE, LOSS_TIME
    from lmc_sim_bridge.worlds.base import ToolSpec

    for rule, clearance in (("ball", ToolSpec().tip_to_surface), ("centre", 0.0)):
        gaps = loss_episodes(R, clearance)
        print(f"contact losses (|F_m| < {LOSS_FORCE} N for >= {1e3 * LOSS_TIME:g} ms, the {rule} above the rim), "
              f"s after first contact: " + (", ".join(f"{b - R[i0, 0]:.3f}-{e - R[i0, 0]:.3f}" for b, e in gaps)
                                            or "none"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
