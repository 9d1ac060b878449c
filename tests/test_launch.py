"""Launch files: the shipped files use only keys of the ROS 2 YAML launch format; ``lmc launch`` runs them
(real nodes, a real MCAP bag read back) and refuses, with the line, what it does not support."""
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from lmc import launch
from lmc.procs import NODE_MODULES
from tests._helpers import wait_until

ROOT = Path(__file__).resolve().parents[1]
FILES = sorted((ROOT / "launch").glob("*.launch.yaml"))

# The attributes the Jazzy frontend parsers read (launch 3.4 ExecuteProcess.parse and DeclareLaunchArgument
# .parse, launch_ros 0.26 Node.parse and its nested-parameter parser; plus the frontend's `if` / `unless`
# on every action). A key outside these makes `ros2 launch` fail with "Unexpected key(s)".
FORMAT_KEYS = {
    "arg": {"name", "default", "description", "choice", "if", "unless"},
    "node": {"pkg", "exec", "name", "namespace", "param", "remap", "args", "ros_args", "output", "on_exit",
             "respawn", "respawn_delay", "respawn_max_retries", "launch-prefix", "cwd", "env", "exec_name",
             "node-name", "sigterm_timeout", "sigkill_timeout", "emulate_tty", "shell", "if", "unless"},
    "param": {"name", "value", "from", "type", "param", "allow_substs"},
}
FORMAT_SUBSTITUTIONS = {"var", "env", "find-pkg-share", "find-pkg-prefix", "find-exec", "command", "eval",
                        "dirname", "anon", "not", "and", "or", "equals", "if", "unless"}


def test_three_files_ship_and_are_installed_to_share_lmc_launch():
    names = {f.name for f in FILES}
    assert {"record.launch.yaml", "execute.launch.yaml", "two_robots.launch.yaml"} <= names
    pyproject = (ROOT / "pyproject.toml").read_text()
    line = next(ln for ln in pyproject.splitlines() if ln.startswith('"share/lmc/launch"'))
    for f in FILES:
        assert f'"launch/{f.name}"' in line, f.name


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_files_use_only_keys_of_the_yaml_launch_format(path):
    doc = yaml.safe_load(path.read_text())
    assert list(doc) == ["launch"] and isinstance(doc["launch"], list)
    for entity in doc["launch"]:
        (kind, body), = entity.items()
        assert kind in ("arg", "node"), kind
        assert set(body) <= FORMAT_KEYS[kind], (kind, set(body) - FORMAT_KEYS[kind])
        if kind == "node":
            assert body["pkg"] == "lmc"
            shim = ROOT / "ros" / "lib" / body["exec"]  # what `ros2 launch` runs: PREFIX/lib/lmc/<exec>
            assert shim.is_file() and os.access(shim, os.X_OK), shim
            assert body.get("on_exit", "shutdown") == "shutdown"
            for p in body.get("param", []):
                assert set(p) <= FORMAT_KEYS["param"] and {"name", "value"} <= set(p), p
        if kind == "arg":
            # launch_yaml does no type coercion: a default must be a string
            assert isinstance(body.get("default", ""), str), body
    for kind in re.findall(r"\$\(\s*([A-Za-z0-9_-]+)", path.read_text()):
        assert kind in FORMAT_SUBSTITUTIONS, kind


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_lmc_launch_reads_every_shipped_file(path):
    overrides = {"policy": "p.yaml"} if "policy" in path.read_text() else {}
    nodes, args = launch.parse_launch(path.read_text(), path.name, overrides)
    assert nodes and all(n.exec in NODE_MODULES for n in nodes)
    for n in nodes:  # every $(var) was replaced
        assert "$(" not in repr(n.params) + str(n.name) + str(n.namespace)


def test_substitution_types_follow_launch_ros():
    text = (ROOT / "launch" / "record.launch.yaml").read_text()
    nodes, _ = launch.parse_launch(text, "record", {"seed": "3", "count": "2", "timeout": "5"})
    driver = next(n for n in nodes if n.exec == "demo_driver")
    assert driver.params["seed"] == 3 and driver.params["count"] == 2 and driver.params["timeout"] == 5
    assert driver.shutdown_on_exit and driver.name == "lmc_demo_driver"
    sim = next(n for n in nodes if n.exec == "sim")
    assert sim.params["lockstep"] is True and sim.params["world"] == "valley"


