"""Frames: the wrench / twist transform, F/T sensor frames in the simulator, the bag reader, the learner, the
recorder and the executor.

The transform is checked against a brute force (a wrench built from point forces, a rigid body's point
velocities), by round trip and on a known lever arm. The moved-sensor-frame tests write the same
demonstrations as an F/T sensor in two different frames reads them and learn the same policy from both, on
two sources that share no code: the shipped PyBullet bags (recorded by the simulator) and the quasi-static
demos of ``lmc_learning.quasistatic_demos``. The executor runs the real PyBullet world in lockstep once with
the world-frame wrench and once with the sensor-frame one.
"""
import math
import types
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lmc_learning.lmc import LMCLearner
from lmc_learning.pipeline import learn_from_bags, reading_summary
from lmc_learning.quasistatic_demos import quasistatic_valley_demo, quasistatic_valley_pair
from lmc_msgs_py import bags, frames, names

ROOT = Path(__file__).resolve().parents[1]
#: the sensor frame moved and turned against the flange mount: 3 cm, 2 cm sideways, 15 cm up the tool, 40 deg
MOVED = ((0.03, -0.02, -0.15), tuple(Rotation.from_rotvec(np.deg2rad(40.0) * np.array([1.0, 2.0, 0.5])
                                                          / math.sqrt(5.25)).as_quat()))


# ------------------------------------------------------------------------------------------------ the math

def _random_pose(rng):
    return Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix(), rng.normal(size=3)


def test_wrench_in_frame_is_the_sum_of_its_point_forces():
    rng = np.random.default_rng(7)
    for _ in range(20):
        points, forces = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))  # in A coordinates
        R, p = _random_pose(rng)
        wrench_a = np.r_[forces.sum(0), np.cross(points, forces).sum(0)]
        points_b, forces_b = points @ R.T + p, forces @ R.T
        expected = np.r_[forces_b.sum(0), np.cross(points_b, forces_b).sum(0)]
        np.testing.assert_allclose(frames.wrench_in_frame(wrench_a, R, p), expected, atol=1e-12)


def test_twist_in_frame_is_the_velocity_of_the_new_origin():
    rng = np.random.default_rng(8)
    for _ in range(20):
        v, w = rng.normal(size=3), rng.normal(size=3)
        R, p = _random_pose(rng)
        origin_b_in_a = R.T @ -p
        expected = np.r_[R @ (v + np.cross(w, origin_b_in_a)), R @ w]
        np.testing.assert_allclose(frames.twist_in_frame(np.r_[v, w], R, p), expected, atol=1e-12)


def test_known_lever_arm_and_round_trip():
    # 10 N down at a sensor 0.2 m along world x from the TCP, sensor axes = world axes: r x f = +2 N m about y
    w = frames.wrench_to_tcp_world([0, 0, -10.0, 0, 0, 0], [0.7, 0.0, 0.3], [0, 0, 0, 1.0], [0.5, 0.0, 0.3])
    np.testing.assert_allclose(w, [0, 0, -10.0, 0, 2.0, 0], atol=1e-12)
    # sensor turned 90 deg about z: its x is world y
    w = frames.wrench_to_tcp_world([5.0, 0, 0, 0, 0, 1.0], [0, 0, 0], [0, 0, math.sin(math.pi / 4),
                                                                        math.cos(math.pi / 4)], [0, 0, 0])
    np.testing.assert_allclose(w, [0, 5.0, 0, 0, 0, 1.0], atol=1e-12)
    rng = np.random.default_rng(9)
    n = 50
    wrench = rng.normal(size=(n, 6))
    R = Rotation.random(n, random_state=3)
    p = rng.normal(size=(n, 3))
    back = frames.wrench_in_frame(frames.wrench_in_frame(wrench, R.as_matrix(), p), R.inv().as_matrix(),
                                  -R.inv().apply(p))
    np.testing.assert_allclose(back, wrench, atol=1e-12)
    tcp, q_tcp = rng.normal(size=(n, 3)), Rotation.random(n, random_state=4).as_quat()
    ps, qs = frames.sensor_pose(tcp, q_tcp, *MOVED)
    in_sensor = frames.tcp_world_to_frame(wrench, tcp, ps, qs)
    np.testing.assert_allclose(frames.wrench_to_tcp_world(in_sensor, ps, qs, tcp), wrench, atol=1e-12)
    # the sensor's origin is MOVED[0] in TCP coordinates, its axes the TCP's turned by MOVED[1]
    np.testing.assert_allclose(Rotation.from_quat(q_tcp).inv().apply(ps - tcp), np.tile(MOVED[0], (n, 1)),
                               atol=1e-12)
    turn = (Rotation.from_quat(q_tcp).inv() * Rotation.from_quat(qs)).magnitude()
    np.testing.assert_allclose(turn, np.deg2rad(40.0), atol=1e-9)


