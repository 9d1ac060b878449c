"""Baselines under the same impedance law: replay, DMP, stiff -- and the valley difference compliance makes."""
import numpy as np
import pytest

from _lmc_pointmass import free_force, simulate, valley_force, valley_phase
from lmc_control import baselines as bl
from lmc_control.impedance import quat_from_rotvec
from lmc_control.lmc_controller import LMCController


@pytest.fixture(scope="module")
def valley_demos():
    """Two 'demonstrations': the LMC itself sliding down either plate (a synthetic valley whose answer we know)."""
    return [simulate(LMCController(valley_phase()), start)[1] for start in ([-0.03, 0.0, 0.08], [0.03, 0.01, 0.07])]


def test_stiffen_phase_fills_compliant_axes():
    ph = valley_phase()
    st = bl.stiffen_phase(ph)
    assert st["translation"]["compliant_axes"] == [] and ph["translation"]["compliant_axes"] == [[1.0, 0.0, 0.0]]
    np.testing.assert_allclose(st["translation"]["stiffness"], np.diag([500.0, 500.0, 500.0]))
    np.testing.assert_allclose(st["rotation"]["stiffness"], np.diag([5.0, 5.0, 5.0]))  # had none compliant
    ph["translation"]["stiffness"] = np.zeros((3, 3)).tolist()
    ph["translation"]["compliant_axes"] = np.eye(3).tolist()
    st = bl.stiffen_phase(ph, stiffness_o=2.0)
    np.testing.assert_allclose(st["translation"]["stiffness"], 500.0 * np.eye(3))  # default fill
    assert bl.StiffController(valley_phase()).trans["compliant"].shape == (0, 3)


def test_valley_lmc_converges_where_stiff_and_replay_do_not(valley_demos):
    start = [0.05, 0.0, 0.09]  # not a demonstrated start
    lmc, _ = simulate(bl.make_controller("lmc", valley_phase()), start)
    stiff, _ = simulate(bl.make_controller("stiff", valley_phase()), start)
    replay, _ = simulate(bl.make_controller("replay", valley_phase(), valley_demos), start)
    assert lmc["reason"] == "stalled" and np.hypot(lmc["position"][0], lmc["position"][2]) < 0.003
    assert stiff["position"][0] > 0.02  # pinned on the plate by the stiff x axis
    assert replay["position"][0] > 0.05  # replayed the +3 cm of demo 0 from the new start: off to the side
    # an object moved by 1.5 cm: the DMP aims at the demonstrated bottom, the LMC finds the real one
    shifted = lambda p, v: valley_force(p, v, center_x=0.015)  # noqa: E731
    dmp, _ = simulate(bl.make_controller("dmp", valley_phase(), valley_demos), start, env=shifted)
    lmc, _ = simulate(bl.make_controller("lmc", valley_phase()), start, env=shifted)
    assert abs(lmc["position"][0] - 0.015) < 0.003
    assert abs(dmp["position"][0] - 0.015) > 0.005


def test_replay_reproduces_demonstrated_displacement(valley_demos):
    d = valley_demos[0]
    start, q0 = np.array([0.2, -0.1, 0.3]), quat_from_rotvec([0.0, 0.0, 0.5])
    c = bl.ReplayController(valley_demos, valley_phase())
    r, run = simulate(c, start, q0, env=free_force, duration=15.0)
    assert r["reason"] == "goal"
    np.testing.assert_allclose(r["position"], start + d.position_world[-1] - d.position_world[0], atol=0.002)
    # the equilibrium is time-indexed: halfway through, it is where the demo was halfway through
    i = len(d.t) // 2
    x_d, _ = bl.interpolate_pose(d.t[i] - d.t[0], c.traj_t, c.traj_position, c.traj_quat)
    np.testing.assert_allclose(x_d, start + d.position_world[i] - d.position_world[0], atol=1e-9)


def test_dmp_reaches_demonstrated_goal_from_a_new_start(valley_demos):
    c = bl.DMPController(valley_demos, valley_phase())
    goal = np.mean([d.position_world[-1] for d in valley_demos], axis=0)
    r, _ = simulate(c, [0.08, -0.02, 0.12], quat_from_rotvec([0.0, 0.2, 0.0]), env=free_force, duration=15.0)
    assert r["reason"] == "goal"
    np.testing.assert_allclose(r["position"], goal, atol=0.002)
    assert abs(np.arccos(min(1.0, abs(r["quat_xyzw"][3]))) * 2) < 0.02  # back to the demonstrated orientation
    assert c.execution_time_ == pytest.approx(np.mean([d.t[-1] for d in valley_demos]))


