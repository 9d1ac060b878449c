"""Why impedance control pushes the floating funnel away on one benchmark seed and not on another: the
learned policies side by side, and one impedance trial of each traced (docs/LOW_GRAVITY.md).

For every ``--seeds`` value the policy ``lmc bench low-gravity`` learns (4 teacher demonstrations on
``floating_funnel``, the air off) is printed: the desired direction (its angle off -z and the azimuth of its
tilt), speed, the translational stiffness (eigenvalues and their axes' angles off z), damping, the leash and
the push ``K leash`` along the direction. Then one impedance trial (``--start`` of that seed's offsets,
``--mass``, ``--friction``) prints every ``--every`` s: the contact force, its horizontal part, the
equilibrium's lead over the TCP, the TCP relative to the funnel and the funnel's displacement.

Run: ``python benchmarks/low_gravity_policies.py --seeds 0,1 --mass 0.5 --friction 0.005 --start 0
[--every 0.5] [--max-time 15]``.
"""
from __future__ import annotations

import argparse
import math
import sys

import numpy as np


def describe_policy(policy):
    """Plain numbers of a learned one-phase LMC: ``{"tilt_deg", "tilt_azimuth_deg", "speed", "stiffness_eig",
    "stiffness_axes_off_z_deg", "damping_eig", "leash", "push_along_direction"}`` (deg, m/s, N/m, N s/m, m,
    N).
    The tilt is the angle of the desired direction from -z, its azimuth the direction (world x-y) the tilt
    leans to; the push is ``d^T K d * leash``, the force the leash lets the equilibrium press with."""
    from lmc_control.execution import execution_params

    ph = policy["phases"][0]
    tr = ph["translation"]
    d = np.asarray(tr["desired_direction"], float)
    d /= np.linalg.norm(d)
    K = np.asarray(tr["stiffness"], float).reshape(3, 3)
    D = np.asarray(tr["damping"], float).reshape(3, 3)
    w, V = np.linalg.eigh(K)
    leash = float(execution_params(ph)["leash"])
    return {"direction": [round(float(v), 4) for v in d],
            "tilt_deg": round(math.degrees(math.acos(float(np.clip(-d[2], -1.0, 1.0)))), 2),
            "tilt_azimuth_deg": round(math.degrees(math.atan2(d[1], d[0])), 1),
            "speed": round(float(tr.get("speed") or 0.0), 4),
            "stiffness_eig": [round(float(v), 1) for v in w],
            "stiffness_axes_off_z_deg": [round(math.degrees(math.acos(min(1.0, abs(float(V[2, i]))))), 1)
                                         for i in range(3)],
            "damping_eig": [round(float(v), 1) for v in np.linalg.eigvalsh(D)],
            "leash": leash, "push_along_direction": round(float(d @ K @ d) * leash, 2),
            "compliant_axes": len(tr.get("compliant_axes") or [])}


def trace_impedance(policy, seed, start, mass, friction, trials=10, max_time=15.0):
    """Rows ``[t, F_m (3), equilibrium - TCP (3), TCP - funnel origin (3), funnel - its start (3)]`` (s, N, m;
    world) of one impedance trial, every control step (500 Hz), and the trial's end reason."""
    from lmc.bench import low_gravity as lg
    from lmc.bench.trials import run_lockstep

    off = lg.start_offsets(trials, seed)[start]
    rows = []
    with lg.floating_trial(policy, friction, mass, off) as (_, sim, robot, core, lock):
        p0 = np.array(sim.object_pose()[0])

        def observe(k, s):
            cur = core.runner.current if core.runner is not None else None
            x = np.asarray(s.position_world, float)
            xd = getattr(cur, "position_d", None)
            lead = np.zeros(3) if xd is None else np.asarray(xd, float) - x
            p = np.array(sim.object_pose()[0])
            rows.append([sim.t, *s.force_world, *lead, *(x - p), *(p - p0)])
        run_lockstep(sim, robot, core, max_time=max_time, settle_time=0.3, observe=observe, sim_core=lock)
        reason = core.runner.current.reason if core.state == "done" else (core.last_fault or "timeout")
    return np.array(rows), reason


def main(argv=None):
    from lmc.bench import low_gravity as lg
    from lmc.bench.convergence import learn_for_bench

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--start", type=int, default=0,
                    help="index of the start offset among --trials (default 0)")
    ap.add_argument("--trials", type=int, default=10,
                    help="offsets drawn from the seed (default 10, the bench's)")
    ap.add_argument("--mass", type=float, default=0.5)
    ap.add_argument("--friction", type=float, default=0.005)
    ap.add_argument("--every", type=float, default=0.5, help="s between printed lines (default 0.5)")
    ap.add_argument("--max-time", type=float, default=15.0)
    a = ap.parse_args(argv)
    try:
        seeds = [int(v) for v in a.seeds.split(",") if v.strip()]
    except ValueError:
        print(f"low_gravity_policies: --seeds: expected comma-separated integers, got {a.seeds!r}",
              file=sys.stderr)
        return 2
    if not seeds or not 0 <= a.start < a.trials or a.every <= 0:
        print("low_gravity_policies: expected at least one seed, 0 <= --start < --trials and --every > 0",
              file=sys.stderr)
        return 2
    for seed in seeds:
        policy, _ = learn_for_bench("floating_funnel", seed=seed, n_demos=lg.N_DEMOS, say=lambda s: None)
        print(f"seed {seed}: {describe_policy(policy)}", flush=True)
        R, reason = trace_impedance(policy, seed, a.start, a.mass, a.friction, a.trials, a.max_time)
        f = np.linalg.norm(R[:, 1:4], axis=1)
        i0 = int(np.argmax(f > lg.ENGAGE_FORCE)) if (f > lg.ENGAGE_FORCE).any() else 0
        print(f"  impedance, start {a.start}, {a.mass:g} kg, friction {a.friction:g}: first contact at "
              f"{R[i0, 0]:.2f} s, end: {reason}; t s, |F_m| N, horizontal F_m N, equilibrium - TCP mm, "
              f"TCP - funnel origin mm, funnel moved mm")
        step = max(1, int(round(a.every / 0.002)))
        for i in list(range(i0, len(R), step)) + [len(R) - 1]:
            r = R[i]
            print(f"  {r[0]:6.2f}  {f[i]:6.2f}  {math.hypot(r[1], r[2]):5.2f}  "
                  f"[{1e3 * r[4]:6.1f} {1e3 * r[5]:6.1f} {1e3 * r[6]:6.1f}]  "
                  f"[{1e3 * r[7]:6.1f} {1e3 * r[8]:6.1f} {1e3 * r[9]:6.1f}]  "
                  f"[{1e3 * r[10]:6.1f} {1e3 * r[11]:6.1f}]", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