def test_frame_names_and_pose_interpolation():
    assert frames.robot_frame("robot1/", frames.FT_SENSOR) == "robot1/ft_sensor"
    assert frames.robot_frame("", frames.FT_SENSOR) == "ft_sensor"
    assert frames.pose_topic_of("robot1/ft_sensor") == "/robot1/ft_sensor_pose"
    assert frames.frame_of_pose_topic("/robot1/ft_sensor_pose") == "robot1/ft_sensor"
    assert frames.frame_of_pose_topic("/tcp_pose") == "tcp" and frames.frame_of_pose_topic("/ft_wrench") is None
    q = Rotation.from_rotvec([[0, 0, 0], [0, 0, 0.2], [0, 0, 0.4]]).as_quat()
    poses = np.hstack([[[0, 0, 0], [1, 0, 0], [2, 0, 0]], q * [[1], [-1], [1]]])  # a sign flip in the middle
    at = frames.interpolate_poses([0.0, 1.0, 2.0], poses, [0.0, 0.5, 1.0, 3.0])
    np.testing.assert_allclose(at[:, 0], [0, 0.5, 1.0, 2.0])
    np.testing.assert_allclose(Rotation.from_quat(at[:, 3:]).magnitude(), [0, 0.1, 0.2, 0.4], atol=2e-3)


# ------------------------------------------------------------------------------------------------ the sim

def test_sim_core_reading_is_the_transform_and_offsets_are_checked():
    from lmc_sim_bridge import sim_core

    rng = np.random.default_rng(10)
    state = types.SimpleNamespace(position_world=rng.normal(size=3), quat_xyzw=Rotation.random(random_state=5)
                                  .as_quat(), force_world=rng.normal(size=3), torque_world=rng.normal(size=3))
    ps, qs, ws = sim_core.ft_sensor_reading(state, *MOVED)
    back = frames.wrench_to_tcp_world(np.array(ws), ps, qs, state.position_world)
    np.testing.assert_allclose(back, np.r_[state.force_world, state.torque_world], atol=1e-12)
    assert sim_core.parse_ft_sensor_offset([0.0] * 7, 0.12) == ((0.0, 0.0, -0.12), (0.0, 0.0, 0.0, 1.0))
    for bad in ([0.0] * 6, [0, 0, 0, 0, 0, 0, 1e-9], [math.nan, 0, 0, 0, 0, 0, 1]):
        with pytest.raises(ValueError, match="^ft_sensor_offset: expected 7 numbers"):
            sim_core.parse_ft_sensor_offset(bad, 0.1)
    with pytest.raises(ValueError, match="^ft_frame: expected one of"):
        sim_core.parse_ft_frame("tool")
    bases = sim_core.parse_robot_bases([0, 0.5, 0, 0, 0, 0, 1, 0, -0.5, 0, 0, 0, 0, 1], 2)
    assert bases == [((0.0, 0.5, 0.0), (0.0, 0.0, 0.0, 1.0)), ((0.0, -0.5, 0.0), (0.0, 0.0, 0.0, 1.0))]
    assert sim_core.parse_robot_bases([0.0] * 7, 2) is None
    with pytest.raises(ValueError, match=r"^robot_bases: robots 0 and 1 are 0\.1 m apart, they would overlap"):
        sim_core.parse_robot_bases([0, 0.05, 0, 0, 0, 0, 1, 0, -0.05, 0, 0, 0, 0, 1], 2)
    with pytest.raises(ValueError, match=r"^robot_bases: expected 7 numbers .* 14 for 2 robot\(s\), got 7"):
        sim_core.parse_robot_bases([1, 0, 0, 0, 0, 0, 1], 2)


