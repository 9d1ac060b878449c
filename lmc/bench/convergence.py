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

from lmc.bench.stats import rate_with_ci
from lmc.bench.trials import interface_settings, run_jobs, run_trial
from lmc_control.baselines import ALL_METHODS, METHODS
from lmc_learning.lmc import LMCLearner
from lmc_learning.multiphase import learn_multiphase
from lmc_msgs_py.bags import expand_bag_paths, read_demos
from lmc_msgs_py.policy import policy_undetermined
from lmc_sim_bridge.robots import ROBOT_NAMES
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


def object_offsets(world, n, seed, scale=1.0, depth=0.0):
    """Per-trial perturbation of the task object (dx, dy m; dyaw rad), seeded; ``scale=0`` turns it off.
    ``depth`` > 0 adds a fourth value, dz uniform in +-``depth`` m (the object raised or lowered: along the
    motion of a task that moves down into it), drawn from its own stream so (dx, dy, dyaw) stay as without it.

    valley: +-15 mm across and along, +-10 deg about z. valley_slide: +-15 mm across, +-5 deg, not along the
    groove (there the task ends where the demos ended; no contact tells where the object sits along it).
    funnel: +-10 mm, +-5 deg. peg_hole: +-1 mm (what the chamfer catches), no turn.
    """
    rng = np.random.default_rng(seed)
    limits = {"valley": (0.015, 0.015, 10.0), "valley_slide": (0.015, 0.0, 5.0), "funnel": (0.01, 0.01, 5.0),
              "peg_hole": (0.001, 0.001, 0.0), "coupler": (0.001, 0.001, 5.0)}.get(world, (0.0, 0.0, 0.0))
    lim = np.array([limits[0], limits[1], np.deg2rad(limits[2])]) * scale
    out = [tuple(float(v) for v in rng.uniform(-lim, lim)) for _ in range(n)]
    if depth > 0:
        if world in ("coupler", "valley_slide"):
            raise ValueError(f"--depth-offset: {world} is not perturbed in height (its task ends by a twist / "
                             "where the demos ended); use valley, funnel or peg_hole")
        dz = np.random.default_rng([seed, 1]).uniform(-depth, depth, n)
        out = [(*o, float(z)) for o, z in zip(out, dz)]
    return out


def _one(args):
    world, policy, pos, quat, method, demos, offset, max_time, *interface = args
    robot_options, world_options = interface[:2] or (None, None)
    label = interface[2] if len(interface) > 2 else method  # "<method>@<robot>" when several robots run
    r = run_trial(world, policy, pos, quat, method=method, demos=demos, object_offset=offset, max_time=max_time,
                  robot_options=robot_options, world_options=world_options)
    return label, r.as_dict(with_path=True)


def method_labels(methods, robots):
    """(label, method, robot) per run: the method's name for one robot, ``<method>@<robot>`` for several."""
    return [(m if len(robots) == 1 else f"{m}@{r}", m, r) for r in robots for m in methods]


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


def learn_multiphase_policy(demos, seed=0, **learner_params):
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
    policy, summary, _ = learn_multiphase(demos, "auto", seed=seed, **learner_params)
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


def learn_coupler_policy(demos, seed=0, phases="auto", **learner_params):
    """The benchmark's learning step for ``coupler``: ``learn_multiphase(demos, phases)`` with
    :data:`COUPLER_SEGMENTATION` (push down, then twist; both phases end by stall). Returns (policy, summary)."""
    policy, summary, _ = learn_multiphase(demos, phases, seed=seed, seg_params=dict(COUPLER_SEGMENTATION),
                                          **learner_params)
    return policy, summary


BENCH_WHEN_UNSURE = "bic"
"""What a benchmark's learner writes for an undetermined compliant-axis count: the thesis' BIC count when it is
plausible, else the most probable (:data:`lmc_learning.lmc.learner.WHEN_UNSURE`). A benchmark measures what
the learned policy does, so it runs the learner's best guess (allowed with ``allow_undetermined``) and reports
which parts were a guess (``undetermined`` in the JSON); the executor alone still refuses such a policy."""


