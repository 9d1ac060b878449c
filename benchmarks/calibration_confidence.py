"""Benchmark (not a test): is the LMC learner's confidence calibrated?

Generated cases with a known answer, from two generators that share no code with the simulator:

* ``lmc_learning.synthetic`` (quasi-static Coulomb sliding, 500 Hz): valley, funnel, free space, table edge;
  recorded at 100 / 250 / 500 Hz by keeping every 5th / 2nd / every sample, at 1000 Hz by linear
  interpolation between the samples;
* ``lmc_learning.quasistatic_demos`` (a quasi-static point tool written from the physics at any rate): the
  valley at 100 / 250 / 500 / 1000 Hz, each demonstration cut where the teacher turns to slide along the
  bottom (the slide down the plate and the stop in the V are one LMC phase).

Per case: 2-4 demonstrations, teacher direction noise 1-8 deg, drawn from a seeded generator. For every
part that moved (translation; rotation for the table edge) it records the probability of each compliant-axis
count, the learned direction and its 95 % cone, and the truth. Output: the reliability table of the most
probable count (binned by its probability), the cone's coverage (with 95 % Wilson intervals), split by case
and by rate, and a JSON file of every case.

Run: ``python benchmarks/calibration_confidence.py --cases 240 --out docs/calibration_confidence.json``
(about 6 min on one core of this machine). The cone factor ``DIRECTION_CONE_SCALE`` comes from
``python benchmarks/calibration_confidence.py --fit-scale --seed 1 --cases 120`` (other cases than the table's).
``python benchmarks/calibration_confidence.py --invariance``: the valley against the sample rate and the
teacher's force on the quasi-static source and the PyBullet teacher (about 3 min);
``--issue-case``: the 100 Hz two-demonstration valley and the suggested extra demonstration (seeds 0-11).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from lmc_learning import quasistatic_demos, synthetic
from lmc_learning.lmc import LMCLearner
from lmc_msgs_py.demo import Demo

SOURCES = ("valley", "funnel", "free_space", "table_edge", "qs_valley")
RATES = (100.0, 250.0, 500.0, 1000.0)


def wilson(k, n, z=1.96):
    """95 % Wilson interval of k successes in n."""
    if n == 0:
        return (float("nan"), float("nan"))
    p = k / n
    den = 1 + z * z / n
    c = (p + z * z / (2 * n)) / den
    h = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (c - h, c + h)


def resample(d, rate):
    """A 500 Hz Demo as recorded at ``rate`` Hz: every k-th sample, or linear interpolation for 1000 Hz."""
    src = 1.0 / np.median(np.diff(d.t))
    if abs(rate - src) < 1e-6:
        return d
    if rate < src:
        k = int(round(src / rate))
        sl = slice(0, None, k)
        return Demo(t=d.t[sl], position_world=d.position_world[sl], quat_xyzw=d.quat_xyzw[sl],
                    force_world=d.force_world[sl], torque_world=d.torque_world[sl],
                    intent_world=d.intent_world[sl], phase=d.phase[sl], name=d.name, meta=d.meta)
    t = np.arange(d.t[0], d.t[-1], 1.0 / rate)

    def lin(a):
        return np.column_stack([np.interp(t, d.t, a[:, i]) for i in range(a.shape[1])])

    q = lin(d.quat_xyzw)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return Demo(t=t, position_world=lin(d.position_world), quat_xyzw=q, force_world=lin(d.force_world),
                torque_world=lin(d.torque_world), intent_world=lin(d.intent_world),
                phase=np.round(np.interp(t, d.t, d.phase)).astype(int), name=d.name, meta=d.meta)


def qs_valley(seed, n_demos, noise_deg, rate):
    """Quasi-static valley demonstrations cut before the bottom slide; truth -z, one axis along x."""
    demos = []
    for j in range(n_demos):
        d = quasistatic_demos.quasistatic_valley_demo("left" if j % 2 == 0 else "right", seed=1000 * seed + j,
                                                      rate_hz=rate, teacher_direction_noise_rad=np.deg2rad(noise_deg))
        n = int(np.searchsorted(d.phase, 2)) if np.any(d.phase == 2) else len(d)
        demos.append(Demo(t=d.t[:n], position_world=d.position_world[:n], quat_xyzw=d.quat_xyzw[:n],
                          force_world=d.force_world[:n], torque_world=d.torque_world[:n],
                          intent_world=d.intent_world[:n], phase=d.phase[:n], name=d.name, meta=d.meta))
    truth = {"translation": {"direction": [0.0, 0.0, -1.0], "n_axes": 1}}
    return demos, truth


def make_case(i, seed0=0):
    """Case ``i``: its source, rate, demo count and noise drawn from a generator seeded by ``(seed0, i)``."""
    rng = np.random.default_rng([seed0, i])
    source = SOURCES[i % len(SOURCES)]
    rate = float(rng.choice(RATES))
    n_demos = int(rng.integers(2, 5))
    noise = float(rng.uniform(1.0, 8.0))
    seed = int(rng.integers(0, 2 ** 31 - 1))
    if source == "qs_valley":
        demos, truth = qs_valley(seed, n_demos, noise, rate)
    else:
        demos = synthetic.CASES[source](seed=seed, n_demos=n_demos, teacher_noise_deg=noise)
        t = demos[0].meta["truth"]
        truth = {}
        for part in ("translation", "rotation"):
            tp = t[part]
            n_axes = 3 if tp["three_dof"] else len(tp["compliant_axes"])
            truth[part] = {"direction": tp["direction"], "n_axes": n_axes}
        demos = [resample(d, rate) for d in demos]
    return {"i": i, "source": source, "rate": rate, "n_demos": n_demos, "noise_deg": noise, "seed": seed}, demos, truth


def run_case(i, seed0=0, **learner):
    info, demos, truth = make_case(i, seed0)
    t0 = time.perf_counter()
    L = LMCLearner(**learner).fit(demos)
    info["fit_s"] = time.perf_counter() - t0
    parts = {}
    for part, r in (("translation", L.translation_), ("rotation", L.rotation_)):
        if part not in truth or not r.moved_:
            continue
        tr = truth[part]
        rec = {"p": {str(k): float(v) for k, v in r.p_n_axes_.items()}, "truth_n": tr["n_axes"],
               "n_written": int(len(r.compliant_axes_)), "determined": bool(r.count_determined_)}
        if tr["direction"] is not None and r.desired_direction_ is not None:
            err = float(np.rad2deg(np.arccos(np.clip(np.dot(r.desired_direction_, tr["direction"]), -1, 1))))
            rec.update(err_deg=err, cone_deg=r.direction_cone_deg_)
        rec["direction_right"] = (tr["direction"] is None) == (r.desired_direction_ is None)
        parts[part] = rec
    info["parts"] = parts
    return info


def _run(args):
    i, seed0, learner = args
    return run_case(i, seed0, **learner)


def tables(results):
    """Markdown: the reliability table of the most probable count, and the cone's coverage."""
    rows = []
    for res in results:
        for part, r in res["parts"].items():
            p = {int(k): v for k, v in r["p"].items()}
            best = min(p, key=lambda d: (-p[d], d))
            rows.append((res, part, best, p[best], best == r["truth_n"], r))
    out = ["| probability of the most probable count | parts | right | right % (95 % Wilson) | mean probability |",
           "|---|---|---|---|---|"]
    for lo, hi in ((0.0, 0.7), (0.7, 0.9), (0.9, 0.97), (0.97, 0.99), (0.99, 1.01)):
        sel = [x for x in rows if lo <= x[3] < hi]
        k = sum(x[4] for x in sel)
        label = f"{lo:.2f} - {min(hi, 1.0):.2f}"
        if not sel:
            out.append(f"| {label} | 0 | - | - | - |")
            continue
        lo_w, hi_w = wilson(k, len(sel))
        out.append(f"| {label} | {len(sel)} | {k} | {100 * k / len(sel):.1f} ({100 * lo_w:.1f}-{100 * hi_w:.1f}) | "
                   f"{np.mean([x[3] for x in sel]):.3f} |")
    sel = [x for x in rows if x[3] >= 0.9]
    k = sum(x[4] for x in sel)
    lo_w, hi_w = wilson(k, len(sel))
    out.append(f"| **>= 0.90** | **{len(sel)}** | **{k}** | **{100 * k / max(len(sel), 1):.1f} "
               f"({100 * lo_w:.1f}-{100 * hi_w:.1f})** | |")
    und = [x for x in rows if x[3] < 0.9]
    wrote_right = sum(x[5]["n_written"] == x[5]["truth_n"] for x in und)
    out.append("")
    out.append(f"Undetermined (most probable count below 0.9): {len(und)} of {len(rows)} parts; the count "
               f"written (--when-unsure stiff) was right in {wrote_right} of them, and never more compliant axes "
               f"than the truth in {sum(x[5]['n_written'] <= x[5]['truth_n'] for x in und)}.")
    out.append("")
    out.append("| cases | parts with a direction | cone holds the truth | % (95 % Wilson) | median cone deg | "
               "median error deg |")
    out.append("|---|---|---|---|---|---|")
    groups = [("all", lambda r: True)] + [(s, (lambda s: lambda r: r["source"] == s)(s)) for s in SOURCES] + \
             [(f"{int(rt)} Hz", (lambda rt: lambda r: r["rate"] == rt)(rt)) for rt in RATES]
    for name, f in groups:
        cones = [(x[5]["err_deg"], x[5]["cone_deg"]) for x in rows if f(x[0]) and "cone_deg" in x[5]
                 and x[5]["cone_deg"] is not None]
        if not cones:
            continue
        k = sum(e <= c for e, c in cones)
        lo_w, hi_w = wilson(k, len(cones))
        out.append(f"| {name} | {len(cones)} | {k} | {100 * k / len(cones):.1f} ({100 * lo_w:.1f}-{100 * hi_w:.1f}) | "
                   f"{np.median([c for _, c in cones]):.2f} | {np.median([e for e, _ in cones]):.2f} |")
    return "\n".join(out)