BAD = [
    ("launch:\n- include: {file: x.launch.yaml}\n", 2, "entity 'include' is not supported"),
    ("launch:\n- node:\n    pkg: lmc\n    exec: sim\n    remap: []\n", 5, "key 'remap' is not supported"),
    ("launch:\n- node:\n    pkg: lmc\n    exec: sim\n    param:\n    - {name: w, value: $(env HOME)}\n", 6,
     "substitution $(env ...) is not supported"),
    ("launch:\n- node: {pkg: other, exec: talker}\n", 2, "pkg 'other' is not run here"),
    ("launch:\n- node: {pkg: lmc, exec: nope}\n", 2, "exec 'nope' is not an executable"),
    ("launch:\n- node: {pkg: lmc, exec: sim, name: $(var w)}\n", 2, "names no launch argument"),
    ("launch:\n- arg: {name: w}\n- node: {pkg: lmc, exec: sim}\n", 2, "has no default"),
    ("launch:\n- node: {pkg: lmc, exec: sim, on_exit: restart}\n", 2, "on_exit: expected shutdown"),
    ("nodes: []\n", 1, "key 'nodes' is not supported"),
    ("launch:\n- node: {pkg: lmc, exec: sim\n", 3, "not YAML"),
]


@pytest.mark.parametrize("text,line,why", BAD, ids=[b[2] for b in BAD])
def test_unsupported_parts_are_refused_with_the_line(text, line, why):
    with pytest.raises(launch.LaunchFileError) as err:
        launch.parse_launch(text, "f.launch.yaml")
    msg = str(err.value)
    assert why in msg, msg
    assert msg.startswith(f"f.launch.yaml:{line}:"), msg


