"""The low-gravity controller (eq. 2.6): apparent inertia on the real PyBullet arm, the stability bound of
K_RI (model and refusal at configure), the reaction to the tool's own push left out of the feedback (and
the drift in a hole it removes), the floating funnel and its pose."""
from __future__ import annotations

import json
import math

import numpy as np
import pybullet
import pytest

from lmc_control.low_gravity import (ContactForceController, apparent_inertia, closed_loop_radius, k_ri_bound,
                                     rigid_k_ri_bound)
from lmc_control.runner import PolicyRunner
from lmc_msgs_py.policy import new_policy, validate_policy
from lmc_msgs_py.rotations import yaw_of
from lmc_sim_bridge.physics import World
from lmc_sim_bridge.worlds import get_world
from lmc_sim_bridge.worlds.floating import goal_in_object, moving_overrides


def _phase(**gains):
    eye = np.eye(3)
    return {"name": "lg", "kind": "lmc", "controller": "low_gravity",
            "force_gains": {"engage_force": 0.0, "force": 0.0, "damping_orthogonal": 0.0, **gains},
            "translation": {"desired_direction": [0.0, 0.0, -1.0], "speed": 0.0, "compliant_axes": [],
                            "stiffness": np.zeros((3, 3)).tolist(), "damping": (20 * eye).tolist()},
            "rotation": {"desired_direction": None, "speed": 0.0, "compliant_axes": [],
                         "stiffness": (20 * eye).tolist(), "damping": (2 * eye).tolist()},
            "pitch": None}


def _cartesian_mass(robot, axis):
    """1 / (e^T J_v M^-1 J_v^T e) at the robot's state: the TCP's mass along ``axis`` for a pure force."""
    c = robot.world.client
    q = [float(v) for v in robot.state().q]
    M = np.array(c.calculateMassMatrix(robot.body, q))
    Jl = np.array(robot._Jl)
    e = np.asarray(axis, float)
    return 1.0 / float(e @ Jl @ np.linalg.solve(M, Jl.T) @ e)


def _push_and_measure(k_ri, force=2.0, cycles=6):
    """Push the tool along world x with a known force (an external force on the tool link, which the F/T
    sensor sees) under the low-gravity law with W = z; returns (apparent mass F / a, Cartesian mass), kg.

    The acceleration is the change of the TCP velocity from the end of the first control cycle (the law has
    seen the force once) to the end of the last, ``cycles`` 2 ms cycles after the push began.
    """
    with World("free") as sim:
        robot = sim.robots[0]
        spec = sim.spec
        robot.reset(np.array(spec.start.center, float), np.array(spec.start.quat_xyzw, float))
        lam = _cartesian_mass(robot, (1.0, 0.0, 0.0))
        phase = _phase(k_ri=k_ri, object_mass=1e-3 if k_ri >= 1 else None)
        # no rotational gains: the law's wrench is a pure force at the TCP, which is what Λ is the mass for
        phase["rotation"]["stiffness"] = phase["rotation"]["damping"] = np.zeros((3, 3)).tolist()
        ctrl = ContactForceController(phase)
        s = robot.state()
        ctrl.reset(s.position_world, s.quat_xyzw, sim.t)
        marks = []
        for _ in range(cycles):  # the lockstep protocol: one command per state, two 1 ms steps each
            s = robot.state()
            w = ctrl.update(sim.t, s.position_world, s.quat_xyzw, s.linear_velocity_world,
                            s.angular_velocity_world, s.force_world, s.torque_world)
            robot.set_wrench_command(w)
            for _ in range(2):
                sim.client.applyExternalForce(robot.body, robot.tool_link, [force, 0.0, 0.0],
                                              [float(v) for v in robot.tcp_position], pybullet.WORLD_FRAME)
                sim.step(1)
            marks.append((sim.t, float(robot.state().linear_velocity_world[0])))
        (t1, v1), (t2, v2) = marks[1], marks[-1]
        return force / ((v2 - v1) / (t2 - t1)), lam