@pytest.mark.ros
def test_sim_node_publishes_the_wrench_in_the_sensor_frame(tmp_path):
    """The sim node with ft_frame:=sensor and a moved sensor: ft_wrench in ``ft_sensor``, its pose on
    ft_sensor_pose with the same stamp, at the offset from tcp_pose; a bad robot_bases is refused in one
    line."""
    import subprocess
    import sys

    from geometry_msgs.msg import PoseStamped, WrenchStamped

    from lmc.procs import NodeGroup
    from lmc.ros_client import RosClient

    res = subprocess.run([sys.executable, "-m", "lmc_sim_bridge.nodes.sim_node", "--ros-args", "-p",
                          "robots:=[a, b]", "-p", "robot_bases:=[0.0, 0.1, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, "
                          "0.0, 0.0, 0.0, 1.0]"], capture_output=True, text=True, timeout=60)
    lines = [ln for ln in res.stderr.strip().splitlines() if not ln.startswith("pybullet build time")]
    assert res.returncode == 2 and len(lines) == 1 and "robot_bases: robots 0 and 1" in lines[0], res.stderr
    got = {"pose": {}, "sensor": {}, "wrench": {}}
    client = RosClient("frames_test")
    try:
        def keep(kind):
            return lambda m: got[kind].setdefault((m.header.stamp.sec, m.header.stamp.nanosec), m)
        client.node.create_subscription(PoseStamped, "/tcp_pose", keep("pose"), 50)
        client.node.create_subscription(PoseStamped, "/" + names.FT_SENSOR_POSE, keep("sensor"), 50)
        client.node.create_subscription(WrenchStamped, "/ft_wrench", keep("wrench"), 50)
        with NodeGroup(log_dir=tmp_path) as group:
            group.start("sim", "sim", {"world": "valley", "ft_frame": "sensor",
                                       "ft_sensor_offset": [*MOVED[0], *MOVED[1]]})
            client.wait_for(lambda: len(set(got["pose"]) & set(got["sensor"]) & set(got["wrench"])) >= 20, 60,
                            "20 stamps with tcp_pose, ft_sensor_pose and ft_wrench", check=group.check_alive)
    finally:
        client.close()
    for stamp in sorted(set(got["pose"]) & set(got["sensor"]) & set(got["wrench"]))[:20]:
        tcp, sensor, wrench = got["pose"][stamp], got["sensor"][stamp], got["wrench"][stamp]
        assert wrench.header.frame_id == "ft_sensor" and sensor.header.frame_id == names.WORLD_FRAME
        ps, qs = frames.sensor_pose_tuple(*_pose(tcp), *MOVED)
        np.testing.assert_allclose(np.r_[_pose(sensor)[0], _pose(sensor)[1]], np.r_[ps, qs], atol=1e-12)


def _pose(msg):
    p, q = msg.pose.position, msg.pose.orientation
    return (p.x, p.y, p.z), (q.x, q.y, q.z, q.w)


# ------------------------------------------------------------------------------------------------ bags, learner

def _sensor_bag_from_sim(demo, path, offset):
    """``demo`` written as the simulator's F/T sensor at ``offset`` publishes it (sim_core.ft_sensor_reading
    per sample); returns the bag and the rows, shape (n, 6), as the sensor read them."""
    from lmc_sim_bridge.sim_core import ft_sensor_reading

    rows = np.array([ft_sensor_reading(types.SimpleNamespace(position_world=p, quat_xyzw=q, force_world=f,
                                                             torque_world=t), *offset)[2]
                     for p, q, f, t in zip(demo.position_world, demo.quat_xyzw, demo.force_world,
                                           demo.torque_world)])
    bag = bags.write_demo_bag(demo, path, ft_sensor_offset=offset)
    # the writer's sensor stream is the simulator's to the last bits that matter
    from lmc_msgs_py.frames import sensor_pose, tcp_world_to_frame
    ps, qs = sensor_pose(demo.position_world, demo.quat_xyzw, *offset)
    np.testing.assert_allclose(tcp_world_to_frame(demo.wrench_world, demo.position_world, ps, qs), rows,
                               atol=1e-12)
    return bag, rows


