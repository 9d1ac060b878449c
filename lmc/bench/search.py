"""``lmc bench search``: learned search (TSHIX) against ergodic coverage, an Archimedean spiral and a random
walk, in the physics.

Every method runs through the executor's core (:class:`~lmc_control.executor_core.ExecutorCore`, lockstep,
as :mod:`lmc.bench.trials`) with the same :class:`~lmc_control.search_controller.SearchController`:
the same impedance law, press, feed-forward of eq. 5.3, speed (10 mm/s), limits and time budget; only the
planned path differs. The hole's true position is drawn per trial (seeded, the same for every method) from
the world's offset distribution around the nominal one; every search starts above the nominal hole.
The kinematic counterpart (no physics) is :mod:`lmc.bench.search_kinematic`.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from lmc.bench.options import parse_list
from lmc.bench.stats import rate_with_ci
from lmc_learning.search import DEFAULT_SPEED, METHODS, SearchLearner, check_in_workspace
from lmc_msgs_py.json_output import STDOUT, add_json_option, emit_json, human_stream
from lmc_msgs_py.policy import new_policy, validate_policy
from lmc_msgs_py.rotations import tool_yaw

# The simulator (lmc_sim_bridge), the executor (lmc_control, lmc.bench.trials) and the bag reader are
# imported inside the functions that use them: ``lmc`` imports this module to build its parser for every
# subcommand, and together they take about 2 s (pybullet, the executor core).

SEARCH_WORLDS = ("peg_hole_search", "plug_socket")
#: search-state dimension per world: (x, y) or (x, y, yaw)
WORLD_DIM = {"peg_hole_search": 2, "plug_socket": 3}
#: methods that only exist in 2-D (reported "n/a" in a 3-D world)
METHODS_2D_ONLY = ("spiral",)
#: the learner's drop depth per world: plug_socket's plug sinks key_low (3 mm) when the bore is found and the
#: key stands on the top face; the rotation search after that is still search (4 mm)
LEARN_DROP_DEPTH = {"peg_hole_search": 2e-3, "plug_socket": 4e-3}
START_HEIGHT = 0.003  # m above the plate's top face


# --------------------------------------------------------------------------------------------- learning
def search_demos(world, count, seed, bags=None, workers=1, prior="default"):
    """The search demonstrations: the given bags, or ``count`` in-process blindfolded teacher runs with the
    hole offsets drawn from ``prior`` (:data:`lmc_sim_bridge.worlds.SEARCH_PRIORS`)."""
    if bags:
        from lmc_msgs_py.bags import expand_bag_paths, read_demos

        return read_demos(expand_bag_paths(bags))
    jobs = [(world, i, seed, prior) for i in range(count)]
    if workers > 1 and count > 1:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            return list(pool.map(_demo_job, jobs))
    return [_demo_job(j) for j in jobs]


def _demo_job(args):
    from lmc_sim_bridge.search_teacher import run_search_demo

    world, i, seed, prior = args
    return run_search_demo(world, i, seed, world_overrides={"prior": prior})


def learn_search(demos, dim=2, drop_depth=2e-3):
    """SearchLearner fitted on ``demos``; ValueError with a clear message for fewer than 2 search demos or a
    degenerate distribution."""
    return SearchLearner(dim=dim, drop_depth=drop_depth).fit(demos)


TSHIX_SAMPLES = 200  # N per tour: one density-ordered tour over the learned distribution is ~0.34 m (~34 s at
#                     10 mm/s), about the 30 s budget; what the budget cuts is the sparse outer block
TSHIX_SHELLS = 4  # density-ordered tour: 4 equal-mass blocks of N/4 samples, the densest toured first


def search_policy(learner, method="tshix", n_samples=TSHIX_SAMPLES, seed=0, budget=30.0, one_tour=False,
                  n_shells=TSHIX_SHELLS, staged=False, **execution):
    """A one-phase lmc-policy/1 dict with a ``kind: search`` phase planning ``method``.

    TSHIX plans ``n_samples`` per tour in ``n_shells`` density-ordered blocks
    (:func:`lmc_learning.search.plan_tshix`), tours repeated until the budget unless ``one_tour``. ``staged``
    (3-D): translation first over the x-y marginal, the yaw sweep once the bore is found
    (:mod:`lmc_control.search_controller`)."""
    plan = {"method": method, "n_samples": int(n_samples), "seed": int(seed)}
    if staged and learner.dim == 3:
        plan["staged"] = True
    if method == "spiral":
        plan["pitch"] = execution.pop("pitch", 2e-3)
    else:
        execution.pop("pitch", None)
    if method == "tshix":
        plan["n_shells"] = int(n_shells)
        if one_tour:
            plan["duration"] = None
    phase = {"name": "search", "kind": "search", "search": learner.to_dict(), "plan": plan,
             "execution": {"timeout": float(budget), **execution}}
    return validate_policy(new_policy([phase]))


# ----------------------------------------------------------------------------------------------- trials
def workspace_of(spec):
    """(lo, hi) x-y box (world, m) where a hole fits in the plate of a search world."""
    g = spec.geometry
    c = np.asarray(g["nominal_hole"], float)[:2]
    half = g["plate_half"] - g["hole_radius"] - 0.02
    return c - half, c + half


def draw_holes(world, n, seed, prior="default"):
    """``n`` hole offsets (dx, dy) from the nominal position (m), or (dx, dy, dyaw) (m, m, rad) in a 3-D
    world, seeded (the same for every method), drawn from ``prior``."""
    from lmc_sim_bridge.worlds import draw_plug_offset, draw_search_offset

    rng = np.random.default_rng(seed)
    draw = draw_plug_offset if WORLD_DIM.get(world, 2) == 3 else draw_search_offset
    return [draw(rng, prior=prior) for _ in range(n)]


def run_search_trial(world, policy, hole_offset, *, max_time=None, steps_per_command=2, max_force=80.0,
                     path_every=10, settle_time=0.2, prior="default", robot_model="iiwa"):
    """One search from above the nominal hole with the hole moved by ``hole_offset`` (dx, dy, m), or
    (dx, dy, dyaw) (the socket also turned by dyaw, rad, about its axis) in a 3-D world, on the arm model
    ``robot_model`` (:data:`lmc_sim_bridge.robots.ROBOT_NAMES`).

    Returns
    -------
    dict
        ``hole`` (world x, y, m), ``success``, ``time`` (s to the drop, or the time spent), ``path_length``
        (m, the TCP's x-y path), ``reason``, ``state``, ``path`` (x, y every ``path_every`` commands).
    """
    from lmc_control.executor_core import ExecutorCore
    from lmc_control.search_controller import search_controller_factory
    from lmc.bench.trials import run_lockstep
    from lmc_sim_bridge.physics import RobotSpec, World
    from lmc_sim_bridge.worlds import get_world

    base = get_world(world)
    nominal = np.asarray(base.geometry["nominal_hole"], float)
    hole = nominal[:2] + np.asarray(hole_offset, float)[:2]
    check_in_workspace(hole, workspace_of(base), "hole")
    dyaw = float(hole_offset[2]) if len(hole_offset) > 2 else 0.0
    spec = get_world(world, prior=prior, object_offset=(float(hole_offset[0]), float(hole_offset[1]), dyaw))
    budget = float(policy["phases"][0].get("execution", {}).get("timeout", 30.0))
    max_time = budget + 5.0 if max_time is None else float(max_time)
    start = np.array([nominal[0], nominal[1], base.geometry["top_z"] + START_HEIGHT])
    with World(spec, robots=(RobotSpec(model=robot_model),)) as sim:
        robot = sim.robots[0]
        robot.reset(start, np.asarray(spec.start.quat_xyzw, float))
        core = ExecutorCore(policy, lockstep=True, max_force=max_force,
                            controller_factory=search_controller_factory)
        path, length, prev = [], 0.0, None

        def observe(k, s):
            nonlocal length, prev
            xy = s.position_world[:2]
            if prev is not None:
                length += math.hypot(xy[0] - prev[0], xy[1] - prev[1])
            prev = (float(xy[0]), float(xy[1]))
            if k % path_every == 0:
                path.append([round(prev[0], 5), round(prev[1], 5)])
        t0, done_at = run_lockstep(sim, robot, core, max_time=max_time, settle_time=settle_time,
                                   steps_per_command=steps_per_command, observe=observe)
        s = robot.state()
        ctrl = core.runner.current
        reason = ctrl.reason if core.state == "done" else (core.last_fault or "timeout")
        success = core.state == "done" and reason == "goal" and spec.goal_reached(s.position_world)
        found = ctrl.found_time
        return {"hole": [round(float(v), 6) for v in hole], "hole_offset": [float(v) for v in hole_offset],
                "final_yaw": round(float(tool_yaw(s.quat_xyzw)[0]), 4),
                "success": bool(success), "time": round(float(found if success else (done_at or sim.t) - t0), 3),
                "path_length": round(float(length), 5), "reason": reason, "state": core.state,
                "final_position": [round(float(v), 5) for v in s.position_world], "path": path}


def _trial_job(args):
    world, policy, offset, label, prior, robot = args
    return label, run_search_trial(world, policy, offset, prior=prior, robot_model=robot)


def _run_jobs(jobs, workers, say):
    from lmc.bench.trials import run_jobs

    return run_jobs(_trial_job, jobs, workers, say, "bench search")


def budget_curve(results, budgets, key="time"):
    """Anytime success: per budget B, the trials that succeeded with ``result[key] <= B``.

    Parameters
    ----------
    results : list of dict
        Trial results (``success``, ``time`` s, ``path_length`` m).
    budgets : sequence of float
        Budgets, in the unit of ``key``.

    Returns
    -------
    dict
        ``{str(B): {"successes": k, "success_rate": k/n, "ci95": [lo, hi]}}`` (Wilson 95 %).
    """
    out = {}
    for b in budgets:
        k = sum(1 for r in results if r["success"] and r[key] <= b + 1e-9)
        out[_budget_key(b)] = {"successes": k, **rate_with_ci(k, len(results))}
    return out


def _budget_key(b):
    return f"{b:g}"


def _summary(rs, note=None, budgets=(), speed=DEFAULT_SPEED):
    if note is not None:
        return {"success_rate": None, "ci95": None, "trials": 0, "mean_time_success": None, "results": [],
                "note": note}
    ok = [r for r in rs if r["success"]]
    out = {"success_rate": len(ok) / len(rs) if rs else 0.0, "ci95": rate_with_ci(len(ok), len(rs))["ci95"],
           "trials": len(rs),
           "mean_time_success": round(float(np.mean([r["time"] for r in ok])), 3) if ok else None}
    if budgets:
        out["by_budget"] = budget_curve(rs, budgets)
        # the same budgets as path length at the search speed: a method that moves faster gains nothing here
        out["by_path_m"] = budget_curve(rs, [b * speed for b in budgets], key="path_length")
    out["results"] = rs
    return out


def bench_search(world="peg_hole_search", trials=30, samples=TSHIX_SAMPLES, methods=METHODS, seed=0, workers=None,
                 bags=None, n_demos=12, budget=30.0, sweep_samples=(), holes=None, progress=True, staged=False,
                 prior="default", budgets=(), robot="iiwa"):
    """Run the benchmark; returns the JSON-ready dict ``{"world", "scenario", "methods": {NAME: {...}}, ...}``.

    ``holes`` (list of (dx, dy), m) replaces the seeded draw (tests, bad input). ``prior`` names the
    hole-position prior (:data:`lmc_sim_bridge.worlds.SEARCH_PRIORS`) of the demonstrations and the trials.
    ``budgets`` (s): the anytime curve, from the same trials run once with the largest of them (or
    ``budget``) -- per method ``by_budget`` and ``by_path_m``, with Wilson 95 % intervals. ``robot``: the arm
    model the trials run on (the demonstrations are the iiwa's, as a policy taught on one arm). Raises ValueError
    for an unknown world, prior or method, fewer than 2 search demonstrations, a degenerate distribution, a
    budget that is not positive or a hole outside the workspace.
    """
    from lmc_sim_bridge.worlds import check_prior, get_world

    check_prior(prior)
    budgets = sorted({float(b) for b in budgets})
    if any(not math.isfinite(b) or b <= 0 for b in budgets):
        raise ValueError(f"--budgets: expected positive seconds, got {budgets}")
    if budgets:
        budget = budgets[-1]

    if world not in SEARCH_WORLDS:
        raise ValueError(f"unknown search world {world!r}; valid: {', '.join(SEARCH_WORLDS)}")
    from lmc_sim_bridge.robots import ROBOT_NAMES

    if robot not in ROBOT_NAMES:
        raise ValueError(f"--robot: expected one of {', '.join(ROBOT_NAMES)}, got {robot!r}")
    bad = [m for m in methods if m not in METHODS]
    if bad:
        raise ValueError(f"unknown method(s) {bad}; valid: {', '.join(METHODS)}")
    if trials < 1:
        raise ValueError(f"--trials: expected at least 1, got {trials}")
    if samples < 1:
        raise ValueError(f"--samples: expected at least 1, got {samples}")
    say = (lambda m: print(m, file=sys.stderr, flush=True)) if progress else (lambda m: None)
    workers = workers or os.cpu_count() or 1
    t_start = time.perf_counter()
    spec = get_world(world)
    if holes is None:
        holes = draw_holes(world, trials, seed + 1, prior)
    else:
        holes = [tuple(float(v) for v in h) for h in holes]
    nominal = np.asarray(spec.geometry["nominal_hole"], float)[:2]
    for h in holes:  # before any demonstration or trial runs
        check_in_workspace(nominal + np.asarray(h)[:2], workspace_of(spec), "hole")
    dim = WORLD_DIM.get(world, 2)
    demos = search_demos(world, n_demos, seed, bags, workers, prior)
    found = sum(bool(d.meta.get("done", True)) for d in demos)
    learner = learn_search(demos, dim, LEARN_DROP_DEPTH.get(world, 2e-3))
    say(f"[bench search] learned from {learner.n_demos_} search demonstrations ({found} found the hole): "
        f"{learner.n_components_} component(s), std {np.sqrt(np.diag(learner.cov_)).round(5).tolist()} m")
    jobs = []
    skipped = [m for m in methods if dim == 3 and m in METHODS_2D_ONLY]
    for m in methods:
        if m in skipped:
            say(f"[bench search] {m}: n/a in the 3-D world {world} (a 2-D search), skipped")
            continue
        for i, h in enumerate(holes):
            pol = search_policy(learner, m, samples, seed=seed * 1000 + i, budget=budget, staged=staged)
            jobs.append((world, pol, h, m, prior, robot))
    for n in sweep_samples:
        for i, h in enumerate(holes):
            pol = search_policy(learner, "tshix", n, seed=seed * 1000 + i, budget=budget, one_tour=True)
            jobs.append((world, pol, h, f"sweep{int(n)}", prior, robot))
    results = _run_jobs(jobs, workers, say)
    out = {"world": world, "scenario": prior, "robot": robot, "seed": seed, "samples": int(samples), "budget_s": budget, "staged": bool(staged),
           "speed_m_s": DEFAULT_SPEED, "n_demos": int(learner.n_demos_),
           "demos_found": int(found), "distribution": learner.distribution_.to_dict(),
           "start": nominal.tolist(), "methods": {}}
    out["dim"] = int(dim)
    for m in methods:
        out["methods"][m] = (_summary([], note=f"n/a: {m} is a 2-D search, {world} is 3-D (x, y, yaw)")
                             if m in skipped else _summary(results.get(m, []), budgets=budgets))
    if sweep_samples:
        out["sweep"] = {str(int(n)): {k: v for k, v in _summary(results.get(f"sweep{int(n)}", [])).items()
                                      if k != "results"} for n in sweep_samples}
        out["sweep_note"] = "tshix, one tour of N samples (the thesis' Table 5.2), same holes and budget"
    out["wall_time_s"] = round(time.perf_counter() - t_start, 1)
    out["_learner"] = learner  # dropped by write_json; used by plot_paths
    return out


# ----------------------------------------------------------------------------------------------- output
def _pct_ci(r):
    lo, hi = r["ci95"]
    return f"{100 * r['success_rate']:.0f}% [{100 * lo:.0f}, {100 * hi:.0f}]"


def format_table(result):
    n_holes = max(r["trials"] for r in result["methods"].values())
    lines = [f"world {result['world']} (prior {result.get('scenario', 'default')}): {n_holes} holes, "
             f"N = {result['samples']} samples, budget {result['budget_s']:.0f} s at 10 mm/s, "
             f"{result['wall_time_s']:.0f} s wall; success with a Wilson 95 % interval",
             f"{'method':<8} {'success':>22} {'mean time s':>12} {'mean path m':>12}"]
    for m, r in result["methods"].items():
        if r.get("note"):
            lines.append(f"{m:<8} {'n/a':>22} ({r['note']})")
            continue
        ok = [x for x in r["results"] if x["success"]]
        mean_t = np.mean([x["time"] for x in ok]) if ok else float("nan")
        mean_l = np.mean([x["path_length"] for x in ok]) if ok else float("nan")
        cell = f"{len(ok)}/{r['trials']} {_pct_ci(r)}"
        lines.append(f"{m:<8} {cell:>22} {mean_t:>12.2f} {mean_l:>12.3f}")
    curves = {m: r["by_budget"] for m, r in result["methods"].items() if r.get("by_budget")}
    if curves:
        budgets = list(next(iter(curves.values())))
        lines.append("success within a time budget (s):")
        lines.append(f"{'method':<8} " + " ".join(f"{b + ' s':>16}" for b in budgets))
        for m, c in curves.items():
            lines.append(f"{m:<8} " + " ".join(f"{_pct_ci(c[b]):>16}" for b in budgets))
    for n, r in result.get("sweep", {}).items():
        lines.append(f"tshix one tour, N = {n:>4}: {_pct_ci(r)} of {r['trials']}")
    return "\n".join(lines)


def write_json(result, path):
    clean = {k: v for k, v in result.items() if not k.startswith("_")}
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(clean, indent=1))
    return path


def plot_paths(result, out_dir, trials=None):
    """PNGs ``search_<world>_trial<i>.png``: each method's executed TCP path over the learned distribution's
    1/2/3 σ ellipses, the start and the true hole; for trial 0 and the first TSHIX failure (if any)."""
    from lmc_learning.search.plots import plot_search_paths  # matplotlib: only when plotting

    learner = result["_learner"]
    methods = {m: r for m, r in result["methods"].items() if r["results"]}
    first = next(iter(methods.values()))["results"]
    if trials is None:
        trials = [0]
        fails = [i for i, r in enumerate(methods.get("tshix", {}).get("results", [])) if not r["success"]]
        if fails and fails[0] != 0:
            trials.append(fails[0])
    written = []
    for i in trials:
        if i >= len(first):
            continue
        paths = {m: np.asarray(r["results"][i]["path"], float) for m, r in methods.items()}
        hole = first[i]["hole"]
        flags = ", ".join(f"{m} {'ok' if r['results'][i]['success'] else 'fail'}" for m, r in methods.items())
        out = Path(out_dir) / f"search_{result['world']}_trial{i:02d}.png"
        plot_search_paths(paths, learner.distribution_, result["start"], hole, out,
                          capture_radius=None, title=f"{result['world']}, trial {i} (executed paths; {flags})")
        written.append(out)
    return written


# ---------------------------------------------------------------------------------------------- the CLI
def add_parser(bench_subparsers):
    """Add ``search`` to the ``lmc bench`` subparsers."""
    c = bench_subparsers.add_parser(
        "search", help="learned search (tshix) vs ergodic, spiral, random walk in the physics",
        description="Learn the search from blindfolded demonstrations, then search for holes placed per trial "
                    "(seeded, the same for every method) with each method under the same impedance law.")
    c.add_argument("--world", default="peg_hole_search", help="peg_hole_search or plug_socket (3-D)")
    c.add_argument("--staged", action="store_true",
                   help="3-D: translation first (x-y marginal), then a yaw sweep once the bore is found")
    c.add_argument("--trials", type=int, default=30, help="hole positions (default 30)")
    c.add_argument("--samples", type=int, default=TSHIX_SAMPLES,
                   help=f"TSHIX samples N per tour (default {TSHIX_SAMPLES})")
    c.add_argument("--methods", default=",".join(METHODS), help="comma-separated subset")
    c.add_argument("--sweep-samples", default="", help="e.g. 100,200,300,400,500: TSHIX one tour per N")
    c.add_argument("--demos", type=int, default=12, help="search demonstrations to learn from (default 12)")
    c.add_argument("--bags", nargs="*", default=None, help="learn from these bags instead of fresh demos")
    c.add_argument("--budget", type=float, default=30.0, help="search time budget per trial, s (default 30)")
    c.add_argument("--budgets", default="", metavar="B1,B2,...",
                   help="anytime curve, e.g. 5,10,15,20,30: success within each budget (s) from one run at the "
                        "largest; replaces --budget")
    c.add_argument("--prior", default="default",
                   help="hole-position prior of demos and trials: default, anisotropic, bimodal or wide")
    c.add_argument("--robot", default="iiwa", help="arm model the trials run on: iiwa (default) or panda (the "
                                                   "demonstrations stay the iiwa's)")
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--workers", type=int, default=None, help="parallel trials (default: the cores)")
    add_json_option(c, "the results")
    c.add_argument("--plot", default=None, metavar="DIR")
    c.set_defaults(func=_cmd)
    return c


def _cmd(a):
    res = bench_search(a.world, trials=a.trials, samples=a.samples,
                       methods=[m for m in a.methods.split(",") if m], seed=a.seed, workers=a.workers,
                       bags=a.bags, n_demos=a.demos, budget=a.budget,
                       sweep_samples=parse_list(a.sweep_samples, "--sweep-samples", int, above=0, empty=True),
                       staged=a.staged, prior=a.prior, budgets=parse_list(a.budgets, "--budgets", empty=True),
                       robot=a.robot)
    out = human_stream(a.json)
    print(format_table(res), file=out)
    if a.json == STDOUT:
        emit_json({k: v for k, v in res.items() if not k.startswith("_")}, STDOUT, indent=1)
    elif a.json:
        write_json(res, a.json)
        print(f"wrote {a.json}")
    if a.plot:
        for p in plot_paths(res, a.plot):
            print(f"wrote {p}", file=out)
    return 0


def main(argv=None):
    """Standalone entry, ``python -m lmc.bench.search ...``: the same as ``lmc bench search ...``."""
    parser = argparse.ArgumentParser(prog="lmc bench")
    sub = parser.add_subparsers(dest="bench")
    add_parser(sub)
    a = parser.parse_args(["search", *(sys.argv[1:] if argv is None else argv)])
    try:
        return a.func(a)
    except ValueError as exc:
        print(f"lmc bench search: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