def invariance(seeds=range(4), pybullet=True):
    """Markdown: the valley's confidence against the sample rate and the teacher's force, on the quasi-static
    source and the PyBullet teacher (2 demonstrations per seed, one down each plate)."""
    rows = ["| source | rate Hz | force x | seeds | 1 axis written | mean p(1 axis) | determined | median cone deg |",
            "|---|---|---|---|---|---|---|---|"]
    grid = [(r, 1.0) for r in RATES] + [(500.0, 0.5), (500.0, 2.0)]
    sources = ["quasi-static"] + (["PyBullet"] if pybullet else [])
    for src in sources:
        for rate, fx in grid:
            res = []
            for seed in seeds:
                if src == "PyBullet":
                    from lmc_sim_bridge.teacher import run_demo_inprocess

                    demos = [run_demo_inprocess("valley", i, seed=seed, sample_rate=rate, force=10.0 * fx)
                             for i in range(2)]
                else:
                    demos = []
                    for j in range(2):
                        d = quasistatic_demos.quasistatic_valley_demo("left" if j == 0 else "right",
                                                                      seed=10 * seed + j, rate_hz=rate,
                                                                      force_n=10.0 * fx)
                        n = int(np.searchsorted(d.phase, 2))
                        demos.append(Demo(t=d.t[:n], position_world=d.position_world[:n],
                                          quat_xyzw=d.quat_xyzw[:n], force_world=d.force_world[:n],
                                          torque_world=d.torque_world[:n], name=d.name))
                res.append(LMCLearner().fit(demos).translation_)
            rows.append(f"| {src} | {int(rate)} | {fx:g} | {len(res)} | {sum(len(r.compliant_axes_) == 1 for r in res)} | "
                        f"{np.mean([r.p_n_axes_[1] for r in res]):.3f} | {sum(r.count_determined_ for r in res)} | "
                        f"{np.median([r.direction_cone_deg_ for r in res]):.2f} |")
            print(rows[-1], file=sys.stderr)
    return "\n".join(rows)


