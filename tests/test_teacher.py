"""Scripted teacher: demonstrations of every world, driven in-process (no ROS)."""
import numpy as np
import pytest

from lmc_sim_bridge.physics import RobotState
from lmc_sim_bridge.teacher import Teacher, run_demo_inprocess
from lmc_sim_bridge.worlds import get_world


def _speed(demo):
    return np.linalg.norm(np.diff(demo.position_world, axis=0), axis=1) / np.diff(demo.t)


def _sector_ok(demo, eps_deg=10.0):
    """Fraction of in-contact moving samples whose intent lies in the sector between v and -F (widened)."""
    F = demo.force_world[1:]
    v = np.diff(demo.position_world, axis=0) / np.diff(demo.t)[:, None]
    d = demo.intent_world[1:]
    keep = (np.linalg.norm(F, axis=1) > 2.0) & (np.linalg.norm(v, axis=1) > 0.01)
    ok = []
    for Fi, vi, di in zip(F[keep], v[keep], d[keep]):
        a, b = vi / np.linalg.norm(vi), -Fi / np.linalg.norm(Fi)
        n = np.cross(a, b)
        n = n / np.linalg.norm(n) if np.linalg.norm(n) > 1e-9 else n
        out_of_plane = np.degrees(np.arcsin(min(1.0, abs(di @ n))))
        dp = di - (di @ n) * n
        dp /= np.linalg.norm(dp)
        ang_ab = np.degrees(np.arccos(np.clip(a @ b, -1, 1)))
        ang_a, ang_b = (np.degrees(np.arccos(np.clip(dp @ x, -1, 1))) for x in (a, b))
        ok.append(out_of_plane < eps_deg and ang_a + ang_b < ang_ab + 2 * eps_deg)
    return np.mean(ok), keep.sum()


@pytest.mark.parametrize("index", [0, 1])
def test_valley_demo_requirements(index):
    demo = run_demo_inprocess("valley", index, seed=3)
    Fn = np.linalg.norm(demo.force_world, axis=1)
    g = demo.meta["geometry"]
    across = (demo.position_world - g["bottom_point"]) @ np.array(g["across_dir"])
    assert demo.meta["done"]
    assert 2.0 <= demo.meta["duration"] <= 8.0
    assert np.all(np.abs(np.diff(demo.t) - 0.002) < 1e-9)  # 500 Hz
    assert Fn[0] < 0.5  # starts in free space
    contact = Fn > 1.0
    assert 0.2 <= contact.mean() <= 0.99
    assert np.ptp(across[contact]) > 0.010  # slides sideways
    assert np.sign(across[0]) == (1 if index % 2 == 0 else -1)  # even above +x plate, odd above -x
    assert abs(across[-1]) < 0.003 and _speed(demo)[-20:].max() < 0.01  # at the bottom, settled
    frac, n = _sector_ok(demo)
    assert n > 200 and frac > 0.95, frac
    assert np.allclose(np.linalg.norm(demo.intent_world, axis=1), 1.0)
    assert demo.intent_world[0] @ (0, 0, -1) > np.cos(np.radians(5))


def test_teacher_start_pose_varies_and_is_seeded():
    spec = get_world("valley")
    starts = [Teacher(spec, i, np.random.default_rng(7)).start_pose[0] for i in range(4)]
    assert starts[0][0] > 0.6 and starts[1][0] < 0.6 and starts[2][0] > 0.6
    again = Teacher(spec, 0, np.random.default_rng(7)).start_pose[0]
    assert np.array_equal(starts[0], again)
    out = Teacher(spec, 0, np.random.default_rng(1)).step(
        0.0, RobotState(0.0, starts[0], np.array([1.0, 0, 0, 0]), np.zeros(3), np.zeros(3), np.zeros(3),
                        np.zeros(3), np.zeros(7), np.zeros(7)))
    assert out.wrench6.shape == (6,) and 5.0 < np.linalg.norm(out.wrench6[:3]) < 15.0 and not out.done


def test_demo_is_deterministic():
    a = run_demo_inprocess("valley", 0, seed=5, max_time=0.5)
    b = run_demo_inprocess("valley", 0, seed=5, max_time=0.5)
    assert np.array_equal(a.position_world, b.position_world)


def test_valley_slide_three_phases():
    demo = run_demo_inprocess("valley_slide", 1, seed=3)
    assert demo.meta["done"]
    assert list(np.unique(demo.phase)) == [0, 1, 2]
    assert np.all(np.diff(demo.phase) >= 0)  # in order
    g = demo.meta["geometry"]
    along = (demo.position_world - g["bottom_point"]) @ np.array(g["bottom_dir"])
    ph2 = demo.phase == 2
    assert np.ptp(along[ph2]) > 0.08  # slid along the bottom
    Fn = np.linalg.norm(demo.force_world, axis=1)
    assert Fn[demo.phase == 0][5:].max() < 0.5 and np.median(Fn[ph2]) > 1.0


@pytest.mark.parametrize("world", ["funnel", "table", "free", "peg_hole"])
def test_other_worlds_reach_goal(world):
    demo = run_demo_inprocess(world, 1, seed=3)
    assert demo.meta["done"], world
    assert demo.meta["duration"] < 8.0
    assert np.linalg.norm(demo.force_world[0]) < 0.5
    if world == "free":
        assert np.linalg.norm(demo.force_world, axis=1).max() < 0.1
    if world == "peg_hole":
        g = demo.meta["geometry"]
        assert (demo.position_world[-1] - g["hole_center"]) @ np.array(g["hole_axis"]) > g["goal_depth"]
        assert list(np.unique(demo.phase)) == [0, 1]
    if world == "funnel":
        frac, n = _sector_ok(demo)
        assert n > 100 and frac > 0.9, frac


def test_perturbed_world_demo_follows_the_object():
    demo = run_demo_inprocess("valley", 0, seed=3, object_offset=(0.02, 0.0, 0.1))
    assert demo.meta["done"]
    assert abs(demo.position_world[-1, 0] - 0.62) < 0.004
