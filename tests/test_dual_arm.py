"""The dual-arm peg-in-hole: the world (reach, joint margins, a base turned 180 deg), joint friction, two-arm
policies and the compliance transfer, the lockstep of one controller per arm (in process and through two
executor processes over DDS), and the CLI's refusals."""
import json
import math
import subprocess

import numpy as np
import pytest
import yaml

from _helpers import wait_until
from lmc.bench import dual_arm as da
from lmc_learning.transfer import restrict_rotation, rotate_policy, still_phase, transfer_to_slave
from lmc_msgs_py.policy import PolicyError, dump_policy
from lmc_msgs_py.robot_policy import policy_for_robot, policy_robots
from lmc_sim_bridge.physics import RobotSpec, World
from lmc_sim_bridge.sim_core import SimCore, parse_start_poses
from lmc_sim_bridge.worlds import arm_options, get_world
from lmc_sim_bridge.worlds.dual_arm import (MASTER, SLAVE, bore_boxes, insertion_error, relative_tilt,
                                            tilted_master_quat)

ARMS = (MASTER, SLAVE)


def _one_line_exit_2(res):
    err = [ln for ln in res.stderr.splitlines() if ln.strip() and not ln.startswith("pybullet build time")]
    assert res.returncode == 2 and len(err) == 1, (res.returncode, res.stdout[-1500:], res.stderr[-1500:])
    return err[0]


def _lmc(capsys, *args):
    """``lmc ARGS`` in this process (the CLI's own main: its exit code and its one-line refusals)."""
    from lmc.cli import main

    capsys.readouterr()
    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return subprocess.CompletedProcess(args, code, out.out, out.err)


# ------------------------------------------------------------------------------------------- the world
def test_both_arms_reach_their_start_poses_with_margin_to_the_joint_limits():
    spec = get_world("dual_arm")
    with World(spec, robots=da.arm_specs(spec)) as world:
        master, slave = world.robots
        c = world.client
        limits = np.array([c.getJointInfo(master.body, j)[8:10] for j in range(7)])
        for theta in (-20.0, 0.0, 20.0):
            master.reset(master.default_start_pose()[0], np.asarray(tilted_master_quat(math.radians(theta))))
            slave.reset(*slave.default_start_pose())
            for r in (master, slave):
                q = r.state().q
                margin = np.minimum(q - limits[:, 0], limits[:, 1] - q).min()
                assert margin > 0.25, (theta, r.spec.namespace, q.round(3).tolist())  # > 14 deg everywhere
            sm, ss = master.state(), slave.state()
            depth, radial = insertion_error(sm.position_world, ss.position_world, ss.quat_xyzw)
            assert depth == pytest.approx(-spec.geometry["gap"], abs=2e-4) and radial < 2e-4
            assert math.degrees(relative_tilt(sm.quat_xyzw, ss.quat_xyzw)) == pytest.approx(abs(theta), abs=0.05)
            assert not da.arms_touch(world, master, slave)


def test_a_base_turned_180_deg_gets_a_world_frame_jacobian():
    """J qdot against the finite difference of the TCP, on the slave (base turned about z)."""
    spec = get_world("dual_arm")
    with World(spec, robots=da.arm_specs(spec)) as world:
        slave = world.robots[1]
        slave.reset(*slave.default_start_pose())
        J = slave.jacobian()
        q0 = np.array(slave.state().q)
        c = world.client
        rng = np.random.default_rng(3)
        dq = 1e-3 * rng.standard_normal(7)

        def tcp(q):
            for j in range(7):
                c.resetJointState(slave.body, j, float(q[j]), 0.0)
            ls = c.getLinkState(slave.body, slave.tool_link, computeForwardKinematics=1)
            R = np.array(c.getMatrixFromQuaternion(ls[5])).reshape(3, 3)
            return np.array(ls[4]) + slave.tcp_offset * R[:, 2]
        fd = (tcp(q0 + dq) - tcp(q0 - dq)) / 2
        assert np.linalg.norm(J[:3] @ dq - fd) < 1e-3 * np.linalg.norm(fd)