def test_a_known_force_on_the_tool_meets_the_inertia_reduced_by_one_plus_k_ri():
    measured0, lam = _push_and_measure(0.0)
    # without feedback the arm answers with its own Cartesian mass
    assert measured0 == pytest.approx(lam, rel=0.10)
    for k_ri in (1.0, 3.0):
        measured, _ = _push_and_measure(k_ri)
        expected = apparent_inertia(lam, k_ri)
        assert measured == pytest.approx(expected, rel=0.10), (k_ri, measured, expected)


def test_stability_bound_rigid_limit_and_rate():
    # rigid contact: 1 against a fixed world, 1 + Λ/m against a free object of mass m
    assert rigid_k_ri_bound(3.0) == 1.0
    assert rigid_k_ri_bound(3.0, 2.0) == pytest.approx(2.5)
    # a very stiff, well damped contact sampled slowly looks rigid to the loop
    k = 1e9
    c = 2 * 0.7 * math.sqrt(k * 3.0)
    assert k_ri_bound(100.0, 3.0, k, None, c) == pytest.approx(1.0, rel=0.05)
    assert k_ri_bound(100.0, 3.0, k, 2.0, c) == pytest.approx(2.5, rel=0.05)
    # a softer contact: the faster the loop, the larger the stable gain
    k = 1e5
    c = 2 * 0.2 * math.sqrt(k * 3.0)
    bounds = [k_ri_bound(rate, 3.0, k, None, c) for rate in (250.0, 500.0, 1000.0, 2000.0)]
    assert all(b2 > b1 for b1, b2 in zip(bounds, bounds[1:]))
    kb = bounds[1]
    assert closed_loop_radius(0.95 * kb, 500.0, 3.0, k, None, c) < 1.0 < closed_loop_radius(1.05 * kb, 500.0,
                                                                                             3.0, k, None, c)


def test_an_unstable_k_ri_is_refused_at_configure_naming_the_bound():
    ok = validate_policy(new_policy([_phase(k_ri=0.9)]))
    PolicyRunner(ok)
    bad = validate_policy(new_policy([_phase(k_ri=1.2)]))
    with pytest.raises(ValueError) as exc:
        PolicyRunner(bad)
    msg = str(exc.value)
    assert "\n" not in msg and "phases[0]" in msg and "k_ri" in msg and "k_ri < 1" in msg and "500 Hz" in msg
    soft = validate_policy(new_policy([_phase(k_ri=20.0, contact_stiffness=1e5, contact_damping=220.0,
                                              apparent_mass=3.0, loop_rate=250.0)]))
    with pytest.raises(ValueError, match=r"unstable at 250 Hz; expected k_ri < \d"):
        PolicyRunner(soft)


def test_floating_funnel_stands_still_moves_when_pushed_and_reports_its_pose():
    spec = get_world("floating_funnel", mass=1.0, table_friction=0.005)
    with World(spec) as sim:
        sim.robots[0].reset(np.array(spec.start.center, float), np.array(spec.start.quat_xyzw, float))
        p0, q0 = sim.object_pose()
        assert np.allclose(p0, spec.geometry["hole_center"], atol=1e-4)
        sim.step(300)
        p1, _ = sim.object_pose()
        assert np.linalg.norm(np.subtract(p1, p0)) < 1e-4  # resting on the table
        bid = sim.moving_ids[0]
        for _ in range(300):  # 1 N along +y for 0.3 s on 1 kg with friction 0.005: it slides
            sim.client.applyExternalForce(bid, -1, [0.0, 1.0, 0.0], [0.0, 0.0, 0.0], pybullet.LINK_FRAME)
            sim.step(1)
        p2, q2 = sim.object_pose()
        a = (1.0 - 0.005 * 9.81 * 1.0) / 1.0
        assert p2[1] - p0[1] == pytest.approx(0.5 * a * 0.3 ** 2, rel=0.15)
        inside = np.array([p2[0], p2[1], p2[2] - 0.02])
        assert goal_in_object(spec, inside, p2, 0.0)
        assert not goal_in_object(spec, inside, p0, 0.0) or abs(p2[1] - p0[1]) < spec.geometry["hole_half"]
    with World(get_world("floating_funnel", table_friction=0.3)) as sim:
        sim.robots[0].reset(np.array(spec.start.center, float), np.array(spec.start.quat_xyzw, float))
        bid = sim.moving_ids[0]
        p0, _ = sim.object_pose()
        for _ in range(300):  # the same push cannot overcome 0.3 x 2 kg x g
            sim.client.applyExternalForce(bid, -1, [0.0, 1.0, 0.0], [0.0, 0.0, 0.0], pybullet.LINK_FRAME)
            sim.step(1)
        assert np.linalg.norm(np.subtract(sim.object_pose()[0], p0)) < 2e-4


