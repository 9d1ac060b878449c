"""Bags: synthetic Demo -> write_demo_bag -> read back identically (rosbags and mcap), bad input, bag_info,
repair after a kill, the threaded writer."""
import json
import math
import shutil

import numpy as np
import pytest
import yaml

from lmc_msgs_py import bag_cli, bag_repair, bags
from lmc_msgs_py.bag_writer import ThreadedBagWriter, cdr_header_stamp_ns, has_header, known_type, typestore
from lmc_msgs_py.demo import Demo


def synthetic_demo(n=1000, rate=500.0, seed=0, contact_from=0.3, phases=True):
    """Free space for the first ``contact_from`` of the samples (|F| = 0.2 N), then pressing (|F| = 5 N)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    force = np.zeros((n, 3))
    k = int(round(contact_from * n))
    force[:k, 2] = -0.2
    force[k:, 2] = -5.0
    force[:, :2] = rng.normal(scale=0.05, size=(n, 2))
    intent = np.tile([0.0, 0.0, -1.0], (n, 1))
    phase = (np.arange(n) >= k).astype(int) if phases else None
    return Demo(t=t, position_world=np.c_[0.01 * t, np.zeros(n), 0.3 - 0.02 * t], quat_xyzw=q,
                force_world=force, torque_world=rng.normal(scale=0.1, size=(n, 3)),
                intent_world=intent if phases else None, phase=phase, name=f"synthetic-{seed}")


def msg_key(topic, log_time, msgtype, msg):
    """Everything a message holds, as plain values (works on rosbags and mcap_ros2 messages)."""
    from lmc_msgs_py import convert
    if msgtype == bags.T_INT32:
        return (topic, log_time, None, None, (int(msg.data),))
    conv = {bags.T_POSE: convert.pose_to_array, bags.T_WRENCH: convert.wrench_to_numpy,
            bags.T_VECTOR3: convert.vector3_to_numpy, bags.T_TWIST: convert.twist_to_numpy}[msgtype]
    return (topic, log_time, convert.stamp_to_ns(msg.header.stamp), msg.header.frame_id,
            tuple(float(v) for v in conv(msg)))


def read_all_rosbags(bag):
    from rosbags.rosbag2 import Reader
    ts = typestore()
    with Reader(bag) as reader:
        return sorted(msg_key(c.topic, t, c.msgtype, ts.deserialize_cdr(d, c.msgtype))
                      for c, t, d in reader.messages())


def read_all_mcap(bag):
    from mcap_ros2.reader import read_ros2_messages
    (mcap_file,) = list(bag.glob("*.mcap"))
    return sorted(msg_key(m.channel.topic, m.log_time_ns, m.schema.name, m.ros_msg)
                  for m in read_ros2_messages(str(mcap_file)))


def assert_demo_equal(a, b, check_phase=True):
    np.testing.assert_allclose(a.t, b.t, rtol=0, atol=1e-9)
    for attr in ("position_world", "quat_xyzw", "force_world", "torque_world"):
        np.testing.assert_array_equal(getattr(a, attr), getattr(b, attr), err_msg=attr)
    if check_phase:
        np.testing.assert_array_equal(a.intent_world, b.intent_world)
        np.testing.assert_array_equal(a.phase, b.phase)


# ------------------------------------------------------------------------------------------ CDR

@pytest.mark.parametrize("frame", ["world", "", "w", "abc", "abcdefgh", "tool0_link"])
def test_cdr_codec_matches_rosbags(frame):
    ts = typestore()
    vals = [1.5, -2.0, 3.25, 0.1, 0.2, 0.3, 0.9]
    data = bags.encode_stamped(1_234_567_890_123, frame, vals)
    msg = ts.deserialize_cdr(data, bags.T_POSE)
    assert ts.serialize_cdr(msg, bags.T_POSE) == data
    assert bags.decode_stamped(data, 7) == (1_234_567_890_123, frame, tuple(vals))
    assert cdr_header_stamp_ns(data) == 1_234_567_890_123
    assert bags.decode_int32(bags.encode_int32(-5)) == -5


def test_cdr_codec_reads_rclpy_serialization():
    pytest.importorskip("rclpy")
    from rclpy.serialization import serialize_message

    from lmc_msgs_py import convert
    msg = convert.new_wrench_stamped("world")
    convert.fill_wrench(msg, [1, 2, 3, 4, 5, 6], stamp_ns=77_000_000_001)
    assert bags.decode_stamped(serialize_message(msg), 6) == (77_000_000_001, "world", (1, 2, 3, 4, 5, 6))


# ------------------------------------------------------------------------------------------ round trip

def test_write_read_round_trip_identical(tmp_path):
    demo = synthetic_demo()
    bag = bags.write_demo_bag(demo, tmp_path / "demo")
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]} == {
        "/tcp_pose": 1000, "/ft_wrench": 1000, "/teacher/intent": 1000, "/teacher/phase": 1000}
    assert all(t["topic_metadata"]["type_description_hash"].startswith("RIHS01_")
               for t in meta["topics_with_message_count"])

    back = bags.read_demo(bag)
    assert_demo_equal(back, demo)
    assert back.meta["dropped_nan"] == 0 and back.meta["rate_hz"] == pytest.approx(500.0)
    assert back.meta["topics"] == {"pose": "/tcp_pose", "wrench": "/ft_wrench", "intent": "/teacher/intent",
                                   "phase": "/teacher/phase"}

    # every message, both readers, identical; log time = header stamp
    a, b = read_all_rosbags(bag), read_all_mcap(bag)
    assert len(a) == 4000
    assert a == b
    for topic, log_time, stamp, frame, _ in a:
        if stamp is not None:
            assert log_time == stamp and frame == "world"

    # writing what was read gives the same messages again
    bag2 = bags.write_demo_bag(back, tmp_path / "again")
    assert read_all_rosbags(bag2) == a


def test_write_options(tmp_path):
    demo = synthetic_demo(n=500, phases=False)
    bag = bags.write_demo_bag(demo, tmp_path / "ns", namespace="robot1", stamp0_ns=5 * 10**9)
    info = bags.bag_info(bag)
    assert [t["name"] for t in info["topics"]] == ["/robot1/ft_wrench", "/robot1/tcp_pose"]
    back = bags.read_demo(bag)
    assert back.intent_world is None and back.phase is None
    assert back.meta["stamp0_ns"] == 5 * 10**9
    assert_demo_equal(back, demo, check_phase=False)

    slow = bags.read_demo(bags.write_demo_bag(synthetic_demo(n=1000), tmp_path / "r100", rate_hz=100.0))
    assert slow.meta["rate_hz"] == pytest.approx(100.0)
    assert len(slow) == 200
    np.testing.assert_allclose(slow.position_world, demo.position_world[0] + 0 * slow.position_world
                               + np.c_[0.01 * slow.t, 0 * slow.t, -0.02 * slow.t], atol=1e-12)

    with pytest.raises(bags.BagError, match="exists"):
        bags.write_demo_bag(demo, tmp_path / "ns")


def test_wrench_interpolated_to_pose_stamps(tmp_path):
    """Wrench at 250 Hz, offset by 1 ms from 500 Hz poses: linear interpolation onto the pose stamps."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    ts = typestore()
    bag = tmp_path / "offset"
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cp = w.add_connection("/tcp_pose", bags.T_POSE, typestore=ts)
        cw = w.add_connection("/ft_wrench", bags.T_WRENCH, typestore=ts)
        for i in range(100):
            st = 10**9 + i * 2_000_000
            w.write(cp, st, bags.encode_stamped(st, "world", [i * 1e-3, 0, 0, 0, 0, 0, 1]))
        for i in range(51):
            st = 10**9 + 1_000_000 + i * 4_000_000
            w.write(cw, st, bags.encode_stamped(st, "world", [i * 4.0, 0, 0, 0, 0, -i]))
    d = bags.read_demo(bag)
    # force = 1000 N/s * (t - 1 ms), held at the first sample before it
    np.testing.assert_allclose(d.force_world[1:, 0], 1000.0 * (d.t[1:] - 1e-3), atol=1e-9)
    assert d.force_world[0, 0] == 0.0
    np.testing.assert_allclose(d.torque_world[1:, 2], -250.0 * (d.t[1:] - 1e-3), atol=1e-9)
    assert d.meta["n_wrench"] == 51


