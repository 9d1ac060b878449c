"""Gain sweep of the low-gravity controller on tuning seeds disjoint from the benchmark's (docs/LOW_GRAVITY.md).

Each seed has its own demonstrations (the policy ``lmc bench low-gravity`` learns from that seed) and its own
start offsets; every named gain setting runs the low-gravity controller alone on all of them, friction 0.005
(the air on). Per setting: trials without a contact loss (the bench's rule, and its centre rule), successes, when the losses began (s after first
contact), trials that ended by the timeout, median and largest displacement, yaw change, peak force and time.

Run: ``python benchmarks/low_gravity_sweep.py --seeds 101,102,103,104 --mass 0.5,2 --trials 4
--setting base: --setting median3:force_median=3 [--json OUT]``; a setting is ``NAME:KEY=NUMBER,KEY=NUMBER``
with the keys of ``lmc bench low-gravity --gain`` (empty after the colon: the bench's defaults).
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np


def parse_setting(text):
    """``"median3:force_median=3,kp=0.5"`` -> ``("median3", {"force_median": 3.0, "kp": 0.5})``; ValueError
    naming the setting otherwise."""
    from lmc.bench.low_gravity import parse_gains

    name, sep, rest = str(text).partition(":")
    if not sep or not name.strip():
        raise ValueError(f"--setting: expected NAME:KEY=NUMBER,..., got {text!r}")
    return name.strip(), parse_gains([item for item in rest.split(",") if item.strip()])


def summarize_setting(gains, results, masses):
    """The counts and medians of one setting's trial ``results`` (dicts of ``run_floating_trial`` with
    ``seed`` and ``mass``): trials without a loss (ball and centre rule), successes, trials that ended by the
    timeout (the run still going at ``max_time``), when the losses began, medians."""
    def med(key):
        return round(float(np.median([x[key] for x in results])), 3) if results else None
    return {"gains": gains, "trials": len(results),
            "no_loss": sum(x["contact_losses"] == 0 for x in results),
            "no_loss_centre_rule": sum(x["contact_losses_centre_rule"] == 0 for x in results),
            "successes": sum(x["success"] for x in results),
            "timeouts": sum(x["reason"] == "timeout" for x in results),
            "no_loss_by_mass": {str(m): sum(x["contact_losses"] == 0 for x in results if x["mass"] == m)
                                for m in masses},
            "loss_starts": sorted(t for x in results for t in x["loss_starts"]),
            "max_displacement_mm": max((x["displacement_mm"] for x in results), default=None),
            "median_displacement_mm": med("displacement_mm"), "median_yaw_change_deg": med("yaw_change_deg"),
            "median_peak_force": med("peak_force"), "median_time": med("time"), "results": results}


def sweep(seeds, masses, trials, settings, friction=0.005, say=print, on_seed=None):
    """``{name: {"trials", "no_loss", "successes", "timeouts", "loss_starts", medians...}}`` over ``seeds`` x
    ``masses`` x ``trials`` start offsets for every ``(name, gains)`` of ``settings``. Seed by seed (every
    setting on one seed, then the next), so a run cut short holds whole seeds; ``on_seed(done, out)`` is
    called after each with the seeds done and the summary so far."""
    from lmc.bench import low_gravity as lg
    from lmc.bench.convergence import learn_for_bench

    results = {name: [] for name, _ in settings}
    out, done = {}, []
    for s in seeds:
        policy = learn_for_bench("floating_funnel", seed=s, n_demos=lg.N_DEMOS, say=lambda _: None)[0]
        for name, gains in settings:
            r = lg.bench_low_gravity(policy, (friction,), masses, trials=trials, seed=s, workers=1,
                                     say=lambda _: None, gains=gains, methods=("low_gravity",))
            for c in r["conditions"]:
                results[name] += [{**x, "seed": s, "mass": c["mass"]}
                                  for x in c["methods"]["low_gravity"]["results"]]
        done.append(s)
        out = {name: summarize_setting(gains, results[name], masses) for name, gains in settings}
        say(f"seed {s} done: " + ", ".join(f"{n} success {o['successes']}/{o['trials']} "
                                           f"no loss {o['no_loss']} timeouts {o['timeouts']}"
                                           for n, o in out.items()))
        if on_seed is not None:
            on_seed(list(done), out)
    for name, o in out.items():
        say(f"{name:>14}: no loss {o['no_loss']:>2}/{o['trials']} {o['no_loss_by_mass']} (centre rule "
            f"{o['no_loss_centre_rule']}), success "
            f"{o['successes']}/{o['trials']}, timeouts {o['timeouts']}/{o['trials']}, "
            f"disp {o['median_displacement_mm']:.1f} mm (largest {o['max_displacement_mm']:.1f}), yaw "
            f"{o['median_yaw_change_deg']:.2f} deg, peak {o['median_peak_force']:.2f} N, time {o['median_time']:.2f} s, "
            f"losses at {o['loss_starts']}")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="101,102,103,104")
    ap.add_argument("--mass", default="0.5,2")
    ap.add_argument("--trials", type=int, default=4)
    ap.add_argument("--friction", type=float, default=0.005)
    ap.add_argument("--setting", action="append", default=[], metavar="NAME:KEY=NUMBER,...")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    try:
        seeds = [int(v) for v in a.seeds.split(",") if v.strip()]
        masses = [float(v) for v in a.mass.split(",") if v.strip()]
        settings = [parse_setting(s) for s in (a.setting or ["base:"])]
    except ValueError as exc:
        print(f"low_gravity_sweep: {exc}", file=sys.stderr)
        return 2
    if set(seeds) & {0, 1}:
        print("low_gravity_sweep: --seeds: expected seeds other than the benchmark's 0 and 1", file=sys.stderr)
        return 2
    def write(done, out):
        # after every seed, so a run cut short keeps the seeds it finished
        if a.json:
            with open(a.json, "w") as fh:
                json.dump({"seeds": seeds, "seeds_done": done, "masses": masses, "trials": a.trials,
                           "friction": a.friction, "settings": out}, fh, indent=1)
    sweep(seeds, masses, a.trials, settings, a.friction, say=lambda s: print(s, flush=True), on_seed=write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