def test_object_offset_moves_the_floating_body_and_its_geometry():
    spec = get_world("floating_funnel", object_offset=(0.012, -0.02, 0.15))
    hole = np.array(spec.geometry["hole_center"])
    with World(spec) as sim:
        sim.robots[0].reset(np.array(spec.start.center, float), np.array(spec.start.quat_xyzw, float))
        sim.step(100)
        p, q = sim.object_pose()
    assert np.allclose(p, hole, atol=1e-4) and not np.allclose(hole, get_world("floating_funnel").geometry[
        "hole_center"], atol=1e-3)
    assert yaw_of(q) == pytest.approx(0.15, abs=1e-3)
    assert goal_in_object(spec, hole - [0.0, 0.0, 0.02], p, yaw_of(q))


def test_moving_overrides_refuse_a_bad_value_or_a_world_without_a_moving_body_in_one_line():
    floating, valley, funnel = (get_world(n) for n in ("floating_funnel", "valley", "funnel"))
    assert moving_overrides(floating) == {} and moving_overrides(valley) == {}
    assert moving_overrides(floating, 0.5, 0.005) == {"mass": 0.5, "table_friction": 0.005}
    for args, words in (((valley, 2.0, -1.0), ("object_mass", "valley", "floating_funnel")),
                        ((funnel, 0.0, 0.3), ("table_friction", "no moving object")),
                        ((floating, -1.0, -1.0), ("object_mass", "> 0")),
                        ((floating, 0.0, -0.5), ("table_friction", ">= 0")),
                        ((floating, math.nan, -1.0), ("object_mass",))):
        with pytest.raises(ValueError) as exc:
            moving_overrides(*args)
        assert "\n" not in str(exc.value) and all(w in str(exc.value) for w in words), str(exc.value)


