"""zstd-compressed bags: the threaded writer's ``compression`` option, read back identically by rosbags and
mcap (and by our readers, bag-info and repair), bad values refused, `lmc record-demos --compress`."""
import subprocess
import sys

import numpy as np
import pytest
from test_recorder import run_recorder
from test_bags import _data_end, assert_demo_equal, read_all_mcap, read_all_rosbags, synthetic_demo

from lmc_msgs_py import bag_cli, bag_repair, bags
from lmc_msgs_py.bag_writer import COMPRESSIONS, ThreadedBagWriter, check_compression


def chunk_compressions(bag):
    """{compression: number of chunks} from the MCAP summary's chunk indexes, read with the mcap library."""
    from mcap.reader import make_reader
    (mcap_file,) = list(bag.glob("*.mcap"))
    with open(mcap_file, "rb") as f:
        summary = make_reader(f).get_summary()
    out = {}
    for ci in summary.chunk_indexes:
        out[ci.compression] = out.get(ci.compression, 0) + 1
    return out


def demo_messages(demo, stamp0_ns=1000 * bags.NS):
    """What write_demo_bag writes for ``demo``, as (topic, type, CDR, stamp) in writing order, and the
    expected decoded keys (the form of test_bags.msg_key), sorted."""
    msgs, want = [], []
    for i, x in enumerate(np.asarray(demo.t, dtype=float)):
        st = stamp0_ns + round(x * bags.NS)
        streams = [("/tcp_pose", bags.T_POSE, [*demo.position_world[i], *demo.quat_xyzw[i]]),
                   ("/ft_wrench", bags.T_WRENCH, [*demo.force_world[i], *demo.torque_world[i]]),
                   ("/teacher/intent", bags.T_VECTOR3, list(demo.intent_world[i]))]
        for topic, mt, vals in streams:
            vals = [float(v) for v in vals]
            msgs.append((topic, mt, bags.encode_stamped(st, "world", vals), st))
            want.append((topic, st, st, "world", tuple(vals)))
        msgs.append(("/teacher/phase", bags.T_INT32, bags.encode_int32(demo.phase[i]), st))
        want.append(("/teacher/phase", st, None, None, (int(demo.phase[i]),)))
    return msgs, sorted(want)


def last_chunk(data):
    """(offset, length) of the last top-level Chunk record (opcode 0x06) before an MCAP file's data end."""
    off, end, found = 8, _data_end(data), None
    while off < end:
        length = int.from_bytes(data[off + 1:off + 9], "little")
        if data[off] == 0x06:
            found = (off, 9 + length)
        off += 9 + length
    return found


def write_with(path, msgs, **kw):
    w = ThreadedBagWriter(path, **kw)
    for m in msgs:
        w.put(*m)
    res = w.close()
    assert res["total"] == len(msgs) and not res["skipped"]
    return path


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """The same 4 x 3000 messages, written uncompressed (the default) and with zstd in 1 s chunks."""
    root = tmp_path_factory.mktemp("compression")
    demo = synthetic_demo(n=3000, seed=11)
    msgs, want = demo_messages(demo)
    plain = write_with(root / "plain", msgs)
    packed = write_with(root / "packed", msgs, flush_interval=1.0, compression="zstd")
    return demo, want, plain, packed


def test_zstd_bag_decodes_identically_with_both_readers(written):
    demo, want, plain, packed = written
    assert set(chunk_compressions(plain)) == {""}  # the default stays uncompressed
    got = chunk_compressions(packed)
    assert set(got) == {"zstd"} and got["zstd"] >= 1
    a, b = read_all_rosbags(packed), read_all_mcap(packed)
    assert len(a) == 12000
    assert a == want
    assert b == want
    assert read_all_rosbags(plain) == want


def test_zstd_bag_is_smaller(written):
    _, _, plain, packed = written
    size = lambda bag: sum(f.stat().st_size for f in bag.iterdir())  # noqa: E731
    print(f"uncompressed {size(plain)} B, zstd {size(packed)} B")
    assert size(packed) < 0.8 * size(plain)


