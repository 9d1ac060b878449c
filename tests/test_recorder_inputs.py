"""The recorder node against bad input over DDS: bag names that leave the output folder (anyone on the domain
can set ``bag_name``), services called out of order, settings that cannot work, and messages with stamps a bag
cannot hold. Each is refused or counted with one clear line; the node records on and nothing is written
outside ``output_dir``."""
import os
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from _helpers import wait_until  # noqa: E402
from lmc_learning.recorder import check_bag_name, next_bag_path  # noqa: E402
from lmc_msgs_py import bags, convert  # noqa: E402
from test_recorder import Harness, run_recorder, start_recorder, stop_process  # noqa: E402

pytestmark = [pytest.mark.ros]

BAD_NAMES = ["../../x", "../escaped", "/tmp/absolute_bag", "a/b", ".", "..", "x\\y", "n" * 300, "é" * 200,
             "tab\there", "new\nline"]


@pytest.mark.parametrize("name", BAD_NAMES + ["x\0y"])
def test_bag_names_must_be_plain_folder_names(tmp_path, name):
    with pytest.raises(ValueError, match="bag_name") as exc:
        check_bag_name(name)
    assert "\n" not in str(exc.value) and len(str(exc.value)) < 300  # one line, even for a long name
    with pytest.raises(ValueError):
        next_bag_path(tmp_path, name)


def test_plain_names_are_kept():
    for name in ("valley_0", "demo 1", "a.b", ".hidden", "ü" * 100, "x" * 255):
        assert check_bag_name(name) == name
    assert check_bag_name("  padded  ") == "padded" and check_bag_name("") == ""


def _set_param(h, name, value, timeout=10.0):
    """Set one recorder parameter; (successful, reason)."""
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    cli = AsyncParameterClient(h.node, f"{h.ns}/recorder")
    assert cli.wait_for_services(timeout_sec=timeout)
    fut = cli.set_parameters([Parameter(name, value=value)])
    h.executor.spin_until_future_complete(fut, timeout_sec=timeout)
    assert fut.done(), "set_parameters timed out"
    r = fut.result().results[0]
    return r.successful, r.reason


@pytest.fixture
def namespace():
    return f"/recin{os.getpid()}_{int(time.monotonic() * 1000) % 100000}"


def _files(root):
    return sorted(str(p.relative_to(root)) for p in Path(root).rglob("*"))


def test_bad_names_calls_settings_and_stamps_through_the_node(tmp_path, namespace):
    out = tmp_path / "deep" / "out"
    out.mkdir(parents=True)
    (tmp_path / "a_file").write_text("mine")
    proc = start_recorder(namespace, out)
    h = Harness(namespace)
    try:
        h.wait_matched()
        before = _files(tmp_path)
        for name in BAD_NAMES:
            ok, reason = _set_param(h, "bag_name", name)
            assert not ok and "bag_name" in reason and "plain" in reason and "\n" not in reason, (name, reason)
        # the refused names never took effect: a start makes an automatic name inside out/
        assert _files(tmp_path) == before
        # out-of-order calls: stop before start, start twice, stop twice
        res = h.call(h.stop_cli)
        assert not res.success and "not recording" in res.message
        ok, _ = _set_param(h, "bag_name", "good")
        assert ok
        res = h.call(h.start_cli)
        assert res.success and Path(res.message) == (out / "good").resolve(), res.message
        res = h.call(h.start_cli)
        assert not res.success and "already recording" in res.message
        # stamps a bag cannot hold (negative) are counted and skipped; 0 and the far future are recorded
        pub, msg = h.pubs[0], h.msgs[0]  # tcp_pose
        for stamp in (-5 * 10**9, 0, 10**9, (2**31 - 1) * 10**9, 2 * 10**9):
            convert.fill_pose(msg, [0.1, 0.0, 0.1], [0.0, 0.0, 0.0, 1.0], stamp_ns=stamp)
            pub.publish(msg)
        # bytes that are no message (a raw publisher can send anything): skipped and counted, never written.
        # From a publisher of their own: DDS stalls the stream of a writer that sent an empty payload, and the
        # other twists must still come through
        import struct

        from geometry_msgs.msg import TwistStamped
        bad = h.node.create_publisher(TwistStamped, "tcp_twist", 10)
        wait_until(lambda: h.executor.spin_once(timeout_sec=0.05) or bad.get_subscription_count() >= 1, 10.0,
                   "the recorder matching the garbage publisher")
        garbage = [b"\x00\x01\x00\x00", b"\x00\x01\x00\x00" + struct.pack("<iII", 1, 0, 2**31) + b"x",
                   b"\x07" * 64, b"\x00\x01" + b"\xff" * 30]
        for data in garbage:
            bad.publish(data)
        h.publish_for(0.2)
        time.sleep(0.3)
        res = h.call(h.stop_cli)
        assert res.success, res.message
        assert '"negative_stamps": {"' in res.message and f'{namespace}/tcp_pose": 1' in res.message, res.message
        assert f'"malformed": {{"{namespace}/tcp_twist": {len(garbage)}}}' in res.message, res.message
        res = h.call(h.stop_cli)
        assert not res.success and "not recording" in res.message
        counts = bags.bag_info(out / "good")["topics"]
        pose = next(t for t in counts if t["name"].endswith("tcp_pose"))
        assert pose["count"] == 4 + h.published["tcp_pose"]  # every writable message kept
        twist = next(t for t in counts if t["name"].endswith("tcp_twist"))
        assert twist["count"] == h.published["tcp_twist"]
        # settings that cannot work: refused at the next start, in one line
        ok, reason = _set_param(h, "max_rate_hz", -3.0)
        assert not ok and "max_rate_hz" in reason
        ok, _ = _set_param(h, "output_dir", str(tmp_path / "a_file"))
        assert ok  # a path; whether it works shows at start
        ok, _ = _set_param(h, "bag_name", "")
        res = h.call(h.start_cli)
        assert not res.success and "cannot start" in res.message and "\n" not in res.message, res.message
        assert (tmp_path / "a_file").read_text() == "mine"
        assert proc.poll() is None  # alive through all of it
        rc, log = stop_process(proc)
        assert rc == 0 and "Traceback" not in log, log
        assert "negative" in log and "malformed" in log  # told once in the log too
    finally:
        h.close()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert not (tmp_path / "x").exists() and not Path("/tmp/absolute_bag").exists()
    assert not (tmp_path / "deep" / "escaped").exists()


def test_a_bad_bag_name_at_start_up_is_refused_in_one_line(tmp_path):
    res = run_recorder(tmp_path / "out", "bag_name:=../outside")
    assert res.returncode == 2, res.stderr
    lines = [ln for ln in (res.stderr + res.stdout).splitlines() if ln.strip()]
    assert len(lines) == 1 and "bag_name" in lines[0] and "Traceback" not in res.stderr, lines
    assert not (tmp_path / "outside").exists() and not (tmp_path / "out").exists()
