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
