"""``lmc bench convergence``: one learned policy from many start poses, with the task object moved, against
record-and-replay, a DMP, and the same LMC made stiff on every axis. All run through the executor's core
under the same impedance law and limits (see :mod:`lmc.bench.trials`)."""
from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from lmc.bench.trials import run_jobs, run_trial
from lmc_control.baselines import METHODS
from lmc_learning.lmc import LMCLearner
from lmc_learning.multiphase import learn_multiphase
from lmc_msgs_py.bags import expand_bag_paths, read_demos
from lmc_sim_bridge.teacher import run_demo_inprocess
from lmc_sim_bridge.worlds import get_world

BENCH_WORLDS = ("valley", "funnel", "peg_hole", "valley_slide", "coupler")


def start_grid(world, n):
    """``n`` start poses over the world's task, deterministic.

    valley / valley_slide: both plates (6 offsets across the valley, 15-45 mm from the bottom line), three
    heights, and positions along the valley. funnel: above all four sides. peg_hole: positions within what
    the chamfer catches and tilts up to 15 deg about the horizontal axes.

    Returns
    -------
    list of (position (3,), quat_xyzw (4,))
    """
    spec = get_world(world)
    g = spec.geometry
    c = np.asarray(spec.start.center, float)
    q0 = np.asarray(spec.start.quat_xyzw, float)
    poses = []
    if g["kind"] in ("valley", "valley_slide"):
        across = np.asarray(g["across_dir"], float)
        along = np.asarray(g["bottom_dir"], float)
        offsets = [-0.045, -0.03, -0.015, 0.015, 0.03, 0.045]
        heights = [-0.015, 0.0, 0.015]
        n_along = max(1, math.ceil(n / (len(offsets) * len(heights))))
        alongs = np.linspace(-0.02, 0.02, n_along) if n_along > 1 else [0.0]
        for a in alongs:
            for h in heights:
                for o in offsets:
                    poses.append((c + o * across + a * along + [0, 0, h], q0))
    elif g["kind"] == "funnel":
        side = max(3, math.ceil(math.sqrt(n)))
        span = 0.03
        for x in np.linspace(-span, span, side):
            for y in np.linspace(-span, span, side):
                poses.append((np.asarray(g["hole_center"], float) * [1, 1, 0] + [x, y, c[2]], q0))
    elif g["kind"] == "peg_hole":
        tilts = [0.0, 5.0, 10.0, 15.0]
        k = max(1, math.ceil(n / len(tilts)))
        for i in range(k):
            ang = 2 * math.pi * i / k
            for tilt in tilts:
                axis = np.array([math.cos(ang), math.sin(ang), 0.0])
                r = Rotation.from_rotvec(np.deg2rad(tilt) * axis) * Rotation.from_quat(q0)
                shift = 0.002 * np.array([math.cos(ang + 1.0), math.sin(ang + 1.0), 0.0])
                poses.append((c + shift, r.as_quat()))
    elif g["kind"] == "coupler":  # +-3 mm around the axis (8 azimuths), yaw -10..+10 deg off the slot
        yaws = [-10.0, -5.0, 0.0, 5.0, 10.0, -7.5, 7.5, 2.5]
        k = max(1, n)
        for i in range(k):
            ang = 2 * math.pi * i / k
            r = Rotation.from_euler("z", yaws[i % len(yaws)], degrees=True) * Rotation.from_quat(q0)
            shift = 0.003 * np.array([math.cos(ang), math.sin(ang), 0.0])
            poses.append((c + shift, r.as_quat()))
    else:
        raise ValueError(f"no start grid for world {world!r}; benchmark worlds: {', '.join(BENCH_WORLDS)}")
    idx = np.linspace(0, len(poses) - 1, min(n, len(poses))).round().astype(int)
    return [poses[i] for i in idx]