def _same_policy(a, b):
    """Scale-free comparison of two translation blocks: direction angle, compliant-axis angles, stiffness
    ratio (Frobenius norm of the difference over the norm)."""
    ta, tb = a["phases"][0]["translation"], b["phases"][0]["translation"]
    cos = np.clip(np.dot(ta["desired_direction"], tb["desired_direction"]), -1, 1)
    direction_deg = math.degrees(math.acos(cos))
    axes_deg = [math.degrees(math.acos(min(1.0, abs(float(np.dot(u, v))))))
                for u, v in zip(ta["compliant_axes"], tb["compliant_axes"])]
    assert len(ta["compliant_axes"]) == len(tb["compliant_axes"])
    ka, kb = np.array(ta["stiffness"]), np.array(tb["stiffness"])
    return direction_deg, axes_deg, float(np.linalg.norm(ka - kb) / np.linalg.norm(ka))


def test_moved_sensor_frame_learns_the_same_policy_pybullet_bags(tmp_path):
    """The shipped PyBullet valley bags (recorded by the simulator in world) as the F/T sensor reads them in
    its default frame (at the flange) and in a moved, turned one: the same policy."""
    demos = [bags.read_demo(ROOT / "bags" / f"valley_{i}") for i in (0, 1)]
    assert all(d.meta["wrench_frames"] == ["world"] for d in demos)  # an old world-frame bag reads as before
    from lmc_sim_bridge.sim_core import parse_ft_sensor_offset
    from lmc_sim_bridge.worlds import get_world
    default = parse_ft_sensor_offset([0.0] * 7, get_world("valley").tool.tcp_offset)  # at the flange
    made = {}
    for name, offset in (("default", default), ("moved", MOVED)):
        paths = []
        for i, d in enumerate(demos):
            bag, rows = _sensor_bag_from_sim(d, tmp_path / name / f"valley_{i}", offset)
            paths.append(bag)
            if name == "moved":  # what was recorded is not the world wrench: the test has something to undo
                contact = np.linalg.norm(d.force_world, axis=1) > 2.0
                cos = np.einsum("ij,ij->i", rows[contact, :3], d.force_world[contact]) / (
                    np.linalg.norm(rows[contact, :3], axis=1) * np.linalg.norm(d.force_world[contact], axis=1))
                assert np.degrees(np.arccos(np.clip(cos, -1, 1))).min() > 20.0
        back = bags.read_demo(paths[0])
        assert back.meta["wrench_frames"] == ["ft_sensor"] and back.meta["dropped_unknown_frame"] == 0
        np.testing.assert_allclose(back.wrench_world, demos[0].wrench_world, atol=1e-9)
        made[name] = learn_from_bags(paths, tmp_path / f"{name}.yaml").policy
    direction_deg, axes_deg, k_ratio = _same_policy(made["default"], made["moved"])
    assert direction_deg < 1e-4 and max(axes_deg) < 1e-4 and k_ratio < 1e-6, (direction_deg, axes_deg, k_ratio)


def test_moved_sensor_frame_learns_the_same_policy_quasistatic(tmp_path):
    """Demos from the quasi-static contact model (no simulator code): world-frame bags and moved-sensor bags
    learn the same LMC."""
    demos = quasistatic_valley_pair(seed=3)
    fitted = {}
    for name, offset in (("world", None), ("moved", MOVED)):
        paths = [bags.write_demo_bag(d, tmp_path / name / f"d{i}", ft_sensor_offset=offset)
                 for i, d in enumerate(demos)]
        fitted[name] = LMCLearner().fit(bags.read_demos(paths)).to_policy(name="lmc", bags=[])
    direction_deg, axes_deg, k_ratio = _same_policy(fitted["world"], fitted["moved"])
    assert direction_deg < 1e-4 and max(axes_deg, default=0.0) < 1e-4 and k_ratio < 1e-6


def _rewrite(bag, out, wrench_row):
    """A copy of ``bag`` at ``out`` whose k-th ft_wrench message is ``wrench_row(k, stamp_ns, values)`` ->
    (frame_id, values), or None to keep it as it is."""
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer

    from lmc_msgs_py.bag_writer import typestore
    from lmc_msgs_py.mcap_crc import add_crcs

    with Reader(bag) as reader:
        w = Writer(out, version=9, storage_plugin=StoragePlugin.MCAP)
        w.open()
        conns = {c.topic: w.add_connection(c.topic, c.msgtype, typestore=typestore()) for c in reader.connections}
        k = 0
        for conn, ts, data in reader.messages():
            if conn.topic == "/ft_wrench":
                st, _, vals = bags.decode_stamped(data, 6)
                row = wrench_row(k, st, vals)
                if row is not None:
                    data = bags.encode_stamped(st, *row)
                k += 1
            w.write(conns[conn.topic], ts, data)
        w.close()
    add_crcs(out / f"{out.name}.mcap")
    return out


