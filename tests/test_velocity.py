"""Velocity-based impedance (eq. 2.4): the law, its refusals, the velocity robot in PyBullet (compliance D^-1 F,
delay, lag), the F/T noise model, soft contact, and a velocity run over loopback DDS matching the in-process
one."""
import json
import math

import numpy as np
import pybullet
import pytest

from _helpers import wait_until
from _lmc_pointmass import valley_phase, valley_policy
from lmc_control.executor_core import ExecutorCore
from lmc_control.impedance import impedance_force, impedance_torque, orientation_error
from lmc_control.lmc_controller import LMCController
from lmc_control.velocity import (check_damping, controller_damping, velocity_reference,
                                  velocity_reference_eq24)
from lmc_msgs_py.names import FT_WRENCH, TCP_POSE, TCP_TWIST, WORLD_FRAME
from lmc_sim_bridge.physics import RobotSpec, World, check_soft_contact
from lmc_sim_bridge.sensor_noise import FTNoise, NoiseSpec, parse_noise
from lmc_sim_bridge.worlds import get_world


def _spd(rng, low=5.0, high=80.0):
    """A random symmetric positive definite 3x3 matrix with eigenvalues in [low, high]."""
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q @ np.diag(rng.uniform(low, high, 3)) @ q.T


def _quat(rng):
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


# ------------------------------------------------------------------------------------------------ the law
def test_law_is_eq_2_4_to_1e12():
    """v + D^-1 (F_imp + F_m) against eq. 2.4 as printed (v_d, F_d, f_c = -F_m), 500 random full-matrix cases,
    translation and rotation."""
    rng = np.random.default_rng(24)
    worst = 0.0
    for _ in range(500):
        K, D = _spd(rng, 0.0, 800.0), _spd(rng)
        x, x_d, v, v_d = (rng.normal(scale=s, size=3) for s in (0.3, 0.3, 0.1, 0.1))
        F_m, F_d = rng.normal(scale=20.0, size=3), rng.normal(scale=5.0, size=3)
        K_o, D_o = _spd(rng, 0.0, 30.0), _spd(rng, 0.1, 3.0)
        q, q_d, w, w_d = _quat(rng), _quat(rng), rng.normal(size=3), rng.normal(size=3)
        T_m = rng.normal(size=3)
        # the impedance wrench of eq. 2.3 with a moving equilibrium (v_d, w_d) and the feed-forward F_d
        F_imp = impedance_force(x, v - v_d, x_d, K, D, F_d)
        T_imp = impedance_torque(q, w - w_d, q_d, K_o, D_o)
        got = velocity_reference(np.concatenate([F_imp, T_imp]), v, w, F_m, T_m, D, D_o)
        want_v = velocity_reference_eq24(x, x_d, v_d, K, D, -F_m, F_d)
        want_w = w_d + np.linalg.solve(D_o, K_o @ orientation_error(q_d, q) + T_m)
        err = np.abs(got - np.concatenate([want_v, want_w])) / (1.0 + np.abs(np.concatenate([want_v, want_w])))
        worst = max(worst, float(err.max()))
    assert worst < 1e-12, worst


def test_the_controllers_wrench_gives_eq_2_4_with_the_equilibrium_at_rest():
    """Through the LMC controller itself: the held equilibrium is damped against zero velocity, so the twist is
    eq. 2.4 with v_d = 0: D^-1 (K (x_d - x) + F_m)."""
    c = LMCController(valley_phase())
    c.reset([0.6, 0.0, 0.2], [1.0, 0.0, 0.0, 0.0], 0.0)
    x, v, F_m = np.array([0.601, 0.002, 0.199]), np.array([0.01, -0.02, 0.005]), np.array([1.0, -2.0, 3.0])
    w = c.update(0.002, x, [1.0, 0.0, 0.0, 0.0], v, np.zeros(3), F_m, np.zeros(3))
    assert not c.saturated
    d_f, d_o = controller_damping(c)
    got = velocity_reference(w, v, np.zeros(3), F_m, np.zeros(3), d_f, d_o)
    want = velocity_reference_eq24(x, c.position_d, np.zeros(3), c.trans["stiffness"], d_f, -F_m)
    np.testing.assert_allclose(got[:3], want, rtol=0, atol=1e-12)