def learn_for_bench(world, seed=0, bags=None, n_demos=None, say=print, when_unsure=BENCH_WHEN_UNSURE):
    """The policy every method of a benchmark on ``world`` runs, and the demonstrations it came from.

    ``bags`` or ``n_demos`` fresh teacher runs (default 2, funnel 4); coupler and :data:`MULTIPHASE_WORLDS`
    are learned multi-phase, the others as one LMC, with ``when_unsure`` (:data:`BENCH_WHEN_UNSURE`); a phase
    with an undetermined part gets ``execution.allow_undetermined: 1``
    (:func:`lmc_msgs_py.policy.policy_undetermined`).
    ``say`` gets the learner's summary.

    Returns
    -------
    policy : dict
    demos : list of Demo
    """
    n_demos = n_demos or {"funnel": 4}.get(world, 2)
    demos = demos_for(world, n_demos, seed, bags)
    if world == "coupler":
        policy, summary = learn_coupler_policy(demos, seed=seed, when_unsure=when_unsure)
    elif world in MULTIPHASE_WORLDS:
        policy, summary = learn_multiphase_policy(demos, seed=seed, when_unsure=when_unsure)
    else:
        learner = LMCLearner(when_unsure=when_unsure).fit(demos)
        policy = learner.to_policy(name=world)
        summary = learner.summary()
    guessed = policy_undetermined(policy)
    for i, ph in enumerate(policy["phases"]):
        if any(g.startswith(f"phases[{i}].") for g in guessed):
            ph.setdefault("execution", {})["allow_undetermined"] = 1
    if guessed:
        summary += (f"\nundetermined (the learner's most probable count runs): {', '.join(guessed)}")
    say(f"[bench] learned from {len(demos)} demonstration(s):\n{summary}")
    return policy, demos


THESIS_FILTER = {"evidence": "motion", "order": "free", "transitions": "input"}
"""``hmm.online`` fields of the thesis' phase filter (eqs. 6.1-6.2 as written; lmc_control.phase_switch)."""


def bench_convergence(world, n_starts=36, methods=METHODS, object_offset_scale=1.0, seed=0, workers=None,
                      bags=None, n_demos=None, max_time=20.0, progress=True, interface=None, switching="policy",
                      when_unsure=BENCH_WHEN_UNSURE, depth_offset=0.0, robots=("iiwa",)):
    """Run the benchmark; returns the JSON-ready result dict (``{"world", "methods": {...}, ...}``).

    ``interface``: keyword arguments of :func:`lmc.bench.trials.interface_settings` (the robot's command
    interface, lag, delay, sensor noise, soft contact); None = the torque robot, noise-free, rigid contact.
    The noise of trial ``i`` is seeded ``seed * 1000 + i`` (the same for every method).
    ``switching="thesis"`` runs a multi-phase policy with the thesis' phase filter (:data:`THESIS_FILTER`)
    instead of the one the policy names. ``when_unsure``: what the learner writes for an undetermined
    compliant-axis count (:func:`learn_for_bench`). ``depth_offset``: the object also raised or lowered by up
    to this, m (:func:`object_offsets`). ``robots``: the arm models the trials run on
    (:data:`lmc_sim_bridge.robots.ROBOT_NAMES`); the policy is learned once, from the iiwa's demonstrations
    (or ``bags``), and every robot runs it from the same starts with the same object offsets; with several
    robots the methods are reported as ``<method>@<robot>`` and ``transfer`` compares them."""
    robots = tuple(robots)
    bad_robots = [r for r in robots if r not in ROBOT_NAMES]
    if not robots or bad_robots or len(set(robots)) != len(robots):
        raise ValueError(f"--robot: expected distinct names among {', '.join(ROBOT_NAMES)}, got {','.join(robots)}")
    if not np.isfinite(depth_offset) or not 0.0 <= depth_offset <= 0.1:
        raise ValueError(f"--depth-offset: expected 0 .. 0.1 m, got {depth_offset!r}")
    if switching not in ("policy", "thesis"):
        raise ValueError(f"switching: expected 'policy' or 'thesis', got {switching!r}")
    if world not in BENCH_WORLDS:
        raise ValueError(f"unknown benchmark world {world!r}; valid: {', '.join(BENCH_WORLDS)}")
    bad = [m for m in methods if m not in ALL_METHODS]
    if bad:
        raise ValueError(f"unknown method(s) {bad}; valid: {', '.join(ALL_METHODS)}")
    say = (lambda m: print(m, file=sys.stderr, flush=True)) if progress else (lambda m: None)
    t_start = time.perf_counter()
    interface_settings(**(interface or {}))  # refused before learning, not in a worker
    object_offsets(world, 1, seed + 1, object_offset_scale, depth_offset)
    policy, demos = learn_for_bench(world, seed, bags, n_demos, say, when_unsure)
    if switching == "thesis" and isinstance(policy.get("hmm"), dict):
        policy["hmm"].setdefault("online", {}).update(THESIS_FILTER)
    starts = start_grid(world, n_starts)
    offsets = object_offsets(world, len(starts), seed + 1, object_offset_scale, depth_offset)
    labels = method_labels(methods, robots)
    jobs = []
    for label, m, rb in labels:
        for i, ((p, q), off) in enumerate(zip(starts, offsets)):
            ro, wo = interface_settings(**{**(interface or {}), "seed": seed * 1000 + i})
            jobs.append((world, policy, p.tolist(), list(q), m, demos, off, max_time, {**ro, "model": rb}, wo,
                         label))
    workers = workers or os.cpu_count() or 1
    results = run_jobs(_one, jobs, workers, say, "bench")
    out = {"world": world, "seed": seed, "object_offset_scale": object_offset_scale, "depth_offset": depth_offset,
           "interface": {"command_interface": "wrench", **(interface or {})}, "switching": switching,
           "robots": list(robots),
           "policy_phase": policy["phases"][0], "undetermined": policy_undetermined(policy),
           "wall_time_s": round(time.perf_counter() - t_start, 1),
           "methods": {}}
    for label, m, rb in labels:
        rs = results[label]
        k = sum(r["success"] for r in rs)
        out["methods"][label] = {"success_rate": k / len(rs), "ci95": rate_with_ci(k, len(rs))["ci95"],
                                 "trials": len(rs), "robot": rb, "results": rs}
        if len(policy["phases"]) > 1:
            out["methods"][label]["switching"] = switching_summary(rs, len(policy["phases"]) - 1)
    if len(robots) > 1:
        out["transfer"] = transfer_summary(out["methods"], methods, robots)
    return out


