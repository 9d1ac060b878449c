"""The same LMC policy from the same starts (same object offsets, same noise seeds) through the wrench interface
and through the velocity interface (eq. 2.4), in one table with 95 % Wilson intervals.

The policy is learned as ``lmc bench convergence`` learns it, or read from a convergence JSON
(``--policy-from docs/velocity_funnel_policy.json``: its ``policy_phase``, e.g. to compare interfaces on a policy
learned before a learner change). Each ``--setting`` is ``interface[:lag=S][:delay=S][:noise=PRESET][:soft]``.

    python benchmarks/velocity_interfaces.py --world funnel --starts 25 --policy-from docs/velocity_funnel_policy.json \
        --setting wrench --setting velocity --workers 2 --json docs/velocity_funnel.json
"""
from __future__ import annotations

import argparse
import json
import sys

from lmc.bench.convergence import learn_for_bench, object_offsets, start_grid
from lmc.bench.stats import rate_with_ci
from lmc.bench.trials import interface_settings, run_jobs, run_trial


def parse_setting(text):
    """``"velocity:lag=0.1:noise=1N+4%:soft"`` -> keyword arguments of interface_settings."""
    parts = text.split(":")
    kw = {"command_interface": parts[0]}
    for p in parts[1:]:
        if p == "soft":
            kw["soft"] = True
        elif "=" in p:
            k, v = p.split("=", 1)
            kw[k] = v if k == "noise" else float(v)
        else:
            raise ValueError(f"--setting {text!r}: expected interface[:lag=S][:delay=S][:noise=P][:soft]")
    interface_settings(**kw)  # a bad setting is refused before any trial runs
    return kw


def _one(job):
    label, world, policy, pos, quat, offset, kw, seed, max_time = job
    robot_options, world_options = interface_settings(**kw, seed=seed)
    r = run_trial(world, policy, pos, quat, object_offset=offset, max_time=max_time, robot_options=robot_options,
                  world_options=world_options)
    return label, r.as_dict()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--world", default="valley")
    ap.add_argument("--starts", type=int, default=36)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--policy-from", default=None, help="a convergence JSON whose policy_phase runs")
    ap.add_argument("--setting", action="append", default=None)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--max-time", type=float, default=20.0)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    settings = [parse_setting(s) for s in (a.setting or ["wrench", "velocity"])]
    say = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
    if a.policy_from:
        src = json.load(open(a.policy_from))
        policy = {"schema": "lmc-policy/1", "frame": "world", "source": {"bags": []}, "phases": [src["policy_phase"]]}
    else:
        policy, _ = learn_for_bench(a.world, a.seed, say=say)
    starts = start_grid(a.world, a.starts)
    offsets = object_offsets(a.world, len(starts), a.seed + 1)
    labels = [":".join(f"{k}={v}" for k, v in kw.items()) for kw in settings]
    jobs = [(lab, a.world, policy, p.tolist(), list(q), off, kw, a.seed * 1000 + i, a.max_time)
            for lab, kw in zip(labels, settings) for i, ((p, q), off) in enumerate(zip(starts, offsets))]
    results = run_jobs(_one, jobs, a.workers, say, "interfaces")
    out = {"world": a.world, "seed": a.seed, "policy_from": a.policy_from, "settings": {}}
    print(f"world {a.world}: {len(starts)} starts")
    for lab in labels:
        rs = results[lab]
        k = sum(r["success"] for r in rs)
        ci = rate_with_ci(k, len(rs))
        out["settings"][lab] = {"successes": k, "trials": len(rs), **ci, "results": rs}
        lo, hi = ci["ci95"]
        print(f"{lab:<60} {k}/{len(rs)}  [{100 * lo:.0f}, {100 * hi:.0f}] %  peak force max "
              f"{max(r['peak_force'] for r in rs):.1f} N")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