def test_the_bore_part_has_its_wall_at_the_bore_radius_and_its_mouth_at_the_tcp():
    spec = get_world("dual_arm")
    bore = spec.arms[SLAVE].tool
    g = spec.geometry
    walls = [b for b in bore_boxes(g["hole_radius"], g["depth"], g["chamfer"], 0.02, 0.008, 24)[1:]
             if b.rpy[1] == 0.0 and b.half_extents[0] == 0.004]
    assert len(walls) == 24
    for b in walls:
        assert math.hypot(b.xyz[0], b.xyz[1]) - b.half_extents[0] == pytest.approx(g["hole_radius"], abs=1e-12)
    assert bore.tcp_offset == pytest.approx(0.02 + g["depth"])
    assert g["hole_radius"] - g["peg_radius"] == pytest.approx(0.00025, abs=1e-12)


def test_arm_options_name_a_namespace_the_world_does_not_have():
    with pytest.raises(ValueError, match=r"^robots: 'left' is not an arm of world 'dual_arm'"):
        arm_options(get_world("dual_arm"), ["master", "left"])
    assert arm_options(get_world("valley"), [""]) == [{}]


# ------------------------------------------------------------------------------------------- friction
def _push_displacement(spec_kw, force):
    with World("free", robots=(RobotSpec(**spec_kw),)) as world:
        r = world.robots[0]
        r.reset(*r.default_start_pose())
        p0 = np.array(r.state().position_world)
        r.set_teacher_wrench([force, 0.0, 0.0, 0.0, 0.0, 0.0])
        world.step(300)
        return float(np.linalg.norm(np.array(r.state().position_world) - p0))


def test_static_joint_friction_holds_a_light_push_and_yields_to_a_hard_one():
    free = _push_displacement({}, 2.0)
    held = _push_displacement({"joint_static_friction": 3.0}, 2.0)
    hard = _push_displacement({"joint_static_friction": 3.0}, 40.0)
    damped = _push_displacement({"joint_viscous_friction": 5.0}, 2.0)
    assert free > 5e-3 and held < 0.05 * free and hard > 5e-3
    assert 0.0 < damped < 0.8 * free
    with pytest.raises(ValueError, match=r"^joint_static_friction: expected one number or 7 numbers >= 0"):
        RobotSpec(joint_static_friction=-1.0)
    with pytest.raises(ValueError, match=r"^joint_static_friction: only for a wrench robot"):
        RobotSpec(command_interface="velocity", joint_static_friction=1.0)


def test_the_identified_friction_model_is_the_sigmoid_slope_at_rest():
    phi = np.asarray(da.PANDA_FRICTION_PHI)

    def tau(qd):  # the identified model itself, N m per joint
        p1, p2, p3 = phi
        return p1 / (1 + np.exp(-p2 * (qd + p3))) - p1 / (1 + np.exp(-p2 * p3))

    h = 1e-6
    numeric = (tau(h) - tau(-h)) / (2 * h)
    assert np.allclose(da.sigmoid_friction_slope(phi), numeric, rtol=1e-6)
    ident = da.FRICTION_MODELS["identified"]
    assert ident["joint_static_friction"] == 0.0
    assert np.allclose(ident["joint_viscous_friction"], numeric, atol=1e-3)
    assert da.friction_options(0.5)["joint_static_friction"] == tuple(
        0.5 * v for v in da.FRICTION_MODELS["stick"]["joint_static_friction"])
    with pytest.raises(ValueError, match=r"^--friction-model: unknown model 'coulomb'; expected one of"):
        da.friction_options(1.0, "coulomb")


def test_contact_joint_torques_are_the_jacobian_transpose_of_the_wrench():
    rng = np.random.default_rng(3)
    Jl, Ja = rng.normal(size=(3, 7)), rng.normal(size=(3, 7))
    f, t = rng.normal(size=3), rng.normal(size=3)
    tau = da.contact_joint_torques(Jl, Ja, f, t)
    assert np.allclose(tau, np.vstack([Jl, Ja]).T @ np.concatenate([f, t]))
    # a pure torque about a joint's axis loads that joint alone when the other columns are orthogonal to it
    Ja = np.zeros((3, 7))
    Ja[2, 4] = 1.0
    assert np.allclose(da.contact_joint_torques(np.zeros((3, 7)), Ja, np.zeros(3), [0.0, 0.0, 0.2]),
                       [0, 0, 0, 0, 0.2, 0, 0])