def transfer_summary(method_results, methods, robots):
    """Per method, each robot's successes on the same starts against the first robot's.

    Returns
    -------
    dict
        method -> ``{"reference": robots[0], "successes": {robot: k}, "difference": {robot: k - k_ref},
        "within_one_trial": bool}`` (every robot within one success of the reference), ``"same_outcome"``
        {robot: starts where both succeeded or both failed}.
    """
    out = {}
    for m in methods:
        ref = method_results[f"{m}@{robots[0]}"]["results"]
        succ = {r: sum(x["success"] for x in method_results[f"{m}@{r}"]["results"]) for r in robots}
        same = {r: sum(a["success"] == b["success"] for a, b in zip(ref, method_results[f"{m}@{r}"]["results"]))
                for r in robots[1:]}
        diff = {r: succ[r] - succ[robots[0]] for r in robots[1:]}
        out[m] = {"reference": robots[0], "successes": succ, "difference": diff,
                  "within_one_trial": all(abs(d) <= 1 for d in diff.values()), "same_outcome": same}
    return out


def switching_summary(results, phase_changes):
    """Who switched the phases of a multi-phase policy, how often, and how long after the contact change.

    Parameters
    ----------
    results : list of dict
        Trial results (``switches[]`` with ``t``, ``from``, ``to``, ``source``; ``contact_change``, s from the
        start, when the world defines one: :data:`lmc.bench.trials.CONTACT_CHANGE`).
    phase_changes : int
        Phase changes the task needs (policy phases - 1).

    Returns
    -------
    dict
        ``by_source`` (switch count per source), ``filter_fraction`` (filter switches / all, None without
        switches), ``per_trial_max``, ``allowed_per_trial`` (``phase_changes + 1``), ``back_and_forth``
        (trials with more switches than allowed, or with a switch to an earlier phase), ``latency_s``:
        per trial with a contact change and a first switch out of phase 0 after it, that switch's time minus
        the contact change (``median``, ``max``, ``n``; ``early``: trials whose first switch came before the
        contact change, ``no_contact``: trials where the contact change never happened).
    """
    by_source, counts, lat, early, no_contact, back = {}, [], [], 0, 0, 0
    for r in results:
        sw = r.get("switches", [])
        counts.append(len(sw))
        for x in sw:
            by_source[x["source"]] = by_source.get(x["source"], 0) + 1
        if len(sw) > phase_changes + 1 or any(x["to"] < x["from"] for x in sw):
            back += 1
        first = next((x for x in sw if x["from"] == 0), None)
        tc = r.get("contact_change")
        if tc is None:
            no_contact += 1
        elif first is not None:
            if first["t"] < tc:
                early += 1
            else:
                lat.append(first["t"] - tc)
    total = sum(by_source.values())
    return {"by_source": by_source, "filter_fraction": None if not total else by_source.get("filter", 0) / total,
            "per_trial_max": max(counts) if counts else 0, "allowed_per_trial": phase_changes + 1,
            "back_and_forth": back,
            "latency_s": {"median": float(np.median(lat)) if lat else None, "max": max(lat) if lat else None,
                          "n": len(lat), "early": early, "no_contact": no_contact}}