@pytest.mark.ros
def test_sim_node_sets_mass_friction_and_offset_and_the_recorder_keeps_the_object_pose(tmp_path):
    """The sim node (floating_funnel, 0.5 kg, friction 0.25, shifted and turned) and the recorder as real
    processes over loopback DDS: the bag's object_pose messages are the funnel where it was put."""
    from rosbags.rosbag2 import Reader
    from std_msgs.msg import String

    from lmc.procs import NodeGroup
    from lmc.ros_client import RosClient
    from lmc_msgs_py.bag_writer import typestore

    offset = [0.01, -0.015, 0.1]
    spec = get_world("floating_funnel", object_offset=offset)
    client = RosClient("test_object_pose")
    try:
        client.subscribe_latest(String, "/sim_status")
        with NodeGroup(log_dir=tmp_path / "logs") as group:
            group.start("sim", "sim", {"world": "floating_funnel", "object_mass": 0.5, "table_friction": 0.25,
                                       "object_offset": offset, "reset_on_start": True})
            group.start("rec", "recorder", {"topics": ["/object_pose"], "output_dir": str(tmp_path),
                                            "bag_name": "floating"}, name="lmc_recorder")
            client.wait_for(lambda: client.latest("/sim_status") is not None, 60, "sim_status",
                            check=group.check_alive)
            status = json.loads(client.latest("/sim_status").data)
            assert client.wait_recorder_matched("/lmc_recorder", 60, check=group.check_alive) == ""
            ok, msg = client.trigger("/lmc_recorder/start", 30.0)
            assert ok, msg
            t0 = json.loads(client.latest("/sim_status").data)["t"]
            client.wait_for(lambda: json.loads(client.latest("/sim_status").data)["t"] > t0 + 0.5, 60,
                            "0.5 s of sim time recorded", check=group.check_alive)
            ok, msg = client.trigger("/lmc_recorder/stop", 30.0)
            assert ok, msg
    finally:
        client.close()
    assert status["world_params"]["mass"] == 0.5 and status["world_params"]["table_friction"] == 0.25
    ts = typestore()
    poses, stamps = [], []
    with Reader(tmp_path / "floating") as reader:
        conns = [c for c in reader.connections if c.topic == "/object_pose"]
        assert conns and conns[0].msgtype == "geometry_msgs/msg/PoseStamped"
        for _, _, raw in reader.messages(connections=conns):
            m = ts.deserialize_cdr(raw, conns[0].msgtype)
            assert m.header.frame_id == "world"
            stamps.append(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)
            o = m.pose.orientation
            poses.append((m.pose.position.x, m.pose.position.y, m.pose.position.z, o.x, o.y, o.z, o.w))
    assert len(poses) >= 100 and len(set(stamps)) == len(stamps)  # 500 Hz for 0.5 s, one per feedback set
    p = np.array(poses)
    assert np.abs(p[:, :3] - spec.geometry["hole_center"]).max() < 1e-3  # where the offset put it, standing
    assert all(yaw_of(q) == pytest.approx(0.1, abs=2e-3) for q in p[:, 3:])


@pytest.mark.ros
def test_sim_node_refuses_a_moving_body_parameter_in_one_line():
    import subprocess
    import sys

    for params, words in ((["world:=valley", "object_mass:=2.0"], ("object_mass", "valley", "no moving object")),
                          (["world:=floating_funnel", "table_friction:=-0.5"], ("table_friction", ">= 0"))):
        cmd = [sys.executable, "-m", "lmc_sim_bridge.nodes.sim_node", "--ros-args"]
        for p in params:
            cmd += ["-p", p]
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        lines = [ln for ln in res.stderr.splitlines() if ln.strip() and "pybullet build time" not in ln]
        assert res.returncode == 2 and len(lines) == 1 and all(w in lines[0] for w in words), res.stderr


def test_the_teacher_demonstrates_on_the_floating_funnel_and_it_stands_with_the_air_off():
    from lmc_sim_bridge.teacher import run_demo_inprocess

    for i in (0, 1):  # above the +x side and above the +y side
        demo = run_demo_inprocess("floating_funnel", i, seed=3)
        g = demo.meta["geometry"]
        rel = demo.position_world[-1] - g["hole_center"]
        assert demo.meta["done"] and abs(rel[0]) < g["hole_half"] and abs(rel[1]) < g["hole_half"]
        f = np.linalg.norm(demo.force_world, axis=1)
        assert f[0] < 0.5 and f.max() > 2.0  # it starts free and pushes on the funnel's side


