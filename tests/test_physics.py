"""PyBullet physics: F/T sensor against the summed contact forces, free-space zero, friction ratio, drift
after a release, Jacobian vs. finite differences, worlds as data."""
import math

import numpy as np
import pytest

from lmc_sim_bridge.physics import RobotSpec, World
from lmc_sim_bridge.worlds import WORLDS, get_world

DOWN = (1.0, 0.0, 0.0, 0.0)


@pytest.fixture
def table():
    w = World("table")
    yield w
    w.close()


def test_unknown_world_lists_worlds():
    with pytest.raises(ValueError, match="valley_slide"):
        get_world("nope")
    with pytest.raises(ValueError, match="mu"):
        get_world("valley", friction=0.3)
    assert get_world("valley", mu=0.35).mu == 0.35
    for name in ("free", "table", "valley", "funnel", "peg_hole", "valley_slide"):
        assert name in WORLDS


def test_object_offset_moves_geometry_and_bodies():
    w = World("valley", object_offset=(0.01, -0.02, math.radians(10)))
    try:
        g = w.task_geometry()
        assert np.allclose(g["bottom_point"], (0.61, -0.02, 0.10))
        assert np.allclose(g["bottom_dir"], (-math.sin(math.radians(10)), math.cos(math.radians(10)), 0))
        pos, _ = w.client.getBasePositionAndOrientation(w.body_ids[0])
        assert np.allclose(pos, w.spec.bodies[0].position)
        assert not np.allclose(w.spec.bodies[0].position, WORLDS["valley"].bodies[0].position)
    finally:
        w.close()


def test_reset_reaches_pose_and_rests(table):
    r = table.robots[0]
    s = r.reset((0.56, 0.02, 0.15), DOWN)
    assert np.allclose(s.position_world, (0.56, 0.02, 0.15), atol=1e-5)
    assert abs(abs(np.dot(s.quat_xyzw, DOWN)) - 1) < 1e-6
    assert np.linalg.norm(s.linear_velocity_world) < 1e-9 and np.linalg.norm(s.force_world) < 1e-6
    assert s.joint_names == [f"lbr_iiwa_joint_{i}" for i in range(1, 8)] and s.q.shape == (7,)


def test_press_on_table_matches_contact_forces(table):
    """Commanded -10 N: from 20 ms after impact, |F| within 2 % of the contact sum and direction within 1 deg."""
    r = table.robots[0]
    r.reset((0.56, 0.0, 0.10 + 0.012 + 0.004), DOWN)
    r.set_wrench_command([0, 0, -10.0, 0, 0, 0])
    impact = None
    checked = 0
    for k in range(400):
        table.step(1)
        F_true, T_true = table.contact_wrench_truth()
        if impact is None and np.linalg.norm(F_true) > 0:
            impact = k
        if impact is not None and k >= impact + 20:
            F = r.state().force_world
            assert abs(np.linalg.norm(F) - np.linalg.norm(F_true)) <= 0.02 * np.linalg.norm(F_true)
            cosang = F @ F_true / np.linalg.norm(F) / np.linalg.norm(F_true)
            assert math.degrees(math.acos(min(1.0, cosang))) < 1.0
            assert np.linalg.norm(r.state().torque_world - T_true) < 0.01
            checked += 1
    assert impact is not None and checked > 200
    assert np.linalg.norm(r.state().force_world - (0, 0, 10.0)) < 0.3  # quasi-static: balances the command


def test_free_space_constant_speed_reads_zero():
    w = World("free")
    try:
        r = w.robots[0]
        r.reset((0.56, -0.05, 0.30), DOWN)
        vd = np.array([0.03, 0.05, -0.02])
        worst = 0.0
        for k in range(500):
            s = r.state()
            r.set_wrench_command(list(80.0 * (vd - s.linear_velocity_world)) + [0, 0, 0])
            w.step(1)
            if k > 150:
                s = r.state()
                assert np.linalg.norm(s.linear_velocity_world - vd) < 0.005
                worst = max(worst, np.linalg.norm(s.force_world))
        assert worst < 0.1
    finally:
        w.close()


def test_sliding_on_valley_plate_friction_ratio():
    """Pushed down onto the 45 deg plate: friction / measured normal force within 5 % of mu (sensor and
    contacts), friction opposite to the velocity."""
    mu = 0.2
    w = World(get_world("valley", mu=mu))
    try:
        r = w.robots[0]
        g = w.task_geometry()
        n = np.array(g["plate_normals"][0])
        up_slope = np.array([math.sqrt(0.5), 0, math.sqrt(0.5)])
        r.reset(np.array(g["bottom_point"]) + 0.07 * up_slope + n * (0.012 + 0.0005), DOWN)
        ratios = []
        for k in range(500):
            v = r.state().linear_velocity_world
            r.set_wrench_command(list(np.array([0, 0, -10.0]) - 100 * v) + [0, 0, 0])
            w.step(1)
            if k > 50 and k % 5 == 0:
                s = r.state()
                F = s.force_world
                fn = F @ n
                ft = F - fn * n
                assert fn > 3.0
                ratios.append(np.linalg.norm(ft) / fn)
                vt = s.linear_velocity_world
                assert ft @ vt / np.linalg.norm(ft) / np.linalg.norm(vt) < -0.99
                Ft, _ = w.contact_wrench_truth()
                assert np.linalg.norm(F - Ft) < 0.02 * np.linalg.norm(Ft)
        ratios = np.array(ratios)
        assert np.all(np.abs(ratios - mu) < 0.05 * mu), (ratios.min(), ratios.max())
    finally:
        w.close()


