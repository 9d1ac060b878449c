"""`lmc learn` and the learner node on bags of the recorder's form (synthetic, known intention)."""
import subprocess
import sys

import numpy as np
import pytest

from lmc_learning import synthetic
from lmc_msgs_py.bags import write_demo_bag
from lmc_msgs_py.policy import load_policy


@pytest.fixture(scope="module")
def valley_bags(tmp_path_factory):
    d = tmp_path_factory.mktemp("valley")
    demos = synthetic.valley(seed=4)
    return [write_demo_bag(demo, d / f"valley_{i}") for i, demo in enumerate(demos)], demos


def _lmc(*args, timeout=180):
    return subprocess.run([sys.executable, "-m", "lmc", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout)


def test_learn_writes_a_valid_policy_with_the_right_answer(valley_bags, tmp_path):
    bags, demos = valley_bags
    out = tmp_path / "policy.yaml"
    res = _lmc("learn", *bags, "-o", out, "--phases", "1", "--plot", tmp_path / "plots")
    assert res.returncode == 0, res.stderr
    assert "desired direction" in res.stdout and "compliant axes (1)" in res.stdout
    pol = load_policy(out)
    tr = pol["phases"][0]["translation"]
    intent = np.mean(np.vstack([d.intent_world for d in demos]), axis=0)
    intent /= np.linalg.norm(intent)
    err = np.rad2deg(np.arccos(np.clip(np.dot(tr["desired_direction"], intent), -1, 1)))
    assert err < 3.0, err
    assert len(tr["compliant_axes"]) == 1
    assert abs(tr["compliant_axes"][0][0]) > 0.99  # across the valley (x)
    K = np.array(tr["stiffness"])
    assert np.allclose(K, K.T) and np.linalg.eigvalsh(K).min() > -1e-9
    assert np.linalg.norm(K @ np.array(tr["compliant_axes"][0])) < 1e-6
    assert len(list((tmp_path / "plots").glob("*.png"))) >= 2


def test_bad_inputs_get_one_clear_line(valley_bags, tmp_path):
    bags, _ = valley_bags
    notabag = tmp_path / "empty"
    notabag.mkdir()
    res = _lmc("learn", notabag, "-o", tmp_path / "p.yaml")
    assert res.returncode == 2 and "Traceback" not in res.stderr and "lmc learn: error:" in res.stderr
    res = _lmc("learn", bags[0], "-o", tmp_path / "p.yaml", "--pose-topic", "/nope")
    assert res.returncode == 2 and "/nope" in res.stderr and "/tcp_pose" in res.stderr  # names what is there
    res = _lmc("learn", bags[0], "-o", tmp_path / "p.yaml", "--phases", "0")
    assert res.returncode == 2 and "--phases" in res.stderr
    bad = tmp_path / "bad.yaml"
    bad.write_text("schema: lmc-policy/2\nframe: world\nphases: []\n")
    from lmc_msgs_py.policy import PolicyError

    with pytest.raises(PolicyError, match="schema"):
        load_policy(bad)


def test_single_demonstration_reports_undetermined_axes(valley_bags, tmp_path):
    bags, _ = valley_bags
    res = _lmc("learn", bags[0], "-o", tmp_path / "one.yaml")
    assert res.returncode == 0, res.stderr
    assert "undetermined" in res.stdout


@pytest.mark.ros
def test_learner_node_learns_on_request_and_latches_the_path(valley_bags, tmp_path):
    from std_msgs.msg import String

    from lmc.procs import NodeGroup
    from lmc.ros_client import RosClient

    bags, _ = valley_bags
    out = tmp_path / "node_policy.yaml"
    client = RosClient("test_learner_client")
    try:
        with NodeGroup(log_dir=tmp_path) as group:
            group.start("learner", "learner", {"bags": [str(b) for b in bags], "output": str(out)})
            ok, msg = client.trigger("/lmc_learner/learn", 120)
            assert ok, msg
            assert "desired direction" in msg and out.is_file()
            load_policy(out)
            # late joiner still gets the path (transient local)
            client.subscribe_latest(String, "/learner/policy", latched=True)
            client.wait_for(lambda: client.latest("/learner/policy") is not None, 20, "learner/policy")
            assert client.latest("/learner/policy").data == str(out)
            # bad input: the answer carries the reason, the node lives on
            client.set_params("/lmc_learner", {"bags": [str(tmp_path / "missing_bag")]})
            ok, msg = client.trigger("/lmc_learner/learn", 60)
            assert not ok and "missing_bag" in msg
            group.check_alive()
    finally:
        client.close()


def _bag_with_bad_samples(demo, bag, nan_pose, nan_wrench, repeat_pose):
    """``demo`` as a recorder bag with NaN in the pose rows ``nan_pose`` and the wrench rows ``nan_wrench``,
    and the pose messages ``repeat_pose`` sent twice (same stamp and values)."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from lmc_msgs_py import bags as B

    ts = B._typestore()
    pose = np.hstack([demo.position_world, demo.quat_xyzw])
    wrench = np.hstack([demo.force_world, demo.torque_world])
    pose[nan_pose, 0] = np.nan
    wrench[nan_wrench, 4] = np.nan
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cp = w.add_connection("/tcp_pose", B.T_POSE, typestore=ts)
        cw = w.add_connection("/ft_wrench", B.T_WRENCH, typestore=ts)
        for i, t in enumerate(demo.t):
            st = 10**12 + round(t * 1e9)
            for _ in range(2 if i in repeat_pose else 1):
                w.write(cp, st, B.encode_stamped(st, "world", pose[i].tolist()))
            w.write(cw, st, B.encode_stamped(st, "world", wrench[i].tolist()))
    return bag


def test_learn_summary_counts_the_samples_dropped_while_reading(tmp_path):
    """The summary and the policy say how many NaN samples the bags held (they once said 0: read_demo drops
    them before the learner sees them) and how many repeated messages were dropped."""
    from lmc_msgs_py.bags import read_demo

    demos = synthetic.valley(seed=4)
    b0 = _bag_with_bad_samples(demos[0], tmp_path / "bad_0", [3, 50], [7, 8, 9], [20, 21, 22, 23])
    b1 = _bag_with_bad_samples(demos[1], tmp_path / "bad_1", [11], [], [5])
    meta = [read_demo(b).meta for b in (b0, b1)]
    assert [m["dropped_nan"] for m in meta] == [5, 1] and [m["dropped_repeated"] for m in meta] == [4, 1]
    out = tmp_path / "p.yaml"
    res = _lmc("learn", b0, b1, "-o", out)
    assert res.returncode == 0, res.stderr
    assert "(6 NaN samples dropped)" in res.stdout, res.stdout
    assert "6 samples with NaN/inf" in res.stdout and "/tcp_pose 3" in res.stdout and "/ft_wrench 3" in res.stdout
    assert "5 repeated messages" in res.stdout, res.stdout
    diag = load_policy(out)["phases"][0]["diagnostics"]
    assert diag["dropped_nan"] == 6
    res = _lmc("learn", b0, b1, "-o", tmp_path / "p2.yaml", "--phases", "2")  # the multi-phase summary too
    assert res.returncode == 0, res.stderr
    assert "6 samples with NaN/inf" in res.stdout and "5 repeated messages" in res.stdout, res.stdout


@pytest.mark.ros
def test_learner_node_refuses_a_second_learn_while_one_runs(tmp_path):
    """Two ~/learn calls at once: one learns, the other is refused at once with a clear message (it was
    queued behind the first instead, and the guard never fired)."""
    from std_srvs.srv import Trigger

    from _helpers import wait_until
    from lmc.procs import NodeGroup
    from lmc.ros_client import RosClient

    # 16 demonstrations (and the learning stack's first import): seconds, long enough for a second call
    demos = synthetic.valley(seed=7, n_demos=16)
    bags = [write_demo_bag(d, tmp_path / f"v_{i}") for i, d in enumerate(demos)]
    client = RosClient("test_learner_busy")
    try:
        with NodeGroup(log_dir=tmp_path) as group:
            group.start("learner", "learner", {"bags": [str(b) for b in bags], "output": str(tmp_path / "p.yaml")})
            cli = client.node.create_client(Trigger, "/lmc_learner/learn")
            assert cli.wait_for_service(timeout_sec=30)
            first = cli.call_async(Trigger.Request())
            second = cli.call_async(Trigger.Request())
            wait_until(lambda: second.done() or first.done(), 300, "an answer from the learner")
            assert second.done() and not first.done(), "the second call waited for the first to finish"
            assert not second.result().success and "already learning" in second.result().message
            wait_until(first.done, 300, "the first learning to finish")
            assert first.result().success, first.result().message
            third = cli.call_async(Trigger.Request())  # after it finished: learning again is fine
            wait_until(third.done, 300, "the third call")
            assert third.result().success, third.result().message
            group.check_alive()
    finally:
        client.close()
