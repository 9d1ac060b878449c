"""Simulator step rate: raw ``stepSimulation`` vs. ``World.step`` for one robot sliding in the valley.

Not a test. Run: ``python benchmarks/bench_sim.py [--steps N] [--json PATH]``. Prints steps/s, real-time
factor and the ratio to the raw rate, for control at 1 kHz and at 500 Hz (torques re-applied for two 1 ms
steps). Raw is the same motion without the control: the torques a controlled run applied, replayed step by
step into a fresh world (it ends where the controlled run did), timed in turn with World.step;
``raw_step_constant_torque`` holds the first torques instead, and that arm leaves the plate. Then the
in-process teacher demo rate and the peg_hole effective clearance. ``query_floor_control_*`` times the replay
and the PyBullet queries World.step makes in one loop: with no Python work, the ceiling of World.step's
ratio to raw; ``teacher_demo.real_time_factor_ceiling`` the demo's with its world built and its steps
at that rate. CPU time (``time.process_time``) is
reported next to wall time because the machine may be shared; ``--json`` writes the same figures (and
``os.getloadavg()`` at the start and the end) to a file.
"""
from __future__ import annotations

import argparse
import functools
import json
import math
import os
import time
from pathlib import Path

import numpy as np
import pybullet

from lmc_msgs_py.rotations import quat_to_matrix_tuple
from lmc_sim_bridge.physics import World
from lmc_sim_bridge.teacher import run_demo_inprocess
from lmc_sim_bridge.worlds import TOOL_DOWN, get_world


def _on_plate(world):
    g = world.task_geometry()
    n = np.array(g["plate_normals"][0])
    up = np.array([math.sqrt(0.5), 0, math.sqrt(0.5)])
    return np.array(g["bottom_point"]) + 0.075 * up + n * (world.spec.tool.radius + 0.0003)


def _sliding_world(control_period=1):
    w = World("valley", control_period=control_period)
    r = w.robots[0]
    r.reset(_on_plate(w), TOOL_DOWN)
    # push down with damping: the tool slides down the plate at ~0.02 m/s for the whole run
    r.set_wrench_command([0.0, 0.0, -10.0, 0, 0, 0])
    r.spec.lin_damping = 250.0
    w.step(50)
    return w, r


def _bound_calls(w, r):
    """setJointMotorControlArray (torques) and stepSimulation bound to the client id (going through
    BulletClient.__getattr__ costs ~5 us a call)."""
    cid = w.client._client
    return (functools.partial(pybullet.setJointMotorControlArray, r.body, r.joints, pybullet.TORQUE_CONTROL,
                              physicsClientId=cid),
            functools.partial(pybullet.stepSimulation, physicsClientId=cid))


def controlled_torques(steps, control_period=1):
    """The joint torques World.step applies at each of ``steps`` steps of the sliding scene, and the tool
    position at the end (the replay's check)."""
    w, r = _sliding_world(control_period)
    taus = []
    for _ in range(steps):
        w.step(1)
        taus.append(r._tau)
    p = tuple(r._p)
    w.close()
    return taus, p


def bench_raw(taus, p_end, control_period=1):
    """Bare loop on the same scene and the same motion: the torques of a controlled run (``taus``) set and
    stepped, nothing else. The tool ends where the controlled run's did (checked), so the two rates compare
    the same physics: contacts, solver work and all."""
    w, r = _sliding_world(control_period)
    set_torques, step = _bound_calls(w, r)
    p_start = r._p
    t0, c0 = time.perf_counter(), time.process_time()
    for tau in taus:
        set_torques(forces=tau)
        step()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    r._read()
    off, slid = np.linalg.norm(np.subtract(r._p, p_end)), np.linalg.norm(np.subtract(p_end, p_start))
    if off > 1e-4 * slid:  # bit for bit at 1 ms; at 2 ms within ~1e-9 m (the queries' order differs)
        raise RuntimeError(f"bench_sim: the replayed torques ended {off:.3g} m from the controlled run's end")
    w.close()
    n = len(taus)
    return n / wall, n / cpu


