"""The thesis' single-arm experiments with the centre of compliance at the wrist, as benchmarks.

* :func:`bench_wrist_world` -- ``hose_coupler`` (two starts tilted opposite ways, one policy, thesis
  sec. 4.4) and ``table_edge`` (a peg turned about a table edge, Fig. 4.6): one policy learned at the wrist
  from the demonstrations (bags or fresh teacher runs), run from unseen starts through the executor's core;
  success per start side with Wilson 95 % intervals, and the learned structure.
* :func:`bench_peg_tilt` -- ``peg_hole`` learned with the centre of compliance at the tooltip and at the
  wrist (from the tip-taught demonstrations, and from demonstrations taught at the wrist), each run over a
  sweep of start tilts: the largest tilt that still inserts (every tilt up to it at least ``threshold``).

Trials run as :func:`lmc.bench.trials.run_trial` (the same ``ExecutorCore`` and physics as every bench;
it tells the executor where the wrist is: the flange, ``wrist_offset`` = (0, 0, -tcp_offset) in the tool
frame).
"""
from __future__ import annotations

import math
import os
import sys
import time

import numpy as np

from lmc.bench.region import region_edge, ring_starts
from lmc.bench.stats import rate_with_ci
from lmc.bench.trials import run_jobs, run_trial
from lmc_learning.lmc import LMCLearner
from lmc_msgs_py.bags import expand_bag_paths, read_demos
from lmc_msgs_py.demo import demo_at_centre
from lmc_msgs_py.policy import policy_undetermined
from lmc_msgs_py.rotations import quat_from_axis_angle, quat_multiply
from lmc_sim_bridge.worlds import get_world

WRIST_WORLDS = ("hose_coupler", "table_edge")
"""Worlds whose task is taught and run with the centre of compliance at the wrist."""

WHEN_UNSURE = "bic"
"""The count written for an undetermined part (as :data:`lmc.bench.convergence.BENCH_WHEN_UNSURE`)."""


def wrist_offset(world):
    """TCP -> wrist (the flange, where the F/T sensor sits), tool frame, m: ``(0, 0, -tcp_offset)``."""
    return [0.0, 0.0, -float(get_world(world).tool.tcp_offset)]


def demos_for(world, count, seed, bags=None):
    """The demonstrations: the given bags, or ``count`` in-process teacher runs of ``seed``."""
    if bags:
        return read_demos(expand_bag_paths(bags))
    from lmc_sim_bridge.teacher import run_demo_inprocess

    return [run_demo_inprocess(world, i, seed) for i in range(count)]


def learn_at(demos, centre, offset, when_unsure=WHEN_UNSURE, name="lmc"):
    """One LMC policy learned from ``demos`` moved to the centre of compliance ``centre``.

    Parameters
    ----------
    demos : list of Demo
        TCP poses and wrenches about the TCP, world axes.
    centre : str or sequence of 3 floats
        ``"tooltip"``, ``"wrist"`` or an offset (m, tool frame).
    offset : sequence of 3 floats
        TCP -> wrist, tool frame, m (for ``"wrist"``).

    Returns
    -------
    policy : dict
        Validated-shape lmc-policy/1 dict; every phase carries ``centre_of_compliance``; a phase with an
        undetermined part gets ``execution.allow_undetermined: 1`` (the learner's count runs, reported).
    learner : LMCLearner
    """
    moved = [demo_at_centre(d, centre, offset) for d in demos]
    learner = LMCLearner(when_unsure=when_unsure).fit(moved)
    policy = learner.to_policy(name=name)
    for ph in policy["phases"]:
        ph["centre_of_compliance"] = centre if isinstance(centre, str) else [float(v) for v in centre]
    guessed = policy_undetermined(policy)
    for i, ph in enumerate(policy["phases"]):
        if any(g.startswith(f"phases[{i}].") for g in guessed):
            ph.setdefault("execution", {})["allow_undetermined"] = 1
    return policy, learner


