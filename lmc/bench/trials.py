"""One execution trial in one process: the simulator's physics and the executor's own core, no DDS.

The loop is the lockstep protocol of the two nodes, step for step: the sim node publishes the robot state,
the executor node feeds it to :class:`~lmc_control.executor_core.ExecutorCore` and answers with one
``wrench_command``; the sim node then advances ``steps_per_command`` physics steps. Running the same
objects here (the sim node's :class:`~lmc_sim_bridge.sim_core.SimCore`, the executor node's core) gives the
same trajectory without DDS in between (a test checks it against the nodes).
"""
from __future__ import annotations

import time
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from lmc_control.baselines import make_controller
from lmc_control.executor_core import ExecutorCore
from lmc_msgs_py.names import FT_WRENCH, TCP_POSE, TCP_TWIST, WORLD_FRAME
from lmc_sim_bridge.physics import RobotSpec, World
from lmc_sim_bridge.sensor_noise import parse_noise
from lmc_sim_bridge.sim_core import SimCore
from lmc_sim_bridge.worlds import get_world, goal_test

FINISHED = ("done", "stopped", "fault")


@dataclass
class TrialResult:
    """Outcome of one trial (plain types, JSON-ready through :meth:`as_dict`)."""

    start: list
    success: bool
    time: float
    peak_force: float
    final_position: list
    state: str
    reason: str | None
    object_offset: list
    path: list = field(default_factory=list)
    switches: list = field(default_factory=list)
    contact_change: float | None = None

    def as_dict(self, with_path=False):
        d = {"start": self.start, "success": self.success, "time": round(self.time, 4),
             "peak_force": round(self.peak_force, 3), "final_position": self.final_position,
             "state": self.state, "reason": self.reason, "object_offset": self.object_offset}
        if self.switches:  # phase changes of a multi-phase policy: when, from -> to, filter or sequence
            d["switches"] = self.switches
        if self.contact_change is not None:  # the world's contact change, s from the start (CONTACT_CHANGE)
            d["contact_change"] = round(self.contact_change, 4)
        if with_path:
            d["path"] = self.path
        return d


SOFT_CONTACT = (1.0e4, 100.0)
"""``--soft``: contact stiffness (N/m) and damping (N s/m) of every static body (a compliant surface)."""


def interface_settings(command_interface="wrench", lag=0.0, delay=0.0, noise="off", soft=False, seed=0):
    """(robot_options, world_options) for :func:`run_trial` from the benchmark's interface options.

    Parameters
    ----------
    command_interface : {"wrench", "velocity"}
    lag, delay : float
        s: the velocity robot's first-order lag time constant and command delay.
    noise : str
        F/T noise preset (:func:`lmc_sim_bridge.sensor_noise.parse_noise`), ``"off"`` = none.
    soft : bool
        Soft contact (:data:`SOFT_CONTACT`) instead of rigid.
    seed : int
        Seed of the noise.
    """
    robot = {"command_interface": command_interface, "ft_noise": parse_noise(noise, seed=seed)}
    if command_interface == "velocity":
        robot.update(velocity_lag=float(lag), command_delay=float(delay))
    elif lag or delay:
        raise ValueError("--lag/--delay: only with --interface velocity")
    RobotSpec(**robot)  # a bad lag or delay is refused here, naming it, not in a worker
    world = {"contact_stiffness": SOFT_CONTACT[0], "contact_damping": SOFT_CONTACT[1]} if soft else {}
    return robot, world


CONTACT_CHANGE = {"valley_slide": "both plates touch the tool (it is in the V)",
                  "coupler": "the tool touches the bore floor"}
"""The contact change the task's phase change follows, per world: the ground truth a switch is timed against."""


