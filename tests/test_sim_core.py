"""The simulator's core without ROS: the peak-force filter, lockstep stamp gating, start poses, reset."""
import numpy as np
import pytest

from lmc_msgs_py import names
from lmc_sim_bridge.physics import World
from lmc_sim_bridge.sim_core import PeakForce, SimCore, parse_start_pose


def test_peak_force_ignores_one_sample_spikes():
    f = PeakForce()
    assert f.update([30.0, 0.0, 0.0]) == 0.0  # a single-sample impact
    assert f.update([0.0, 0.0, 0.0]) == 0.0
    f.update([0.0, 3.0, 4.0])
    assert f.update([0.0, 0.0, 6.0]) == pytest.approx(5.0)  # held for two samples: the smaller one counts
    f.reset()
    assert f.peak == 0.0


def test_parse_start_pose():
    assert parse_start_pose([0.0] * 7) is None
    pose = parse_start_pose([0.6, 0.0, 0.2, 0.0, 0.0, 0.0, 2.0])
    assert pose == [0.6, 0.0, 0.2, 0.0, 0.0, 0.0, 1.0]
    with pytest.raises(ValueError, match="quaternion"):
        parse_start_pose([0.6, 0.0, 0.2, 0.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="finite"):
        parse_start_pose([float("nan"), 0.0, 0.2, 0.0, 0.0, 0.0, 1.0])


def test_lockstep_steps_only_on_answers_to_the_newest_state():
    stamps = []
    core = SimCore(World("free"), lockstep=True, steps_per_command=2,
                   on_publish=lambda sec, nsec: stamps.append(sec * 1_000_000_000 + nsec))
    try:
        core.start()
        assert stamps == [core.last_pub_ns] and core.world.t == 0.0
        newest = core.last_pub_ns
        core.command(0, [0.0] * 6, newest)
        assert core.world.steps == 2 and len(stamps) == 2 and core.last_pub_ns == 2_000_000
        core.command(0, [0.0] * 6, newest)  # an answer to an older state: commanded, no step
        core.command(0, [0.0] * 6, None)
        core.teacher(0, [0.0] * 6, core.last_pub_ns)  # not the lockstep topic
        assert core.world.steps == 2 and len(stamps) == 2
        core.publish_if_idle(idle=0.0)  # a re-publish of the same state: one answer to it steps once
        core.command(0, [0.0] * 6, core.last_pub_ns)
        core.command(0, [0.0] * 6, stamps[-2])
        assert core.world.steps == 4
        st = core.status()["robots"]["/"]
        assert st["controller_active"] and not st["holding"] and len(st["tcp_position"]) == 3
    finally:
        core.close()


def test_lockstep_on_the_teacher_and_reset():
    core = SimCore(World("free"), lockstep=True, lockstep_topic=names.TEACHER_WRENCH)
    try:
        core.start()
        core.command(0, [0.0] * 6, core.last_pub_ns)  # a controller's answer does not step
        assert core.world.steps == 0
        core.teacher(0, [0.0, 0.0, 1.0, 0.0, 0.0, 0.0], core.last_pub_ns)
        assert core.world.steps == 2
        ch = core.channels[0]
        ch.peak.peak = 7.0
        start = np.array(core.world.spec.start.center) + [0.01, 0.0, 0.0]
        t = core.reset([*start, 1.0, 0.0, 0.0, 0.0])
        assert t == core.world.t and ch.peak_force == 0.0 and not ch.active
        assert np.allclose(ch.last_position, start, atol=1e-4)
    finally:
        core.close()


def test_commands_beyond_the_robot_limits_are_clamped_counted_and_warned():
    """A 1e9 N wrench_command moves the TCP no more than a 200 N one (it once threw the TCP 1.4 m); the
    status counts it and one warning per second says so. The same for teacher_wrench."""
    warnings = []

    def run(wrench, topic=names.WRENCH_COMMAND, cycles=10):
        core = SimCore(World("free"), lockstep=True, lockstep_topic=topic, warn=warnings.append)
        try:
            core.start()
            p0 = np.array(core.channels[0].last_position)
            feed = core.command if topic == names.WRENCH_COMMAND else core.teacher
            for _ in range(cycles):
                feed(0, wrench, core.last_pub_ns)
            return np.linalg.norm(np.array(core.channels[0].last_position) - p0), core.status()["robots"]["/"]
        finally:
            core.close()

    huge, st = run([1e9, 0, 0, 0, 0, 0])  # 20 ms
    assert huge < 0.1, huge  # 200 N for 20 ms; unclamped, 1e9 N threw the TCP 0.6 m
    limit, limited = run([200.0, 0, 0, 0, 0, 0])
    assert huge == pytest.approx(limit, rel=1e-6), (huge, limit)  # scaled to exactly the limit
    assert limited["clamped_commands"] == 0 and len(warnings) == 1
    assert st["clamped_commands"] == 10 and st["clamped_teacher_wrenches"] == 0
    assert len(warnings) == 1 and "wrench_command" in warnings[0] and "200 N" in warnings[0]
    far, st = run([1e308, -1e308, 1e308, 1e308, 0, 0])  # no overflow to inf or 0 in the norm
    assert st["clamped_commands"] == 10 and 0.01 < far < 0.1, far
    teacher_limit, _ = run([0, 0, 200.0, 0, 0, 0], topic=names.TEACHER_WRENCH)
    teacher_huge, st = run([0, 0, 1e9, 0, 0, 0], topic=names.TEACHER_WRENCH)
    assert teacher_huge == pytest.approx(teacher_limit, rel=1e-6)
    assert st["clamped_teacher_wrenches"] == 10 and st["clamped_commands"] == 0
    _, st = run([0, 0, 0, 0, 0, 1e6])  # torque beyond 30 N m
    assert st["clamped_commands"] == 10


def test_clamp_wrench_keeps_the_direction():
    from lmc_sim_bridge.physics import RobotSpec, clamp_wrench

    w, clamped = clamp_wrench([300.0, 400.0, 0.0, 0.0, 0.0, 3.0], 200.0, 30.0)
    assert clamped and w == pytest.approx([120.0, 160.0, 0.0, 0.0, 0.0, 3.0])
    w, clamped = clamp_wrench([1.7e308, 1.7e308, 0.0, 0.0, -1e300, 0.0], 200.0, 30.0)
    assert clamped and w == pytest.approx([200 / 2 ** 0.5, 200 / 2 ** 0.5, 0.0, 0.0, -30.0, 0.0])
    w, clamped = clamp_wrench([1.0, 2.0, 3.0, 0.1, 0.2, 0.3], 200.0, 30.0)
    assert not clamped and w == [1.0, 2.0, 3.0, 0.1, 0.2, 0.3]
    with pytest.raises(ValueError, match="max_command_force"):
        RobotSpec(max_command_force=float("nan"))


def test_a_silent_teacher_lets_go():
    """Real time: a teacher_wrench is held only while the teacher keeps sending; a teacher that died
    mid-push must not leave its force on the arm."""
    from _helpers import wait_until

    warnings = []
    core = SimCore(World("free"), command_timeout=0.1, warn=warnings.append)
    try:
        core.start()
        robot = core.channels[0].robot
        core.teacher(0, [0.0, 0.0, 5.0, 0.0, 0.0, 0.0], None)
        assert robot._w_teacher[2] == 5.0
        wait_until(lambda: robot._w_teacher == [0.0] * 6, 5.0, "the teacher wrench to be let go")
        assert any("teacher_wrench silent" in w for w in warnings), warnings
    finally:
        core.close()


def test_unusable_samples_are_named():
    from lmc_sim_bridge.teaching import unusable_sample

    good_pose = [0.6, 0.0, 0.2, 1.0, 0.0, 0.0, 0.0]
    assert unusable_sample("tcp_pose", good_pose, "world") is None
    assert unusable_sample("tcp_pose", good_pose, "/world") is None
    for kind, values, frame, words in (
            ("tcp_pose", [np.nan] + good_pose[1:], "world", "NaN/inf"),
            ("tcp_pose", good_pose, "tool", "frame 'tool'"),
            ("tcp_pose", good_pose, "", "frame ''"),
            ("tcp_pose", [1e308, -1e308, 0, 1, 0, 0, 0], "world", "plausible 100 m"),
            ("tcp_pose", [0.6, 0, 0.2, 0, 0, 0, 0], "world", "norm 0"),
            ("tcp_twist", [0, 0, 0, 0, 0, 1e3], "world", "rad/s"),
            ("ft_wrench", [2e4, 0, 0, 0, 0, 0], "world", "10000 N"),
            ("ft_wrench", [0] * 6, "w" * 10_000, "expected 'world'")):
        why = unusable_sample(kind, values, frame)
        assert why is not None and words in why and len(why) < 200, (kind, values, why)


@pytest.mark.parametrize("kwargs,words", [
    ({"steps_per_command": 0}, "steps_per_command"), ({"lockstep_topic": "nonsense"}, "lockstep_topic"),
    ({"command_timeout": -1.0}, "command_timeout"), ({"publish_rate": 0.0}, "publish_rate"),
    ({"real_time_factor": float("nan")}, "real_time_factor")])
def test_settings_that_cannot_work_are_refused(kwargs, words):
    world = World("free")
    try:
        with pytest.raises(ValueError, match=words):
            SimCore(world, **kwargs)
    finally:
        world.close()


@pytest.mark.parametrize("kwargs,words", [
    ({"dt": 0.0}, "dt"), ({"dt": 1e308}, "dt"), ({"control_period": 0}, "control_period"),
    ({"object_offset": [1.0]}, "object_offset"), ({"object_offset": [0.0, float("inf"), 0.0]}, "object_offset")])
def test_world_settings_that_cannot_work_are_refused(kwargs, words):
    with pytest.raises(ValueError, match=words):
        World("free", **kwargs)


def test_robot_settings_and_duplicate_namespaces_are_refused():
    from lmc_sim_bridge.physics import RobotSpec

    for kw, words in (({"tool_mass": -2.0}, "tool_mass"), ({"tcp_offset": 1e308}, "tcp_offset"),
                      ({"max_command_torque": 0.0}, "max_command_torque")):
        with pytest.raises(ValueError, match=words):
            RobotSpec(**kw)
    with pytest.raises(ValueError, match="distinct namespaces"):
        World("free", robots=[RobotSpec(namespace="a"), RobotSpec(namespace="a")])


def test_a_refused_reset_leaves_the_robot_where_it_was():
    """A far or unreachable start pose is refused and the robot stays put (the IK once left its last
    iterate, NaN for a 1e308 target, in the joints)."""
    core = SimCore(World("valley"), lockstep=True)
    try:
        core.start()
        robot = core.channels[0].robot
        core.reset([0.6, 0.0, 0.2, 1.0, 0.0, 0.0, 0.0])
        joints = [s[:2] for s in robot._getJointStates()]  # positions and velocities in the physics
        for pose in ([1e308, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], [1.9, 0.0, 0.2, 0.0, 0.0, 0.0, 1.0]):
            with pytest.raises(ValueError, match="unreachable"):
                core.reset(parse_start_pose(pose))
            assert [s[:2] for s in robot._getJointStates()] == joints, pose
        with pytest.raises(ValueError, match="7 numbers"):
            parse_start_pose([0.6, 0.0, 0.2, 1.0])
        pose = parse_start_pose([0.6, 0.0, 0.2, 1e308, 0.0, 0.0, 1e308])  # no overflow in the norm
        assert pose[3:] == pytest.approx([2 ** -0.5, 0.0, 0.0, 2 ** -0.5])
    finally:
        core.close()