def test_cli_refuses_in_one_line_with_exit_2(tmp_path, capsys):
    from lmc.cli import main

    bad = tmp_path / "bad.launch.yaml"
    bad.write_text("launch:\n- node: {pkg: lmc, exec: sim}\n- group: {}\n")
    assert main(["launch", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"{bad}:3: entity 'group'" in err, err
    assert main(["launch", str(ROOT / "launch" / "record.launch.yaml"), "wrold:=valley"]) == 2
    assert "no launch argument 'wrold'" in capsys.readouterr().err
    assert main(["launch", str(ROOT / "launch" / "record.launch.yaml"), "world"]) == 2
    assert "expected name:=value" in capsys.readouterr().err


def _env():
    return dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")


@pytest.mark.ros
def test_sigterm_stops_every_node(tmp_path):
    """SIGTERM to `lmc launch`: every node it started is gone, exit code 143 (as other lmc commands)."""
    f = tmp_path / "one.launch.yaml"
    f.write_text("launch:\n- node: {pkg: lmc, exec: teacher, name: t_sig, namespace: sigtest}\n")
    proc = subprocess.Popen([sys.executable, "-m", "lmc", "launch", str(f), "--log-dir", str(tmp_path / "logs")],
                            env=_env(), stderr=subprocess.PIPE, text=True)
    try:
        first = proc.stderr.readline()  # "[launch] teacher as sigtest_t_sig (pid N)"
        child = int(re.search(r"pid (\d+)", first).group(1))
        assert "node(s) started" in proc.stderr.readline()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(60) == 143
        with pytest.raises(ProcessLookupError):  # stopped and reaped by the runner
            os.kill(child, 0)
    finally:
        if proc.poll() is None:
            proc.kill()


@pytest.mark.ros
def test_record_launch_records_a_valley_demo_like_record_demos(tmp_path):
    """`lmc launch launch/record.launch.yaml`: the sim, teacher, recorder and demo driver record one valley
    demonstration into a CRC-checked MCAP bag, and the launch ends by itself when it is done."""
    from lmc_msgs_py.bags import bag_info, read_demo
    from lmc_sim_bridge.teacher import run_demo_inprocess

    out = tmp_path / "bags"
    cmd = [sys.executable, "-m", "lmc", "launch", str(ROOT / "launch" / "record.launch.yaml"), f"out:={out}",
           "seed:=3", "--log-dir", str(tmp_path / "logs")]
    res = subprocess.run(cmd, env=_env(), capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    assert [p.name for p in out.iterdir()] == ["valley_0"]
    bag = out / "valley_0"
    info = bag_info(bag)
    names = {t["name"]: t for t in info["topics"]}
    assert names["/tcp_pose"]["rate_hz"] >= 450 and "/teacher/intent" in names
    d = read_demo(bag)
    f = np.linalg.norm(d.force_world, axis=1)
    assert f[:20].max() < 0.5  # starts at rest in free space
    assert 0.2 <= (f > 1.0).mean() <= 0.99
    # the same demonstration as the teacher makes without ROS: same start, same end within 1 % of the path
    ref = run_demo_inprocess("valley", 0, 3)
    np.testing.assert_allclose(d.position_world[0], ref.position_world[0], atol=1e-6)
    # the whole demonstration is in the bag: the driver opened it once the recorder had every publisher
    intents = names["/teacher/intent"]["count"]
    assert intents >= 0.98 * len(ref), (intents, len(ref))
    path = np.linalg.norm(np.diff(ref.position_world, axis=0), axis=1).sum()
    assert np.linalg.norm(d.position_world[-1] - ref.position_world[-1]) < 0.01 * path
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    qos = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
           for t in meta["topics_with_message_count"]}
    assert [p["reliability"] for p in qos["/tcp_pose"]] == ["reliable"]  # the sim's one publisher, as offered
    from mcap.reader import make_reader

    with open(next(bag.glob("*.mcap")), "rb") as fh:  # mcap's own reader, CRCs checked
        n = sum(1 for _ in make_reader(fh, validate_crcs=True).iter_messages())
    assert n == info["message_count"]


@pytest.mark.ros
def test_a_demonstration_that_overruns_stops_cleanly_with_exit_1(tmp_path):
    """timeout:=0.5 s cannot hold a valley demonstration: the driver lets the teacher go, closes the bag
    (readable, the part recorded so far), exits 1, and the launch ends with that code."""
    from lmc_msgs_py.bags import bag_info

    out = tmp_path / "bags"
    cmd = [sys.executable, "-m", "lmc", "launch", str(ROOT / "launch" / "record.launch.yaml"), f"out:={out}",
           "timeout:=0.5", "--log-dir", str(tmp_path / "logs")]
    res = subprocess.run(cmd, env=_env(), capture_output=True, text=True, timeout=300)
    assert res.returncode == 1, res.stderr[-3000:]
    log = (tmp_path / "logs" / "lmc_demo_driver.log").read_text()
    assert "did not finish within 0.5 s" in log, log[-2000:]
    assert bag_info(out / "valley_0")["message_count"] > 0


@pytest.mark.ros
def test_two_robots_launch_starts_both_namespaces_and_stops_on_sigint(tmp_path):
    from lmc.ros_client import RosClient

    cmd = [sys.executable, "-m", "lmc", "launch", str(ROOT / "launch" / "two_robots.launch.yaml"),
           f"out:={tmp_path / 'bags'}", "--log-dir", str(tmp_path / "logs")]
    proc = subprocess.Popen(cmd, env=_env(), stderr=subprocess.PIPE, text=True)
    client = RosClient("two_robots_test")
    try:
        pids = [int(m.group(1)) for m in (re.search(r"pid (\d+)", proc.stderr.readline()) for _ in range(4))]
        assert len(pids) == 4
        for ns in ("robot1", "robot2"):
            ok, msg = client.trigger(f"/{ns}/lmc_teacher/stop", 60)
            assert ok and "not demonstrating" in msg
        wait_until(lambda: {"/robot1/ft_wrench", "/robot2/ft_wrench"} <= {
            n for n, _ in client.node.get_topic_names_and_types()}, 60, "both robots' ft_wrench")
        proc.send_signal(signal.SIGINT)
        assert proc.wait(60) == 130
        for pid in pids:
            with pytest.raises(ProcessLookupError):
                os.kill(pid, 0)
    finally:
        client.close()
        if proc.poll() is None:
            proc.kill()


@pytest.mark.ros
def test_a_node_survives_the_forwarded_sigint_of_ros2_launch(tmp_path):
    """A terminal's Ctrl-C reaches `ros2 launch` and its nodes, and the launch forwards it: two SIGINTs ms
    apart. The recorder takes them as one request: it closes the open bag and exits 0."""
    from lmc.ros_client import RosClient
    from lmc_msgs_py.bags import bag_info

    ns = f"/dsig{os.getpid()}"
    proc = subprocess.Popen([sys.executable, "-m", "lmc_learning.nodes.recorder_node", "--ros-args", "-r",
                             f"__ns:={ns}", "-p", f"output_dir:={tmp_path}", "-p", "bag_name:=b"], env=_env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    client = RosClient("dsig_test")
    try:
        ok, msg = client.trigger(f"{ns}/recorder/start", 60)
        assert ok, msg
        proc.send_signal(signal.SIGINT)
        # the forwarded copy arrives a few ms later (sent at once, the kernel would merge the two): this pause
        # is the scenario, not a wait for a condition
        time.sleep(0.03)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(60) == 0, proc.stderr.read()[-2000:]
        assert (tmp_path / "b" / "metadata.yaml").is_file()
        assert bag_info(tmp_path / "b")["message_count"] == 0
    finally:
        client.close()
        if proc.poll() is None:
            proc.kill()