def test_wrench_in_a_frame_without_a_pose_is_skipped_and_counted(tmp_path):
    demo = quasistatic_valley_demo("left", seed=1)
    n = len(demo)
    moved = bags.write_demo_bag(demo, tmp_path / "moved", ft_sensor_offset=MOVED)
    mixed = _rewrite(moved, tmp_path / "mixed", lambda k, st, vals: ("tool0", vals) if k < 100 else None)
    d = bags.read_demo(mixed)
    assert d.meta["dropped_unknown_frame"] == 100 and d.meta["dropped_unknown_frame_by_frame"] == {"tool0": 100}
    assert d.meta["n_wrench"] == n - 100
    line = reading_summary([d])
    assert "skipped 100 wrench samples in frame(s) without a pose ('tool0' 100" in line and "\n" not in line
    world = bags.write_demo_bag(demo, tmp_path / "world")
    renamed = _rewrite(world, tmp_path / "renamed", lambda k, st, vals: ("robot9/ft_sensor", vals))
    with pytest.raises(bags.BagError, match=r"/ft_wrench is in frame\(s\) \['robot9/ft_sensor'\], expected "
                                            r"'world' or a frame F whose pose the bag holds"):
        bags.read_demo(renamed)


def test_wrench_in_the_tcp_frame_reads_with_tcp_pose(tmp_path):
    """The TCP frame's pose is the bag's own /tcp_pose: a wrench in frame ``tcp`` (TCP axes) reads as well."""
    demo = quasistatic_valley_demo("right", seed=5)
    demo.quat_xyzw[:] = Rotation.from_rotvec(np.outer(np.linspace(0, 1, len(demo)), [0.3, -0.2, 0.1])).as_quat()
    world = bags.write_demo_bag(demo, tmp_path / "world")
    in_tcp = frames.tcp_world_to_frame(demo.wrench_world, demo.position_world, demo.position_world, demo.quat_xyzw)
    assert np.abs(in_tcp - demo.wrench_world).max() > 0.5  # turned: different numbers
    tcp = _rewrite(world, tmp_path / "tcp", lambda k, st, vals: ("tcp", tuple(in_tcp[k])))
    d = bags.read_demo(tcp)
    assert d.meta["wrench_frames"] == ["tcp"]
    np.testing.assert_allclose(d.wrench_world, demo.wrench_world, atol=1e-9)


# ------------------------------------------------------------------------------------------------ recorder

def test_recorder_keeps_wrenches_whose_frame_pose_is_recorded(tmp_path):
    from lmc_learning.recorder import RecorderCore

    told = []
    core = RecorderCore(["/ft_wrench", "/tcp_pose", "/ft_sensor_pose"], 10, 0.01, "none", warn=told.append)
    core.start(tmp_path / "b", 0.0)
    for k in range(5):
        st = 1_000_000_000 + k * 2_000_000
        core.write("/tcp_pose", bags.T_POSE, bags.encode_stamped(st, "world", (0.5, 0, 0.3, 0, 0, 0, 1)))
        core.write("/ft_sensor_pose", bags.T_POSE, bags.encode_stamped(st, "world", (0.5, 0, 0.4, 0, 0, 0, 1)))
        frame = "ft_sensor" if k % 2 else "tool0"
        core.write("/ft_wrench", bags.T_WRENCH, bags.encode_stamped(st, frame, (0, 0, -1.0, 0, 0, 0)))
    result = core.stop()
    assert result["counts"]["/ft_wrench"] == 2 and result["unknown_frames"] == {"/ft_wrench": 3}
    assert len(told) == 1 and "'tool0'" in told[0] and "/tool0_pose" in told[0]
    assert bags.read_demo(tmp_path / "b").meta["wrench_frames"] == ["ft_sensor"]


# ------------------------------------------------------------------------------------------------ teacher