def test_pivot_damping_is_the_cheapest_friction_for_the_turn_and_holding_the_tcp_costs_more():
    rng = np.random.default_rng(7)
    b = rng.uniform(0.5, 2.0, 7)
    J = rng.normal(size=(6, 7))
    z = np.array([0.0, 0.0, 1.0])
    held, free = da.pivot_damping(J, b, z)
    # the cheapest joint velocity giving the twist (0, z): the B-weighted pseudo-inverse
    twist = np.concatenate([np.zeros(3), z])
    qd = np.diag(1 / b) @ J.T @ np.linalg.solve(J @ np.diag(1 / b) @ J.T, twist)
    assert J @ qd == pytest.approx(twist, abs=1e-9)
    assert held == pytest.approx(qd @ (b * qd), rel=1e-9)
    # any other joint velocity with the same twist costs more
    null = np.linalg.svd(J)[2][-1]
    assert (qd + 0.1 * null) @ (b * (qd + 0.1 * null)) > held
    # a moment alone (the TCP free to move) meets less friction than a turn about the held TCP
    assert 0 < free < held
    # friction three times as high: three times the damping
    held2, free2 = da.pivot_damping(J[:, :6], 3.0 * b[:6], z)
    held1, free1 = da.pivot_damping(J[:, :6], b[:6], z)
    assert held2 == pytest.approx(3.0 * held1) and free2 == pytest.approx(3.0 * free1)


def test_a_flat_peg_end_is_a_plain_cylinder_and_a_bad_end_is_refused():
    assert get_world("dual_arm").tool.kind == "peg"
    flat = get_world("dual_arm", peg_end="flat")
    assert flat.tool.kind == "flat_peg" and flat.tool.radius == get_world("dual_arm").tool.radius
    with pytest.raises(ValueError, match=r"^peg_end: expected 'round' or 'flat', got 'square'$"):
        get_world("dual_arm", peg_end="square")


def test_one_trial_inserts_before_it_settles_and_the_probe_sees_the_contact():
    """One real trial (configuration E, 0 deg, the identified friction): the tip reaches the goal depth before
    the settled window starts, the joint distance up to then is part of the whole, and the probe's contact
    torques are zero before the first contact."""
    probe = da.FrictionProbe(every=5)
    pol = da.split_policy(da.config_policy("E"))
    r = da.run_dual_trial(pol, 0.0, (0.0005, -0.0003), friction="identified", probe=probe)
    assert r["success"], r["reason"]
    assert 0.0 < r["time_inserted"] <= r["time"]
    for arm in ARMS:
        assert 0.0 <= r["joint_dist_inserted"][arm] <= r["joint_dist"][arm]
    f = np.asarray(probe.force[MASTER])
    first = int(np.flatnonzero(f > 0.5)[0])
    assert first > 0 and np.abs(np.asarray(probe.tau_contact[MASTER])[:first]).max() < 0.05
    summary = da.sticking_summary(probe, np.zeros(7))
    assert summary[MASTER]["contact_cycles"] > 0 and len(summary[SLAVE]["max_contact_torque"]) == 7