def structure(phase):
    """The learned structure of one policy phase: per part the desired direction (or None), the compliant
    axes, 3-DoF compliance and the probabilities of the axis counts (plain types)."""
    out = {}
    diag = phase.get("diagnostics", {})
    for part in ("translation", "rotation"):
        p = phase[part]
        d = p.get("desired_direction")
        conf = p.get("confidence") or {}
        out[part] = {"direction": None if d is None else [round(float(v), 4) for v in d],
                     "compliant_axes": [[round(float(v), 4) for v in a] for a in p.get("compliant_axes", [])],
                     "three_dof": bool(diag.get(part, {}).get("three_dof", False)),
                     "moved": bool(diag.get(part, {}).get("moved", False)),
                     "p_n_axes": conf.get("p_n_axes"), "determined": conf.get("determined")}
    return out


TILT_RANGE = (4.0, 13.0)
"""hose_coupler: start tilts of the benchmark, deg (each side; the demonstrations start at 9-15)."""


def start_poses(world, n_per_side):
    """Unseen starts, ``n_per_side`` on each side (deterministic).

    hose_coupler: tilted about world x by :data:`TILT_RANGE` (positive side, then negative), the nose 6-12 mm
    above the top face and up to 1.5 mm off the axis. table_edge: leaning -3 ... -16 deg about the edge
    (the demonstrations: -6 ... -12 deg), on the edge line, +-20 mm along it; one side only.

    Returns
    -------
    list of (side, position (3,), quat_xyzw (4,))
        ``side`` is +1 / -1 (hose_coupler) or +1 (table_edge).
    """
    spec = get_world(world)
    g = spec.geometry
    q0 = np.asarray(spec.start.quat_xyzw, float)
    out = []
    if g["kind"] == "hose_coupler":
        c = np.asarray(g["hole_center"], float)
        tilts = np.linspace(TILT_RANGE[0], TILT_RANGE[1], n_per_side)
        for side in (1.0, -1.0):
            for i, tilt in enumerate(tilts):
                ang = 2 * math.pi * (i + 0.25 * (side > 0)) / n_per_side
                q = quat_multiply(np.asarray(quat_from_axis_angle(g["tilt_axis"], side * math.radians(tilt))), q0)
                p = c + [0.0015 * math.cos(ang), 0.0015 * math.sin(ang), 0.006 + 0.006 * (i % 3) / 2]
                out.append((int(side), p, q))
    elif g["kind"] == "table_edge":
        tilts = np.linspace(-3.0, -16.0, n_per_side)
        along = np.linspace(-0.02, 0.02, n_per_side)
        for tilt, a in zip(tilts, along):
            q = quat_multiply(np.asarray(quat_from_axis_angle(g["bottom_dir"], math.radians(tilt))), q0)
            out.append((1, np.asarray(g["pivot"], float) + a * np.asarray(g["bottom_dir"], float), q))
    else:
        raise ValueError(f"no wrist start grid for world {world!r}; worlds: {', '.join(WRIST_WORLDS)}")
    return out


def object_offsets(world, n, seed):
    """Per-trial perturbation of the task object, unknown to the policy, seeded: hose_coupler +-1 mm
    (dx, dy), table_edge +-10 mm along the edge (y) only (the start is put on the nominal edge line)."""
    rng = np.random.default_rng(seed)
    lim = {"hose_coupler": (0.001, 0.001), "table_edge": (0.0, 0.01)}[world]
    return [(float(rng.uniform(-lim[0], lim[0])), float(rng.uniform(-lim[1], lim[1])), 0.0) for _ in range(n)]


def _one(job):
    world, policy, pos, quat, offset, max_time, label = job
    r = run_trial(world, policy, pos, quat, object_offset=offset, max_time=max_time)
    return label, r.as_dict()


