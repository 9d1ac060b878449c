"""``lmc demo``: record -> learn -> execute from unseen starts, all through the real nodes; plots to a folder."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from lmc_sim_bridge.teacher import make_teacher
from lmc_sim_bridge.teaching import demo_rng
from lmc_sim_bridge.worlds import get_world


def _angle_deg(q1, q2):
    return float(np.rad2deg(2 * np.arccos(min(1.0, abs(float(np.dot(q1, q2)))))))


def unseen_starts(world, n, demo_starts):
    """``n`` start poses from the convergence grid, none of them a demonstration's: each is at least 10 mm or
    3 deg away from every demonstration start pose (position (3,), quat_xyzw (4,))."""
    from lmc.bench.convergence import start_grid

    grid = start_grid(world, 36)
    demo_starts = [(np.asarray(p, float), np.asarray(q, float)) for p, q in demo_starts]
    far = [(p, q) for p, q in grid
           if all(np.linalg.norm(p - dp) > 0.01 or _angle_deg(q, dq) > 3.0 for dp, dq in demo_starts)]
    idx = np.linspace(0, len(far) - 1, min(n, len(far))).round().astype(int)
    return [far[i] for i in idx]


def plot_executions(results, world, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 5))
    for r in results:
        p = np.asarray(r["path"])
        col = "tab:green" if r["success"] else "tab:red"
        if len(p):
            ax.plot(p[:, 0], p[:, 2], "-", color=col, lw=1)
        ax.plot(r["start"][0], r["start"][2], "o", color=col)
    ax.set_xlabel("x [m] (across the valley)")
    ax.set_ylabel("z [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(f"{world}: executions from unseen starts (green: success)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


DEFAULT_OUT = "lmc-demo-out"
"""The demo's output folder when none is given; when it holds files, the first new or empty one of
``lmc-demo-out-2``, ``-3``, ..."""


def _is_empty_dir(path):
    return path.is_dir() and next(path.iterdir(), None) is None


def demo_out_dir(out=None):
    """The folder the demo writes into: ``out`` when it is new or an empty folder, else FileExistsError (the
    demo never writes into a folder that holds anything, so it cannot replace or delete a user's file).
    ``out`` None: :data:`DEFAULT_OUT` in the current folder, or the first of ``lmc-demo-out-2``, ``-3``, ...
    that is new or empty, so a second run keeps the first run's output."""
    if out is not None:
        out = Path(out)
        if out.exists() and not out.is_dir():
            raise FileExistsError(f"--out: {out} is not a folder; expected a new or empty folder")
        if out.exists() and not _is_empty_dir(out):
            raise FileExistsError(f"--out: {out} is not empty; expected a new or empty folder (the demo "
                                  f"writes bags/, logs/, policy.yaml, results.json and PNGs, and replaces "
                                  f"nothing)")
        return out
    k = 1
    while True:
        out = Path(DEFAULT_OUT if k == 1 else f"{DEFAULT_OUT}-{k}")
        if not out.exists() or _is_empty_dir(out):
            return out
        k += 1


MAX_EXTRA_DEMOS = 2
"""Demonstrations ``lmc demo`` adds while the learner marks a compliant-axis count undetermined."""


def start_watch(world, policy_path, port, log_dir):
    """``lmc watch`` in its own process on this ROS domain, for ``--watch``: returns the Popen (its output in
    ``log_dir/watch.log``)."""
    import subprocess

    log_dir = Path(log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    log = open(log_dir / "watch.log", "w")
    try:
        return subprocess.Popen([sys.executable, "-m", "lmc", "watch", "--world", world, "--policy",
                                 str(policy_path), "--port", str(int(port))], stdout=log,
                                stderr=subprocess.STDOUT)
    finally:
        log.close()  # the child holds its own descriptor


def stop_watch(proc):
    if proc is not None and proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(10.0)
        except Exception:  # noqa: BLE001 -- a page that does not stop is killed
            proc.kill()


def run_demo(world="valley", out=None, seed=0, n_demos=2, n_starts=5, object_offset=(0.0, 0.0, 0.0),
             watch=None):
    """The whole pipeline on one world; returns the per-start results.

    ``watch``: a port; the run is then shown live by ``lmc watch`` on http://127.0.0.1:PORT (read-only).

    While the learner marks a compliant-axis count undetermined, one more demonstration is recorded (the
    teacher's next one), up to :data:`MAX_EXTRA_DEMOS`.

    ``out``: a new or empty folder (see :func:`demo_out_dir`; None picks a free ``lmc-demo-out*``)."""
    get_world(world)
    out = demo_out_dir(out)
    out.mkdir(parents=True, exist_ok=True)
    say = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
    say(f"[demo] writing into {out}/")
    watcher = None
    if watch is not None:
        watcher = start_watch(world, out / "policy.yaml", watch, out / "logs")
        say(f"[demo] live view: open http://127.0.0.1:{int(watch)} in a browser (read-only; it closes with the "
            f"demo)")
    try:
        return _run_demo(world, out, seed, n_demos, n_starts, object_offset, say)
    finally:
        stop_watch(watcher)


def _run_demo(world, out, seed, n_demos, n_starts, object_offset, say):
    from lmc_learning.pipeline import learn_from_bags
    from lmc_msgs_py.bags import read_demo
    from lmc_msgs_py.policy import policy_undetermined
    from lmc.execute import execute_over_dds
    from lmc.plots import plot_demo
    from lmc.record import record_demos

    bag_dir = out / "bags"
    say(f"[demo] 1/3 recording {n_demos} demonstrations of {world!r} (sim, teacher, recorder over DDS)")
    bags = record_demos(world, n_demos, bag_dir, seed=seed, log_dir=out / "logs")
    say("[demo] 2/3 learning")
    res = learn_from_bags(bags, out / "policy.yaml", plot_dir=out)
    # the learner says when the demonstrations do not settle the compliant axes: show it one more, as a
    # person would, up to MAX_EXTRA_DEMOS times (the executor refuses an undetermined policy)
    while (unsure := policy_undetermined(res.policy)) and len(bags) < n_demos + MAX_EXTRA_DEMOS:
        say(f"[demo] the learner is unsure of {', '.join(unsure)}: recording demonstration {len(bags) + 1}")
        bags += record_demos(world, 1, bag_dir, seed=seed, log_dir=out / "logs", first=len(bags))
        res = learn_from_bags(bags, out / "policy.yaml", plot_dir=out)
    for b in bags:
        plot_demo(read_demo(b), out / f"demo_{b.name}.png")
    print(res.summary)
    starts = unseen_starts(world, n_starts, [make_teacher(world, i, demo_rng(seed, i)).start_pose
                                                    for i in range(len(bags))])
    say(f"[demo] 3/3 executing the policy through lmc-executor from {len(starts)} unseen start poses")
    results = execute_over_dds(res.policy_path, world, starts, object_offset=object_offset, log_dir=out / "logs")
    print(f"\n{'start [m]':<26} {'result':<8} {'time s':>7} {'peak N':>7}  reason")
    for r in results:
        st = "[" + ", ".join(f"{v:+.3f}" for v in r["start"]) + "]"
        print(f"{st:<26} {'success' if r['success'] else 'FAILED':<8} {r['time']:>7.2f} {r['peak_force']:>7.1f}  "
              f"{r['reason']}")
    n_ok = sum(r["success"] for r in results)
    print(f"{n_ok}/{len(results)} unseen starts succeeded; outputs in {out}/")
    plot_executions(results, world, out / "executions.png")
    (out / "results.json").write_text(json.dumps(results, indent=1))
    return results
