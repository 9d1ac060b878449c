"""Boundary accuracy of ``segment_demos(demos, "auto")`` over every source of valley_slide demonstrations.

One table, one row per source, for one setting of the segmentation (JSON overrides of
``lmc_learning.multiphase.DEFAULTS``; ``{"contact": true}`` is the 3-segment option):

* ``sim``: the simulator, ``run_demo_inprocess("valley_slide", i, seed)`` for i = 0, 1 (one per plate),
  seeds 0..4, EM seeds 0..2 (15 runs, 30 demos; the demos take ~2 s of CPU each to record);
* ``synthetic``: ``lmc_learning.synthetic_phases.valley_slide_demos(2, seed)``, seeds 0..7, EM seeds 0..1;
* ``quasistatic``: ``lmc_learning.quasistatic_demos`` — the grid ``GRID`` (teacher force 5/10/20 N, speed
  0.03/0.08 m/s, μ 0.1/0.4, rate 100/500/1000 Hz, sensor noise x1/x3; 72 cells), one pair per cell
  (left and right plate, pair seed = cell index), EM seeds 0..1 (``--grid small``: 24 cells, noise x3);
* ``bags``: the shipped ``bags/valley_slide_0`` and ``_1`` (500 Hz, simulator, with the teacher's phase),
  EM seeds 0..2.

Per demo: the segment boundary nearest the teacher's intention change (the last true phase change:
plate -> bottom) and, for the 3-segment option, the one nearest the first contact (free -> plate) and the
one nearest the tool's arrival in the V (the contact-formation change plate -> line, where the source
records it: quasistatic ``meta["t_bottom"]``, synthetic ``|x| < 0.5 mm``). Per run
(a pair of demos, one per plate): both demos' label sequences equal. Per pair of demos: the number of
phases the same for every EM seed. ``--invariance`` also re-segments every synthetic pair and the
500 Hz quasistatic cells with all forces x0.5 and x2 and resampled to 100 Hz (every 5th sample) and
counts runs whose segment counts change.

    python benchmarks/segment_boundaries.py                               # defaults, every source
    python benchmarks/segment_boundaries.py '{"contact": true}'           # the 3-segment option
    python benchmarks/segment_boundaries.py --sources quasistatic --grid small --invariance
    python benchmarks/segment_boundaries.py --sources synthetic --synthetic-noise 4
    python benchmarks/segment_boundaries.py --json out.json --markdown

Progress (run, elapsed, estimated time left) goes to stderr, the JSON summary to stdout (or ``--json``).
"""
import argparse
import json
import os
import sys
import time
import warnings

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from lmc_learning.multiphase import segment_demos  # noqa: E402
from lmc_learning.quasistatic_demos import GRID, quasistatic_valley_pair, valley_grid  # noqa: E402
from lmc_learning.synthetic_phases import valley_slide_demos  # noqa: E402
from lmc_msgs_py.demo import Demo  # noqa: E402

TOL_S = 0.1
SMALL_GRID = {"force_n": (5.0, 20.0), "speed_mps": (0.03, 0.08), "mu": (0.1, 0.4), "rate_hz": (100.0, 500.0, 1000.0),
              "noise": (3.0,)}
SOURCES = ("sim", "synthetic", "quasistatic", "bags")


def true_changes(demo):
    """Times of the teacher's phase changes (s): first contact, ..., the intention change (last)."""
    ch = np.flatnonzero(np.diff(np.asarray(demo.phase)) != 0) + 1
    return [float(demo.t[i]) for i in ch]


def v_arrival(demo):
    """When the tool reaches the groove's bottom line (s), the contact-formation change plate -> line; None
    when the source does not say (the simulator switches the intention 3 mm before it)."""
    if demo.meta.get("t_bottom") is not None:          # quasistatic_demos records it
        return float(demo.meta["t_bottom"])
    if "phase_names" in demo.meta and "t_switch" in demo.meta:  # synthetic_phases: |x| < 0.5 mm on the plate
        t0, t1 = demo.meta["t_switch"][:2]
        at = np.flatnonzero((demo.t >= t0) & (demo.t <= t1) & (np.abs(demo.position_world[:, 0]) < 5e-4))
        return float(demo.t[at[0]]) if len(at) else None
    return None


def boundary_error(segs, t_true):
    starts = np.array([s["t_start"] for s in segs[1:]])
    return float(np.min(np.abs(starts - t_true))) if len(starts) else np.inf


def scaled(demo, force_scale=1.0, every=1):
    """The demo with forces and torques times ``force_scale`` and every ``every``-th sample kept."""
    sl = slice(None, None, every)
    return Demo(t=demo.t[sl], position_world=demo.position_world[sl], quat_xyzw=demo.quat_xyzw[sl],
                force_world=force_scale * demo.force_world[sl], torque_world=force_scale * demo.torque_world[sl],
                intent_world=None if demo.intent_world is None else demo.intent_world[sl],
                phase=None if demo.phase is None else demo.phase[sl], name=demo.name, meta=dict(demo.meta))


