"""Input-driven vs state-driven vs fixed transitions on the same synthetic valley_slide demos.

For each seed: two demos (left and right plate). Reports, per transition model,
  * auto  : `select_n_phases` (K = 4 fitted, merged down by the information criterion),
  * K = 3 : plain EM with the true number of phases, no selection, no merging,
and, for the input-driven model, which K each criterion picks before merging (BIC with our full
parameter count, BIC with the thesis' p = K^2 + 2K - 1, AIC). Prints Markdown tables (docs/SEGMENTATION.md).

    /work/venv/bin/python benchmarks/compare_transitions.py [--seeds 5] [--noise 1] [--input-gain shared]
        [--ridge 0.1] [--sim]

``--input-gain`` / ``--ridge`` set the dynamics model (core defaults: per-phase gain, ridge 1e-3; the
segmentation's defaults: shared, 0.1). ``--sim``: the simulator's demos (``run_demo_inprocess``, one per
plate per seed) cut to their active window as ``segment_demos`` does, instead of the synthetic ones.
"""
import argparse
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import warnings  # noqa: E402

import numpy as np  # noqa: E402

from lmc_learning import hmm  # noqa: E402
from lmc_learning.multiphase import active_window, slice_demo  # noqa: E402
from lmc_learning.synthetic_phases import valley_slide_demos  # noqa: E402

TOL = 0.1  # s


def score_segmentation(model, demos):
    """Per-demo metrics of one fitted model."""
    rows = []
    for d in demos:
        segs = hmm.segments(model.predict(d), d.t)
        starts = np.array([s["t_start"] for s in segs[1:]])
        ch = np.flatnonzero(np.diff(np.asarray(d.phase)) != 0) + 1
        t_contact, t_change = (float(d.t[ch[0]]), float(d.t[ch[-1]]))
        true = np.array([t_contact, t_change])
        err = float(np.min(np.abs(starts - t_change))) if len(starts) else np.inf
        spurious = int(sum(np.min(np.abs(true - b)) > TOL for b in starts))
        online = hmm.segments(model.predict(d, method="filter"), d.t)
        o_starts = np.array([s["t_start"] for s in online[1:]])
        o_err = float(np.min(np.abs(o_starts - t_change))) if len(o_starts) else np.inf
        rows.append({"n_seg": len(segs), "err": err, "contact_found": bool(np.any(np.abs(starts - t_contact) < TOL)),
                     "spurious": spurious, "n_bound": len(starts), "labels": [s["phase"] for s in segs],
                     "online_err": o_err, "online_switches": len(o_starts)})
    return rows


def summarise(per_seed):
    rows = [r for seed_rows, _ in per_seed for r in seed_rows]
    errs = np.array([r["err"] for r in rows])
    n_b = sum(r["n_bound"] for r in rows)
    return {
        "K": sorted({k for _, k in per_seed}),
        "segs": np.mean([r["n_seg"] for r in rows]),
        "err_med": np.median(errs), "err_max": np.max(errs),
        "within": np.mean(errs < TOL),
        "contact": np.mean([r["contact_found"] for r in rows]),
        "overseg": sum(r["spurious"] for r in rows) / max(n_b, 1),
        "overseg_demos": np.mean([r["spurious"] > 0 for r in rows]),
        "online_err": np.median([r["online_err"] for r in rows]),
        "online_sw": np.mean([r["online_switches"] for r in rows]),
        "same": np.mean([seed_rows[0]["labels"] == seed_rows[1]["labels"] for seed_rows, _ in per_seed]),
    }