def test_a_sweep_stops_after_its_first_cell_below_nine_in_ten_and_says_so():
    # 0.5 sim s: the tip has not reached the mouth, every trial times out
    res = da.bench_dual_arm(("B",), (0, 4), trials=1, friction=False, workers=1, say=lambda s: None,
                            max_time=0.5)
    b = res["configs"]["B"]
    assert [c["theta_deg"] for c in b["cells"]] == [0.0] and b["stopped_after_deg"] == 0.0
    assert b["theta_max_deg"] is None and b["cells"][0]["results"][0]["failure"] == "timeout"
    assert res["friction"] == "off" and res["friction_model"] is None
    seen = []
    res = da.bench_dual_arm(("B",), (0,), trials=1, friction="stick", workers=1, say=lambda s: None,
                            max_time=0.5, all_angles=True, on_angle=seen.append,
                            execution={"stall_time": 10.0})
    assert res["configs"]["B"]["stopped_after_deg"] is None and res["friction_model"] == "stick"
    assert [r["partial_up_to_deg"] for r in seen] == [0.0] and "partial_up_to_deg" not in res
    assert res["jam_rule"] == {"progress": da.PROGRESS_JAM}
    # one configuration after the other: the partial results hold the configurations begun, in that order
    seen = []
    res = da.bench_dual_arm(("D", "B"), (0, 4), trials=1, friction=False, workers=1, say=lambda s: None,
                            max_time=0.5, on_angle=seen.append, by_config=True)
    assert [list(r["configs"]) for r in seen] == [["D"], ["D", "B"]] and list(res["configs"]) == ["D", "B"]
    with pytest.raises(ValueError, match="jam_rule: expected one of progress, stall, got 'speed'"):
        da.bench_dual_arm(("B",), (0,), trials=1, jam_rule="speed", say=lambda s: None)


def test_progress_is_depth_gained_or_tilt_lost_over_the_window():
    t = np.arange(0.0, 3.0, 0.05)
    flat = np.full_like(t, 0.02)
    # the window not yet filled: no verdict against the trial
    assert da.made_progress(t[:30], flat[:30], flat[:30], 2.0, 1e-4, 0.05)
    assert not da.made_progress(t, flat, np.full_like(t, 8.0), 2.0, 1e-4, 0.05)
    # slow but steady: 0.1 mm/s deeper, or 0.05 deg/s less tilt, is progress
    assert da.made_progress(t, 0.02 + 1e-4 * t, np.full_like(t, 8.0), 2.0, 1e-4, 0.05)
    assert da.made_progress(t, flat, 8.0 - 0.05 * t, 2.0, 1e-4, 0.05)
    # a tilt that grows and falls back to where the window started gained nothing; nor does a shallower tip
    bump = 8.0 + 0.5 * np.sin(np.pi * (t - t[-1]) / 2.0) ** 2
    assert not da.made_progress(t, 0.02 - 1e-3 * t, bump, 2.0, 1e-4, 0.05)
    # only the last window counts: fast progress before it does not carry over
    early = np.where(t < 0.5, 0.01 * t, 0.005)
    assert not da.made_progress(t, early, np.full_like(t, 8.0), 2.0, 1e-4, 0.05)


def test_a_master_that_never_moves_is_a_jam_by_the_progress_rule_and_a_timeout_without_it():
    pols = da.split_policy(da.config_policy("E", gains={**da.GAINS, "speed": 0.0}, max_time=3.0))
    jam = da.run_dual_trial(pols, 4.0, (0.0, 0.0), max_time=3.0, jam_rule=da.PROGRESS_JAM)
    assert jam["failure"] == "jam" and jam["reason"].startswith("no progress for 2 s at depth -10.0 mm")
    assert da.PROGRESS_JAM["window"] <= jam["time"] < 3.0
    # out of contact the executors' stall rule never fires: only the trial's time ends it
    still = da.run_dual_trial(pols, 4.0, (0.0, 0.0), max_time=3.0)
    assert still["failure"] == "timeout" and still["time"] >= 3.0


# ------------------------------------------------------------------------------------------- policies
def _single_policy():
    return da.split_policy(da.config_policy("B"))[MASTER]


