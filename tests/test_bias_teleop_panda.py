"""The bias study's estimator, the teleoperation teacher and the Panda: real PyBullet, real MCAP bags, seeded."""
import math

import numpy as np
import pytest
from scipy.signal import savgol_filter

from lmc.bench import bias
from lmc.bench.convergence import start_grid
from lmc_learning.naive_direction import angle_deg, contact_samples, naive_direction
from lmc_learning.quasistatic_demos import quasistatic_valley_demo
from lmc_msgs_py.bags import bag_info, read_demo
from lmc_msgs_py.demo import Demo
from lmc_sim_bridge.physics import RobotSpec, World
from lmc_sim_bridge.robots import get_arm_model
from lmc_sim_bridge.teleop import run_teleop_demo, wrench_from_joint_torques


# ------------------------------------------------------------------------------------------ bias estimator
def _qs_plate_demo(mu, side, seed):
    """A quasi-static valley demonstration without teacher fluctuations, cut when the tool reaches the bottom."""
    d = quasistatic_valley_demo(side, seed=seed, mu=mu, teacher_direction_noise_rad=0.0, teacher_force_noise=0.0,
                                reaction_s=(0.0, 0.0), noise=0.2)
    k = int(np.searchsorted(d.phase, 2))
    return Demo(t=d.t[:k], position_world=d.position_world[:k], quat_xyzw=d.quat_xyzw[:k],
                force_world=d.force_world[:k], torque_world=d.torque_world[:k], intent_world=d.intent_world[:k],
                phase=d.phase[:k], name=d.name)


@pytest.mark.parametrize("mu", [0.1, 0.3])
def test_naive_direction_is_the_friction_turned_normal(mu):
    # pushing straight down a 45 deg plate, -F_m = normal + friction: theta - atan(mu) off the push (physics,
    # not this code), whichever plate
    for side, seed in (("left", 1), ("right", 2)):
        d = _qs_plate_demo(mu, side, seed)
        u, n = naive_direction(d.t, d.force_world)
        assert n > 50
        expected = 45.0 - math.degrees(math.atan(mu))
        assert abs(angle_deg(u, [0, 0, -1.0]) - expected) < 1.0
        assert np.sign(u[0]) == (-1.0 if side == "left" else 1.0)  # tilted into the plate it slides on


def test_contact_samples_skip_the_impact():
    t = np.arange(100) * 0.002
    F = np.zeros((100, 3))
    F[40:, 2] = 5.0
    m = contact_samples(t, F, impact_skip_s=0.02)
    assert not m[:50].any() and m[50:].all()  # 10 samples (20 ms) after the onset left out


def test_bias_study_on_quasistatic_demos_lmc_beats_the_naive_estimate():
    res = bias.study(bias.quasistatic_demos(4, seed=3))
    naive, lmc = res["naive"]["vs_intention"], res["lmc"]["vs_intention"]
    assert naive["n_without_estimate"] == 0 and lmc["n_without_estimate"] == 0
    # each demonstration's naive estimate is tilted toward its plate's normal; the learner's is not
    assert naive["min_deg"] > 3 * lmc["max_deg"]
    assert res["naive"]["across"]["mean_deg"] > 3 * res["naive"]["along"]["mean_deg"]
    assert res["lmc_all"]["err_deg"] < naive["min_deg"] / 3


# ------------------------------------------------------------------------------------------ teleoperation
def test_wrench_from_joint_torques_inverts_jacobian_transpose():
    rng = np.random.default_rng(0)
    J = rng.standard_normal((6, 7))
    w = rng.standard_normal(6)
    assert np.allclose(wrench_from_joint_torques(J, J.T @ w, damping=0.0), w, atol=1e-9)


def _roughness(demo):
    """RMS of the force about its 0.1 s smoothing over the contact samples, over the median contact force."""
    F = demo.force_world
    c = np.linalg.norm(F, axis=1) > 1.5
    r = F - savgol_filter(F, 51, 2, axis=0)
    return float(np.sqrt((r[c] ** 2).sum(1).mean()) / np.median(np.linalg.norm(F[c], axis=1)))


@pytest.fixture(scope="module")
def teleop_bag(tmp_path_factory):
    from lmc.record_teleop import record_teleop_demos

    out = tmp_path_factory.mktemp("teleop")
    (path,) = record_teleop_demos("valley", 1, out, seed=0, progress=False)
    return path