def contact_change_test(sim, robot):
    """``f() -> bool``: the world's :data:`CONTACT_CHANGE` has happened (PyBullet contact points of the tool),
    or None for a world without one."""
    kind = sim.spec.geometry.get("kind")
    if kind == "valley_slide":
        bodies = {sim.body_ids[0], sim.body_ids[1]}  # the two plates
        need = 2
    elif kind == "coupler":
        bodies = {sim.body_ids[i] for i, b in enumerate(sim.spec.bodies) if b.shape == "cylinder"}  # the floor
        need = 1
    else:
        return None
    client = sim.client

    def test():
        touched = {cp[2] for cp in client.getContactPoints(bodyA=robot.body, linkIndexA=robot.tool_link)}
        return len(touched & bodies) >= need
    return test


def feed_state(core, state, stamp):
    """Hand one robot state to the executor core exactly as the executor node does with the sim's messages."""
    core.feed(TCP_POSE, stamp, WORLD_FRAME, stamp, state.position_world, state.quat_xyzw)
    core.feed(TCP_TWIST, stamp, WORLD_FRAME, stamp, state.linear_velocity_world, state.angular_velocity_world)
    core.feed(FT_WRENCH, stamp, WORLD_FRAME, stamp, state.force_world, state.torque_world)


def _clock(seconds):
    m, s = divmod(int(round(seconds)), 60)
    return f"{m}:{s:02d}" if m < 60 else f"{m // 60}:{m % 60:02d}:{s:02d}"


DASK_ENV = {"distributed.worker.daemon": False, "distributed.admin.system-monitor.gil.enabled": False}
"""Dask settings for the benchmark's workers: they may start processes of their own (a bench's demos), and
no GIL sampler runs beside the physics."""

_DASK = []  # the scheduler address while use_dask() is active ("" = a LocalCluster on 127.0.0.1)

_WATCH = []  # the state publisher while use_watch() is active


@contextmanager
def use_watch(publisher):
    """Inside, :func:`run_lockstep` hands every state to ``publisher(t, state, status, policy)`` (e.g.
    :class:`lmc.watch.StatePublisher`, which ``lmc watch`` shows) and :func:`run_jobs` runs its trials one
    after the other in this process, so one page follows them."""
    _WATCH.append(publisher)
    try:
        yield
    finally:
        _WATCH.pop()


@contextmanager
def use_dask(address=""):
    """Inside, :func:`run_jobs` runs its trials as Dask tasks: on the scheduler at ``address`` (e.g.
    ``tcp://10.0.0.5:8786``, a ``dask scheduler`` with ``dask worker`` processes on any machines), or on a
    ``LocalCluster`` of ``workers`` one-thread worker processes bound to 127.0.0.1 when ``address`` is ""."""
    _DASK.append(str(address or ""))
    try:
        yield
    finally:
        _DASK.pop()


def _dask_results(fn, jobs, workers, address):
    """``(index, fn(jobs[index]))`` as Dask finishes them (any order)."""
    import logging

    import dask
    from distributed import Client, LocalCluster, as_completed

    with dask.config.set(DASK_ENV):
        if address:
            cluster = None
            client = Client(address)
        else:
            # loopback only, no dashboard (nothing listens beyond this machine, nothing is fetched); the
            # workers' logs stay quiet (a worker's heartbeat racing the shutdown logs a harmless traceback)
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address=None, silence_logs=logging.CRITICAL)
            client = Client(cluster)
        try:
            futures = client.map(fn, jobs, pure=False)
            index = {f.key: i for i, f in enumerate(futures)}
            for f in as_completed(futures):
                yield index[f.key], f.result()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()