def demo_sets(sources, grid, synthetic_noise=1.0):
    """(source, name, demos-factory, EM seeds) for every pair of demos; factories defer the recording."""
    out = []
    k = synthetic_noise
    noise = {} if k == 1 else dict(force_noise_n=0.2 * k, teacher_noise_n=0.5 * k, velocity_noise=1e-3 * k,
                                   position_noise=2e-5 * k)
    if "sim" in sources:
        def sim_pair(s):
            from lmc_sim_bridge.teacher import run_demo_inprocess  # pybullet only when asked for
            return [run_demo_inprocess("valley_slide", i, s) for i in (0, 1)]
        out += [("sim", f"sim seed {s}", (lambda s=s: sim_pair(s)), (0, 1, 2)) for s in range(5)]
    if "synthetic" in sources:
        out += [("synthetic", f"synthetic seed {s}", (lambda s=s: valley_slide_demos(2, seed=s, **noise)), (0, 1))
                for s in range(8)]
    if "quasistatic" in sources:
        for i, cell in enumerate(valley_grid(grid)):
            out.append(("quasistatic", f"cell {i} {json.dumps(cell)}",
                        (lambda i=i, cell=cell: quasistatic_valley_pair(seed=i, **cell)), (0, 1)))
    if "bags" in sources:
        def bag_pair():
            from lmc_msgs_py.bags import read_demo
            root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "bags")
            return [read_demo(os.path.join(root, f"valley_slide_{i}")) for i in (0, 1)]
        out.append(("bags", "bags/valley_slide_0, _1", bag_pair, (0, 1, 2)))
    return out


def run_one(demos, em, params):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = segment_demos(demos, "auto", seed=em, **params)
    rows = []
    for d, sg in zip(demos, r["segments"]):
        ch = true_changes(d)
        tv = v_arrival(d)
        rows.append({"err": boundary_error(sg, ch[-1]), "err_contact": boundary_error(sg, ch[0]),
                     "err_v": None if tv is None else boundary_error(sg, tv),
                     "n_seg": len(sg), "labels": [s["phase"] for s in sg]})
    return {"K": int(r["n_phases"]), "K_hmm": int(r["criterion"]["n_hmm_phases"]), "rows": rows,
            "tau": float(r["criterion"]["tau"])}


def summarise(results, wall):
    rows = [row for res in results for row in res["rows"]]
    errs = np.array([row["err"] for row in rows])
    three = [row["n_seg"] == 3 and row["err"] < TOL_S and row["err_contact"] < TOL_S for row in rows]
    # the same with the last boundary at the intention change or at the contact-formation change (reaching
    # the V), which the 3-segment option may take for it
    three_v = [row["n_seg"] == 3 and row["err_contact"] < TOL_S and row["err_v"] is not None
               and min(row["err"], row["err_v"]) < TOL_S for row in rows]
    has_v = sum(row["err_v"] is not None for row in rows)
    same = [res["rows"][0]["labels"] == res["rows"][1]["labels"] for res in results]
    by_set = {}
    for res in results:
        by_set.setdefault(res["set"], set()).add(res["K"])
    counts = lambda vals: {str(k): int(v) for k, v in zip(*np.unique(vals, return_counts=True))}  # noqa: E731
    misses = [{"demos": res["set"], "em_seed": res["em"], "labels": [r["labels"] for r in res["rows"]],
               "errors_ms": [round(1e3 * r["err"], 1) for r in res["rows"]]}
              for res in results if any(r["err"] >= TOL_S for r in res["rows"])
              or res["rows"][0]["labels"] != res["rows"][1]["labels"]]
    return {"runs": len(results), "demos": len(rows), "within_0.1s": int(np.sum(errs < TOL_S)),
            "median_ms": round(1e3 * float(np.median(errs)), 1), "max_ms": round(1e3 * float(np.max(errs)), 1),
            "same_labels": int(sum(same)), "K": counts([res["K"] for res in results]),
            "K_hmm": counts([res["K_hmm"] for res in results]),
            "K_stable_sets": int(sum(len(v) == 1 for v in by_set.values())), "sets": len(by_set),
            "segments_per_demo": counts([row["n_seg"] for row in rows]),
            "three_segments_both_within_0.1s": int(sum(three)),
            "three_segments_contact_and_intention_or_v_within_0.1s": int(sum(three_v)),
            "demos_with_v_arrival": int(has_v),
            "tau_median": round(float(np.median([res["tau"] for res in results])), 1),
            "wall_s": round(wall, 1), "misses": misses}