def test_bench_gain_overrides_are_checked_by_the_controller_in_one_line():
    from lmc.bench.low_gravity import check_k_ri, low_gravity_policy, parse_gains, steps_per_command_for

    assert parse_gains(["damping_orthogonal=40", "force=4"]) == {"damping_orthogonal": 40.0, "force": 4.0}
    for bad, words in ((["k_ri=1"], ("--gain", "KEY=NUMBER")), (["damping"], ("--gain",)),
                       (["force=much"], ("--gain force", "a number"))):
        with pytest.raises(ValueError) as exc:
            parse_gains(bad)
        assert "\n" not in str(exc.value) and all(w in str(exc.value) for w in words)
    check_k_ri(None, [0.5, 2.0], {"damping_orthogonal": 40.0})
    with pytest.raises(ValueError, match=r"^force_gains\.kp: expected a number >= 0"):
        check_k_ri(None, [2.0], {"kp": -1.0})
    with pytest.raises(ValueError, match=r"force_gains\.k_ri: 3 makes the loop unstable"):
        check_k_ri(3.0, [2.0])
    assert [steps_per_command_for(r) for r in (1000.0, 500.0, 1000.0 / 3)] == [1, 2, 3]
    for bad in (300.0, 2000.0, 0.0, math.inf):
        with pytest.raises(ValueError, match=r"^--loop-rate: expected 1000 Hz divided by an integer"):
            steps_per_command_for(bad)
    policy = {"phases": [{"translation": {"desired_direction": [0.0, 0.0, -1.0]}}]}
    g = low_gravity_policy(policy, 2.0, None, {"damping_orthogonal": 40.0})["phases"][0]["force_gains"]
    assert g["damping_orthogonal"] == 40.0 and g["object_mass"] == 2.0 and 0 < g["k_ri"] < 1 + 0.8 / 2.0


def test_the_bench_leaves_the_own_reaction_out_while_the_law_defaults_to_eq_2_6():
    import importlib.util
    import pathlib

    from lmc.bench.low_gravity import low_gravity_policy
    from lmc_control.low_gravity import DEFAULT_FORCE_GAINS

    policy = {"phases": [{"translation": {"desired_direction": [0.0, 0.0, -1.0]}}]}
    g = low_gravity_policy(policy, 0.5)["phases"][0]["force_gains"]
    assert (g["reaction_excluded"], g["reaction_angle"]) == (1.0, 30.0)
    assert DEFAULT_FORCE_GAINS["reaction_excluded"] == 0.0  # a policy without the key runs eq. 2.6 as written
    g = low_gravity_policy(policy, 0.5, None, {"reaction_excluded": 0.0})["phases"][0]["force_gains"]
    assert g["reaction_excluded"] == 0.0  # the sweep's and the traces' way back to eq. 2.6
    # the sweep's summary counts the trials that ended by the timeout, per setting
    path = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "low_gravity_sweep.py"
    spec = importlib.util.spec_from_file_location("low_gravity_sweep", path)
    sweep = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(sweep)
    trial = {"contact_losses": 0, "contact_losses_centre_rule": 0, "success": True, "loss_starts": [],
             "displacement_mm": 10.0, "yaw_change_deg": 0.1, "peak_force": 3.0, "time": 2.5,
             "reason": "stalled", "mass": 0.5}
    results = [trial, {**trial, "reason": "timeout", "time": 15.0, "displacement_mm": 70.0},
               {**trial, "mass": 2.0}]
    o = sweep.summarize_setting({}, results, [0.5, 2.0])
    assert (o["trials"], o["successes"], o["timeouts"], o["max_displacement_mm"]) == (3, 3, 1, 70.0)
    assert o["no_loss_by_mass"] == {"0.5": 2, "2.0": 1}