def run_jobs(fn, jobs, workers, say, tag):
    """Run independent trials, in worker processes when ``workers`` > 1 (each builds its own physics client),
    or as Dask tasks inside :func:`use_dask`.

    ``fn(job) -> (label, result)`` must be a module-level function; ``result`` a dict with ``success``,
    ``reason`` and ``time``. Returns ``{label: [result, ...]}`` in job order, the same as a serial run (a
    Dask run too: its results are put back in job order). ``say`` gets one progress line per finished
    trial, prefixed ``[tag]``; where a person watches (:mod:`lmc.progress`) a bar with the count and the time
    left stays below those lines.
    """
    from lmc import progress

    t0 = time.perf_counter()
    done = [0]
    with progress.bar(len(jobs), tag) as bar:
        tell = bar.write if bar.drawn else say

        def record(label, r):
            done[0] += 1
            elapsed = time.perf_counter() - t0
            left = elapsed / done[0] * (len(jobs) - done[0])  # trials of one bench take about the same time
            tell(f"[{tag}] {done[0]}/{len(jobs)} {label}: {'ok' if r['success'] else 'FAIL'} "
                 f"({r['reason']}, {r['time']:.1f} s) -- {_clock(elapsed)} elapsed, "
                 f"about {_clock(left)} left")
            bar.update()
        if _DASK and not _WATCH:
            by_index = {}
            for i, (label, r) in _dask_results(fn, jobs, max(1, workers), _DASK[-1]):
                by_index[i] = (label, r)
                record(label, r)
            ordered = [by_index[i] for i in range(len(jobs))]
        elif workers > 1 and len(jobs) > 1 and not _WATCH:
            ordered = []
            with ProcessPoolExecutor(max_workers=workers) as pool:
                for label, r in pool.map(fn, jobs):
                    ordered.append((label, r))
                    record(label, r)
        else:
            ordered = []
            for job in jobs:
                label, r = fn(job)
                ordered.append((label, r))
                record(label, r)
    results = {}
    for label, r in ordered:
        results.setdefault(label, []).append(r)
    return results


def run_lockstep(sim, robot, core, *, max_time, settle_time=0.3, steps_per_command=2, observe=None,
                 sim_core=None):
    """Drive ``core`` (an ExecutorCore) against ``robot`` in ``sim`` exactly as the two nodes do in lockstep.

    Every cycle: the robot state goes to the core as the three feedback messages would, the core's wrench is
    the answer to that state, and the world advances ``steps_per_command`` physics steps. Stops
    ``settle_time`` sim seconds after the core reports done (holding), at once on a fault or stop, or after
    ``max_time`` sim seconds.

    Parameters
    ----------
    observe : callable (k, RobotState) -> None, optional
        Called with every state before it is fed (cycle index k), e.g. to log the path.
    sim_core : SimCore, optional
        The lockstep simulator around ``sim`` (default: a new one with ``steps_per_command``); pass one to
        read what it tracks afterwards, e.g. ``sim_core.channels[robot.index].peak_force``.

    Returns
    -------
    t0 : float
        Sim time at the start, s.
    done_at : float or None
        Sim time the core first finished (done, stopped or fault), s.
    """
    lock = sim_core
    if lock is None:
        lock = SimCore(sim, lockstep=True, steps_per_command=steps_per_command)
    t0 = sim.t
    core.start(t0)
    lock.start()  # publishes the state at t0
    k, done_at = 0, None
    while True:
        s = robot.state()
        if observe is not None:
            observe(k, s)
        if _WATCH:
            # the status is built only when the publisher's rate limit lets a sample out
            _WATCH[-1](sim.t, s, core.status, getattr(core.runner, "policy", None))
        feed_state(core, s, sim.t)
        wrench = core.step(sim.t)
        if core.state in FINISHED and done_at is None:
            done_at = sim.t
        stop = ((done_at is not None and (core.state != "done" or sim.t - done_at >= settle_time))
                or sim.t - t0 >= max_time)
        # the answer to the newest state steps the world; the last one answers no state (commanded, no step)
        send = lock.twist if getattr(core, "command_interface", "wrench") == "velocity" else lock.command
        send(robot.index, wrench, None if stop else lock.last_pub_ns)
        if stop:
            break
        k += 1
    return t0, done_at