def test_two_arm_policy_schema_and_its_refusals():
    pol = da.config_policy("A")
    assert policy_robots(pol) == [MASTER, SLAVE]
    parts = da.split_policy(pol)
    assert parts[MASTER]["phases"][0]["centre_of_compliance"] == "wrist"
    assert parts[SLAVE]["phases"][0]["translation"]["compliant_axes"] == []
    assert "robot" not in parts[SLAVE]["phases"][0]
    bad = json.loads(json.dumps(pol))
    bad["phases"][1]["robot"] = "left"
    with pytest.raises(PolicyError, match=r"^phases\[1\]\.robot: no robot has namespace 'left'; the robots: "
                                          r"master, slave"):
        da.split_policy(bad)
    mixed = json.loads(json.dumps(pol))
    del mixed["phases"][0]["robot"]
    with pytest.raises(PolicyError, match=r"^phases\[0\]\.robot: missing"):
        policy_robots(mixed)
    with pytest.raises(PolicyError, match=r"^phases: no phase for robot 'other'"):
        policy_for_robot(pol, "other")
    single = _single_policy()
    assert policy_for_robot(single, "anyone") is single


def test_transfer_gives_the_slave_the_same_world_compliance_standing_still():
    src = _single_policy()
    out = transfer_to_slave(src)
    master = policy_for_robot(out, MASTER)["phases"]
    slave = policy_for_robot(out, SLAVE)["phases"]
    assert master == src["phases"]
    assert len(slave) == 1
    for part in ("translation", "rotation"):
        s, m = slave[0][part], src["phases"][0][part]
        assert s["desired_direction"] is None and s["speed"] == 0.0
        assert s["compliant_axes"] == m["compliant_axes"] and s["stiffness"] == m["stiffness"]
    assert slave[0]["centre_of_compliance"] == "tooltip" and slave[0]["pitch"] is None
    assert "goal_distance" not in still_phase({**src["phases"][0], "execution": {"goal_distance": 0.03}})
    with pytest.raises(PolicyError, match=r"^transfer: expected two different robot namespaces"):
        transfer_to_slave(src, to=MASTER)


def test_rotated_policy_keeps_its_gains_in_the_turned_frame():
    src = _single_policy()
    R = da.DEMO_TO_DUAL
    assert np.allclose(R @ R.T, np.eye(3)) and np.linalg.det(R) == pytest.approx(1.0)
    out = rotate_policy(src, R)
    a, b = src["phases"][0]["translation"], out["phases"][0]["translation"]
    assert np.allclose(R @ np.array(a["desired_direction"]), b["desired_direction"])
    assert np.allclose(R @ np.array(a["stiffness"]) @ R.T, b["stiffness"])
    with pytest.raises(ValueError, match=r"^rotate_policy: expected a proper 3x3 rotation"):
        rotate_policy(src, np.diag([1.0, 1.0, -1.0]))
    one = restrict_rotation(src, [0.0, 0.0, 1.0], 20.0)["phases"][0]["rotation"]
    K = np.array(one["stiffness"])
    assert one["compliant_axes"] == [[0.0, 0.0, 1.0]] and np.allclose(K @ [0, 0, 1.0], 0.0)
    assert np.allclose(np.sort(np.linalg.eigvalsh(K)), [0.0, 20.0, 20.0])


def test_joint_distances_and_theta_max():
    q = np.zeros((3, 7))
    q[1, 0], q[2, :2] = 0.3, [0.3, 0.4]
    w = da.link_weights(da.arm_link_lengths(0.08))
    d = da.joint_distances(q, w)
    assert d["joint_dist"] == pytest.approx(0.7) and d["max_joint_dist"] == pytest.approx(0.7)
    assert w.mean() == pytest.approx(1.0)
    assert d["weighted_joint_dist"] == pytest.approx(0.3 * w[0] + 0.4 * w[1])
    cells = [{"theta_deg": t, "trials": 10, "successes": s} for t, s in ((0, 10), (4, 9), (8, 8), (12, 10))]
    assert da.theta_max(cells) == 4
    assert da.theta_max([{"theta_deg": 0, "trials": 10, "successes": 8}]) is None


