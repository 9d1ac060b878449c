"""The demonstration-bias study (thesis §3.4, its first publication): valley demonstrations, the naive
desired direction read from ``-F_m`` against the LMC learner's sector vote.

The thesis: "when we assumed that [in the valley] the desired direction should have been directly down, in 30
demonstrations the mean desired direction was 4.6 degrees off from the assumed desired direction, with only
1.3 degree variance", the estimate there taking the F/T reading as the teacher's intention. Here the same
number of valley demonstrations come from two sources that share no code:

* ``pybullet``: the scripted kinesthetic teacher on the PyBullet valley
  (:func:`lmc_sim_bridge.teacher.run_demo_inprocess`), demonstration ``i`` of the seed, alternating plates,
  with the push force and speed drawn per demonstration (:func:`teacher_variation`);
* ``quasistatic``: :func:`lmc_learning.quasistatic_demos.quasistatic_valley_demo` (a point tool written from
  the Coulomb physics), alternating plates, force, speed and friction drawn per demonstration, cut where the
  teacher turns to slide along the bottom (the valley task ends at the bottom).

and, with ``teacher="teleop"``, the PyBullet teacher driving the arm through a relative pose mapping with
the wrench estimated from joint torques (:mod:`lmc_sim_bridge.teleop`).

Each estimator is scored per demonstration against the teacher's own intention (known here) and against the
assumed straight-down direction (the thesis' reference; the PyBullet teacher tilts its intention up to 4 deg
off it); the LMC learner also on plate pairs (one demonstration down each plate: how the valley is taught)
and on all demonstrations together.
"""
from __future__ import annotations

import sys
import time

import numpy as np

from lmc_learning.lmc import LMCLearner
from lmc_learning.naive_direction import angle_deg, error_stats, naive_direction
from lmc_learning.preprocess import LearningError
from lmc_msgs_py.demo import Demo

THESIS = {"mean_deg": 4.6, "variance": 1.3, "n_demos": 30, "source": "thesis §3.4 (its Publication I), real "
          "valley, 'variance' as printed (unit not stated)"}
SOURCES = ("pybullet", "quasistatic")
DOWN = np.array([0.0, 0.0, -1.0])


def teacher_variation(seed, i):
    """PyBullet teacher parameters of demonstration ``i``: push 8-12 N, speed 0.03-0.05 m/s (seeded)."""
    rng = np.random.default_rng([int(seed), int(i), 19])
    return {"force": float(rng.uniform(8.0, 12.0)), "speed": float(rng.uniform(0.03, 0.05))}


def pybullet_demos(n, seed, teacher="kinesthetic"):
    """``n`` PyBullet valley demonstrations (alternating plates) of ``seed``; ``teacher`` "kinesthetic" or
    "teleop"."""
    if teacher == "teleop":
        from lmc_sim_bridge.teleop import run_teleop_demo as run
    else:
        from lmc_sim_bridge.teacher import run_demo_inprocess as run
    return [run("valley", i, seed, **teacher_variation(seed, i)) for i in range(n)]


def quasistatic_demos(n, seed):
    """``n`` quasi-static valley demonstrations (alternating plates), each cut before the bottom slide."""
    from lmc_learning.quasistatic_demos import quasistatic_valley_demo

    out = []
    for j in range(n):
        rng = np.random.default_rng([int(seed), j, 23])
        d = quasistatic_valley_demo("left" if j % 2 == 0 else "right", seed=1000 * int(seed) + j,
                                    force_n=float(rng.uniform(5.0, 20.0)), speed_mps=float(rng.uniform(0.03, 0.08)),
                                    mu=float(rng.uniform(0.1, 0.4)))
        k = int(np.searchsorted(d.phase, 2)) if np.any(d.phase == 2) else len(d)
        out.append(Demo(t=d.t[:k], position_world=d.position_world[:k], quat_xyzw=d.quat_xyzw[:k],
                        force_world=d.force_world[:k], torque_world=d.torque_world[:k],
                        intent_world=d.intent_world[:k], phase=d.phase[:k], name=d.name,
                        meta={**d.meta, "mu": d.meta["params"]["mu"]}))
    return out


def demo_intention(demo):
    """The teacher's intention of a valley demonstration (unit, world): the mean of ``intent_world``."""
    m = np.asarray(demo.intent_world, float).mean(axis=0)
    return m / np.linalg.norm(m)


