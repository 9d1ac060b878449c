"""Stable stiffness and damping of eq. 2.4 against the velocity robot's lag, on rigid contact.

One LMC phase pushes the tool down onto the ``table`` world (desired direction -z at 3 cm/s, isotropic
translational stiffness K and damping D, leash 1 cm, so the held push is K * 1 cm) through the velocity
interface: ExecutorCore(command_interface="velocity") -> twist -> the velocity robot (joint servo, first-order
lag ``lag``), in lockstep, noise-free. A run is **stable** when the phase ends ``stalled`` (in contact, the TCP
slower than 3 mm/s for 0.5 s) within ``--max-time`` without the executor stopping on max_force (80 N): an
oscillating contact never stalls. Every (lag, K, D) of the grid is one run.

    python benchmarks/velocity_stability.py --workers 1 --json docs/velocity_stability.json \
        --plot docs/velocity_stability.png --table
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from lmc.bench.trials import run_jobs, run_lockstep
from lmc_control.executor_core import ExecutorCore
from lmc_sim_bridge.physics import RobotSpec, World
from lmc_sim_bridge.sim_core import SimCore
from lmc_sim_bridge.worlds import get_world

LAGS = (0.0, 0.05, 0.1, 0.2)
STIFFNESS = (300.0, 800.0, 2000.0)
DAMPING = (10.0, 20.0, 40.0, 80.0, 160.0, 320.0)


def press_policy(k, d):
    """One LMC phase: down onto the table, K and D isotropic (N/m, N s/m), leash 1 cm."""
    diag = lambda v: np.diag([v] * 3).tolist()  # noqa: E731
    return {"schema": "lmc-policy/1", "frame": "world", "source": {"bags": []}, "phases": [{
        "name": "press", "pitch": None,
        "translation": {"desired_direction": [0.0, 0.0, -1.0], "speed": 0.03, "compliant_axes": [],
                        "stiffness": diag(k), "damping": diag(d)},
        "rotation": {"desired_direction": None, "speed": 0.0, "compliant_axes": [], "stiffness": diag(20.0),
                     "damping": diag(2.0)},
        "execution": {"leash": 0.01, "timeout": 60.0}}]}


def one(job):
    """(label, result) of one (lag, K, D) run."""
    lag, k, d, max_time, servo = job
    spec = get_world("table")
    robot_spec = RobotSpec(command_interface="velocity", velocity_lag=lag, servo_bandwidth=servo)
    with World(spec, robots=(robot_spec,)) as sim:
        robot = sim.robots[0]
        robot.reset(np.asarray(spec.start.center, float), np.asarray(spec.start.quat_xyzw, float))
        core = ExecutorCore(press_policy(k, d), lockstep=True, max_force=80.0, command_interface="velocity")
        lock = SimCore(sim, lockstep=True, steps_per_command=2)
        forces = []
        t0, done_at = run_lockstep(sim, robot, core, max_time=max_time, sim_core=lock,
                                   observe=lambda i, s: forces.append(float(s.force_world[2])))
        reason = core.runner.current.reason if core.state == "done" else (core.last_fault or "timeout")
        stable = core.state == "done" and reason == "stalled"
        f_end = float(np.mean(forces[-100:]))
        f_osc = float(np.std(forces[-250:]))  # over the last 0.5 s (500 Hz)
        return "grid", {"lag": lag, "stiffness": k, "damping": d, "success": bool(stable), "reason": reason,
                        "time": float((done_at or sim.t) - t0),
                        "peak_force": round(float(lock.channels[robot.index].peak_force), 2),
                        "final_force_z": round(f_end, 3), "force_std_last_0.5s": round(f_osc, 3),
                        "held_push": round(k * 0.01, 3)}


def servo_stiffness(servo_bandwidth, force=10.0, seconds=1.5):
    """TCP stiffness of the holding velocity robot (zero twist) per world axis, N/m: a constant ``force`` (N)
    on the tool along x, y, z in turn (free world), the static deflection after ``seconds``."""
    import pybullet

    spec = get_world("free")
    out = []
    for axis in range(3):
        with World(spec, robots=(RobotSpec(command_interface="velocity", servo_bandwidth=servo_bandwidth),)) as w:
            r = w.robots[0]
            r.reset(np.asarray(spec.start.center, float), np.asarray(spec.start.quat_xyzw, float))
            p0 = np.array(r.tcp_position)
            f = [0.0, 0.0, 0.0]
            f[axis] = force
            for _ in range(int(seconds / w.dt)):
                w.client.applyExternalForce(r.body, r.tool_link, f, list(r.tcp_position), pybullet.WORLD_FRAME)
                w.step(1)
            out.append(round(float(force / abs(r.tcp_position[axis] - p0[axis])), 1))
    return out


def stable_ranges(results):
    """{lag: {K: [D stable, ...]}} of the grid."""
    out = {}
    for r in results:
        out.setdefault(r["lag"], {}).setdefault(r["stiffness"], [])
        if r["success"]:
            out[r["lag"]][r["stiffness"]].append(r["damping"])
    return out


def format_table(results):
    """Markdown: one row per lag, one column per K; each cell the stable D values (N s/m) of the grid."""
    ranges = stable_ranges(results)
    ks = sorted({r["stiffness"] for r in results})
    lines = ["| lag s | " + " | ".join(f"K = {k:g} N/m" for k in ks) + " |",
             "|---|" + "---|" * len(ks)]
    for lag in sorted(ranges):
        cells = []
        for k in ks:
            ds = sorted(ranges[lag][k])
            cells.append(", ".join(f"{d:g}" for d in ds) if ds else "none")
        lines.append(f"| {lag:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lags = sorted({r["lag"] for r in results})
    fig, axes = plt.subplots(1, len(lags), figsize=(3.2 * len(lags), 3.4), sharey=True, squeeze=False)
    for ax, lag in zip(axes[0], lags):
        for r in (x for x in results if x["lag"] == lag):
            ax.plot(r["damping"], r["stiffness"], "o" if r["success"] else "x", ms=8,
                    color="tab:green" if r["success"] else "tab:red")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(f"lag {lag:g} s")
        ax.set_xlabel("damping D [N s/m]")
    axes[0][0].set_ylabel("stiffness K [N/m]")
    fig.suptitle("eq. 2.4 on rigid contact (table): stable (green o) / unstable (red x)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--max-time", type=float, default=10.0, help="sim seconds per run")
    ap.add_argument("--json", default=None)
    ap.add_argument("--plot", default=None)
    ap.add_argument("--table", action="store_true", help="print the markdown table")
    ap.add_argument("--servo-bandwidth", type=float, default=RobotSpec.servo_bandwidth,
                    help="the joint servo's natural frequency, rad/s (0: PyBullet's rigid joint motors)")
    ap.add_argument("--lags", default=",".join(f"{v:g}" for v in LAGS), help="comma-separated lags, s")
    ap.add_argument("--stiffness", default=",".join(f"{v:g}" for v in STIFFNESS), help="comma-separated K, N/m")
    ap.add_argument("--damping", default=",".join(f"{v:g}" for v in DAMPING), help="comma-separated D, N s/m")
    ap.add_argument("--servo-stiffness", action="store_true",
                    help="only measure the holding robot's TCP stiffness per axis (N/m) and exit")
    a = ap.parse_args(argv)
    if a.servo_stiffness:
        print(f"servo_bandwidth {a.servo_bandwidth:g} rad/s: TCP stiffness x, y, z = "
              f"{servo_stiffness(a.servo_bandwidth)} N/m")
        return 0
    lags, ks, ds = ([float(v) for v in text.split(",") if v] for text in (a.lags, a.stiffness, a.damping))
    jobs = [(lag, k, d, a.max_time, a.servo_bandwidth) for lag in lags for k in ks for d in ds]
    results = run_jobs(one, jobs, a.workers, lambda m: print(m, file=sys.stderr, flush=True), "stability")["grid"]
    if a.table:
        print(format_table(results))
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"lags": lags, "stiffness": ks, "damping": ds,
                       "servo_bandwidth": a.servo_bandwidth, "results": results}, f, indent=1)
    if a.plot:
        plot(results, a.plot)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