def object_offsets(world, n, seed, scale=1.0):
    """Per-trial perturbation of the task object (dx, dy m; dyaw rad), seeded; ``scale=0`` turns it off.

    valley: +-15 mm across and along, +-10 deg about z. valley_slide: +-15 mm across, +-5 deg, not along the
    groove (there the task ends where the demos ended; no contact tells where the object sits along it).
    funnel: +-10 mm, +-5 deg. peg_hole: +-1 mm (what the chamfer catches), no turn.
    """
    rng = np.random.default_rng(seed)
    limits = {"valley": (0.015, 0.015, 10.0), "valley_slide": (0.015, 0.0, 5.0), "funnel": (0.01, 0.01, 5.0),
              "peg_hole": (0.001, 0.001, 0.0), "coupler": (0.001, 0.001, 5.0)}.get(world, (0.0, 0.0, 0.0))
    lim = np.array([limits[0], limits[1], np.deg2rad(limits[2])]) * scale
    return [tuple(float(v) for v in rng.uniform(-lim, lim)) for _ in range(n)]


def _one(args):
    world, policy, pos, quat, method, demos, offset, max_time = args
    r = run_trial(world, policy, pos, quat, method=method, demos=demos, object_offset=offset, max_time=max_time)
    return method, r.as_dict(with_path=True)


def demos_for(world, count, seed, bags=None):
    """The demonstrations every method learns from: the given bags, or in-process teacher runs (seeded)."""
    if bags:
        return read_demos(expand_bag_paths(bags))
    return [run_demo_inprocess(world, i, seed) for i in range(count)]


MULTIPHASE_WORLDS = ("valley_slide",)
"""Worlds whose policy is learned multi-phase (segmentation + one LMC per phase + online phase switching)."""


def demo_end_along(demos, phase):
    """World coordinate ``d . p`` (m) at the end of each of ``phase``'s demo segments, d its desired direction."""
    d = phase["translation"].get("desired_direction")
    if d is None:
        return []
    d = np.asarray(d, float) / np.linalg.norm(d)
    by_name = {dm.name: dm for dm in demos}
    out = []
    for seg in phase["diagnostics"].get("segments", []):
        dm = by_name.get(seg["demo"])
        if dm is not None:
            i1 = min(int(np.searchsorted(dm.t, seg["t_end"])), len(dm.t) - 1)
            out.append(float(d @ np.asarray(dm.position_world[i1], float)))
    return out


def learn_multiphase_policy(demos, seed=0):
    """The benchmark's learning step for :data:`MULTIPHASE_WORLDS`: ``learn_multiphase(demos, "auto")``.

    The phases are LMCs without a goal. The last one (sliding along the valley bottom) would never end
    on its own (the groove has no stop at its end), so it gets the teacher's own termination: it ends where
    the demonstrations ended, ``execution.goal_along`` = the largest ``d . p`` (world, m) at the end of its
    demo segments (d its desired direction). Where the task object sits *along* the groove is not
    observable by contact, so the benchmark does not shift it along the groove (:func:`object_offsets`).
    The other phases end by stall or by the phase filter.

    Returns
    -------
    policy : dict
    summary : str
    """
    policy, summary, _ = learn_multiphase(demos, "auto", seed=seed)
    last = policy["phases"][-1]
    ends = demo_end_along(demos, last)
    if len(policy["phases"]) > 1 and ends:
        last.setdefault("execution", {})["goal_along"] = round(max(ends), 4)
        summary += (f"\nlast phase ({last['name']}): goal_along {max(ends):.4f} m = largest d.p at the end of "
                    f"its demo segments ({', '.join(f'{v:.4f}' for v in ends)} m)")
    return policy, summary


COUPLER_SEGMENTATION = {"state": ("position", "rotation"), "inputs": ("force", "torque"), "ridge": 0.3,
                        "lmc_lead_in_s": 0.0}
"""coupler: the AR-HMM sees pose and wrench with rotation and torque (the default, position/force, cannot see
the twist phase), and a ridge of 0.3 on the input terms, so each phase is told by its constant velocity (the
intention) rather than by the friction it causes (see docs/SEGMENTATION.md). No lead-in: the twist's LMC must
not learn the push before it as a translation of its own (with 0.4 s it did, and the lock failed)."""


