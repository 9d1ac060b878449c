"""The edge of the convergence region: how far from the demonstrations a learned policy still works.

``lmc bench convergence --grid wide`` runs every method on rings of starts ever farther from the
demonstrated ones (and, separately, on ever larger perturbations of the task object), until the methods
fail, and reports per method and ring the success rate with its Wilson 95 % interval and the *edge*: the
largest ring up to which every ring succeeds at least ``threshold`` of the time.

Rings, per world (distances from the world's start centre, world frame):

* valley, valley_slide -- the start moved across the valley by 15 ... 90 mm (alternately on either plate,
  40, 55 or 70 mm above it, which leaves room for the 15 mm object shift; the plates end 85 mm from the
  bottom line); the demonstrations start near the
  centre (see :func:`lmc.bench.convergence.start_grid`, whose grid ends at 45 mm);
* funnel -- the start moved 10 ... 60 mm from above the hole, azimuths spread evenly;
* peg_hole -- the start tilted 0 ... 30 deg about horizontal axes (the default grid ends at 15 deg);
* coupler -- the start turned 0 ... 30 deg about the coupler's axis (the default grid ends at 10 deg).

The object sweep keeps :func:`~lmc.bench.convergence.start_grid`'s starts and scales the object perturbation
of :func:`~lmc.bench.convergence.object_offsets` by 1 ... 4.
"""
from __future__ import annotations

import math
import os
import sys
import time

import numpy as np

from lmc.bench.stats import rate_with_ci, wilson_interval
from lmc_msgs_py.policy import policy_undetermined
from lmc_msgs_py.rotations import quat_from_axis_angle, quat_multiply

START_RINGS = {
    "valley": ("across offset", "mm", (15, 30, 45, 60, 75, 90)),
    "valley_slide": ("across offset", "mm", (15, 30, 45, 60, 75, 90)),
    "funnel": ("distance from above the hole", "mm", (10, 20, 30, 40, 50, 60)),
    "peg_hole": ("start tilt", "deg", (0, 5, 10, 15, 20, 25, 30)),
    "coupler": ("start yaw off the slot", "deg", (0, 5, 10, 15, 20, 25, 30)),
}
"""Per world: (what a ring measures, its unit, the ring values)."""

OBJECT_SCALES = (1.0, 2.0, 3.0, 4.0)
"""Multiples of the default object perturbation in the object sweep."""