def run_trial(world, policy, start_position, start_quat_xyzw=None, *, method="lmc", demos=None,
              object_offset=(0.0, 0.0, 0.0), max_time=25.0, settle_time=0.3, steps_per_command=2,
              max_force=80.0, path_every=20, execution=None, robot_options=None, world_options=None):
    """Run one policy (or baseline) from one start pose and judge it against the world's success test.

    Parameters
    ----------
    world : str
        World name (``lmc_sim_bridge.worlds``).
    policy : dict
        Validated lmc-policy/1 dict.
    start_position : array, shape (3,)
        TCP start position, world frame, m.
    start_quat_xyzw : array, shape (4,), optional
        TCP start orientation (default: the world's start orientation).
    method : str
        Which controller runs the phases (``lmc_control.baselines.ALL_METHODS``: ``lmc``, ``replay``, ``dmp``,
        ``stiff``, ``replay+compliance``, ``dmp+compliance``, the oracle ``dmp-oracle``).
    demos : list of Demo, optional
        Needed by ``replay`` and ``dmp``.
    object_offset : (dx, dy, dyaw)
        Perturbation of the task object, m, m, rad; unknown to every method.
    max_time : float
        Sim seconds before the trial counts as a timeout.
    settle_time : float
        Sim seconds the controller keeps holding after it reports done, before judging "settled".
    robot_options : dict, optional
        :class:`~lmc_sim_bridge.physics.RobotSpec` fields, e.g. ``{"command_interface": "velocity",
        "velocity_lag": 0.1, "ft_noise": NoiseSpec(...)}``; the executor commands the robot's interface.
    world_options : dict, optional
        :class:`~lmc_sim_bridge.physics.World` options, e.g. ``{"contact_stiffness": 1e4,
        "contact_damping": 100}``.
    """
    spec = get_world(world, object_offset=tuple(object_offset))
    overrides = dict(execution or {})
    factory = None
    if method != "lmc":
        def factory(phase, **kw):
            return make_controller(method, phase, demos=demos, object_offset=tuple(object_offset),
                                   pivot=get_world(world).geometry.get("pivot"), **kw)
    robot_spec = RobotSpec(**(robot_options or {}))
    with World(spec, robots=(robot_spec,), **(world_options or {})) as sim:
        robot = sim.robots[0]
        quat = spec.start.quat_xyzw if start_quat_xyzw is None else start_quat_xyzw
        robot.reset(np.asarray(start_position, float), np.asarray(quat, float))
        # the sim's F/T sensor sits at the flange: a wrist centre of compliance is there
        core = ExecutorCore(policy, lockstep=True, max_force=max_force, controller_factory=factory,
                            command_interface=robot_spec.command_interface,
                            wrist_offset=(0.0, 0.0, -robot.tcp_offset), **overrides)
        # the sim node's core: the lockstep protocol, and the peak force filtered as the node does
        lock = SimCore(sim, lockstep=True, steps_per_command=steps_per_command)
        path = []
        touched = contact_change_test(sim, robot)
        change = []

        def observe(k, s):
            if k % path_every == 0:
                path.append([round(float(v), 5) for v in s.position_world])
            if touched is not None and not change and touched():
                change.append(sim.t)
        t0, done_at = run_lockstep(sim, robot, core, max_time=max_time, settle_time=settle_time,
                                   observe=observe, sim_core=lock)
        peak = lock.channels[robot.index].peak_force
        s = robot.state()
        speed = float(np.linalg.norm(s.linear_velocity_world))
        success = core.state in ("done", "running") and goal_test(spec, s.position_world, speed, s.quat_xyzw,
                                                                  float(np.linalg.norm(s.angular_velocity_world)))
        reason = core.runner.current.reason if core.state == "done" else (core.last_fault or "timeout")
        return TrialResult(start=[float(v) for v in start_position], success=bool(success),
                           time=float((done_at or sim.t) - t0), peak_force=float(peak),
                           final_position=[round(float(v), 5) for v in s.position_world], state=core.state,
                           reason=reason, object_offset=[float(v) for v in object_offset], path=path,
                           switches=[{**sw, "t": round(float(sw["t"]) - t0, 4)}
                                     for sw in getattr(core.runner, "switches", [])],
                           contact_change=float(change[0] - t0) if change else None)