def learn_coupler_policy(demos, seed=0, phases="auto"):
    """The benchmark's learning step for ``coupler``: ``learn_multiphase(demos, phases)`` with
    :data:`COUPLER_SEGMENTATION` (push down, then twist; both phases end by stall). Returns (policy, summary)."""
    policy, summary, _ = learn_multiphase(demos, phases, seed=seed, seg_params=dict(COUPLER_SEGMENTATION))
    return policy, summary


def bench_convergence(world, n_starts=36, methods=METHODS, object_offset_scale=1.0, seed=0, workers=None,
                      bags=None, n_demos=None, max_time=20.0, progress=True):
    """Run the benchmark; returns the JSON-ready result dict (``{"world", "methods": {...}, ...}``)."""
    if world not in BENCH_WORLDS:
        raise ValueError(f"unknown benchmark world {world!r}; valid: {', '.join(BENCH_WORLDS)}")
    bad = [m for m in methods if m not in METHODS]
    if bad:
        raise ValueError(f"unknown method(s) {bad}; valid: {', '.join(METHODS)}")
    say = (lambda m: print(m, file=sys.stderr, flush=True)) if progress else (lambda m: None)
    t_start = time.perf_counter()
    n_demos = n_demos or {"funnel": 4}.get(world, 2)
    demos = demos_for(world, n_demos, seed, bags)
    if world == "coupler":
        policy, summary = learn_coupler_policy(demos, seed=seed)
    elif world in MULTIPHASE_WORLDS:
        policy, summary = learn_multiphase_policy(demos, seed=seed)
    else:
        learner = LMCLearner().fit(demos)
        policy = learner.to_policy(name=world)
        summary = learner.summary()
    say(f"[bench] learned from {len(demos)} demonstration(s):\n{summary}")
    starts = start_grid(world, n_starts)
    offsets = object_offsets(world, len(starts), seed + 1, object_offset_scale)
    jobs = [(world, policy, p.tolist(), list(q), m, demos, off, max_time)
            for m in methods for (p, q), off in zip(starts, offsets)]
    workers = workers or os.cpu_count() or 1
    results = run_jobs(_one, jobs, workers, say, "bench")
    out = {"world": world, "seed": seed, "object_offset_scale": object_offset_scale,
           "policy_phase": policy["phases"][0], "wall_time_s": round(time.perf_counter() - t_start, 1),
           "methods": {}}
    for m in methods:
        rs = results[m]
        out["methods"][m] = {"success_rate": sum(r["success"] for r in rs) / len(rs), "trials": len(rs),
                             "results": rs}
    return out


def format_table(result):
    lines = [f"world {result['world']}: {len(next(iter(result['methods'].values()))['results'])} starts, "
             f"object offset scale {result['object_offset_scale']}",
             f"{'method':<8} {'success':>8} {'mean time s':>12} {'peak force N (max)':>19}"]
    for m, r in result["methods"].items():
        ok = [x for x in r["results"] if x["success"]]
        mean_t = np.mean([x["time"] for x in ok]) if ok else float("nan")
        peak = max(x["peak_force"] for x in r["results"])
        lines.append(f"{m:<8} {100 * r['success_rate']:>7.0f}% {mean_t:>12.2f} {peak:>19.1f}")
    return "\n".join(lines)


def plot_map(result, path):
    """PNG: per method, each start (across vs height, or tilt) marked success / failure, with its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = list(result["methods"])
    fig, axes = plt.subplots(1, len(methods), figsize=(4 * len(methods), 4), squeeze=False, sharey=True)
    for ax, m in zip(axes[0], methods):
        for r in result["methods"][m]["results"]:
            p = np.asarray(r["path"])
            col = "tab:green" if r["success"] else "tab:red"
            if len(p):
                ax.plot(p[:, 0], p[:, 2], color=col, lw=0.6, alpha=0.6)
            ax.plot(r["start"][0], r["start"][2], "o", color=col, ms=4)
        ax.set_title(f"{m}: {100 * result['methods'][m]['success_rate']:.0f} %")
        ax.set_xlabel("x [m]")
        ax.set_aspect("equal", adjustable="datalim")
    axes[0][0].set_ylabel("z [m]")
    fig.suptitle(f"convergence, {result['world']} (green: success, red: failure; object moved per trial)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_json(result, path):
    Path(path).write_text(json.dumps(result, indent=1))