def issue_case(seeds=range(12)):
    """Markdown: two ``synthetic.valley`` demonstrations kept at 100 Hz; when the count is undetermined, one more
    demonstration generated from the physics (``synthetic.simulate_sliding``) at the suggested start."""
    a = np.deg2rad(45.0)
    planes = [(np.array([np.sin(a), 0.0, np.cos(a)]), 0.0), (np.array([-np.sin(a), 0.0, np.cos(a)]), 0.0)]
    rows = ["| seed | axes written | p(1 axis) | determined | suggested start m | after it: axes | p(1 axis) |",
            "|---|---|---|---|---|---|---|"]
    for seed in seeds:
        demos = [resample(d, 100.0) for d in synthetic.valley(seed=seed)]
        r = LMCLearner().fit(demos).translation_
        row = f"| {seed} | {len(r.compliant_axes_)} | {r.p_n_axes_[1]:.3f} | {r.count_determined_} |"
        if r.suggest_:
            st = np.array(r.suggest_["start_position"])
            extra = synthetic.simulate_sliding(planes, st, (0.0, 0.0, -1.0), np.random.default_rng(100 + seed),
                                               teacher_noise_deg=3.0, name="suggested")
            r2 = LMCLearner().fit(demos + [resample(extra, 100.0)]).translation_
            row += f" {np.round(st, 3).tolist()} | {len(r2.compliant_axes_)} | {r2.p_n_axes_[1]:.3f} |"
        else:
            row += " - | - | - |"
        rows.append(row)
    return "\n".join(rows)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", type=int, default=240)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", default=None, help="JSON file of every case")
    ap.add_argument("--cone-scale", type=float, default=None, help="LMCLearner cone_scale (default its own)")
    ap.add_argument("--fit-scale", action="store_true",
                    help="measure the cone factor instead: learn with cone_scale 1 and print the 95 %% quantile "
                         "of error / cone (run it on a seed set apart from the reported one, e.g. --seed 1)")
    ap.add_argument("--invariance", action="store_true",
                    help="instead: the valley against rate (100-1000 Hz) and teacher force (0.5-2x), quasi-static "
                         "and PyBullet sources, seeds 0-3")
    ap.add_argument("--issue-case", action="store_true",
                    help="instead: the 100 Hz two-demonstration valley, and the suggested extra demonstration")
    a = ap.parse_args(argv)
    if a.issue_case:
        print(issue_case())
        return
    if a.invariance:
        print(invariance())
        return
    learner = {"cone_scale": 1.0} if a.fit_scale else ({} if a.cone_scale is None else {"cone_scale": a.cone_scale})
    t0 = time.perf_counter()
    if a.workers > 1:
        with ProcessPoolExecutor(a.workers) as ex:
            results = list(ex.map(_run, [(i, a.seed, learner) for i in range(a.cases)], chunksize=4))
    else:
        results = []
        for i in range(a.cases):
            results.append(run_case(i, a.seed, **learner))
            if (i + 1) % 20 == 0:
                print(f"{i + 1}/{a.cases} cases, {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    print(f"{len(results)} cases in {time.perf_counter() - t0:.0f} s "
          f"(fit median {np.median([r['fit_s'] for r in results]):.2f} s)")
    if a.fit_scale:
        ratio = [x["err_deg"] / x["cone_deg"] for r in results for x in r["parts"].values()
                 if x.get("cone_deg") and np.isfinite(x["cone_deg"])]
        print(f"error / standard error over {len(ratio)} directions: median {np.median(ratio):.3f}, "
              f"95 % quantile {np.quantile(ratio, 0.95):.3f} (the cone factor)")
    else:
        print(tables(results))
    if a.out:
        Path(a.out).write_text(json.dumps({"cases": results, "argv": sys.argv[1:]}, indent=1))
        print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