# ------------------------------------------------------------------------------------------- lockstep
def test_lockstep_waits_for_every_active_robot_and_the_listed_ones():
    spec = get_world("dual_arm")
    world = World(spec, robots=da.arm_specs(spec))
    core = SimCore(world, lockstep=True, steps_per_command=2)
    try:
        core.start()
        t = world.t
        core.command(0, [0.0] * 6, core.last_pub_ns)  # robot 1 not active yet: robot 0 alone steps the world
        assert world.t > t
        core.command(1, [0.0] * 6, None)  # active, answers no state
        t = world.t
        core.command(0, [0.0] * 6, core.last_pub_ns)
        assert world.t == t  # robot 1 has not answered the newest state
        core.command(1, [0.0] * 6, core.last_pub_ns)
        assert world.t > t
    finally:
        core.close()
    world = World(spec, robots=da.arm_specs(spec))
    core = SimCore(world, lockstep=True, steps_per_command=2, lockstep_wait=(0, 1))
    try:
        core.start()
        t = world.t
        core.command(0, [0.0] * 6, core.last_pub_ns)
        assert world.t == t  # robot 1 is waited for before its first command
        core.publish_all()  # a re-publish of the same state keeps the answer of robot 0
        core.command(1, [0.0] * 6, core.last_pub_ns)
        assert world.t > t
        with pytest.raises(ValueError, match=r"^lockstep_wait: robot 2 does not exist"):
            SimCore(world, lockstep=True, lockstep_wait=(2,))
    finally:
        core.close()
    assert parse_start_poses([0.0] * 14, 2) is None
    assert parse_start_poses([1, 0, 0, 0, 0, 0, 1] + [0.0] * 7, 2)[1] is None
    with pytest.raises(ValueError, match=r"^start_pose: expected 7 numbers .* or 7 per robot \(14 for 2\)"):
        parse_start_poses([0.0] * 9, 2)


# ------------------------------------------------------------------------------------------- DDS
def _dds_run(tmp_path, tag, policies, master_pose, stamp_window):
    """Two executor processes (namespaces master, slave) started first, then the sim in lockstep, reset to
    the start poses before its first state; returns the master's tcp_pose by stamp within ``stamp_window``."""
    pytest.importorskip("rclpy")
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from lmc.execute import ACTIVATE, CONFIGURE, change_state
    from lmc.procs import NodeGroup
    from lmc.ros_client import RosClient

    files = {}
    for arm in ARMS:
        files[arm] = tmp_path / f"{tag}_{arm}.yaml"
        files[arm].write_text(dump_policy(policies[arm]))
    poses = {}
    with NodeGroup(log_dir=tmp_path / f"logs_{tag}") as group:
        for arm in ARMS:
            group.start(f"ex_{arm}", "executor", {"policy": str(files[arm]), "lockstep": True,
                                                  "startup_timeout": 120.0, "max_force": 50.0},
                        name="lmc_executor", namespace=f"/{arm}")
        client = RosClient(f"dual_arm_test_{tag}")
        try:
            newest = [-1.0]  # the newest stamp heard (the callback runs in the client's own thread)

            def record(msg):
                st = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
                newest[0] = max(newest[0], st)
                if stamp_window[0] <= st <= stamp_window[1]:
                    p, o = msg.pose.position, msg.pose.orientation
                    poses[round(st, 6)] = (p.x, p.y, p.z, o.x, o.y, o.z, o.w)
            client.node.create_subscription(PoseStamped, "/master/tcp_pose", record,
                                            QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE))
            for arm in ARMS:
                assert change_state(client, f"/{arm}/lmc_executor", CONFIGURE)
                assert change_state(client, f"/{arm}/lmc_executor", ACTIVATE)
                ok, msg = client.trigger(f"/{arm}/lmc_executor/start")
                assert ok, msg
            group.start("sim", "sim", {"world": "dual_arm", "robots": list(ARMS), "lockstep": True,
                                       "lockstep_wait": list(ARMS), "reset_on_start": True,
                                       "start_pose": [float(v) for v in master_pose] + [0.0] * 7,
                                       # world-frame F/T: with the sensor frame the first wrench may come
                                       # before its frame's first pose and is skipped, or not (a race)
                                       "ft_frame": "world",
                                       # the first state again only after 2 s of silence (it may be lost
                                       # before the executors are matched); no copy comes mid-run
                                       "idle_republish": 2.0})
            wait_until(lambda: (group.check_alive() or True) and newest[0] >= stamp_window[1] - 0.01,
                       90.0, f"master tcp_pose stamps up to {stamp_window[1]} s")
        finally:
            client.close()
    return poses