def test_teacher_reads_a_sensor_frame_wrench_at_the_tcp():
    """lmc_sim_bridge.teaching.wrench_at_tcp: a sensor-frame wrench with the pose of its stamp gives the world
    wrench about the TCP; without that stamp's pose the newest is used; an unknown frame, a non-finite or an
    implausible sample is refused in words naming it."""
    from lmc_sim_bridge.teaching import wrench_at_tcp

    rng = np.random.default_rng(11)
    poses = frames.FramePoses()
    tcp = np.array([0.6, 0.05, 0.25])
    q_tcp = Rotation.from_rotvec([0.2, -0.1, 3.0]).as_quat()
    world = np.r_[rng.normal(size=3) * 10.0, rng.normal(size=3)]
    ps, qs = frames.sensor_pose(tcp[None], q_tcp[None], *MOVED)
    sent = frames.tcp_world_to_frame(world[None], tcp[None], ps, qs)[0]
    assert np.abs(sent - world).max() > 1.0  # turned and moved: other numbers
    poses.update("ft_sensor", 1.0, ps[0], qs[0])
    poses.update("ft_sensor", 1.002, ps[0] + 0.5, qs[0])  # a later pose far off: the stamp's one is taken
    w, why = wrench_at_tcp(sent, "ft_sensor", 1.0, poses, tcp)
    assert why is None
    np.testing.assert_allclose(w, world, atol=1e-12)
    w, why = wrench_at_tcp(sent, "/ft_sensor", 1.004, poses, tcp + 0.5)  # no pose of 1.004: the newest
    np.testing.assert_allclose(w, world, atol=1e-12)
    w, why = wrench_at_tcp(world, "world", 1.0, poses, tcp)
    np.testing.assert_array_equal(w, world)
    for values, frame, words in ((sent, "tool0", "ft_wrench in frame 'tool0', expected 'world' or a frame "
                                                 "whose pose arrives on ft_sensor_pose"),
                                 (np.r_[np.nan, sent[1:]], "ft_sensor", "NaN/inf"),
                                 (sent * 1e6, "ft_sensor", "beyond the plausible")):
        w, why = wrench_at_tcp(values, frame, 1.0, poses, tcp)
        assert w is None and words in why, why


@pytest.mark.ros
def test_teacher_node_answers_sensor_frame_and_unknown_frame_wrenches(tmp_path):
    """The teacher node demonstrating on wrenches in ``ft_sensor`` (its pose on ft_sensor_pose) and in an
    unknown frame: every sample answered exactly once (also one sent before its frame's pose), the unknown
    one skipped, counted and told in one line."""
    from geometry_msgs.msg import PoseStamped, WrenchStamped

    from _helpers import wait_until
    from lmc.procs import NodeGroup
    from lmc.ros_client import RosClient
    from lmc_sim_bridge.teacher import make_teacher
    from lmc_sim_bridge.teaching import demo_rng

    position, quat = make_teacher("valley", 0, demo_rng(0, 0)).start_pose
    ps, qs = frames.sensor_pose_tuple(position, quat, *MOVED)
    answers = []
    client = RosClient("frames_teacher_test")
    try:
        client.node.create_subscription(WrenchStamped, "/teacher_wrench", lambda m: answers.append(
            (m.header.stamp.sec, m.header.stamp.nanosec)), 100)
        pubs = {t: client.node.create_publisher(PoseStamped if t.endswith("pose") else WrenchStamped, "/" + t, 50)
                for t in ("tcp_pose", "ft_sensor_pose", "ft_wrench")}

        def stamped(msg, frame, sec, nsec):
            msg.header.frame_id = frame
            msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
            return msg

        def pose(xyz, q, nsec):
            m = stamped(PoseStamped(), "world", 1, nsec)
            (m.pose.position.x, m.pose.position.y, m.pose.position.z) = map(float, xyz)
            (m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w) = map(float, q)
            return m

        with NodeGroup(log_dir=tmp_path) as group:
            group.start("teacher", "teacher", {"world": "valley"})
            ok, msg = client.trigger("/lmc_teacher/start", 30)
            assert ok, msg
            for pub in pubs.values():
                wait_until(lambda: pub.get_subscription_count() >= 1, 10.0, "the teacher subscribing")
            stamps = [(1, k * 2_000_000) for k in range(6)]
            for k, (sec, nsec) in enumerate(stamps):
                pubs["tcp_pose"].publish(pose(position, quat, nsec))
                w = stamped(WrenchStamped(), "tool0" if k == 3 else "ft_sensor", sec, nsec)
                w.wrench.force.z = -1.0
                if k == 5:  # the wrench before its frame's pose: it waits for the pose, then is answered
                    pubs["ft_wrench"].publish(w)
                    pubs["ft_sensor_pose"].publish(pose(ps, qs, nsec))
                else:
                    pubs["ft_sensor_pose"].publish(pose(ps, qs, nsec))
                    pubs["ft_wrench"].publish(w)
                wait_until(lambda: len(answers) > k, 20, lambda: f"an answer to ft_wrench {k}; got {answers}")
            ok, msg = client.trigger("/lmc_teacher/stop")
            assert ok and msg == "stopped"
            group.check_alive()
    finally:
        client.close()
    assert answers == stamps  # each once, in order
    log = (tmp_path / "teacher.log").read_text()
    told = [ln for ln in log.splitlines() if "skipped" in ln]
    assert len(told) == 1 and "skipped 1 input(s)" in told[0] and "'tool0'" in told[0], log
    assert "Traceback" not in log