def fmt_ms(x):
    return "∞" if not np.isfinite(x) else f"{1000 * x:.0f}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--k-max", type=int, default=4)
    ap.add_argument("--noise", type=float, default=1.0,
                    help="scale of teacher, velocity, sensor and position noise (1 = the defaults)")
    ap.add_argument("--input-gain", choices=("phase", "shared"), default="phase")
    ap.add_argument("--ridge", type=float, default=1e-3)
    ap.add_argument("--sim", action="store_true", help="simulator demos instead of synthetic ones")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore", hmm.HMMConvergenceWarning)
    kw = {"input_gain": args.input_gain, "ridge": args.ridge}
    if args.sim:
        # the simulator (pybullet) is loaded only when its demos are asked for
        from lmc_sim_bridge.teacher import run_demo_inprocess

        def active(dm):
            return slice_demo(dm, *active_window(dm, 0.005, 50.0, 0.5), t_zero=False)

        data = {seed: [active(run_demo_inprocess("valley_slide", i, seed)) for i in (0, 1)]
                for seed in range(args.seeds)}
    else:
        d = dict(force_noise_n=0.2, teacher_noise_n=0.5, velocity_noise=1e-3, position_noise=2e-5)
        noise = {key: val * args.noise for key, val in d.items()}
        data = {seed: valley_slide_demos(2, seed=seed, **noise) for seed in range(args.seeds)}
    results = {}
    crit = {"bic (full count)": [], "bic (thesis count)": [], "aic": []}
    for mode in ("input", "state", "fixed"):
        auto, k3 = [], []
        for seed, demos in data.items():
            m = hmm.select_n_phases(demos, k_max=args.k_max, random_state=seed, transitions=mode, **kw)
            auto.append((score_segmentation(m, demos), m.n_phases_))
            if mode == "input":
                n_obs = m.n_samples_
                lls = {}
                for k in range(1, args.k_max + 1):
                    mk = hmm.InputDrivenARHMM(n_phases=k, random_state=seed, transitions=mode, **kw).fit(demos)
                    lls[k] = (mk.log_likelihood_, mk.n_parameters("full"), mk.n_parameters("thesis"))
                crit["bic (full count)"].append(min(lls, key=lambda k: -2 * lls[k][0] + lls[k][1] * np.log(n_obs)))
                crit["bic (thesis count)"].append(min(lls, key=lambda k: -2 * lls[k][0] + lls[k][2] * np.log(n_obs)))
                crit["aic"].append(min(lls, key=lambda k: -2 * lls[k][0] + 2 * lls[k][1]))
            m3 = hmm.InputDrivenARHMM(n_phases=3, random_state=seed, transitions=mode, **kw).fit(demos)
            k3.append((score_segmentation(m3, demos), 3))
        results[mode] = (summarise(auto), summarise(k3))

    src = "simulator" if args.sim else f"synthetic, noise x{args.noise:g}"
    print(f"{args.seeds} seeds x 2 demos (left, right), {src}, input_gain={args.input_gain}, ridge={args.ridge:g}; "
          f"boundary = plate -> bottom "
          f"(the intention change); tolerance {TOL} s\n")
    for title, idx in (("Auto (select_n_phases: K = %d merged down by the criterion)" % args.k_max, 0),
                       ("K = 3, no selection, no merging", 1)):
        print(f"**{title}**\n")
        print("| transitions | K chosen | segments / demo | boundary error median / max (ms) | within 0.1 s "
              "| contact boundary found | spurious boundaries | demos over-segmented | same labels both sides "
              "| online filter: error median (ms) / switches per demo |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        for mode, res in results.items():
            r = res[idx]
            print(f"| {mode} | {','.join(map(str, r['K']))} | {r['segs']:.1f} | {fmt_ms(r['err_med'])} / "
                  f"{fmt_ms(r['err_max'])} | {100 * r['within']:.0f} % | {100 * r['contact']:.0f} % | "
                  f"{100 * r['overseg']:.0f} % | {100 * r['overseg_demos']:.0f} % | {100 * r['same']:.0f} % | "
                  f"{fmt_ms(r['online_err'])} / {r['online_sw']:.1f} |")
        print()
    print("**K picked before merging (input-driven), per seed**\n")
    print("| criterion | K per seed |")
    print("|---|---|")
    for name, ks in crit.items():
        print(f"| {name} | {', '.join(map(str, ks))} |")


if __name__ == "__main__":
    main()