def bench_wrist_world(world, n_per_side=10, seed=0, bags=None, n_demos=2, workers=None, max_time=20.0,
                      progress=True, when_unsure=WHEN_UNSURE):
    """Learn one policy at the wrist and run it from :func:`start_poses`; the JSON-ready result.

    Returns
    -------
    dict
        ``world``, ``seed``, ``bags``, ``structure`` (:func:`structure` of the phase), ``policy_phase``,
        ``undetermined``, ``sides``: per side ``{"successes", "trials", "success_rate", "ci95", "results"}``,
        ``all`` the same over both, ``wall_time_s``.
    """
    if world not in WRIST_WORLDS:
        raise ValueError(f"unknown wrist world {world!r}; valid: {', '.join(WRIST_WORLDS)}")
    say = (lambda m: print(m, file=sys.stderr, flush=True)) if progress else (lambda m: None)
    t0 = time.perf_counter()
    demos = demos_for(world, n_demos, seed, bags)
    offset = wrist_offset(world)
    policy, learner = learn_at(demos, "wrist", offset, when_unsure, name=world)
    say(f"[bench {world}] learned at the wrist from {len(demos)} demonstration(s):\n{learner.summary()}")
    starts = start_poses(world, n_per_side)
    offs = object_offsets(world, len(starts), seed + 1)
    jobs = [(world, policy, p.tolist(), list(q), off, max_time, side)
            for (side, p, q), off in zip(starts, offs)]
    results = run_jobs(_one, jobs, workers or os.cpu_count() or 1, say, f"bench {world}")
    sides = {}
    for side, rs in sorted(results.items(), reverse=True):
        k = sum(bool(r["success"]) for r in rs)
        sides["+" if side > 0 else "-"] = {"successes": k, "trials": len(rs), **rate_with_ci(k, len(rs)),
                                           "results": rs}
    k = sum(s["successes"] for s in sides.values())
    n = sum(s["trials"] for s in sides.values())
    return {"world": world, "seed": seed, "bags": [str(b) for b in (bags or [])], "n_demos": len(demos),
            "centre_of_compliance": "wrist", "wrist_offset": offset, "structure": structure(policy["phases"][0]),
            "policy_phase": policy["phases"][0], "undetermined": policy_undetermined(policy), "sides": sides,
            "all": {"successes": k, "trials": n, **rate_with_ci(k, n)},
            "wall_time_s": round(time.perf_counter() - t0, 1)}


PEG_TILTS = (0, 4, 8, 12, 16, 20, 24)
"""Start tilts of the peg_hole sweep, deg."""

WRIST_TAUGHT_TILT_DEG = 11.0
"""Start tilt of the wrist-taught peg demonstrations (x 0.75-1.25, opposite ways about world x), deg."""


def wrist_taught_peg_demos(count, seed, tilt_deg=WRIST_TAUGHT_TILT_DEG):
    """peg_hole demonstrations taught at the wrist: :class:`~lmc_sim_bridge.teachers_thesis.HoseCouplerTeacher`
    (the flange pushed down the hole axis, the peg turned upright once it presses on the hole) from starts
    tilted ``tilt_deg`` x 0.75-1.25 about world x, even ones positive, odd ones negative."""
    from lmc_sim_bridge.teachers_thesis import HoseCouplerTeacher
    from lmc_sim_bridge.teaching import run_demo

    return [run_demo(HoseCouplerTeacher, "peg_hole", i, seed, 15.0, start_tilt_deg=tilt_deg,
                     tilt_axis=(1.0, 0.0, 0.0)) for i in range(count)]