def ring_starts(world, value, count):
    """``count`` start poses on one ring of :data:`START_RINGS` (deterministic).

    Parameters
    ----------
    world : str
    value : float
        The ring (mm or deg, see :data:`START_RINGS`).
    count : int

    Returns
    -------
    list of (position (3,), quat_xyzw (4,))
        World frame, m.
    """
    from lmc_sim_bridge.worlds import get_world

    spec = get_world(world)
    g = spec.geometry
    c = np.asarray(spec.start.center, float)
    q0 = np.asarray(spec.start.quat_xyzw, float)
    out = []
    for i in range(count):
        if g["kind"] in ("valley", "valley_slide"):
            across = np.asarray(g["across_dir"], float)
            sign = 1.0 if i % 2 == 0 else -1.0
            a = 1e-3 * value
            # the same clearance above the plate as the default grid's outer starts (25-55 mm): a start
            # inside the plate would test the controller's force limit, not the region
            n = np.asarray(g["plate_normals"][0], float)
            surface = float(np.asarray(g["bottom_point"], float)[2] + a * abs(n @ across) / n[2])
            p = c + sign * a * across
            p[2] = surface + (0.04, 0.055, 0.07)[(i // 2) % 3]
            out.append((p, q0))
        elif g["kind"] == "funnel":
            ang = 2 * math.pi * (i + 0.5) / count
            above = np.asarray(g["hole_center"], float) * [1, 1, 0] + [0.0, 0.0, c[2]]
            out.append((above + 1e-3 * value * np.array([math.cos(ang), math.sin(ang), 0.0]), q0))
        elif g["kind"] == "peg_hole":
            ang = 2 * math.pi * i / count
            axis = (math.cos(ang), math.sin(ang), 0.0)
            q = quat_multiply(np.asarray(quat_from_axis_angle(axis, math.radians(value))), q0)
            out.append((c.copy(), q))
        elif g["kind"] == "coupler":
            sign = 1.0 if i % 2 == 0 else -1.0
            q = quat_multiply(np.asarray(quat_from_axis_angle((0.0, 0.0, 1.0), sign * math.radians(value))), q0)
            ang = 2 * math.pi * i / count
            out.append((c + 0.002 * np.array([math.cos(ang), math.sin(ang), 0.0]), q))
        else:
            raise ValueError(f"no wide grid for world {world!r}; worlds: {', '.join(START_RINGS)}")
    return out


def region_edge(rings, threshold=0.9):
    """The edge of the region: the largest ring value up to which every ring succeeds ``>= threshold``.

    Parameters
    ----------
    rings : list of dict
        ``{"value", "successes", "trials"}``, in increasing ``value``.
    threshold : float
        Success fraction, 0..1.

    Returns
    -------
    dict
        ``edge`` (the point estimate's edge, None if the first ring already fails) and ``edge_lower`` (the
        same with each ring's Wilson 95 % lower bound in place of its rate: an edge the data support at
        95 % per ring).
    """
    def edge(ok):
        last = None
        for r in rings:
            if not ok(r):
                break
            last = r["value"]
        return last

    return {"edge": edge(lambda r: r["successes"] >= threshold * r["trials"]),
            "edge_lower": edge(lambda r: wilson_interval(r["successes"], r["trials"])[0] >= threshold)}


def _ring_summary(rs, value):
    k = sum(bool(r["success"]) for r in rs)
    return {"value": value, "successes": k, "trials": len(rs), **rate_with_ci(k, len(rs))}


def bench_region(world, methods, per_ring=6, seed=0, workers=None, max_time=20.0, threshold=0.9, progress=True,
                 rings=None, scales=OBJECT_SCALES, bags=None, robot="iiwa"):
    """Run the wide grid on the arm model ``robot``; returns the JSON-ready dict.

    Parameters
    ----------
    world : str
        A world of :data:`START_RINGS`.
    methods : sequence of str
        ``lmc_control.baselines.ALL_METHODS`` names.
    per_ring : int
        Trials per ring (and per object scale).
    rings : sequence of float, optional
        Override the world's ring values.
    scales : sequence of float
        Object-perturbation multiples of the object sweep (empty: no object sweep).
    bags : list of str, optional
        Learn from these bags instead of fresh demonstrations.

    Returns
    -------
    dict
        ``{"world", "grid": "wide", "ring": {"what", "unit", "values"}, "threshold", "methods": {NAME:
        {"start_rings": [...], "start_edge": {...}, "object_rings": [...], "object_edge": {...},
        "success_rate", "ci95", "trials", "results": [...]}}}``; each result has its ``sweep`` ("start" or
        "object") and ``ring``.
    """
    from lmc_sim_bridge.robots import ROBOT_NAMES

    if robot not in ROBOT_NAMES:
        raise ValueError(f"--robot: expected one of {', '.join(ROBOT_NAMES)}, got {robot!r}")
    from lmc.bench import convergence as cv
    from lmc.bench.trials import run_jobs

    if world not in START_RINGS:
        raise ValueError(f"no wide grid for world {world!r}; worlds: {', '.join(START_RINGS)}")
    if per_ring < 1:
        raise ValueError(f"--starts per ring: expected at least 1, got {per_ring}")
    say = (lambda m: print(m, file=sys.stderr, flush=True)) if progress else (lambda m: None)
    t_start = time.perf_counter()
    what, unit, values = START_RINGS[world]
    values = tuple(values if rings is None else rings)
    policy, demos = cv.learn_for_bench(world, seed, bags, say=say)
    jobs, tags = [], []
    base_offsets = cv.object_offsets(world, per_ring, seed + 1)
    for v in values:
        for (p, q), off in zip(ring_starts(world, v, per_ring), base_offsets):
            for m in methods:
                jobs.append((world, policy, np.asarray(p).tolist(), list(q), m, demos, off, max_time,
                             {"model": robot}, None))
                tags.append(("start", v))
    grid = cv.start_grid(world, per_ring)
    for s in scales:
        for (p, q), off in zip(grid, cv.object_offsets(world, len(grid), seed + 2, s)):
            for m in methods:
                jobs.append((world, policy, np.asarray(p).tolist(), list(q), m, demos, off, max_time,
                             {"model": robot}, None))
                tags.append(("object", s))
    # run_jobs returns each method's results in job order: the tags follow the same order per method
    results = run_jobs(cv._one, jobs, workers or os.cpu_count() or 1, say, "bench region")
    out = {"world": world, "grid": "wide", "robot": robot, "seed": seed, "threshold": threshold,
           "undetermined": policy_undetermined(policy),
           "ring": {"what": what, "unit": unit, "values": list(values)}, "object_scales": list(scales),
           "methods": {}}
    per_method = {m: [] for m in methods}
    for (sweep, v), job in zip(tags, jobs):
        per_method[job[4]].append((sweep, v))
    for m in methods:
        rs = results[m]
        for r, (sweep, v) in zip(rs, per_method[m]):
            r["sweep"], r["ring"] = sweep, v
        start = [_ring_summary([r for r in rs if r["sweep"] == "start" and r["ring"] == v], v) for v in values]
        obj = [_ring_summary([r for r in rs if r["sweep"] == "object" and r["ring"] == s], s) for s in scales]
        k = sum(bool(r["success"]) for r in rs)
        out["methods"][m] = {"start_rings": start, "start_edge": region_edge(start, threshold),
                             "object_rings": obj, "object_edge": region_edge(obj, threshold),
                             "trials": len(rs), **rate_with_ci(k, len(rs)), "results": rs}
    out["wall_time_s"] = round(time.perf_counter() - t_start, 1)
    return out


def format_region(result):
    """Plain-text table: per method, each ring's successes and Wilson interval, then the edges."""
    ring = result["ring"]
    lines = [f"world {result['world']}, wide grid: {ring['what']} ({ring['unit']}); edge = the largest ring "
             f"up to which every ring has >= {100 * result['threshold']:.0f} % (lower: by the Wilson 95 % "
             f"lower bound); {result.get('wall_time_s', 0):.0f} s wall"]
    head = " ".join(f"{v:>13g}" for v in ring["values"])
    lines.append(f"{'method':<18} {head}   edge (lower)")
    for m, r in result["methods"].items():
        cells = " ".join(f"{x['successes']:>2}/{x['trials']:<2} [{100 * x['ci95'][0]:>2.0f},{100 * x['ci95'][1]:>3.0f}]"
                         for x in r["start_rings"])
        e = r["start_edge"]
        lines.append(f"{m:<18} {cells}   {e['edge']} ({e['edge_lower']})")
    if result["object_scales"]:
        head = " ".join(f"{'x' + format(s, 'g'):>13}" for s in result["object_scales"])
        lines.append("object perturbation (multiples of the default), starts of the default grid:")
        lines.append(f"{'method':<18} {head}   edge (lower)")
        for m, r in result["methods"].items():
            cells = " ".join(f"{x['successes']:>2}/{x['trials']:<2} [{100 * x['ci95'][0]:>2.0f},"
                             f"{100 * x['ci95'][1]:>3.0f}]" for x in r["object_rings"])
            e = r["object_edge"]
            lines.append(f"{m:<18} {cells}   {e['edge']} ({e['edge_lower']})")
    return "\n".join(lines)


def plot_region(result, path):
    """PNG: success rate per ring with Wilson 95 % bars, one line per method (start sweep; object sweep
    beside it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sweeps = [("start_rings", f"{result['ring']['what']} [{result['ring']['unit']}]")]
    if result["object_scales"]:
        sweeps.append(("object_rings", "object perturbation [x default]"))
    fig, axes = plt.subplots(1, len(sweeps), figsize=(6.5 * len(sweeps), 4.2), squeeze=False)
    n = len(result["methods"])
    for ax, (key, xlabel) in zip(axes[0], sweeps):
        for j, (m, r) in enumerate(result["methods"].items()):
            rows = r[key]
            x = np.array([row["value"] for row in rows], float)
            width = (x[1] - x[0]) if len(x) > 1 else 1.0
            xs = x + (j - (n - 1) / 2) * 0.08 * width  # side by side, so the bars do not hide each other
            y = np.array([row["success_rate"] for row in rows], float)
            lo = y - np.array([row["ci95"][0] for row in rows])
            hi = np.array([row["ci95"][1] for row in rows]) - y
            ax.errorbar(xs, 100 * y, yerr=100 * np.vstack([lo, hi]), marker="o", ms=4, capsize=3, label=m)
        ax.axhline(100 * result["threshold"], color="0.5", lw=0.8, ls="--")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("success [%]")
        ax.set_ylim(-5, 105)
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8, loc="lower left")
    fig.suptitle(f"edge of the convergence region, {result['world']} "
                 f"({result['methods'][next(iter(result['methods']))]['start_rings'][0]['trials']} trials per "
                 f"ring, Wilson 95 % bars; dashed: {100 * result['threshold']:.0f} %)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