def test_teleop_bag_is_well_formed_and_noisier_than_a_direct_demo(teleop_bag):
    from lmc_sim_bridge.teacher import run_demo_inprocess

    info = bag_info(teleop_bag)
    counts = {t["name"]: t["count"] for t in info["topics"]}
    assert {"/tcp_pose", "/ft_wrench", "/teacher/intent", "/teacher/phase"} <= set(counts)
    assert len(set(counts.values())) == 1  # one message of each per sample
    d = read_demo(teleop_bag)
    assert len(d) == counts["/tcp_pose"]
    assert len(d) > 500 and np.isfinite(d.wrench_world).all()
    assert np.allclose(np.diff(d.t), 0.002, atol=1e-6)
    # it reached the valley bottom and touched a plate
    assert (np.linalg.norm(d.force_world, axis=1) > 1.5).mean() > 0.3
    assert abs(d.position_world[-1, 0] - 0.6) < 0.003
    direct = run_demo_inprocess("valley", 0, 0)
    assert _roughness(d) > 1.5 * _roughness(direct)


def test_joint_torque_estimate_without_noise_matches_the_wrist_sensor():
    d = run_teleop_demo("valley", 1, 4, torque_noise=0.0, gravity_error=0.0, max_time=2.0)
    truth = d.meta["ft_wrench_truth"][:, :3]
    c = np.linalg.norm(truth, axis=1) > 1.5
    assert c.sum() > 100
    err = np.linalg.norm(d.force_world - truth, axis=1)
    assert np.median(err[c]) < 0.01 * np.median(np.linalg.norm(truth[c], axis=1))  # 1 % of the contact force
    noisy = run_teleop_demo("valley", 1, 4, max_time=2.0)
    err_noisy = np.linalg.norm(noisy.force_world - noisy.meta["ft_wrench_truth"][:, :3], axis=1)
    assert np.median(err_noisy) > 5 * np.median(err)  # the sensor noise and model error do show


def test_record_demos_refuses_a_world_the_operator_cannot_drive(tmp_path, capsys):
    from lmc.cli import main

    assert main(["record-demos", "--teacher", "teleop", "--world", "peg_hole", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "peg_hole" in err[0] and "valley" in err[0]
    assert not any(tmp_path.iterdir())


# ------------------------------------------------------------------------------------------ Panda
@pytest.mark.parametrize("world", ["valley", "funnel", "peg_hole"])
def test_panda_reaches_the_worlds_start_poses(world):
    model = get_arm_model("panda")
    lo = np.array([-2.9671, -1.8326, -2.9671, -3.1416, -2.9671, -0.0873, -2.9671])
    hi = np.array([2.9671, 1.8326, 2.9671, 0.0, 2.9671, 3.8223, 2.9671])
    with World(world, robots=(RobotSpec(model="panda"),)) as w:
        r = w.robots[0]
        assert r.state().joint_names == list(model.joint_names)
        for p, q in start_grid(world, 12)[::3]:
            s = r.reset(p, q)
            assert np.linalg.norm(s.position_world - p) < 1e-4
            assert abs(abs(float(np.dot(s.quat_xyzw, q))) - 1.0) < 1e-6
            assert (s.q > lo).all() and (s.q < hi).all()
            w.step(200)  # gravity compensated at zero stiffness: it stays
            assert np.linalg.norm(r.state().position_world - p) < 1e-4


def test_panda_is_a_different_arm_with_the_same_interface():
    # the same TCP wrench moves the two arms differently (other kinematics and inertia), both along the push
    moved = {}
    for model in ("iiwa", "panda"):
        with World("free", robots=(RobotSpec(model=model),)) as w:
            r = w.robots[0]
            p0 = r.reset(*r.default_start_pose()).position_world.copy()
            r.set_wrench_command([0.0, 0.0, -5.0, 0.0, 0.0, 0.0])
            w.step(200)
            moved[model] = r.state().position_world - p0
    for m in moved.values():
        assert m[2] < -0.005
    assert np.linalg.norm(moved["iiwa"] - moved["panda"]) > 0.1 * np.linalg.norm(moved["iiwa"])


def test_unknown_robot_model_is_refused():
    with pytest.raises(ValueError, match="robot: expected one of iiwa, panda"):
        RobotSpec(model="ur5")


def test_transfer_summary_compares_robots_start_by_start():
    from lmc.bench.convergence import method_labels, transfer_summary

    assert method_labels(["lmc"], ["iiwa"]) == [("lmc", "lmc", "iiwa")]
    assert [x[0] for x in method_labels(["lmc"], ["iiwa", "panda"])] == ["lmc@iiwa", "lmc@panda"]
    res = {"lmc@iiwa": {"results": [{"success": s} for s in (True, True, False, True)]},
           "lmc@panda": {"results": [{"success": s} for s in (True, False, True, False)]}}
    tr = transfer_summary(res, ["lmc"], ["iiwa", "panda"])["lmc"]
    assert tr["successes"] == {"iiwa": 3, "panda": 2} and tr["difference"] == {"panda": -1}
    assert tr["within_one_trial"] and tr["same_outcome"] == {"panda": 1}
    res["lmc@panda"]["results"][0]["success"] = False
    assert not transfer_summary(res, ["lmc"], ["iiwa", "panda"])["lmc"]["within_one_trial"]