def invariance(params, grid, progress):
    """Segment counts under force x0.5 / x2 and 500 -> 100 Hz: runs where any count changes."""
    pairs = [(f"synthetic seed {s}", valley_slide_demos(2, seed=s)) for s in range(8)]
    pairs += [(f"quasistatic cell {i}", quasistatic_valley_pair(seed=i, **cell))
              for i, cell in enumerate(valley_grid(grid)) if cell["rate_hz"] == 500.0]
    changed, rows = 0, []
    for n, (name, demos) in enumerate(pairs):
        base = [r["n_seg"] for r in run_one(demos, 0, params)["rows"]]
        variants = {"force x0.5": [scaled(d, 0.5) for d in demos], "force x2": [scaled(d, 2.0) for d in demos],
                    "100 Hz": [scaled(d, 1.0, 5) for d in demos]}
        got = {k: [r["n_seg"] for r in run_one(v, 0, params)["rows"]] for k, v in variants.items()}
        bad = {k: v for k, v in got.items() if v != base}
        changed += bool(bad)
        rows.append({"demos": name, "segments": base, **({"changed": bad} if bad else {})})
        progress(n + 1, len(pairs), f"invariance {name}")
    return {"runs": len(pairs), "runs_changed": changed, "rows": rows}


def markdown(summary):
    head = ("| source | runs / demos | intention boundary within 0.1 s | median / max (ms) | same labels both "
            "plates | K (final; HMM) | K stable over EM seeds | segments per demo | 3 segments: contact and "
            "intention change within 0.1 s | 3 segments: contact, and intention change or V arrival, within 0.1 s "
            "| τ median | wall (s) |")
    lines = [head, "|" + "---|" * 12]
    for src, s in summary["sources"].items():
        d = s["demos"]
        lines.append(
            f"| {src} | {s['runs']} / {d} | {s['within_0.1s']}/{d} ({100 * s['within_0.1s'] / d:.0f} %) | "
            f"{s['median_ms']:g} / {s['max_ms']:g} | {s['same_labels']}/{s['runs']} | "
            f"{', '.join(f'{k}: {v}' for k, v in s['K'].items())}; "
            f"{', '.join(f'{k}: {v}' for k, v in s['K_hmm'].items())} | {s['K_stable_sets']}/{s['sets']} | "
            f"{', '.join(f'{k}: {v}' for k, v in s['segments_per_demo'].items())} | "
            f"{s['three_segments_both_within_0.1s']}/{d} | "
            + (f"{s['three_segments_contact_and_intention_or_v_within_0.1s']}/{s['demos_with_v_arrival']}"
               if s["demos_with_v_arrival"] else "–")
            + f" | {s['tau_median']:g} | {s['wall_s']:g} |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("params", nargs="?", default="{}", help="JSON overrides of multiphase.DEFAULTS")
    ap.add_argument("--sources", default=",".join(SOURCES), help=f"comma-separated subset of {SOURCES}")
    ap.add_argument("--grid", choices=("full", "small"), default="full", help="quasistatic grid (72 / 24 cells)")
    ap.add_argument("--invariance", action="store_true", help="also the force-scale / resampling check")
    ap.add_argument("--synthetic-noise", type=float, default=1.0,
                    help="scale of the synthetic demos' teacher, velocity, F/T and position noise")
    ap.add_argument("--json", default=None, help="write the summary there instead of stdout")
    ap.add_argument("--markdown", action="store_true", help="print the table (Markdown) on stderr at the end")
    a = ap.parse_args(argv)
    params = json.loads(a.params)
    sources = [s.strip() for s in a.sources.split(",") if s.strip()]
    unknown = sorted(set(sources) - set(SOURCES))
    if unknown:
        ap.error(f"unknown sources {unknown}; choose from {SOURCES}")
    grid = GRID if a.grid == "full" else SMALL_GRID
    sets = demo_sets(sources, grid, a.synthetic_noise)
    total = sum(len(em) for *_, em in sets)
    t0 = time.perf_counter()

    def progress(done, of, what):
        el = time.perf_counter() - t0
        left = el / done * (of - done)
        print(f"[{done}/{of}] {what} | {el / 60:.1f} min elapsed, ~{left / 60:.1f} min left", file=sys.stderr,
              flush=True)

    results, walls, done = {}, {}, 0
    for src, name, make, ems in sets:
        ts = time.perf_counter()
        demos = make()
        for em in ems:
            res = run_one(demos, em, params)
            res.update({"set": name, "em": em})
            results.setdefault(src, []).append(res)
            done += 1
            ok = all(r["err"] < TOL_S for r in res["rows"]) and res["rows"][0]["labels"] == res["rows"][1]["labels"]
            progress(done, total, f"{name} em {em}: K={res['K']} {'ok' if ok else 'MISS'}")
        walls[src] = walls.get(src, 0.0) + time.perf_counter() - ts
    out = {"params": params, "grid": {k: list(v) for k, v in grid.items()}, "synthetic_noise": a.synthetic_noise,
           "sources": {src: summarise(res, walls[src]) for src, res in results.items()}}
    if a.invariance:
        t0 = time.perf_counter()  # the progress line restarts for this part
        out["invariance"] = invariance(params, grid, progress)
        out["invariance"]["wall_s"] = round(time.perf_counter() - t0, 1)
    out["wall_s"] = round(sum(walls.values()) + out.get("invariance", {}).get("wall_s", 0.0), 1)
    text = json.dumps(out, indent=1)
    if a.json:
        with open(a.json, "w") as fh:
            fh.write(text + "\n")
    else:
        print(text)
    if a.markdown:
        print(markdown(out), file=sys.stderr)


if __name__ == "__main__":
    main()