# ------------------------------------------------------------------------------------------------ executor

def _run_executor(frame_mode, policy, start, max_cycles=400):
    """The executor core against the PyBullet valley in lockstep from ``start`` (position, quat), on a
    velocity-controlled robot (eq. 2.4: the measured wrench enters the command), fed the world-frame wrench
    (``world``), the one of an F/T sensor at MOVED with its pose (``sensor``), or that sensor's numbers
    labelled ``world`` (``unconverted``: what not transforming would do). Returns the TCP path, shape
    (k, 3), the contact force norms, shape (k,), and the core."""
    from lmc.bench.trials import feed_state
    from lmc_control.executor_core import ExecutorCore
    from lmc_sim_bridge.physics import RobotSpec, World
    from lmc_sim_bridge.sim_core import SimCore, ft_sensor_reading
    from lmc_sim_bridge.worlds import get_world

    world = World(get_world("valley"), robots=(RobotSpec(command_interface="velocity"),))
    try:
        robot = world.robots[0]
        robot.reset(*start)
        core = ExecutorCore(policy, lockstep=True, max_force=80.0, command_interface="velocity")
        lock = SimCore(world, lockstep=True, steps_per_command=2)
        core.start(world.t)
        lock.start()
        path, force = [], []
        for _ in range(max_cycles):
            s = robot.state()
            path.append(np.array(s.position_world))
            force.append(float(np.linalg.norm(s.force_world)))
            if frame_mode == "world":
                feed_state(core, s, world.t)
            else:
                ps, qs, ws = ft_sensor_reading(s, *MOVED)
                t = world.t
                core.feed(names.TCP_POSE, t, "world", t, s.position_world, s.quat_xyzw)
                core.feed(names.TCP_TWIST, t, "world", t, s.linear_velocity_world, s.angular_velocity_world)
                core.feed(names.FT_WRENCH, t, "ft_sensor" if frame_mode == "sensor" else "world", t, ws[:3],
                          ws[3:])
                # once the frame is known, a set waits for its pose of this stamp
                assert frame_mode != "sensor" or not core.set_complete() or not path[:-1]
                core.feed_frame_pose("ft_sensor", t, ps, qs)
            assert core.set_complete()
            lock.twist(robot.index, core.step(world.t), lock.last_pub_ns)
            if core.state != "running":
                break
        return np.array(path), np.array(force), core
    finally:
        world.close()


def test_executor_acts_the_same_on_a_sensor_frame_wrench():
    from _lmc_pointmass import valley_policy

    policy = valley_policy()
    demo = bags.read_demo(ROOT / "bags" / "valley_0")  # start 0.1 s before the recorded first contact
    i = int(np.flatnonzero(np.linalg.norm(demo.force_world, axis=1) > 1.0)[0]) - 50
    start = (demo.position_world[i], demo.quat_xyzw[i])
    world_path, world_force, world_core = _run_executor("world", policy, start)
    sensor_path, _, sensor_core = _run_executor("sensor", policy, start)
    raw_path, _, _ = _run_executor("unconverted", policy, start)
    assert len(world_path) == len(sensor_path) > 100
    # it moved and touched: there is a path to compare, and a wrench that matters in it
    assert np.ptp(world_path[:, 2]) > 0.005 and world_force.max() > 2.0, world_force.max()
    n = min(len(raw_path), len(world_path))
    assert np.abs(raw_path[:n] - world_path[:n]).max() > 1e-3  # the sensor's numbers taken as world: off
    drift = np.abs(world_path - sensor_path).max()
    assert drift < 1e-6, drift
    assert sensor_core.skipped_wrenches == 0 and world_core.state == sensor_core.state