def test_contact_losses_count_the_tool_leaving_the_funnel_not_the_ball_rolling_into_the_hole():
    from lmc.bench.low_gravity import LOSS_TIME, ContactLossCounter
    from lmc_sim_bridge.worlds.base import ToolSpec

    r = ToolSpec().tip_to_surface

    def count(gap, height_begin, height_end, clearance):
        c = ContactLossCounter(clearance)
        t, T = 0.0, 0.002
        for _ in range(10):  # in contact on the funnel's side
            c.update(t, 2.0, 0.02)
            t += T
        n = int(round(gap / T))
        for i in range(n):  # no force, the TCP going from height_begin to height_end
            c.update(t, 0.0, height_begin + (height_end - height_begin) * i / max(n - 1, 1))
            t += T
        c.update(t, 1.5, height_end)  # contact again
        return len(c.episodes)
    # off the side and back onto it, for longer than LOSS_TIME: a loss by either rule; shorter: none
    assert count(1.5 * LOSS_TIME, 0.02, 0.018, r) == count(1.5 * LOSS_TIME, 0.02, 0.018, 0.0) == 1
    assert count(0.8 * LOSS_TIME, 0.02, 0.018, r) == 0
    # a ball that rolls over the 45° edge of the hole leaves it with its centre r / sqrt(2) above the rim and
    # meets the tube wall with its centre still above the rim: the centre rule counts that drop, the ball
    # rule does not
    drop = (3.0 * LOSS_TIME, r / math.sqrt(2.0), 0.15 * r)
    assert count(*drop, 0.0) == 1 and count(*drop, r) == 0
    # a drop that ends below the rim is none by either rule
    assert count(3.0 * LOSS_TIME, r / math.sqrt(2.0), -0.01, 0.0) == 0


def test_the_feedback_leaves_out_the_reaction_to_the_own_push_and_keeps_what_exceeds_it():
    from lmc_control.low_gravity import feedback_force, own_push_reaction

    rng = np.random.default_rng(12)
    for theta in np.radians([3.3, 10.0, 45.0, 70.0]):
        d = np.array([0.0, 0.0, -1.0])  # W: the push direction
        a = rng.uniform(0, 2 * math.pi)
        n = np.array([math.sin(theta) * math.cos(a), math.sin(theta) * math.sin(a),
                      math.cos(theta)])  # the surface's normal, theta from -d
        f_d = 3.0 * d
        f_m = (3.0 / math.cos(theta)) * n  # the steady contact: the PI holds W F_m = -F_d
        Q = np.eye(3) - np.outer(d, d)
        full = np.linalg.norm(Q @ feedback_force(f_m, f_d, 0.0))
        left = np.linalg.norm(Q @ feedback_force(f_m, f_d, 1.0))
        half = np.linalg.norm(Q @ feedback_force(f_m, f_d, 0.5))
        # what is left across W is the part of the steady force the push does not explain: sin^2 of the angle
        assert left / full == pytest.approx(math.sin(theta) ** 2, rel=1e-9)
        assert left < half < full
        # an impact beyond the steady force is fed back in full, along the normal
        extra = own_push_reaction(f_m, f_d) + 5.0 * n
        assert feedback_force(extra, f_d, 1.0) == pytest.approx(5.0 * n)
    # no force, or a force from behind the push: nothing is left out
    assert np.all(own_push_reaction(np.zeros(3), [0.0, 0.0, -3.0]) == 0.0)
    assert feedback_force([0.0, 0.0, -2.0], [0.0, 0.0, -3.0], 1.0) == pytest.approx([0.0, 0.0, -2.0])
    for bad, words in (({"reaction_excluded": 1.5}, "reaction_excluded: expected a fraction from 0 to 1"),
                       ({"reaction_angle": 0.0}, "reaction_angle: expected degrees in (0, 180]")):
        with pytest.raises(ValueError) as exc:
            ContactForceController(_phase(k_ri=0.5, **bad))
        assert str(exc.value).startswith("force_gains." + words) and "\n" not in str(exc.value)