def format_table(result):
    lines = [f"world {result['world']}: {len(next(iter(result['methods'].values()))['results'])} starts, "
             f"object offset scale {result['object_offset_scale']}"
             + (f", raised/lowered up to {1e3 * result['depth_offset']:g} mm" if result.get("depth_offset") else ""),
             f"{'method':<18} {'success [Wilson 95 %]':>24} {'mean time s':>12} {'peak force N (max)':>19}"]
    for m, r in result["methods"].items():
        ok = [x for x in r["results"] if x["success"]]
        mean_t = np.mean([x["time"] for x in ok]) if ok else float("nan")
        peak = max(x["peak_force"] for x in r["results"])
        lo, hi = r.get("ci95") or rate_with_ci(len(ok), len(r["results"]))["ci95"]
        cell = f"{len(ok)}/{len(r['results'])} {100 * r['success_rate']:.0f}% [{100 * lo:.0f}, {100 * hi:.0f}]"
        lines.append(f"{m:<18} {cell:>24} {mean_t:>12.2f} {peak:>19.1f}")
    for m, r in result["methods"].items():
        sw = r.get("switching")
        if sw:
            lat = sw["latency_s"]
            fmt = (lambda v: "-" if v is None else f"{1000 * v:.0f}")
            lines.append(f"{m}: switches by source {sw['by_source']}, per trial max {sw['per_trial_max']} (allowed "
                         f"{sw['allowed_per_trial']}), back-and-forth in {sw['back_and_forth']} trial(s); first "
                         f"switch after the contact change median {fmt(lat['median'])} ms, max {fmt(lat['max'])} ms "
                         f"(n {lat['n']}, before it {lat['early']}, no contact change {lat['no_contact']})")
    for m, tr in result.get("transfer", {}).items():
        lines.append(f"{m}: successes {tr['successes']} on the same starts; difference to {tr['reference']} "
                     f"{tr['difference']}, same outcome on {tr['same_outcome']} starts; within one trial: "
                     f"{'yes' if tr['within_one_trial'] else 'NO'}")
    return "\n".join(lines)


def plot_map(result, path):
    """PNG: per method, each start (across vs height, or tilt) marked success / failure, with its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = list(result["methods"])
    ncols = min(4, len(methods))  # rows of at most four panels stay readable on a page
    nrows = math.ceil(len(methods) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4 * ncols, 3.8 * nrows), squeeze=False, sharey=True)
    for ax in axes.flat[len(methods):]:
        ax.set_visible(False)
    for ax, m in zip(axes.flat, methods):
        for r in result["methods"][m]["results"]:
            p = np.asarray(r["path"])
            col = "tab:green" if r["success"] else "tab:red"
            if len(p):
                ax.plot(p[:, 0], p[:, 2], color=col, lw=0.6, alpha=0.6)
            ax.plot(r["start"][0], r["start"][2], "o", color=col, ms=4)
        r = result["methods"][m]
        k = sum(bool(x["success"]) for x in r["results"])
        lo, hi = r.get("ci95") or rate_with_ci(k, len(r["results"]))["ci95"]
        ax.set_title(f"{m}: {k}/{len(r['results'])} [{100 * lo:.0f}, {100 * hi:.0f}] %")
        ax.set_xlabel("x [m]")
        ax.set_aspect("equal", adjustable="datalim")
    for row in axes:
        row[0].set_ylabel("z [m]")
    fig.suptitle(f"convergence, {result['world']} (green: success, red: failure; object moved per trial)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_json(result, path):
    Path(path).write_text(json.dumps(result, indent=1))