def test_unknown_method_lists_valid_ones(valley_demos):
    with pytest.raises(ValueError, match="valid: lmc, replay, dmp, stiff"):
        bl.make_controller("teleport", valley_phase(), valley_demos)
    with pytest.raises(ValueError, match="needs the demonstrations"):
        bl.make_controller("dmp", valley_phase())


def test_compliance_variants_track_with_the_learned_gains(valley_demos):
    ph = valley_phase()
    for base in ("replay", "dmp"):
        stiff_c = bl.make_controller(base, ph, valley_demos)
        soft_c = bl.make_controller(f"{base}+compliance", ph, valley_demos)
        ax = np.asarray(ph["translation"]["compliant_axes"][0])
        assert ax @ stiff_c.trans["stiffness"] @ ax > 100.0  # stiffened along the compliant axis
        assert ax @ soft_c.trans["stiffness"] @ ax == pytest.approx(ax @ np.asarray(ph["translation"]["stiffness"]) @ ax)
    # with the object moved, the compliant DMP reference slides into the real bottom like the LMC
    start = [0.05, 0.0, 0.09]
    shifted = lambda p, v: valley_force(p, v, center_x=0.015)  # noqa: E731
    soft, _ = simulate(bl.make_controller("dmp+compliance", ph, valley_demos), start, env=shifted)
    stiff, _ = simulate(bl.make_controller("dmp", ph, valley_demos), start, env=shifted)
    assert abs(soft["position"][0] - 0.015) < 0.003 and abs(stiff["position"][0] - 0.015) > 0.005


def test_dmp_oracle_goal_moves_with_the_object(valley_demos):
    goal = np.mean([d.position_world[-1] for d in valley_demos], axis=0)
    pivot = np.array([0.0, 0.0, 0.0])
    c = bl.make_controller("dmp-oracle", valley_phase(), valley_demos, object_offset=(0.015, -0.01, 0.0),
                           pivot=pivot)
    np.testing.assert_allclose(c.goal_position, goal + [0.015, -0.01, 0.0], atol=1e-12)
    p, q = bl.moved_with_object([1.0, 0.0, 0.2], [0.0, 0.0, 0.0, 1.0], (0.0, 0.0, np.pi / 2), [0.0, 0.0, 0.0])
    np.testing.assert_allclose(p, [0.0, 1.0, 0.2], atol=1e-12)
    np.testing.assert_allclose(q, [0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5)], atol=1e-12)
    p, _ = bl.moved_with_object([1.0, 0.0, 0.2], [0.0, 0.0, 0.0, 1.0], (0.0, 0.0, np.pi / 2, -0.02), [0.0, 0.0, 0.0])
    np.testing.assert_allclose(p, [0.0, 1.0, 0.18], atol=1e-12)
    with pytest.raises(ValueError, match="needs the trial's object_offset"):
        bl.make_controller("dmp-oracle", valley_phase(), valley_demos)
    with pytest.raises(ValueError, match="valid: .*dmp\\+compliance, dmp-oracle"):
        bl.make_controller("dmp+stiffness", valley_phase(), valley_demos)


def test_object_raised_or_lowered_moves_its_geometry_and_keeps_the_other_draws():
    """A 4th offset value raises the task object and every height of its task geometry; the (dx, dy, dyaw)
    draws of a benchmark are the same with and without it."""
    from lmc.bench.convergence import object_offsets
    from lmc_sim_bridge.worlds import get_world

    for name, key in (("valley", "bottom_point"), ("peg_hole", "hole_center"), ("coupler", "top_z")):
        base, moved = get_world(name).geometry, get_world(name, object_offset=(0.0, 0.0, 0.0, -0.02)).geometry
        z0 = base[key] if np.ndim(base[key]) == 0 else base[key][2]
        z1 = moved[key] if np.ndim(moved[key]) == 0 else moved[key][2]
        assert z1 == pytest.approx(z0 - 0.02, abs=1e-12), name
    plain, deep = object_offsets("funnel", 8, 3), object_offsets("funnel", 8, 3, depth=0.02)
    assert [d[:3] for d in deep] == plain and all(abs(d[3]) <= 0.02 for d in deep)
    assert len({round(d[3], 6) for d in deep}) == 8
    with pytest.raises(ValueError, match="not perturbed in height"):
        object_offsets("coupler", 2, 0, depth=0.01)
    with pytest.raises(ValueError, match="expected \\(dx, dy, dyaw\\)"):
        get_world("valley", object_offset=(0.0, 0.0))