def tilt_deg(u, axis):
    """Tilt (deg, signed) of a direction ``u`` (3,) from straight down toward world ``axis`` (0 x, across the
    valley; 1 y, along it), in the vertical plane of that axis; NaN for None."""
    if u is None:
        return float("nan")
    return float(np.degrees(np.arctan2(u[axis], -u[2])))


def lmc_direction(demos):
    """The LMC learner's translational desired direction from ``demos`` (unit, world), or None."""
    try:
        d = LMCLearner().fit(list(demos)).translation_.desired_direction_
    except LearningError:
        return None
    return None if d is None else np.asarray(d, float)


def study(demos):
    """Score the naive and the LMC estimators on valley demonstrations.

    Parameters
    ----------
    demos : list of Demo
        Valley demonstrations with ``intent_world``, alternating plates (pairs ``2k, 2k+1`` on opposite
        plates).

    Returns
    -------
    dict
        ``per_demo``: one row per demonstration (naive and LMC direction and errors); ``naive`` and ``lmc``:
        :func:`~lmc_learning.naive_direction.error_stats` against the intention and against straight down,
        and of the error's components across and along the valley (:func:`tilt_deg`, absolute);
        ``lmc_pairs``: the same over plate pairs (error to the pair's mean intention); ``naive_pooled`` /
        ``lmc_all``: one estimate from all demonstrations together (the naive one the unit mean of the
        per-demonstration estimates).
    """
    rows = []
    for j, d in enumerate(demos):
        truth = demo_intention(d)
        nv, n_used = naive_direction(d.t, d.force_world)
        lm = lmc_direction([d])
        rows.append({"demo": d.name, "intention": truth.round(5).tolist(), "contact_samples": n_used,
                     "naive": None if nv is None else nv.round(5).tolist(),
                     "lmc": None if lm is None else lm.round(5).tolist(),
                     "naive_err_deg": angle_deg(nv, truth), "lmc_err_deg": angle_deg(lm, truth),
                     "naive_err_down_deg": angle_deg(nv, DOWN), "lmc_err_down_deg": angle_deg(lm, DOWN),
                     "intention_off_down_deg": angle_deg(truth, DOWN)})
        for name, u in (("naive", nv), ("lmc", lm)):  # error components across and along the valley
            for axis, part in ((0, "across"), (1, "along")):
                rows[-1][f"{name}_{part}_deg"] = abs(tilt_deg(u, axis) - tilt_deg(truth, axis))
    pairs = []
    for k in range(len(demos) // 2):
        a, b = demos[2 * k], demos[2 * k + 1]
        truth = demo_intention(a) + demo_intention(b)
        lm = lmc_direction([a, b])
        pairs.append({"demos": [a.name, b.name], "lmc": None if lm is None else lm.round(5).tolist(),
                      "lmc_err_deg": angle_deg(lm, truth), "lmc_err_down_deg": angle_deg(lm, DOWN)})
    truth_all = np.sum([demo_intention(d) for d in demos], axis=0)
    nvs = [np.asarray(r["naive"]) for r in rows if r["naive"] is not None]
    pooled = np.sum(nvs, axis=0) if nvs else None
    lm_all = lmc_direction(demos)

    def col(key, src=rows):
        return [r[key] for r in src]

    return {
        "n_demos": len(demos),
        **{k: {"vs_intention": error_stats(col(f"{k}_err_deg")), "vs_down": error_stats(col(f"{k}_err_down_deg")),
               "across": error_stats(col(f"{k}_across_deg")), "along": error_stats(col(f"{k}_along_deg"))}
           for k in ("naive", "lmc")},
        "lmc_pairs": {"vs_intention": error_stats(col("lmc_err_deg", pairs)),
                      "vs_down": error_stats(col("lmc_err_down_deg", pairs))},
        "intention_off_down": error_stats(col("intention_off_down_deg")),
        "naive_pooled": {"direction": None if pooled is None else (pooled / np.linalg.norm(pooled)).round(5).tolist(),
                         "err_deg": round(angle_deg(pooled, truth_all), 3),
                         "err_down_deg": round(angle_deg(pooled, DOWN), 3)},
        "lmc_all": {"direction": None if lm_all is None else lm_all.round(5).tolist(),
                    "err_deg": round(angle_deg(lm_all, truth_all), 3),
                    "err_down_deg": round(angle_deg(lm_all, DOWN), 3)},
        "per_demo": [{k: (round(v, 3) if isinstance(v, float) else v) for k, v in r.items()} for r in rows],
        "pairs": [{k: (round(v, 3) if isinstance(v, float) else v) for k, v in r.items()} for r in pairs],
    }


def bench_bias(sources=SOURCES, n_demos=30, seed=0, teacher="kinesthetic", progress=True):
    """Run the study on each source; returns the JSON-ready dict (``thesis``, ``sources: {name: study}``).

    ``teacher`` ("kinesthetic" or "teleop") applies to the PyBullet source."""
    bad = [s for s in sources if s not in SOURCES]
    if bad:
        raise ValueError(f"unknown source(s) {bad}; valid: {', '.join(SOURCES)}")
    if teacher not in ("kinesthetic", "teleop"):
        raise ValueError(f"teacher: expected 'kinesthetic' or 'teleop', got {teacher!r}")
    if not 2 <= int(n_demos) <= 1000:
        raise ValueError(f"n_demos: expected 2 .. 1000, got {n_demos!r}")
    say = (lambda m: print(m, file=sys.stderr, flush=True)) if progress else (lambda m: None)
    out = {"thesis": THESIS, "seed": int(seed), "n_demos": int(n_demos), "teacher": teacher, "sources": {}}
    for s in sources:
        t0 = time.perf_counter()
        demos = pybullet_demos(n_demos, seed, teacher) if s == "pybullet" else quasistatic_demos(n_demos, seed)
        t1 = time.perf_counter()
        res = study(demos)
        res["time_s"] = {"demos": round(t1 - t0, 1), "learning": round(time.perf_counter() - t1, 1)}
        out["sources"][s] = res
        say(f"[bias] {s}: {format_source(res)}")
    return out


def _fmt(st):
    if st["mean_deg"] is None:
        return "-"
    return f"{st['mean_deg']:.2f} / {st['std_deg']:.2f} / {st['variance_deg2']:.2f}"


def format_source(res):
    return (f"naive {_fmt(res['naive']['vs_intention'])}, LMC per demo {_fmt(res['lmc']['vs_intention'])}, "
            f"LMC per pair {_fmt(res['lmc_pairs']['vs_intention'])} (mean / std / var deg); pooled naive "
            f"{res['naive_pooled']['err_deg']:.2f}, LMC on all {res['lmc_all']['err_deg']:.2f} deg")


def format_table(result):
    """Markdown: one row per source and estimator, the thesis' figure first."""
    t = result["thesis"]
    lines = ["| source | estimator | demos | mean err deg | std deg | variance deg^2 | max deg | vs straight down: "
             "mean / std deg | across / along the valley: mean deg |", "|---|---|---|---|---|---|---|---|---|",
             f"| thesis (real valley) | -F_m read as the intention | {t['n_demos']} | {t['mean_deg']} | - | "
             f"{t['variance']} (as printed) | - | {t['mean_deg']} / - | - |"]
    for s, res in result["sources"].items():
        for key, label in (("naive", "naive -F_m, per demo"), ("lmc", "LMC, per demo"),
                           ("lmc_pairs", "LMC, per plate pair")):
            a, b = res[key]["vs_intention"], res[key]["vs_down"]
            n = a["n"] - a["n_without_estimate"]
            if a["mean_deg"] is None:
                lines.append(f"| {s} | {label} | 0/{a['n']} | - | - | - | - | - | - |")
                continue
            comp = (f"{res[key]['across']['mean_deg']:.2f} / {res[key]['along']['mean_deg']:.2f}"
                    if "across" in res[key] else "-")
            lines.append(f"| {s} | {label} | {n}/{a['n']} | {a['mean_deg']:.2f} | {a['std_deg']:.2f} | "
                         f"{a['variance_deg2']:.2f} | {a['max_deg']:.2f} | {b['mean_deg']:.2f} / {b['std_deg']:.2f} | "
                         f"{comp} |")
        lines.append(f"| {s} | naive, pooled over all | {res['n_demos']} | {res['naive_pooled']['err_deg']:.2f} | - | "
                     f"- | - | {res['naive_pooled']['err_down_deg']:.2f} / - | - |")
        lines.append(f"| {s} | LMC, all together | {res['n_demos']} | {res['lmc_all']['err_deg']:.2f} | - | - | - | "
                     f"{res['lmc_all']['err_down_deg']:.2f} / - | - |")
    return "\n".join(lines)