def test_executor_skips_a_wrench_in_an_unknown_frame():
    from _lmc_pointmass import valley_policy
    from lmc_control.executor_core import ExecutorCore

    told = []
    core = ExecutorCore(valley_policy(), lockstep=True, warn=told.append)
    core.start(0.0)
    for k in range(3):
        t = 0.002 * k
        core.feed(names.TCP_POSE, t, "world", t, [0.5, 0, 0.3], [1.0, 0, 0, 0])
        core.feed(names.TCP_TWIST, t, "world", t, [0, 0, 0], [0, 0, 0])
        core.feed(names.FT_WRENCH, t, "tool0", t, [0, 0, 5.0], [0, 0, 0])
        assert core.set_complete()
        assert not core.step(t).any()
    assert core.skipped_wrenches == 3 and core.status()["skipped_wrenches"] == 3
    assert len(told) == 1 and "'tool0'" in told[0] and "expected 'world'" in told[0]


@pytest.mark.ros
def test_executor_node_runs_on_the_sim_nodes_sensor_frame_wrench(tmp_path):
    """Sim node (lockstep, ft_frame:=sensor, moved sensor) and executor node (lockstep) over loopback DDS: the
    executor takes the wrench in ``ft_sensor`` with the pose from ``ft_sensor_pose``; the run moves the arm and
    skips at most the one set that can come before the first sensor pose."""
    import json

    from std_msgs.msg import String
    from _lmc_pointmass import valley_policy

    from lmc.execute import ACTIVATE, CONFIGURE, change_state
    from lmc.procs import NodeGroup
    from lmc.ros_client import RosClient
    from lmc_msgs_py.policy import save_policy

    policy = save_policy(valley_policy(), tmp_path / "p.yaml")
    client = RosClient("frames_exec_test")
    try:
        client.subscribe_latest(String, "/" + names.EXECUTOR_STATUS)
        client.subscribe_latest(String, "/" + names.SIM_STATUS)
        with NodeGroup(log_dir=tmp_path / "logs") as group:
            group.start("sim", "sim", {"world": "valley", "lockstep": True, "steps_per_command": 2,
                                       "ft_frame": "sensor", "ft_sensor_offset": [*MOVED[0], *MOVED[1]]})
            # startup_timeout: on a loaded machine the first feedback after the start can come later than the
            # default 1 s of wall time ("no messages on ..."): a wait on the machine, not what this test checks
            group.start("executor", "executor", {"policy": str(policy), "lockstep": True, "startup_timeout": 10.0},
                        name="lmc_executor")
            assert change_state(client, "/lmc_executor", CONFIGURE) and change_state(client, "/lmc_executor",
                                                                                     ACTIVATE)
            ok, msg = client.trigger("/lmc_sim/reset", 30.0)
            assert ok, msg
            t_reset = json.loads(msg)["t"]
            start = None

            def sim():
                m = client.latest("/" + names.SIM_STATUS)
                return None if m is None else json.loads(m.data)
            client.wait_for(lambda: (s := sim()) is not None and s["t"] >= t_reset, 30, "the reset's sim status")
            start = np.array(sim()["robots"]["/"]["tcp_position"])
            ok, msg = client.trigger("/lmc_executor/start")
            assert ok, msg
            client.wait_for(lambda: sim()["t"] - t_reset > 0.6, 120, "0.6 s of sim time in lockstep",
                            check=group.check_alive)
            status = json.loads(client.latest("/" + names.EXECUTOR_STATUS).data)
            moved = np.linalg.norm(np.array(sim()["robots"]["/"]["tcp_position"]) - start)
            client.trigger("/lmc_executor/stop")
    finally:
        client.close()
    assert status["state"] in ("running", "done") and status["last_fault"] is None, (status["last_fault"], status)
    assert status["skipped_wrenches"] <= 1, status
    assert moved > 0.002, moved