def bench_query_floor(taus, control_period=1):
    """The replay of :func:`bench_raw` plus the PyBullet queries World.step makes per control step (joint
    states with the F/T joint, the tool link's state, the Jacobian, gravity + Coriolis, the mass matrix every
    ``null_refresh`` steps), their answers unused, each part timed inside the same loop: the time per step
    of the physics and of the queries from the same iterations, so that a drift of the machine's speed
    hits both alike. ``step / (step + queries)`` is the ratio to raw World.step would reach with no Python
    work at all.

    Returns
    -------
    (step_us, queries_us) : tuple of float
        µs per step (wall) in ``stepSimulation`` + setting the torques, and in the queries.
    """
    w, r = _sliding_world(control_period)
    set_torques, step = _bound_calls(w, r)
    mass_matrix = functools.partial(pybullet.calculateMassMatrix, r.body, physicsClientId=w.client._client)
    q, zeros, local, every = list(r._q), r._zeros7, r._tcp_local, w.null_refresh
    clock = time.perf_counter
    t_step = t_query = 0.0
    for k, tau in enumerate(taus):
        t0 = clock()
        set_torques(forces=tau)
        step()
        t1 = clock()
        if k % control_period == 0:
            r._getJointStates()
            r._getLinkState()
            r._calculateJacobian(local, q, zeros, zeros)
            r._calculateInverseDynamics(q, zeros, zeros)
            if k % (every * control_period) == 0:
                mass_matrix(q)
        t_step += t1 - t0
        t_query += clock() - t1
    w.close()
    n = len(taus)
    return 1e6 * t_step / n, 1e6 * t_query / n


def world_setup_s(repeat=3):
    """s to build the valley world and reset the arm to a start pose (the IK): what every in-process demo
    pays before its first step (best of ``repeat``)."""
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        w = World("valley")
        w.robots[0].reset(_on_plate(w), TOOL_DOWN)
        best = min(best, time.perf_counter() - t0)
        w.close()
    return best


def bench_raw_constant(steps):
    """The first step's torques held constant for ``steps`` steps: with no control the arm leaves the plate
    after ~2 s and flails in free space, cheaper physics than the controlled scene's (kept for comparison
    with earlier figures)."""
    w, r = _sliding_world()
    tau = r._tau
    set_torques, step = _bound_calls(w, r)
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        set_torques(forces=tau)
        step()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    w.close()
    return steps / wall, steps / cpu


def bench_world(steps, control_period):
    w, r = _sliding_world(control_period)
    p0 = r.state().position_world.copy()
    t0, c0 = time.perf_counter(), time.process_time()
    w.step(steps)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    moved = np.linalg.norm(r.state().position_world - p0)
    F = r.state().force_world
    w.close()
    return steps / wall, steps / cpu, moved, float(np.linalg.norm(F))


def bench_demo():
    t0, c0 = time.perf_counter(), time.process_time()
    d = run_demo_inprocess("valley", 0, seed=3)
    return d.meta["duration"], time.perf_counter() - t0, time.process_time() - c0


def measure_clearance(n_dirs=8, depth=0.030, probe=0.025):
    """Peg tip ``depth`` deep in the hole, pushed sideways (2 N, held vertical) toward ``n_dirs`` directions;
    the effective radial clearance is half the travel, between opposite walls, of the axis point ``probe``
    above the tip (on the cylindrical part: the rounded tip is 16.5 mm long). Geometric: 0.25 mm."""
    spec = get_world("peg_hole")
    g = spec.geometry
    w = World(spec)
    r = w.robots[0]
    c = np.array(g["hole_center"])
    r.reset(c + np.array([0, 0, -depth]), TOOL_DOWN)
    travel = []
    for k in range(n_dirs):
        a = 2 * math.pi * k / n_dirs
        u = np.array([math.cos(a), math.sin(a), 0.0])
        ext = []
        for sgn in (1, -1):
            for _ in range(300):
                s = r.state()
                z = _tool_z(s.quat_xyzw)
                r.set_wrench_command(list(sgn * 2.0 * u - 60 * s.linear_velocity_world)
                                     + list(20.0 * np.cross(z, [0, 0, -1.0]) - 1.0 * s.angular_velocity_world))
                w.step(1)
            s = r.state()
            ext.append((s.position_world - probe * _tool_z(s.quat_xyzw) - c) @ u)
        travel.append(ext[0] - ext[1])
    w.close()
    return np.array(travel) / 2, g["clearance"]