def test_released_at_rest_drifts_less_than_1mm(table):
    """The teacher pushes, brakes to rest and lets go: the TCP then moves < 1 mm in 5 s."""
    from scipy.spatial.transform import Rotation

    r = table.robots[0]
    r.reset((0.55, 0.0, 0.25), DOWN)
    for k in range(1500):
        s = r.state()
        if k < 200:
            w6 = [4.0, 3.0, 2.0, 0.1, 0.0, 0.0]
        else:  # brake; weakly about the tool axis (joint 7 + tool: ~1e-3 kg m^2, explicit damping limit)
            z = Rotation.from_quat(s.quat_xyzw).as_matrix()[:, 2]
            om = s.angular_velocity_world
            om_z = (om @ z) * z
            w6 = list(-200.0 * s.linear_velocity_world) + list(-3.0 * (om - om_z) - 0.2 * om_z)
        r.set_teacher_wrench(w6)
        table.step(1)
    assert np.linalg.norm(r.state().linear_velocity_world) < 1e-4
    r.set_teacher_wrench([0.0] * 6)
    p0 = r.state().position_world.copy()
    table.step(5000)
    drift = np.linalg.norm(r.state().position_world - p0)
    assert drift < 1e-3, drift


def test_teacher_wrench_not_seen_by_sensor(table):
    r = table.robots[0]
    r.reset((0.55, 0.0, 0.25), DOWN)
    r.set_teacher_wrench([5.0, -3.0, 2.0, 0.2, 0.1, -0.1])
    for _ in range(100):
        table.step(1)
        assert np.linalg.norm(r.state().force_world) < 0.05
    assert np.linalg.norm(r.state().linear_velocity_world) > 0.05


def test_jacobian_twist_matches_finite_difference(table):
    """J qdot (the control Jacobian at the TCP; also the reported twist) vs. finite differences of the pose."""
    r = table.robots[0]
    r.reset((0.55, 0.0, 0.25), DOWN)
    r.set_teacher_wrench([3.0, -2.0, 1.0, 0.3, -0.2, 0.4])
    table.step(150)
    k = 10
    s0 = r.state()
    p0, q0 = s0.position_world.copy(), s0.quat_xyzw.copy()
    vs, ws = [], []
    for _ in range(k):
        table.step(1)
        twist_J = r.jacobian() @ r.state().qdot  # the control Jacobian at the TCP
        assert np.allclose(twist_J[:3], r.state().linear_velocity_world, atol=1e-6)
        assert np.allclose(twist_J[3:], r.state().angular_velocity_world, atol=1e-6)
        vs.append(twist_J[:3])
        ws.append(twist_J[3:])
    s1 = r.state()
    # semi-implicit Euler: x_k = x_{k-1} + v_k dt, so the mean of the k post-step velocities
    v_fd = (s1.position_world - p0) / (k * table.dt)
    v_mean = np.mean(vs, axis=0)
    assert np.linalg.norm(v_mean) > 0.02 and np.linalg.norm(ws[-1]) > 0.1
    assert np.linalg.norm(v_fd - v_mean) < 1e-3 * np.linalg.norm(v_mean) + 2e-5
    # angular: rotation vector of q1 * q0^-1
    from scipy.spatial.transform import Rotation

    rv = (Rotation.from_quat(s1.quat_xyzw) * Rotation.from_quat(q0).inv()).as_rotvec()
    w_mean = np.mean(ws, axis=0)
    assert np.linalg.norm(rv / (k * table.dt) - w_mean) < 2e-3 * np.linalg.norm(w_mean) + 1e-4


def test_two_robots_and_namespaces():
    w = World("free", robots=(RobotSpec(namespace="left", base_position=(0, 0.5, 0)),
                              RobotSpec(namespace="right", base_position=(0, -0.5, 0))))
    try:
        a, b = w.robots
        a.reset((0.5, 0.5, 0.3), DOWN)
        b.reset((0.5, -0.5, 0.3), DOWN)
        a.set_teacher_wrench([0, 0, 2.0, 0, 0, 0])
        w.step(100)
        assert a.state().position_world[2] > 0.301
        assert abs(b.state().position_world[2] - 0.3) < 1e-6
    finally:
        w.close()


def test_hold_keeps_pose_against_push(table):
    r = table.robots[0]
    r.reset((0.55, 0.0, 0.25), DOWN)
    r.hold(True)
    r.set_teacher_wrench([10.0, 0, 0, 0, 0, 0])
    table.step(500)
    assert np.linalg.norm(r.state().position_world - (0.55, 0, 0.25)) < 0.005
    r.hold(False)
    table.step(100)
    assert r.state().position_world[0] > 0.56


def test_peg_hole_effective_clearance():
    """The capsule peg in the 32-face primitive hole: half the wall-to-wall travel is ~0.25 mm."""
    import importlib.util
    import pathlib

    path = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "bench_sim.py"
    spec = importlib.util.spec_from_file_location("bench_sim", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    half, geometric = bench.measure_clearance(n_dirs=3)
    assert geometric == 0.00025
    assert np.all(half > 0.00020) and np.all(half < 0.00030), half