def test_nan_samples_dropped_and_counted(tmp_path):
    demo = synthetic_demo(n=200)
    demo.position_world[[3, 50], 0] = np.nan
    demo.force_world[7, 1] = np.inf
    demo.torque_world[[8, 9], 2] = np.nan
    back = bags.read_demo(bags.write_demo_bag(demo, tmp_path / "nan"))
    assert back.meta["dropped_nan"] == 5
    assert back.meta["dropped_nan_by_topic"]["/tcp_pose"] == 2
    assert back.meta["dropped_nan_by_topic"]["/ft_wrench"] == 3
    assert len(back) == 198
    assert np.isfinite(back.wrench_world).all() and np.isfinite(back.position_world).all()
    keep = np.ones(200, bool)
    keep[[3, 50]] = False
    np.testing.assert_allclose(back.t, demo.t[keep], atol=1e-9)
    # dropped wrench samples (7, 8, 9) are bridged by interpolating between their neighbours (6, 10)
    j = int(np.argmin(np.abs(back.t - demo.t[7])))
    f6, f10 = demo.force_world[6, 1], demo.force_world[10, 1]
    np.testing.assert_allclose(back.force_world[j, 1], f6 + 0.25 * (f10 - f6), atol=1e-12)


def test_read_demos_expands_directories(tmp_path):
    for i in range(3):
        bags.write_demo_bag(synthetic_demo(n=100, seed=i), tmp_path / "set" / f"valley_{i}")
    demos = bags.read_demos([tmp_path / "set"])
    assert [d.name.rsplit("/", 1)[-1] for d in demos] == ["valley_0", "valley_1", "valley_2"]
    assert len(bags.read_demos([tmp_path / "set" / "valley_1"])) == 1