def _tool_z(q):
    """The tool axis (+z of the tool frame), world frame, of the TCP orientation ``q`` (quat_xyzw)."""
    return np.array(quat_to_matrix_tuple(q))[:, 2]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--repeat", type=int, default=3, help="best of this many runs")
    ap.add_argument("--json", default=None, help="also write the figures to this file as JSON")
    args = ap.parse_args()
    out = {"load_average": {"start": os.getloadavg()[0]}, "steps": args.steps, "repeat": args.repeat}
    best = lambda runs: tuple(max(col) for col in zip(*runs))  # noqa: E731 (best of the repeats)
    const_wall, const_cpu = best([bench_raw_constant(args.steps) for _ in range(args.repeat)])
    out["raw_step_constant_torque"] = {"steps_per_s_wall": const_wall, "steps_per_s_cpu": const_cpu}
    print(f"raw stepSimulation, constant torques (the arm leaves the plate): {const_wall:8.0f} steps/s wall")
    for cp in (1, 2):
        taus, p_end = controlled_torques(args.steps, cp)
        runs = []
        for _ in range(args.repeat):  # raw, World.step and the floor in turn: a drift hits all alike
            runs.append(bench_raw(taus, p_end, cp) + bench_world(args.steps, cp) + bench_query_floor(taus, cp))
        raw_wall, raw_cpu, sw, sc = best([run[:4] for run in runs])
        moved, F = runs[-1][4:6]
        step_us, query_us = min(run[6] for run in runs), min(run[7] for run in runs)
        ceiling = step_us / (step_us + query_us)
        if cp == 1:
            out["raw_step"] = {"steps_per_s_wall": raw_wall, "steps_per_s_cpu": raw_cpu}
        print(f"control every {cp} ms: raw (the same torques replayed) {raw_wall:8.0f} steps/s wall; "
              f"World.step {sw:8.0f} steps/s wall ({sw / 1000:5.1f}x real time, "
              f"{100 * sw / raw_wall:4.0f} % of raw), "
              f"{sc:8.0f} cpu ({100 * sc / raw_cpu:4.0f} % of raw); slid {1e3 * moved:.0f} mm, |F| {F:.2f} N")
        out[f"world_step_control_{cp}ms"] = {"steps_per_s_wall": sw, "steps_per_s_cpu": sc,
                                             "real_time_factor": sw / 1000, "ratio_to_raw": sw / raw_wall,
                                             "ratio_to_raw_cpu": sc / raw_cpu, "slid_m": moved, "force_n": F,
                                             "raw_steps_per_s_wall": raw_wall, "raw_steps_per_s_cpu": raw_cpu}
        print(f"control every {cp} ms: the step {step_us:5.1f} us, the queries World.step needs {query_us:5.1f} us "
              f"per step: with no Python work {100 * ceiling:4.0f} % of raw (the ceiling of its ratio)")
        out[f"query_floor_control_{cp}ms"] = {"step_us": step_us, "queries_us": query_us,
                                              "ratio_to_raw": ceiling}
    dur, wall, cpu = bench_demo()
    print(f"valley demo in-process (teacher at 500 Hz): {dur:.2f} s sim in {wall:.2f} s wall "
          f"({dur / wall:.1f}x), {cpu:.2f} s cpu ({dur / cpu:.1f}x)")
    setup = world_setup_s()
    f = out["query_floor_control_1ms"]
    # a fresh world, then the demo's steps with the physics and the queries only
    ceiling = dur / (setup + dur * 1000 * 1e-6 * (f["step_us"] + f["queries_us"]))
    print(f"  of which building the world and the start pose (IK) {setup:.3f} s; with the steps at the "
          f"query floor the demo would run at most {ceiling:.1f}x")
    out["teacher_demo"] = {"sim_s": dur, "wall_s": wall, "cpu_s": cpu, "real_time_factor": dur / wall,
                           "real_time_factor_cpu": dur / cpu, "world_setup_s": setup,
                           "real_time_factor_ceiling": ceiling}
    half, geo = measure_clearance()
    print(f"peg_hole effective clearance (radial, per direction): mean {1e3 * half.mean():.3f} mm, "
          f"min {1e3 * half.min():.3f}, max {1e3 * half.max():.3f} (geometric {1e3 * geo:.3f} mm)")
    out["peg_hole_clearance_m"] = {"mean": float(half.mean()), "min": float(half.min()), "max": float(half.max()),
                                   "geometric": geo}
    out["load_average"]["end"] = os.getloadavg()[0]
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
