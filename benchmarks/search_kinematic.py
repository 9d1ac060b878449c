"""Kinematic comparison of the search methods (TSHIX, ergodic, spiral, random walk) and the TSHIX sample-count
sweep (the analogue of the thesis' Table 5.2), on synthetic blindfolded demonstrations.

The model is kinematic (``lmc.bench.search_kinematic.kinematic_trial``): a hole is found when the path
passes within the capture radius. Every method gets the same holes, the same start, the same speed and the
same time budget. Not a test: it writes a JSON report, a markdown table and PNGs.

    python benchmarks/search_kinematic.py --trials 30 --json docs/search_kinematic.json \
        --markdown docs/search_kinematic.md --plot docs/figures
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

if __package__ in (None, "") and str(Path(__file__).resolve().parents[1]) not in sys.path:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing

from lmc_learning.search import SearchLearner  # noqa: E402
from lmc_learning.search.plots import plot_search_paths  # noqa: E402
from lmc_learning.search.synthetic import NOMINAL_HOLE_XY, draw_holes, make_search_demos  # noqa: E402
from lmc.bench.search_kinematic import compare_methods_kinematic  # noqa: E402


def method_table(samples, budget, speed, capture_radius):
    return {
        "tshix": ("tshix", {"n_samples": samples, "duration": budget, "speed": speed}),
        "tshix-1tour": ("tshix", {"n_samples": samples}),
        "ergodic": ("ergodic", {"duration": budget, "speed": speed}),
        "ergodic-s1": ("ergodic", {"duration": budget, "speed": speed, "sobolev_s": 1.0}),
        "spiral": ("spiral", {"pitch": 2 * capture_radius}),
        "random": ("random", {"duration": budget, "speed": speed}),
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=30)
    ap.add_argument("--samples", type=int, default=300, help="TSHIX sample count N")
    ap.add_argument("--sweep-samples", default="100,200,300,400,500", help="comma list, '' to skip")
    ap.add_argument("--demos", type=int, default=12)
    ap.add_argument("--capture-radius", type=float, default=0.5e-3, help="m")
    ap.add_argument("--budget", type=float, default=30.0, help="time budget of every method, s")
    ap.add_argument("--speed", type=float, default=0.01, help="m/s")
    ap.add_argument("--seed", type=int, default=2024)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--markdown", type=Path)
    ap.add_argument("--plot", type=Path, help="directory for PNGs")
    args = ap.parse_args(argv)

    t0 = time.time()
    demos = make_search_demos(args.demos, np.random.default_rng(args.seed))
    learner = SearchLearner().fit(demos)
    holes = draw_holes(args.trials, np.random.default_rng(args.seed + 1))
    start = np.array(NOMINAL_HOLE_XY)
    common = dict(capture_radius=args.capture_radius, speed=args.speed, time_budget=args.budget)
    methods = method_table(args.samples, args.budget, args.speed, args.capture_radius)
    rep = compare_methods_kinematic(learner, holes, start, methods, rng=np.random.default_rng(args.seed + 2),
                                    keep_paths=bool(args.plot), **common)

    sweep = {}
    for n in [int(v) for v in args.sweep_samples.split(",") if v.strip()]:
        sm = {f"tshix-1tour@{n}": ("tshix", {"n_samples": n}),
              f"tshix@{n}": ("tshix", {"n_samples": n, "duration": args.budget, "speed": args.speed})}
        r = compare_methods_kinematic(learner, holes, start, sm, rng=np.random.default_rng(args.seed + 3 + n),
                                      **common)
        sweep[n] = {"single_tour": r[f"tshix-1tour@{n}"], "until_budget": r[f"tshix@{n}"]}

    lines = [f"Kinematic search benchmark: {args.trials} holes drawn around the nominal one, "
             f"{args.demos} synthetic demos, capture radius {args.capture_radius * 1e3:g} mm, "
             f"{args.speed * 1e3:g} mm/s, time budget {args.budget:g} s for every method, seed {args.seed}.",
             f"Learned distribution: K = {learner.n_components_}, std "
             f"{np.round(np.sqrt(np.diag(learner.cov_)) * 1e3, 2).tolist()} mm, "
             f"mean {np.round(learner.mean_ * 1e3, 2).tolist()} mm (search frame).", "",
             "| method | success | mean time to insert (s) | mean path length used (m) |",
             "|---|---|---|---|"]
    for label, r in rep.items():
        mt = "-" if r["mean_time"] is None else f"{r['mean_time']:.1f}"
        pl = np.mean([x["path_length"] for x in r["results"]])
        ok = sum(x["success"] for x in r["results"])
        lines.append(f"| {label} | {ok}/{r['trials']} ({100 * r['success_rate']:.0f} %) | {mt} | {pl:.3f} |")
    if sweep:
        lines += ["", "| TSHIX samples N | one tour (thesis) | tours until the budget |", "|---|---|---|"]
        for n, r in sweep.items():
            lines.append(f"| {n} | {100 * r['single_tour']['success_rate']:.0f} % | "
                         f"{100 * r['until_budget']['success_rate']:.0f} % |")
    lines.append("")
    lines.append(f"({time.time() - t0:.0f} s)")
    table = "\n".join(lines)
    print(table)

    if args.plot:
        idx = int(np.argmax([not x["success"] for x in rep["tshix"]["results"]]))  # a failure if any, else 0
        for k in sorted({0, idx}):
            paths = {m: rep[m]["paths"][k] for m in ("tshix", "ergodic", "spiral", "random")}
            out = plot_search_paths(paths, learner.distribution_, start, holes[k],
                                    args.plot / f"search_kinematic_trial{k:02d}.png",
                                    capture_radius=args.capture_radius, time_budget=args.budget, speed=args.speed,
                                    title=f"trial {k}: hole {np.round((holes[k] - start) * 1e3, 2).tolist()} mm "
                                          f"from the start; path after {args.budget:g} s faint")
            print("wrote", out)
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(table + "\n")
    if args.json:
        out = {"world": "kinematic", "settings": {k: (str(v) if isinstance(v, Path) else v)
                                                   for k, v in vars(args).items()},
               "methods": {label: {k: v for k, v in r.items() if k != "paths"} for label, r in rep.items()},
               "sweep_samples": {str(n): {k: {"success_rate": v["success_rate"], "trials": v["trials"]}
                                          for k, v in r.items()} for n, r in sweep.items()}}
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