def test_our_readers_on_a_zstd_bag(written):
    demo, _, plain, packed = written
    back = bags.read_demo(packed)
    assert_demo_equal(back, demo)
    assert_demo_equal(bags.read_demo(next(packed.glob("*.mcap"))), demo)  # a bare .mcap file too
    assert_demo_equal(bags.read_demos([packed])[0], demo)
    assert bags.bag_info(packed)["message_count"] == 12000
    info_plain, info_packed = bags.bag_info(plain), bags.bag_info(packed)
    assert info_packed["topics"] == info_plain["topics"]
    assert bag_cli.main([str(packed)]) == 0
    assert not bag_repair.repair_bag(packed)["repaired"]  # healthy


def test_repair_of_a_killed_zstd_bag(tmp_path):
    """Complete zstd chunks are recovered; the one cut short is lost and counted; the rebuilt bag is zstd."""
    msgs = [("/ft_wrench", bags.T_WRENCH, bags.encode_stamped(10**9 + i * 10**6, "world", [float(i)] * 6),
             10**9 + i * 10**6) for i in range(2000)]
    live = write_with(tmp_path / "live", msgs, flush_interval=1e-4, compression="zstd")
    data = (live / "live.mcap").read_bytes()
    cut = tmp_path / "cut"
    cut.mkdir()
    start, length = last_chunk(data)
    (cut / "cut.mcap").write_bytes(data[:start + length // 2])  # no metadata.yaml, last chunk cut in half
    with pytest.raises(bags.BagError, match="repair"):
        bags.bag_info(cut)
    res = bag_repair.repair_bag(cut)
    assert res["repaired"] and res["compression"] == "zstd" and res["lost_chunks"] == 1
    n = res["messages"]
    assert 1000 < n < 2000
    got = read_all_rosbags(cut)
    assert got == read_all_mcap(cut)
    assert [v[4][0] for v in got] == [float(i) for i in range(n)]  # a prefix, nothing invented
    assert set(chunk_compressions(cut)) == {"zstd"}


@pytest.mark.parametrize("bad", ["gzip", "ZSTD", "", None, 3])
def test_bad_compression_value(tmp_path, bad):
    with pytest.raises(ValueError, match=r"compression.*'none'.*'zstd'") as err:
        ThreadedBagWriter(tmp_path / "bag", compression=bad)
    assert repr(bad) in str(err.value)
    assert not (tmp_path / "bag").exists()
    assert COMPRESSIONS == ("none", "zstd") and check_compression("zstd") == "zstd"


# ------------------------------------------------------------------------------------------ ROS

@pytest.mark.ros
def test_recorder_refuses_a_bad_compression(tmp_path):
    pytest.importorskip("rclpy")
    res = run_recorder(tmp_path, "compression:=lz5")
    assert res.returncode == 2, res.stderr
    assert "compression" in res.stderr and "'lz5'" in res.stderr and "'zstd'" in res.stderr
    assert "Traceback" not in res.stderr


@pytest.mark.ros
@pytest.mark.slow
def test_record_demos_compress(tmp_path):
    pytest.importorskip("rclpy")
    cmd = [sys.executable, "-m", "lmc", "record-demos", "--world", "valley", "--count", "1",
           "--out", str(tmp_path), "--seed", "3", "--compress",
           "--topics", "tcp_pose,ft_wrench,teacher/phase"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    bag = tmp_path / "valley_0"
    got = chunk_compressions(bag)
    assert set(got) == {"zstd"}, got
    d = bags.read_demo(bag)
    assert len(d) > 1000 and d.phase is not None
    assert 0.2 <= (np.linalg.norm(d.force_world, axis=1) > 1.0).mean() <= 0.99
    info = bags.bag_info(bag)
    from lmc_sim_bridge.sim_core import DEFAULT_FT_FRAME  # a sensor-frame wrench comes with its pose

    pose = {"/ft_sensor_pose"} if DEFAULT_FT_FRAME == "sensor" else set()
    assert {t["name"] for t in info["topics"]} == {"/tcp_pose", "/ft_wrench", "/teacher/phase"} | pose
    assert "compression zstd" in (tmp_path / ".logs" / "recorder.log").read_text()