# ------------------------------------------------------------------------------------------ bad input

def _bag_with(tmp_path, name, topics):
    """A bag with given (topic, type, frame) streams of 10 messages."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    ts = typestore()
    bag = tmp_path / name
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        for topic, msgtype, frame in topics:
            c = w.add_connection(topic, msgtype, typestore=ts)
            for i in range(10):
                st = 10**9 + i * 2_000_000
                values = [0.0] * bags.N_DOUBLES[msgtype]
                if msgtype == bags.T_POSE:
                    values[6] = 1.0  # a unit quaternion: a plausible pose
                w.write(c, st, bags.encode_stamped(st, frame, values))
    return bag


def test_missing_topics_name_the_topics_present(tmp_path):
    bag = _bag_with(tmp_path, "nowrench", [("/tcp_pose", bags.T_POSE, "world"),
                                           ("/tcp_twist", bags.T_TWIST, "world")])
    with pytest.raises(bags.BagError, match=r"no wrench topic.*ft_wrench.*/tcp_pose \(geometry_msgs/msg/Pose"
                                            r"Stamped\), /tcp_twist"):
        bags.read_demo(bag)
    with pytest.raises(bags.BagError, match="no pose topic"):
        bags.read_demo(_bag_with(tmp_path, "nopose", [("/ft_wrench", bags.T_WRENCH, "world")]))
    with pytest.raises(bags.BagError, match="no pose topic '/other'"):
        bags.read_demo(bag, pose_topic="/other")
    # given topics win over the suffix rule
    two = _bag_with(tmp_path, "two", [("/a/tcp_pose", bags.T_POSE, "world"),
                                      ("/b/tcp_pose", bags.T_POSE, "world"),
                                      ("/a/ft_wrench", bags.T_WRENCH, "world")])
    with pytest.raises(bags.BagError, match="several pose topics"):
        bags.read_demo(two)
    assert len(bags.read_demo(two, pose_topic="/b/tcp_pose")) == 10
    assert bags.read_demo(two, pose_topic="b/tcp_pose").meta["topics"]["pose"] == "/b/tcp_pose"


def test_frame_other_than_world(tmp_path):
    bag = _bag_with(tmp_path, "tool", [("/tcp_pose", bags.T_POSE, "world"),
                                       ("/ft_wrench", bags.T_WRENCH, "tool0")])
    with pytest.raises(bags.BagError, match=r"/ft_wrench.*'tool0'.*expected 'world'"):
        bags.read_demo(bag)


def test_not_a_bag(tmp_path):
    with pytest.raises(bags.BagError, match="no such bag"):
        bags.read_demo(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(bags.BagError, match="not a rosbag2 bag"):
        bags.bag_info(tmp_path / "empty")
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(bags.BagError, match="not a bag"):
        bags.read_demo(tmp_path / "notes.txt")
    (tmp_path / "fake.mcap").write_bytes(b"garbage" * 10)
    with pytest.raises(bags.BagError, match="not an MCAP"):
        bags.bag_info(tmp_path / "fake.mcap")
    bad = tmp_path / "badmeta"
    bad.mkdir()
    (bad / "metadata.yaml").write_text("just: text\n")
    with pytest.raises(bags.BagError, match="cannot read bag"):
        bags.read_demo(bad)
    assert issubclass(bags.BagError, ValueError)


def test_pose_topic_without_finite_sample(tmp_path):
    demo = synthetic_demo(n=20)
    demo.position_world[:] = np.nan
    with pytest.raises(bags.BagError, match="no finite message"):
        bags.read_demo(bags.write_demo_bag(demo, tmp_path / "allnan"))


# ------------------------------------------------------------------------------------------ info

def test_bag_info(tmp_path, capsys):
    bag = bags.write_demo_bag(synthetic_demo(n=1000, contact_from=0.3), tmp_path / "info")
    info = bags.bag_info(bag)
    assert info["message_count"] == 4000
    assert info["duration_s"] == pytest.approx(999 / 500)
    assert info["contact_fraction"] == pytest.approx(0.7)
    by = {t["name"]: t for t in info["topics"]}
    assert by["/tcp_pose"]["count"] == 1000 and by["/tcp_pose"]["rate_hz"] == pytest.approx(500.0)
    assert by["/tcp_pose"]["type"] == bags.T_POSE
    assert by["/ft_wrench"]["contact_fraction"] == pytest.approx(0.7)
    text = bags.format_bag_info(info)
    assert "/teacher/phase" in text and "70.0 %" in text and "500.0" in text
    assert "500 Hz poses" in bags.summary_line(info)
    json.dumps(info)  # plain types

    assert bag_cli.main([str(bag)]) == 0
    assert "/tcp_pose" in capsys.readouterr().out
    assert bag_cli.main([str(tmp_path / "nope")]) == 1
    assert "error:" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------ repair

def _killed_copy(bag, dst, keep_bytes=None):
    """Simulate a SIGKILL: no metadata.yaml, the MCAP cut at its data end (or at keep_bytes)."""
    shutil.copytree(bag, dst)
    (dst / "metadata.yaml").unlink()
    src = dst / f"{bag.name}.mcap"
    data = src.read_bytes()
    src.unlink()
    if keep_bytes is None:
        keep_bytes = data.index(b"\x0c", _data_end(data))  # up to the rosbag2 metadata record
    (dst / f"{dst.name}.mcap").write_bytes(data[:keep_bytes])
    return dst


def _data_end(data):
    """Offset of the DataEnd-preceding metadata record: scan top-level records until opcode 0x0C."""
    off = 8
    while True:
        op = data[off]
        length = int.from_bytes(data[off + 1:off + 9], "little")
        if op == 0x0C:
            return off
        off += 9 + length


def test_repair_after_kill_keeps_every_message(tmp_path):
    bag = bags.write_demo_bag(synthetic_demo(n=3000), tmp_path / "orig")
    full = read_all_rosbags(bag)
    killed = _killed_copy(bag, tmp_path / "killed")
    with pytest.raises(bags.BagError, match="repair"):
        bags.read_demo(killed)
    res = bag_repair.repair_bag(killed)
    assert res["repaired"] and res["messages"] == 12000 and res["lost_bytes"] == 0
    assert (killed / "repair-backup" / "killed.mcap").exists()
    assert read_all_rosbags(killed) == full
    assert read_all_mcap(killed) == full
    assert_demo_equal(bags.read_demo(killed), bags.read_demo(bag))
    # a healthy bag is left alone
    assert not bag_repair.repair_bag(killed)["repaired"]
    assert bag_repair.repair_bag(killed, force=True)["repaired"]
    assert (killed / "repair-backup-2").is_dir() and read_all_rosbags(killed) == full


def test_repair_cut_mid_chunk_and_stale_metadata(tmp_path):
    """A writer that flushes small chunks, its file cut in the middle of the last chunk."""
    w = ThreadedBagWriter(tmp_path / "live", flush_interval=1e-4)
    data = [bags.encode_stamped(10**9 + i * 10**6, "world", [float(i)] * 6) for i in range(2000)]
    for i, d in enumerate(data):
        w.put("/ft_wrench", bags.T_WRENCH, d, 10**9 + i * 10**6)
    res = w.close()
    assert res["counts"] == {"/ft_wrench": 2000}
    mcap = (tmp_path / "live" / "live.mcap").read_bytes()
    end = _data_end(mcap)
    # keep the metadata.yaml (stale: it claims 2000 messages), cut 1000 bytes into the data section's tail
    cut = tmp_path / "cut"
    cut.mkdir()
    shutil.copy(tmp_path / "live" / "metadata.yaml", cut / "metadata.yaml")
    (cut / "cut.mcap").write_bytes(mcap[:end - 1000])
    (cut / "metadata.yaml").write_text((cut / "metadata.yaml").read_text().replace("live.mcap", "cut.mcap"))
    res = bag_repair.repair_bag(cut)
    assert res["repaired"]
    n = res["messages"]
    assert 1900 < n < 2000 and res["lost_bytes"] > 0
    got = read_all_rosbags(cut)
    assert got == read_all_mcap(cut)
    assert [v[4][0] for v in got] == [float(i) for i in range(n)]  # a prefix, nothing invented
    info = bags.bag_info(cut)
    assert info["message_count"] == n


def test_repair_bad_input(tmp_path):
    with pytest.raises(bags.BagError, match="directory"):
        bag_repair.repair_bag(tmp_path / "nothing")
    (tmp_path / "d").mkdir()
    with pytest.raises(bags.BagError, match="nothing to repair"):
        bag_repair.repair_bag(tmp_path / "d")


# ------------------------------------------------------------------------------------------ writer

def test_threaded_writer(tmp_path):
    assert has_header(bags.T_POSE) and has_header("sensor_msgs/msg/JointState")
    assert not has_header(bags.T_INT32) and not has_header("no_pkg/msg/Nothing")
    assert known_type("/robot1/tcp_pose") == bags.T_POSE and known_type("teacher/phase") == bags.T_INT32
    assert known_type("/something_else") is None
    w = ThreadedBagWriter(tmp_path / "w")
    with pytest.raises(FileExistsError):
        ThreadedBagWriter(tmp_path / "w")
    for i in range(100):
        w.put("/tcp_pose", bags.T_POSE, bags.encode_stamped(i, "world", [0.0] * 6 + [1.0]), i)
        w.put("/teacher/phase", bags.T_INT32, bags.encode_int32(i), 10 * i)
    w.put("/weird", "no_pkg/msg/Nothing", b"\x00\x01\x00\x00", 0)
    res = w.close()
    assert res["counts"] == {"/tcp_pose": 100, "/teacher/phase": 100, "/weird": 0}
    assert "/weird" in res["skipped"] and res["total"] == 200
    assert w.close()["total"] == 200  # idempotent
    got = read_all_rosbags(tmp_path / "w")
    assert len(got) == 200 and got == read_all_mcap(tmp_path / "w")
    assert math.isclose(bags.bag_info(tmp_path / "w")["duration_s"], 990e-9)