@pytest.mark.ros
def test_the_same_seed_in_lockstep_gives_the_same_result_through_two_executor_processes(tmp_path):
    policies = da.split_policy(da.config_policy("E"))
    offset = da.start_offsets(1, seed=7)[0]
    spec = get_world("dual_arm")
    p0 = (np.asarray(spec.arms[MASTER].start.center) + offset[0] * np.asarray(da.LATERAL_AXIS)
          + offset[1] * np.asarray(da.TILT_AXIS))
    pose = [*p0, *tilted_master_quat(math.radians(4.0))]
    # a wide window: the test's own subscriber is not part of the lockstep loop and may match the sim's
    # publisher only after the first stamps have gone by (a loaded machine: one run's first stamp was at
    # 2.6 s; the loop runs faster than real time, so a late match costs seconds of sim time)
    window = (0.45, 6.0)
    a = _dds_run(tmp_path, "a", policies, pose, window)
    b = _dds_run(tmp_path, "b", policies, pose, window)
    common = sorted(set(a) & set(b))
    assert len(common) >= 20, (sorted(a)[:3], sorted(b)[:3])
    assert all(a[s] == b[s] for s in common)  # bit for bit
    first = np.array(a[common[0]][:3])
    assert np.linalg.norm(first - p0) > 0.001  # the master did move in between (2.5 mm measured by 0.45 s)


# ------------------------------------------------------------------------------------------- the CLI
def test_transfer_cli_writes_refuses_to_overwrite_and_names_bad_input(tmp_path, capsys):
    src = tmp_path / "single.yaml"
    src.write_text(dump_policy(_single_policy()))
    out = tmp_path / "two.yaml"
    res = _lmc(capsys, "transfer", src, "--to", "slave", "-o", out)
    assert res.returncode == 0, res.stderr
    pol = yaml.safe_load(out.read_text())
    assert [ph["robot"] for ph in pol["phases"]] == [MASTER, SLAVE]
    before = out.read_text()
    line = _one_line_exit_2(_lmc(capsys, "transfer", src, "--to", "slave", "-o", out))
    assert "refusing to overwrite" in line and out.read_text() == before
    assert _lmc(capsys, "transfer", src, "--to", "slave", "-o", out, "--force").returncode == 0
    line = _one_line_exit_2(_lmc(capsys, "transfer", src, "--to", "master", "-o", tmp_path / "x.yaml"))
    assert "two different robot namespaces" in line


def test_bench_cli_refuses_a_policy_for_a_missing_robot_a_bad_centre_and_a_bad_config(tmp_path, capsys):
    pol = da.config_policy("E")
    pol["phases"][1]["robot"] = "left"
    bad_ns = tmp_path / "bad_ns.yaml"
    bad_ns.write_text(dump_policy(pol))
    line = _one_line_exit_2(_lmc(capsys, "bench", "dual-arm", "--policy", bad_ns, "--trials", "1"))
    assert "no robot has namespace 'left'" in line
    pol = da.config_policy("E")
    pol["phases"][0]["centre_of_compliance"] = "elbow"
    bad_coc = tmp_path / "bad_coc.yaml"
    bad_coc.write_text(dump_policy(pol))
    line = _one_line_exit_2(_lmc(capsys, "bench", "dual-arm", "--policy", bad_coc, "--trials", "1"))
    assert "centre_of_compliance: expected 'tooltip', 'wrist' or 3 numbers" in line
    line = _one_line_exit_2(_lmc(capsys, "bench", "dual-arm", "--configs", "A,F"))
    assert "unknown configuration 'F'" in line
    line = _one_line_exit_2(_lmc(capsys, "bench", "dual-arm", "--stall-time", "0"))
    assert "--stall-time: expected seconds in (0, 600], got 0.0" in line
    line = _one_line_exit_2(_lmc(capsys, "bench", "dual-arm", "--stall-time", "10"))
    assert "--stall-time: only with --jam-rule stall" in line