@pytest.mark.parametrize("part", ["translation", "rotation"])
def test_a_damping_that_is_not_positive_definite_is_refused_naming_the_field(part):
    pol = valley_policy()
    pol["phases"][0][part]["damping"] = np.diag([0.0, 40.0, 40.0] if part == "translation"
                                                else [0.5, 0.0, 0.5]).tolist()
    ExecutorCore(pol)  # PSD: fine for the wrench interface (a free axis)
    with pytest.raises(ValueError, match=rf"phases\[0\]\.{part}\.damping: expected a positive definite"):
        ExecutorCore(pol, command_interface="velocity")
    with pytest.raises(ValueError, match="command_interface: expected one of wrench, velocity, got 'torque'"):
        ExecutorCore(valley_policy(), command_interface="torque")
    with pytest.raises(ValueError, match="symmetric"):
        check_damping([[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], "d")


def test_the_safe_command_is_a_zero_twist():
    core = ExecutorCore(valley_policy(), lockstep=True, command_interface="velocity")
    assert not core.step(0.0).any() and core.state == "idle"
    core.start(0.0)
    for k, fz in enumerate((0.0, 90.0, 90.0)):  # 90 N > max_force, two samples in a row: stop
        for topic, a, b in ((TCP_POSE, [0.6, 0.0, 0.2], [1.0, 0, 0, 0]), (TCP_TWIST, [0, 0, 0], [0, 0, 0]),
                            (FT_WRENCH, [0.0, 0.0, fz], [0, 0, 0])):
            core.feed(topic, 0.002 * k, WORLD_FRAME, 0.002 * k, a, b)
        twist = core.step(0.002 * k)
        if k == 1:  # one sample above max_force is no stop yet; the twist yields to the push (D^-1 F)
            assert core.state == "running" and twist[2] == pytest.approx(90.0 / 40.0, rel=0.05)
    assert not twist.any() and core.state == "stopped" and "max_force" in core.last_fault


# --------------------------------------------------------------------------------------- the sim robot
def _press_run(world, robot, core, force, seconds, steps_per_command=2):
    """Lockstep with an external force (world, N) on the tool at the TCP every physics step; returns the
    states fed to the core."""
    from lmc.bench.trials import feed_state

    r = world.robots[0]
    c = world.client
    core.start(world.t)
    states = []
    for _ in range(int(round(seconds / (world.dt * steps_per_command)))):
        s = r.state()
        states.append(s)
        feed_state(core, s, world.t)
        r.set_twist_command(core.step(world.t))
        for _ in range(steps_per_command):
            c.applyExternalForce(r.body, r.tool_link, list(force), list(r.tcp_position), pybullet.WORLD_FRAME)
            world.step(1)
    return states


def test_a_constant_force_along_a_compliant_axis_moves_the_tcp_at_D_inv_F():
    """Compliant along x (K_xx = 0, D_xx = 40 N s/m), no desired motion, 2 N along x: the TCP moves at
    2/40 m/s (within 2 %), the stiff axes hold."""
    phase = valley_phase()
    phase["translation"].update(desired_direction=None, speed=0.0)
    pol = valley_policy()
    pol["phases"] = [phase]
    spec = get_world("free")
    with World(spec, robots=(RobotSpec(command_interface="velocity"),)) as w:
        w.robots[0].reset(np.asarray(spec.start.center), np.asarray(spec.start.quat_xyzw))
        core = ExecutorCore(pol, lockstep=True, command_interface="velocity")
        states = _press_run(w, w.robots[0], core, (2.0, 0.0, 0.0), 1.5)
    late = states[len(states) // 2:]
    v = np.mean([s.linear_velocity_world for s in late], axis=0)
    f = np.mean([s.force_world for s in late], axis=0)
    assert core.state == "running"
    assert abs(v[0] - 2.0 / 40.0) < 0.02 * (2.0 / 40.0), (v, f)
    assert abs(f[0] - 2.0) < 0.02 * 2.0, f  # the sensor sees the push
    assert np.abs(v[1:]).max() < 0.02 * abs(v[0]), v


def _step_response(**robot):
    """TCP speed along x after a 0.05 m/s twist command at t = 0 in free space; (t, speed) arrays."""
    spec = get_world("free")
    with World(spec, robots=(RobotSpec(command_interface="velocity", **robot),)) as w:
        r = w.robots[0]
        r.reset(np.asarray(spec.start.center), np.asarray(spec.start.quat_xyzw))
        t0 = w.t
        r.set_twist_command([0.05, 0.0, 0.0, 0.0, 0.0, 0.0])
        ts, vs = [], []
        for _ in range(600):
            w.step(1)
            ts.append(w.t - t0)
            vs.append(r.state().linear_velocity_world[0])
    return np.array(ts), np.array(vs)


def _rise(t, v, frac):
    return float(t[np.argmax(v >= frac * 0.05)])


def test_the_velocity_robot_tracks_with_its_delay_and_lag():
    t, v0 = _step_response()
    _, vd = _step_response(command_delay=0.05)
    _, vl = _step_response(velocity_lag=0.1)
    assert abs(v0[-1] - 0.05) < 0.01 * 0.05  # tracks a constant twist
    assert np.abs(vd[t < 0.049]).max() < 0.01 * 0.05  # nothing before the delay
    assert abs(_rise(t, vd, 0.5) - _rise(t, v0, 0.5) - 0.05) < 0.003  # the same response, 50 ms later
    # a first-order lag of 0.1 s in series: the 63 % rise comes ~0.1 s later (the servo's own rise adds a bit)
    extra = _rise(t, vl, 0.632) - _rise(t, v0, 0.632)
    assert 0.08 < extra < 0.12, extra


def test_bad_velocity_settings_are_refused():
    for kw, words in (({"command_interface": "torque"}, "command_interface"), ({"velocity_lag": -0.1}, "velocity_lag"),
                      ({"command_delay": math.nan}, "command_delay"), ({"max_command_speed": 0.0}, "max_command_speed"),
                      ({"servo_torque_limit": (1.0,) * 6}, "servo_torque_limit")):
        with pytest.raises(ValueError, match=words):
            RobotSpec(**kw)
    with pytest.raises(ValueError, match="twist command: expected 6 finite numbers"):
        with World("free", robots=(RobotSpec(command_interface="velocity"),)) as w:
            w.robots[0].set_twist_command([0.0, math.inf, 0, 0, 0, 0])


# ---------------------------------------------------------------------------------- noise and contact
def test_noise_preset_seeded_white_and_drift():
    spec = parse_noise("1N+4%", seed=3)
    assert spec == NoiseSpec(1.0, 0.04, 1.0, 3) and parse_noise("off") is None and parse_noise(" 0.5 N + 2 % ").drift == 0.02
    for bad in ("1N", "4%", "loud", "1N+4"):
        with pytest.raises(ValueError, match="expected 'off' or '<white> N \\+ <drift> %'"):
            parse_noise(bad)
    a, b, c = FTNoise(spec), FTNoise(spec), FTNoise(parse_noise("1N+4%", seed=4))
    load = np.array([0.0, 0.0, 10.0, 0.0, 0.0, 0.0])
    ts = np.arange(100_000) * 0.002  # 200 s at 500 Hz
    ya = np.array([a.apply(load, t) for t in ts])
    yb = np.array([b.apply(load, t) for t in ts[:100]])
    yc = np.array([c.apply(load, t) for t in ts[:100]])
    assert np.array_equal(ya[:100], yb) and not np.allclose(ya[:100], yc)
    # white: the unloaded axes are pure white noise of 1 N (force) and 0.05 N m (torque)
    assert abs(ya[:, 0].std() - 1.0) < 0.03 and abs(ya[:, 3].std() - 0.05) < 0.0015
    # drift: the loaded axis' slow error (1 s means) is 4 % of 10 N
    slow = ya[:, 2].reshape(-1, 500).mean(axis=1) - 10.0
    assert 0.25 < slow.std() < 0.6, slow.std()


def test_soft_contact_reaches_the_bodies_and_one_setting_alone_is_refused():
    assert check_soft_contact(None, None) is None and check_soft_contact(0.0, 0.0) is None
    for k, d in ((1e4, None), (0.0, 50.0), (-1.0, 5.0)):
        with pytest.raises(ValueError, match="contact_(stiffness|damping): expected a number > 0"):
            check_soft_contact(k, d)
    with World("table", contact_stiffness=1e4, contact_damping=100.0) as w:
        info = w.client.getDynamicsInfo(w.body_ids[0], -1)
        assert info[9] == pytest.approx(1e4) and info[8] == pytest.approx(100.0)  # stiffness, damping


# ------------------------------------------------------------------------------------------- the nodes
@pytest.mark.ros
def test_a_velocity_run_over_dds_matches_the_in_process_trial(tmp_path):
    """Sim and executor nodes, both command_interface velocity, lockstep: the same run as lmc.bench.trials."""
    from std_msgs.msg import String

    from lmc.bench.trials import run_trial
    from lmc.execute import ACTIVATE, CONFIGURE, change_state, run_status
    from lmc.procs import NodeGroup
    from lmc.ros_client import RosClient
    from lmc_msgs_py.policy import save_policy

    pol = valley_policy()
    path = save_policy(pol, tmp_path / "valley.yaml")
    spec = get_world("valley")
    start = np.asarray(spec.start.center) + [0.025, 0.005, 0.0]
    quat = np.asarray(spec.start.quat_xyzw, float)
    local = run_trial("valley", pol, start, quat, max_time=10.0, robot_options={"command_interface": "velocity"})
    assert local.success and local.reason == "stalled", local
    with NodeGroup(log_dir=tmp_path) as group:
        group.start("sim", "sim", {"world": "valley", "lockstep": True, "command_interface": "velocity"})
        group.start("executor", "executor", {"policy": str(path), "lockstep": True,
                                             "command_interface": "velocity"}, name="lmc_executor")
        client = RosClient("test_velocity")
        try:
            client.subscribe_latest(String, "/executor/status")
            client.subscribe_latest(String, "/sim_status")
            assert change_state(client, "/lmc_executor", CONFIGURE)
            assert change_state(client, "/lmc_executor", ACTIVATE)
            client.set_params("/lmc_sim", {"start_pose": [float(v) for v in (*start, *quat)]})
            ok, msg = client.trigger("/lmc_sim/reset", 30.0)
            assert ok, msg
            ok, msg = client.trigger("/lmc_executor/start")
            assert ok, msg
            run = json.loads(msg)["run"]

            def finished():
                group.check_alive()
                st = run_status(client.latest("/executor/status"), run)
                return st if st is not None and st["state"] in ("done", "stopped", "fault") else None
            status = wait_until(finished, 120.0, "the executor to finish")
            t_done = json.loads(client.latest("/sim_status").data)["t"]

            def sim_after():  # a sim status from after the run ended (the pose it holds)
                m = client.latest("/sim_status")
                return json.loads(m.data) if m is not None and json.loads(m.data)["t"] > t_done else None
            robot = wait_until(sim_after, 10.0, "a sim status after the run")["robots"]["/"]
        finally:
            client.close()
    assert status["state"] == "done" and status["reason"] == "stalled", (status, robot)
    assert status["command_interface"] == "velocity" and robot["command_interface"] == "velocity"
    assert robot["clamped_commands"] == 0, robot  # no wrench_command reached the velocity robot
    assert np.linalg.norm(np.asarray(robot["tcp_position"]) - local.final_position) < 0.002, (robot, local)


@pytest.mark.parametrize("args,words", [(["--interface", "velocity", "--noise", "loud"], "ft_noise: expected 'off'"),
                                        (["--lag", "0.1"], "--lag/--delay: only with --interface velocity")])
def test_bench_refuses_bad_interface_options_before_learning(args, words):
    import subprocess
    import sys

    res = subprocess.run([sys.executable, "-m", "lmc", "bench", "convergence", "--starts", "1", *args],
                         capture_output=True, text=True, timeout=120)
    lines = [ln for ln in res.stderr.strip().splitlines() if not ln.startswith("pybullet build time")]
    assert res.returncode == 2 and len(lines) == 1 and words in lines[0], res.stderr[-2000:]