def test_the_reaction_angle_keeps_the_feedback_on_a_side_and_leaves_the_reaction_out_on_a_floor():
    from lmc_control.low_gravity import feedback_force, reaction_weight

    f_d = np.array([0.0, 0.0, -3.0])
    Q = np.diag([1.0, 1.0, 0.0])

    def steady(phi_deg):  # the steady force on a surface whose normal is phi from -F_d
        p = math.radians(phi_deg)
        return (3.0 / math.cos(p)) * np.array([math.sin(p), 0.0, math.cos(p)])
    side, floor = steady(45.0), steady(3.3)
    # within half the angle: all of it left out; beyond the angle: the feedback of eq. 2.6 unchanged
    assert reaction_weight(floor, f_d, 30.0) == 1.0 and reaction_weight(side, f_d, 30.0) == 0.0
    assert np.array_equal(feedback_force(side, f_d, 1.0, 30.0), side)
    assert np.linalg.norm(Q @ feedback_force(floor, f_d, 1.0, 30.0)) == pytest.approx(
        math.sin(math.radians(3.3)) ** 2 * np.linalg.norm(Q @ floor), rel=1e-9)
    # in between it fades without a step, and 180 degrees leaves it out wherever the push meets the surface
    w = [reaction_weight(steady(a), f_d, 30.0) for a in np.linspace(14.0, 31.0, 69)]
    assert all(b <= a for a, b in zip(w, w[1:])) and max(abs(np.diff(w))) < 0.05
    assert reaction_weight(side, f_d, 180.0) == 1.0 and reaction_weight(np.zeros(3), f_d, 30.0) == 0.0


def _drift_in_the_hole(reaction_excluded, tilt_deg=5.0, mass=0.5, duration=1.0):
    """The tool pressing 3 N on the floor of the hole of a light floating funnel (friction 0.005) along a
    ``W`` tilted ``tilt_deg`` from -z; returns the funnel's speed over the last 0.2 s (m/s) and ``k_ri``."""
    spec = get_world("floating_funnel", mass=mass, table_friction=0.005)
    axis = np.array(spec.geometry["hole_center"])
    th = math.radians(tilt_deg)
    k_ri = 0.8 * (1.0 + 0.8 / mass)
    phase = _phase(engage_force=0.0, force=3.0, kp=0.9, ki=5.0, damping=10.0, damping_orthogonal=100.0,
                   k_ri=k_ri, apparent_mass=0.8, object_mass=mass, force_median=3,
                   reaction_excluded=reaction_excluded)
    phase["translation"]["desired_direction"] = [math.sin(th), 0.0, -math.cos(th)]
    with World(spec) as sim:
        robot = sim.robots[0]
        # the ball's centre 1.5 mm above where it rests on the floor
        robot.reset(axis + [0.0, 0.0, -0.027], np.asarray(spec.start.quat_xyzw, float))
        ctrl = ContactForceController(phase, timeout=100.0)
        s = robot.state()
        ctrl.reset(s.position_world, s.quat_xyzw, sim.t)
        t0, marks = sim.t, []
        while sim.t - t0 < duration:
            s = robot.state()
            robot.set_wrench_command(ctrl.update(sim.t, s.position_world, s.quat_xyzw,
                                                 s.linear_velocity_world, s.angular_velocity_world,
                                                 s.force_world, s.torque_world))
            sim.step(2)
            if sim.t - t0 >= duration - 0.2:
                marks.append((sim.t, np.array(sim.object_pose()[0][:2])))
        assert np.linalg.norm(s.force_world) > 2.0  # it presses on the floor throughout
    (ta, pa), (tb, pb) = marks[0], marks[-1]
    return float(np.linalg.norm(pb - pa) / (tb - ta)), k_ri


def test_leaving_the_own_reaction_out_of_the_feedback_removes_its_share_of_the_drift_in_the_hole():
    full, k_ri = _drift_in_the_hole(0.0)
    left, _ = _drift_in_the_hole(1.0)
    # the floor's reaction to a push tilted from its normal drives tool and funnel sideways; fed back it
    # drives them (1 + K_RI) times as fast as the reaction alone does
    assert full > 0.002 and left / full == pytest.approx(1.0 / (1.0 + k_ri), rel=0.25)