def bench_peg_tilt(tilts=PEG_TILTS, per_tilt=8, seed=0, bags=None, n_demos=2, workers=None, max_time=20.0,
                   threshold=0.9, progress=True, when_unsure=WHEN_UNSURE):
    """peg_hole policies at the tooltip and at the wrist, each run over a sweep of start tilts.

    Three policies: ``tooltip`` and ``wrist_tip_taught`` learned from the same demonstrations (``bags`` or
    fresh runs of the peg_hole teacher, which pushes through the tip) at the two centres, and
    ``wrist_taught`` learned at the wrist from :func:`wrist_taught_peg_demos` (``n_demos`` of ``seed``).
    Each tilt has ``per_tilt`` starts (:func:`lmc.bench.region.ring_starts`: the peg tilted about horizontal
    axes at evenly spread azimuths, tip at the world's start centre); the hole is moved by +-1 mm (seeded) as
    in ``lmc bench convergence``. ``max_tilt`` = the largest tilt up to which every tilt succeeds at least
    ``threshold`` of the time (``max_tilt_lower``: by the Wilson 95 % lower bound).

    Returns
    -------
    dict
        ``tilts``, ``threshold``, ``centres``: per policy ``{"centre", "demos", "structure", "rings":
        [{"value", "successes", "trials", "success_rate", "ci95", "reasons"}], "max_tilt", "max_tilt_lower",
        "results"}``.
    """
    from lmc.bench.convergence import object_offsets as cv_offsets

    say = (lambda m: print(m, file=sys.stderr, flush=True)) if progress else (lambda m: None)
    t0 = time.perf_counter()
    tip_taught = demos_for("peg_hole", n_demos, seed, bags)
    offset = wrist_offset("peg_hole")
    offs = cv_offsets("peg_hole", per_tilt, seed + 1)
    variants = (("tooltip", "tooltip", tip_taught, "tip-taught"),
                ("wrist_tip_taught", "wrist", tip_taught, "tip-taught"),
                ("wrist_taught", "wrist", wrist_taught_peg_demos(n_demos, seed), "wrist-taught"))
    out = {"world": "peg_hole", "seed": seed, "bags": [str(b) for b in (bags or [])], "tilts": list(tilts),
           "threshold": threshold, "wrist_offset": offset, "centres": {}}
    jobs, policies = [], {}
    for label, centre, demos, taught in variants:
        policy, learner = learn_at(demos, centre, offset, when_unsure, name=f"peg_hole_{label}")
        policies[label] = policy
        say(f"[bench peg tilt] {label}: learned at the {centre} from {taught} demonstrations:\n{learner.summary()}")
        for tilt in tilts:
            for (p, q), off in zip(ring_starts("peg_hole", tilt, per_tilt), offs):
                jobs.append(("peg_hole", policy, np.asarray(p).tolist(), list(q), off, max_time, (label, tilt)))
    results = run_jobs(_one, jobs, workers or os.cpu_count() or 1, say, "bench peg tilt")
    for label, centre, _, taught in variants:
        rings = []
        for tilt in tilts:
            rs = results[(label, tilt)]
            k = sum(bool(r["success"]) for r in rs)
            rings.append({"value": tilt, "successes": k, "trials": len(rs), **rate_with_ci(k, len(rs)),
                          "reasons": sorted({str(r["reason"]) for r in rs if not r["success"]})})
        edge = region_edge(rings, threshold)
        out["centres"][label] = {"centre": centre, "demos": taught,
                                 "structure": structure(policies[label]["phases"][0]), "rings": rings,
                                 "max_tilt": edge["edge"], "max_tilt_lower": edge["edge_lower"],
                                 "results": {str(t): results[(label, t)] for t in tilts}}
    out["wall_time_s"] = round(time.perf_counter() - t0, 1)
    return out


def format_wrist(result):
    """Plain-text summary of :func:`bench_wrist_world`."""
    s = result["structure"]
    lines = [f"{result['world']}: policy learned at the wrist from {result['n_demos']} demonstration(s)"]
    for part in ("translation", "rotation"):
        p = s[part]
        d = "none" if p["direction"] is None else "[" + ", ".join(f"{v:+.3f}" for v in p["direction"]) + "]"
        ax = "; ".join("[" + ", ".join(f"{v:+.3f}" for v in a) + "]" for a in p["compliant_axes"]) or "none"
        lines.append(f"  {part}: direction {d}, {len(p['compliant_axes'])} compliant axis/axes {ax}"
                     f"{' (3-DoF)' if p['three_dof'] else ''}, p(n axes) {p['p_n_axes']}")
    for side, r in result["sides"].items():
        lo, hi = r["ci95"]
        lines.append(f"  side {side}: {r['successes']}/{r['trials']} [{100 * lo:.0f}, {100 * hi:.0f}] %")
    return "\n".join(lines)


def format_peg_tilt(result):
    """Plain-text table of :func:`bench_peg_tilt`."""
    head = " ".join(f"{t:>8g}" for t in result["tilts"])
    lines = [f"peg_hole start tilt (deg) {head}   largest tilt >= {100 * result['threshold']:.0f} % (Wilson lower)"]
    for centre, r in result["centres"].items():
        cells = " ".join(f"{x['successes']:>4}/{x['trials']:<3}" for x in r["rings"])
        lines.append(f"{centre:<25} {cells}   {r['max_tilt']} ({r['max_tilt_lower']})")
    return "\n".join(lines)
