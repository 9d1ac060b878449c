"""Anytime search curves over the hole-position priors: success within each time budget, TSHIX against
ergodic coverage (or any methods), one ``lmc bench search`` run per prior, and one figure.

    python benchmarks/search_scenarios.py --trials 60 --methods tshix,ergodic --workers 2 \\
        --out docs/search_prior_{prior}.json --plot docs/search_scenarios.png
    python benchmarks/search_scenarios.py --from docs/search_prior_{prior}.json --plot docs/search_scenarios.png

``--from`` redraws the figure (and the table) from earlier runs. A budget's success counts the trials that
inserted within it (``by_budget`` of each method, Wilson 95 % intervals); "separated" marks budgets where the
two methods' intervals do not overlap.
"""
import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from lmc.bench.search import bench_search, write_json  # noqa: E402
from lmc.bench.stats import intervals_overlap  # noqa: E402
from lmc_sim_bridge.worlds import SEARCH_PRIORS  # noqa: E402

BUDGETS = (5.0, 10.0, 15.0, 20.0, 30.0)


def table(results):
    """Markdown: per prior and budget, each method's successes with the interval; 'separated' where the first
    two methods' intervals do not overlap."""
    methods = list(next(iter(results.values()))["methods"])
    budgets = list(next(iter(results.values()))["methods"][methods[0]]["by_budget"])
    lines = ["| prior | budget (s) | " + " | ".join(methods) + " | |", "|---" * (len(methods) + 3) + "|"]
    for prior, res in results.items():
        for b in budgets:
            cells = [res["methods"][m]["by_budget"][b] for m in methods]
            sep = "" if len(cells) < 2 or intervals_overlap(cells[0]["ci95"], cells[1]["ci95"]) else "separated"
            n = res["methods"][methods[0]]["trials"]
            lines.append(f"| {prior} | {b} | " + " | ".join(
                f"{c['successes']}/{n} [{100 * c['ci95'][0]:.0f}, {100 * c['ci95'][1]:.0f}]" for c in cells)
                + f" | {sep} |")
    return "\n".join(lines)


def plot(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(results), figsize=(4.2 * len(results), 3.8), squeeze=False, sharey=True)
    for ax, (prior, res) in zip(axes[0], results.items()):
        for j, (m, r) in enumerate(res["methods"].items()):
            if not r.get("by_budget"):
                continue
            bs = [float(b) for b in r["by_budget"]]
            y = [100 * c["success_rate"] for c in r["by_budget"].values()]
            lo = [y_ - 100 * c["ci95"][0] for y_, c in zip(y, r["by_budget"].values())]
            hi = [100 * c["ci95"][1] - y_ for y_, c in zip(y, r["by_budget"].values())]
            xs = [b + (j - 0.5) * 0.4 for b in bs]  # side by side, so the bars stay apart
            ax.errorbar(xs, y, yerr=[lo, hi], marker="o", ms=4, capsize=3, label=m)
        learned = res.get("distribution", {}).get("weights", [])
        ax.set_title(f"prior {prior} ({len(learned)} learned component(s))", fontsize=10)
        ax.set_xlabel("time budget [s]")
        ax.set_ylim(-5, 105)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("inserted within the budget [%]")
    axes[0][0].legend(fontsize=8, loc="upper left")
    n = next(iter(next(iter(results.values()))["methods"].values()))["trials"]
    fig.suptitle(f"anytime search, peg_hole_search in the physics ({n} holes per prior, Wilson 95 % bars)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--priors", default=",".join(SEARCH_PRIORS))
    ap.add_argument("--trials", type=int, default=60)
    ap.add_argument("--methods", default="tshix,ergodic")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="JSON per prior, with {prior} in the name")
    ap.add_argument("--from", dest="src", default=None, help="read JSON per prior ({prior} in the name)")
    ap.add_argument("--plot", default=None)
    a = ap.parse_args(argv)
    results = {}
    for prior in [p for p in a.priors.split(",") if p]:
        if a.src:
            results[prior] = json.loads(Path(a.src.format(prior=prior)).read_text())
            continue
        results[prior] = bench_search("peg_hole_search", trials=a.trials, methods=a.methods.split(","),
                                      seed=a.seed, workers=a.workers, prior=prior, budgets=BUDGETS)
        if a.out:
            write_json(results[prior], a.out.format(prior=prior))
    print(table(results))
    if a.plot:
        print(f"wrote {plot(results, a.plot)}", file=sys.stderr)


if __name__ == "__main__":
    main()
