"""The recorder's ``max_rate_hz`` (`lmc record-demos --max-rate HZ`): per topic, a message is written only if
stamped at least 1/max_rate_hz after the last written one; bad values refused with one line; search learning
from decimated bags."""
import math
import subprocess
import sys

import numpy as np
import pytest
from test_recorder import run_recorder

from lmc_msgs_py import bags
from lmc_msgs_py.bag_writer import RateLimiter, ThreadedBagWriter, check_max_rate

MS = 1_000_000


def test_rate_limiter_decimates_per_topic():
    lim = RateLimiter(100.0)
    assert lim.period_ns == 10 * MS
    stamps = [1000 * MS + 2 * MS * k for k in range(500)]  # 1 s at 500 Hz
    kept = {t: [s for s in stamps if lim.keep(t, s)] for t in ("/tcp_pose", "/ft_wrench")}
    for t, ks in kept.items():
        assert ks[0] == stamps[0]  # the first message of a topic is always written
        assert np.all(np.diff(ks) == 10 * MS)  # every 5th: exactly 100 Hz
        assert len(ks) == 100 and lim.dropped[t] == 400


def test_rate_limiter_gaps_jitter_and_clock_jumps():
    lim = RateLimiter(100.0)
    assert lim.keep("/a", 0)
    assert not lim.keep("/a", 9 * MS)  # too soon
    assert lim.keep("/a", 10 * MS - 1)  # 1 ns short of the period: stamp rounding, kept
    assert not lim.keep("/a", 15 * MS)
    assert lim.keep("/a", 50 * MS)  # a gap longer than the period
    assert lim.keep("/a", 5 * MS)  # the clock jumped back (sim reset): kept, and the new reference
    assert not lim.keep("/a", 10 * MS)
    assert lim.keep("/b", 10 * MS)  # topics are independent
    # irregular stamps: never two written closer than the period (minus the tolerance)
    rng = np.random.default_rng(0)
    stamps = np.cumsum(rng.uniform(0.5, 4.0, 2000) * MS).astype(int)
    ks = [s for s in stamps if lim.keep("/c", int(s))]
    assert np.diff(ks).min() >= 10 * MS * (1 - RateLimiter.TOLERANCE)


def test_rate_limiter_zero_keeps_everything():
    lim = RateLimiter()
    assert lim.period_ns == 0 and all(lim.keep("/a", 7) for _ in range(10)) and not lim.dropped
    assert RateLimiter(100).max_rate_hz == 100.0  # an integer is a number too


@pytest.mark.parametrize("bad", [-1.0, -0.001, math.nan, math.inf, "fast", None, True, [100.0]])
def test_bad_max_rate(bad):
    with pytest.raises(ValueError, match=r"max_rate_hz: expected a finite number >= 0") as err:
        check_max_rate(bad)
    assert repr(bad) in str(err.value)
    with pytest.raises(ValueError):
        RateLimiter(bad)


@pytest.mark.parametrize("bad", ["-5", "nan"])
def test_record_demos_refuses_a_bad_max_rate(tmp_path, bad):
    """Before any node starts: one line, exit 2, nothing written."""
    cmd = [sys.executable, "-m", "lmc", "record-demos", "--out", str(tmp_path / "o"),
           "--count", "1", f"--max-rate={bad}"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert res.returncode == 2, res.stderr
    assert "--max-rate: max_rate_hz: expected a finite number >= 0" in res.stderr
    assert "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_search_learning_from_decimated_bags(tmp_path):
    """Search demos at 500 Hz and the same bags put through RateLimiter(100) + the threaded writer (what the
    recorder does): `lmc bench search --bags` reads either folder and learns the same distribution."""
    from lmc_learning.search.synthetic import make_search_demos
    from lmc.bench.search import learn_search, search_demos

    full, thin = tmp_path / "full", tmp_path / "thin"
    for i, demo in enumerate(make_search_demos(6, np.random.default_rng(14))):
        bags.write_demo_bag(demo, full / f"peg_hole_search_{i}", rate_hz=500.0)
        lim, w = RateLimiter(100.0), ThreadedBagWriter(thin / f"peg_hole_search_{i}", compression="zstd",
                                                       flush_interval=1.0)
        reader = bags._open_reader(full / f"peg_hole_search_{i}")
        try:
            for conn, ts, data in reader.messages():
                if lim.keep(conn.topic, ts):
                    w.put(conn.topic, conn.msgtype, data, ts)
        finally:
            reader.close()
        w.close()
    a = search_demos("peg_hole_search", 0, 0, bags=[full])
    b = search_demos("peg_hole_search", 0, 0, bags=[thin])
    assert len(a) == len(b) == 6
    assert all(499 <= d.meta["rate_hz"] <= 501 for d in a) and all(99 <= d.meta["rate_hz"] <= 101 for d in b)
    la, lb = learn_search(a), learn_search(b)
    assert np.abs(la.mean_ - lb.mean_).max() < 1e-4  # m
    assert np.allclose(np.sqrt(np.diag(lb.cov_)), np.sqrt(np.diag(la.cov_)), rtol=0.02)
    assert np.abs(la.dynamics_.mean[2:] - lb.dynamics_.mean[2:]).max() < 0.05  # N, N m


# ------------------------------------------------------------------------------------------ ROS

@pytest.mark.ros
def test_recorder_refuses_a_bad_max_rate(tmp_path):
    pytest.importorskip("rclpy")
    res = run_recorder(tmp_path, "max_rate_hz:=fast")
    assert res.returncode == 2, res.stderr
    assert "max_rate_hz" in res.stderr and "'fast'" in res.stderr
    assert "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1


@pytest.mark.ros
@pytest.mark.slow
def test_record_demos_max_rate(tmp_path):
    """A compressed 100 Hz recording of one valley demo: ~100 Hz per topic, read back by read_demo."""
    pytest.importorskip("rclpy")
    cmd = [sys.executable, "-m", "lmc", "record-demos", "--world", "valley", "--count", "1",
           "--out", str(tmp_path), "--seed", "3", "--compress", "--max-rate", "100",
           "--topics", "tcp_pose,ft_wrench"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "100 Hz poses" in res.stdout
    bag = tmp_path / "valley_0"
    info = bags.bag_info(bag)
    rates = {t["name"]: t["rate_hz"] for t in info["topics"]}
    from lmc_sim_bridge.sim_core import DEFAULT_FT_FRAME  # a sensor-frame wrench comes with its pose

    pose = {"/ft_sensor_pose"} if DEFAULT_FT_FRAME == "sensor" else set()
    assert set(rates) == {"/tcp_pose", "/ft_wrench"} | pose
    assert all(90 <= r <= 110 for r in rates.values()), rates
    d = bags.read_demo(bag)
    # every 10 ms of the demo is there once (its length varies with where the teacher lets go)
    assert 90 <= d.meta["rate_hz"] <= 110 and d.t[-1] > 1.0 and abs(len(d) - 1 - 100 * d.t[-1]) <= 2
    assert np.all(np.diff(d.t) >= 0.0099)
    assert 0.2 <= (np.linalg.norm(d.force_world, axis=1) > 1.0).mean() <= 0.99
    log = (tmp_path / ".logs" / "recorder.log").read_text()
    assert "at most 100 Hz per topic" in log and "dropped by max_rate_hz" in log
