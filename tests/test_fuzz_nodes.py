"""Fuzz the node processes: malformed messages on every subscribed topic, raw garbage bytes, random lifecycle
transitions and random / wrong service calls.

* **sim** (``wrench_command``, ``teacher_wrench``) and, together, **executor** (``tcp_pose``, ``tcp_twist``,
  ``ft_wrench``; configured, active and started), **recorder** (recording: all its default topics) and
  **teacher** (started: ``tcp_pose``, ``tcp_twist``, ``ft_wrench``) get at least
  :data:`N_MESSAGES_PER_NODE` malformed messages each over their subscribed topics, published fast from one
  test node: NaN, inf, ±1e308, zero / huge / tiny quaternions, wrong / empty / 1000-character frame ids,
  stamps 0 / negative / far future / backwards, random values; plus :data:`N_RAW_PER_TOPIC` raw garbage
  CDR byte strings per topic (``Publisher.publish(bytes)``). The sim is fed until its own counter has
  dropped N_MESSAGES_PER_NODE invalid ones (what the queues lose does not count); the executor and the
  teacher are started again before each round of feedback sets with one defect each
  (:data:`ROUND_DEFECTS`), so the defects reach their controllers, not only the first NaN check. Afterwards every node process is alive, answers a service, has no
  "Traceback" in its log; the sim still publishes finite poses; the executor ends in fault / idle / stopped
  with a zero last ``wrench_command`` and never commanded a non-finite or over-limit wrench.
* **executor lifecycle**: seeded random sequences of configure / activate / deactivate / cleanup / shutdown
  / invalid transition ids / ``~/start`` / ``~/stop`` / get_state; every call is answered, success or a
  clear refusal, the state follows the ROS 2 lifecycle state machine, the process stays alive (after a
  shutdown transition it is in ``finalized`` and may exit).
* **services** of sim, recorder, teacher and learner called in random orders with bad parameters.

Failure messages name the node, the input (seed, index, message fields) and what happened (log tail).
"""
from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest

import _fuzz
from _fuzz import FRAMES, bad_floats, failure_report, last_line, ros_call, stamp_pair

rclpy = pytest.importorskip("rclpy")

pytestmark = [pytest.mark.ros, pytest.mark.slow]

SEED = 31337
N_MESSAGES_PER_NODE = 10_000
"""Malformed (deserializable) messages each node receives at least, over its subscribed topics."""
N_RAW_PER_TOPIC = 200
"""Raw garbage byte strings published on every subscribed topic (on top of the messages)."""
BURST = 100
"""Messages per burst; a short pause between bursts lets the subscribers keep up (the nodes must see them)."""
BURST_PAUSE = 0.004
SIM_BURST = 10
"""The sim also runs its physics in real time: smaller bursts, so that most messages reach its callbacks."""
N_LIFECYCLE_STEPS = 240
"""Random executor lifecycle / service actions (in sequences of LIFECYCLE_SEQUENCE)."""
LIFECYCLE_SEQUENCE = 40
N_SERVICE_CALLS = 120
"""Random service calls over sim, recorder, teacher and learner."""
ANSWER_TIMEOUT = 10.0


# ================================================================================================ messages

def _header(msg, rng, i):
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp_pair(rng, i)
    msg.header.frame_id = FRAMES[int(rng.integers(0, len(FRAMES)))]


def _quat(rng):
    choice = int(rng.integers(0, 8))
    if choice == 0:
        return [0.0, 0.0, 0.0, 0.0]  # zero quaternion
    if choice == 1:
        return [1e308, 1e308, -1e308, 1e308]  # huge (its norm overflows)
    if choice == 2:
        return [1e-300, 0.0, 0.0, 1e-300]  # tiny
    if choice == 3:
        return [math.nan, 0.0, 0.0, 1.0]
    if choice == 4:
        return [2.0, 0.0, 0.0, 0.0]  # not unit
    if choice == 5:
        q = rng.normal(size=4)
        return (q / np.linalg.norm(q)).tolist()
    return bad_floats(rng, 4)


def make_message(topic, rng, i):
    """One malformed message for ``topic`` (seeded by the caller's rng and index ``i``)."""
    from geometry_msgs.msg import PoseStamped, TwistStamped, Vector3Stamped, WrenchStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Int32

    if topic == "tcp_pose":
        m = PoseStamped()
        _header(m, rng, i)
        p, q = bad_floats(rng, 3), _quat(rng)
        m.pose.position.x, m.pose.position.y, m.pose.position.z = p
        o = m.pose.orientation
        o.x, o.y, o.z, o.w = q
        return m
    if topic in ("tcp_twist",):
        m = TwistStamped()
        _header(m, rng, i)
        v = bad_floats(rng, 6)
        t = m.twist
        t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z = v
        return m
    if topic in ("ft_wrench", "wrench_command", "teacher_wrench"):
        m = WrenchStamped()
        _header(m, rng, i)
        v = bad_floats(rng, 6)
        w = m.wrench
        w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z = v
        return m
    if topic == "joint_states":
        m = JointState()
        _header(m, rng, i)
        n = int(rng.integers(0, 12))
        m.name = [FRAMES[int(rng.integers(0, len(FRAMES)))][:50] for _ in range(n)]
        m.position = bad_floats(rng, int(rng.integers(0, 12)))
        m.velocity = bad_floats(rng, int(rng.integers(0, 3)))
        m.effort = bad_floats(rng, int(rng.integers(0, 3)))
        return m
    if topic == "teacher/intent":
        m = Vector3Stamped()
        _header(m, rng, i)
        m.vector.x, m.vector.y, m.vector.z = bad_floats(rng, 3)
        return m
    if topic == "teacher/phase":
        return Int32(data=int(rng.choice([0, -1, 2 ** 31 - 1, -2 ** 31,
                                          int(rng.integers(-2 ** 31, 2 ** 31))])))
    raise KeyError(topic)


MSG_TYPES = {}


def msg_type(topic):
    from geometry_msgs.msg import PoseStamped, TwistStamped, Vector3Stamped, WrenchStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Int32

    return {"tcp_pose": PoseStamped, "tcp_twist": TwistStamped, "ft_wrench": WrenchStamped,
            "wrench_command": WrenchStamped, "teacher_wrench": WrenchStamped, "joint_states": JointState,
            "teacher/intent": Vector3Stamped, "teacher/phase": Int32}[topic]


def raw_garbage(topic, rng, i):
    """Bytes that are not (or not quite) the topic's CDR: random, cut, lengths that lie, the wrong type."""
    from rclpy.serialization import serialize_message

    valid = serialize_message(make_message(topic, rng, i))
    choice = int(rng.integers(0, 6))
    if choice == 0:
        return bytes(rng.integers(0, 256, int(rng.integers(0, 300)), dtype=np.uint8))
    if choice == 1:
        return valid[:int(rng.integers(0, len(valid)))]  # cut short
    if choice == 2 and len(valid) > 12:  # the frame_id length field says 2**31
        return valid[:8] + b"\xff\xff\xff\x7f" + valid[12:]
    if choice == 3:
        return b"\x00\x01\x00\x00" + bytes(rng.integers(0, 256, 8, dtype=np.uint8))
    if choice == 4:
        return b""
    buf = bytearray(valid)
    for b in rng.integers(0, 8 * len(buf), 4):
        buf[b // 8] ^= 1 << (b % 8)
    return bytes(buf)


ROUND_DEFECTS = ("zero_quat", "huge_quat", "tiny_quat", "unnormalized_quat", "nan_quat", "huge_values",
                 "inf_values", "wrong_frame", "empty_frame", "long_frame", "stamp_zero", "stamp_negative",
                 "stamp_future", "stamp_backwards", "random")
"""One defect per round of feedback sets, on an otherwise valid, still TCP (so the executor and the teacher,
started again before each round, get past the NaN check to their controllers); ``random``: all garbage."""


def feedback_set(defect, rng, k):
    """{topic: message} of one feedback set (tcp_pose, tcp_twist, ft_wrench) with ``defect``; sim time
    1000 s + 2 ms per k."""
    if defect == "random":
        return {t: make_message(t, rng, k) for t in ("tcp_pose", "tcp_twist", "ft_wrench")}
    from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped

    pose, twist, wrench = PoseStamped(), TwistStamped(), WrenchStamped()
    stamp_ns = 1000 * 10 ** 9 + 2_000_000 * k
    msgs = {"tcp_pose": pose, "tcp_twist": twist, "ft_wrench": wrench}
    for m in msgs.values():
        m.header.frame_id = "world"
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns, 10 ** 9)
    pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = 0.6, 0.0, 0.2
    pose.pose.orientation.x, pose.pose.orientation.w = 1.0, 0.0  # tool pointing down
    wrench.wrench.force.z = float(rng.normal(0.0, 1.0))
    target = msgs[("tcp_pose", "tcp_twist", "ft_wrench")[int(rng.integers(0, 3))]]
    q = pose.pose.orientation
    if defect.endswith("_quat"):
        q.x, q.y, q.z, q.w = {"zero_quat": [0.0] * 4, "huge_quat": [1e308, 1e308, -1e308, 1e308],
                              "tiny_quat": [1e-300, 0.0, 0.0, 1e-300],
                              "unnormalized_quat": [3.0, 0.0, 0.0, 4.0],
                              "nan_quat": [math.nan, 0.0, 0.0, 1.0]}[defect]
    elif defect in ("huge_values", "inf_values"):
        big = float(rng.choice([1e308, -1e308, 1.7976931348623157e308])) if defect == "huge_values" else \
            float(rng.choice([math.inf, -math.inf]))
        if target is pose:
            pose.pose.position.z = big
        elif target is twist:
            twist.twist.linear.x = big
        else:
            wrench.wrench.torque.y = big
    elif defect.endswith("_frame"):
        target.header.frame_id = {"wrong_frame": "tool0", "empty_frame": "", "long_frame": "w" * 1000}[defect]
    else:
        st = target.header.stamp
        if defect == "stamp_zero":
            st.sec, st.nanosec = 0, 0
        elif defect == "stamp_negative":
            st.sec = -int(rng.integers(1, 2 ** 31))
        elif defect == "stamp_future":
            st.sec, st.nanosec = 2 ** 31 - 1, 999_999_999
        else:  # backwards: every set earlier than the last
            for m in msgs.values():
                m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns - 4_000_000 * k, 10 ** 9)
    return msgs


def _valid_wrench(m):
    w = m.wrench
    vals = (w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z)
    return all(math.isfinite(v) for v in vals) and m.header.frame_id.lstrip("/") == "world"


class Publisher:
    """The test's node: reliable publishers on the fuzzed topics, counts of what was published."""

    def __init__(self, client, topics, burst=BURST, pause=BURST_PAUSE):
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

        self.burst, self.pause = burst, pause
        self.invalid = 0  # wrench messages published that a node must drop (non-finite or not in 'world')
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=200, reliability=ReliabilityPolicy.RELIABLE)
        self.pubs = {t: client.node.create_publisher(msg_type(t), "/" + t, qos) for t in topics}
        self.sent = {t: 0 for t in topics}
        self.raw = {t: 0 for t in topics}
        self.raw_refused = {}  # topic -> byte strings rmw would not send (not the node's fault)

    def wait_matched(self, counts, timeout=30.0, check=None):
        """Until topic t has >= counts[t] subscribers."""
        deadline = time.monotonic() + timeout
        while True:
            missing = {t: (self.pubs[t].get_subscription_count(), n) for t, n in counts.items()
                       if self.pubs[t].get_subscription_count() < n}
            if not missing:
                return
            if check:
                check()
            if time.monotonic() > deadline:
                raise AssertionError(f"subscribers (have, want) still missing after {timeout} s: {missing}")
            time.sleep(0.05)

    def send(self, items):
        """Publish (topic, message) pairs in bursts with a short pause between."""
        for k in range(0, len(items), self.burst):
            for t, m in items[k:k + self.burst]:
                self.pubs[t].publish(m)
                self.sent[t] += 1
                if t in ("wrench_command", "teacher_wrench") and not _valid_wrench(m):
                    self.invalid += 1
            time.sleep(self.pause)

    def fuzz(self, plan, seed, raw=True):
        """``plan``: {topic: n messages}; published interleaved in bursts. Then raw bytes on every topic."""
        rng = np.random.default_rng(seed)
        queue = [t for t, n in plan.items() for _ in range(n)]
        order = rng.permutation(len(queue))
        self.send([(queue[j], make_message(queue[j], rng, k)) for k, j in enumerate(order)])
        if raw:
            self.send_raw(plan, rng)

    def send_raw(self, topics, rng, after_topic=None):
        """N_RAW_PER_TOPIC garbage byte strings per topic; ``after_topic(topic)`` is called after each."""
        for t in topics:
            for k in range(N_RAW_PER_TOPIC):
                data = raw_garbage(t, rng, k)
                try:
                    self.pubs[t].publish(data)
                    self.raw[t] += 1
                except Exception as exc:  # noqa: BLE001 -- rmw refused these bytes: count, go on
                    key = f"{t}: {type(exc).__name__}: {last_line(exc, 80)}"
                    self.raw_refused[key] = self.raw_refused.get(key, 0) + 1
                if k % self.burst == 0:
                    time.sleep(self.pause)
            if after_topic is not None:
                after_topic(t)


# ================================================================================================ helpers

@pytest.fixture
def client():
    from lmc.ros_client import RosClient

    c = RosClient("fuzz_probe")
    yield c
    c.close()


def _log_tracebacks(log_dir):
    out = []
    for log in sorted(log_dir.glob("*.log")):
        text = log.read_text(errors="replace")
        if "Traceback" in text:
            at = text.index("Traceback")
            out.append(f"'Traceback' in the log of {log.stem}: {text[at:at + 2000]}")
    return out


def _alive(group, log_dir, when, skip=()):
    """Problems for the node processes that died (those in ``skip`` were reported already)."""
    out = []
    for key, p in group.procs.items():
        if p.poll() is not None and key not in skip:
            log = log_dir / f"{key}.log"
            tail = log.read_text(errors="replace")[-2000:] if log.exists() else ""
            out.append(f"node {key!r} died {when} (exit code {p.returncode}); log tail:\n{tail}")
    return out


def _policy_file(tmp_path):
    from _lmc_pointmass import valley_policy
    from lmc_msgs_py.policy import dump_policy

    path = tmp_path / "valley_policy.yaml"
    path.write_text(dump_policy(valley_policy()))
    return path


def _trigger(client, name, timeout=ANSWER_TIMEOUT):
    from std_srvs.srv import Trigger

    res = ros_call(client, Trigger, name, Trigger.Request(), timeout)
    return res.success, res.message


def _transition(client, tid, node="/executor", timeout=ANSWER_TIMEOUT):
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState

    return ros_call(client, ChangeState, f"{node}/change_state",
                    ChangeState.Request(transition=Transition(id=tid)), timeout).success


def _state(client, node="/executor", timeout=ANSWER_TIMEOUT):
    from lifecycle_msgs.srv import GetState

    return ros_call(client, GetState, f"{node}/get_state", GetState.Request(), timeout).current_state.label


# ============================================================================================= messages: sim

def test_sim_survives_malformed_wrench_messages(client, tmp_path):
    from geometry_msgs.msg import PoseStamped
    from std_msgs.msg import String

    from lmc.procs import NodeGroup

    logs = tmp_path / "logs"
    poses = []
    client.node.create_subscription(PoseStamped, "/tcp_pose", lambda m: poses.append(m), 10)
    client.subscribe_latest(String, "/sim_status")
    topics = ("wrench_command", "teacher_wrench")
    pub = Publisher(client, topics, burst=SIM_BURST, pause=BURST_PAUSE)
    problems = []
    with NodeGroup(log_dir=logs) as group:
        group.start("sim", "sim", {"world": "valley", "command_timeout": 0.1})
        client.wait_for(lambda: client.latest("/sim_status") is not None, 60, "sim_status",
                        check=group.check_alive)
        pub.wait_matched({t: 1 for t in topics}, check=group.check_alive)
        # in chunks until the sim itself has counted N_MESSAGES_PER_NODE dropped (invalid) messages: what the
        # queues lose under load does not count
        t0 = time.monotonic()

        def counted():
            st = client.latest("/sim_status")
            return json.loads(st.data)["robots"]["/"].get("dropped_messages") or 0 if st is not None else 0
        chunk = 0
        while counted() < N_MESSAGES_PER_NODE and sum(pub.sent.values()) < 4 * N_MESSAGES_PER_NODE:
            pub.fuzz({t: 1000 for t in topics}, [SEED, 1, chunk], raw=False)
            chunk += 1
            time.sleep(0.3)
            if group.procs["sim"].poll() is not None:
                break
        pub.send_raw(topics, np.random.default_rng([SEED, 1]))
        seconds = time.monotonic() - t0
        time.sleep(1.0)
        problems += _alive(group, logs, f"after {sum(pub.sent.values())} malformed messages and "
                                        f"{sum(pub.raw.values())} raw byte strings on {list(topics)} "
                                        f"(seed {SEED}, 1)")
        if not problems:
            try:
                ok, msg = _trigger(client, "/lmc_sim/reset", 30.0)
                if not ok:
                    problems.append(f"sim: ~/reset after the fuzz refused: {msg}")
            except Exception as exc:  # noqa: BLE001
                problems.append(f"sim: ~/reset after the fuzz not answered: {type(exc).__name__}: {exc}")
            client.clear("/sim_status")
            poses.clear()
            try:
                client.wait_for(lambda: client.latest("/sim_status") is not None and len(poses) > 10, 20,
                                "sim_status and tcp_pose after the fuzz")
                status = json.loads(client.latest("/sim_status").data)
                robot = status["robots"]["/"]
                dropped = robot.get("dropped_messages") or 0
                share = 100 * dropped / max(1, pub.invalid)
                print(f"\nsim fuzz: {pub.sent} messages + {pub.raw} raw in {seconds:.1f} s; the sim dropped "
                      f"{dropped} of the {pub.invalid} invalid ones published ({share:.0f} % reached it; the "
                      f"rest were lost in the queues), clamped {robot.get('clamped_commands')} commands / "
                      f"{robot.get('clamped_teacher_wrenches')} teacher wrenches")
                if dropped < N_MESSAGES_PER_NODE:
                    problems.append(f"sim: counted only {dropped} dropped (invalid) messages of the "
                                    f"{pub.invalid} published, expected >= {N_MESSAGES_PER_NODE}: {robot}")
                last = poses[-1].pose
                vals = [last.position.x, last.position.y, last.position.z, last.orientation.x,
                        last.orientation.y, last.orientation.z, last.orientation.w]
                if not all(math.isfinite(v) for v in vals):
                    problems.append(f"sim: tcp_pose after the fuzz and a reset is not finite: {vals}")
            except Exception as exc:  # noqa: BLE001
                problems.append(f"sim: no sim_status / tcp_pose after the fuzz: {exc}")
        problems += _alive(group, logs, "after the reset")
    problems += _log_tracebacks(logs)
    assert not problems, failure_report(problems, 10)


# ======================================================================================= messages: the rest

def test_executor_recorder_teacher_survive_malformed_feedback(client, tmp_path):
    from geometry_msgs.msg import WrenchStamped
    from lifecycle_msgs.msg import Transition
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    from lmc.procs import NodeGroup
    from lmc_control.execution import DEFAULT_EXECUTION

    logs = tmp_path / "logs"
    commands = []
    client.node.create_subscription(WrenchStamped, "/wrench_command", lambda m: commands.append(m),
                                    QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    client.subscribe_latest(String, "/executor/status")
    feedback = ("tcp_pose", "tcp_twist", "ft_wrench")
    recorder_only = ("joint_states", "teacher/intent", "teacher/phase", "teacher_wrench")
    pub = Publisher(client, feedback + recorder_only)
    problems = []
    with NodeGroup(log_dir=logs) as group:
        group.start("executor", "executor", {"policy": str(_policy_file(tmp_path)), "startup_timeout": 30.0})
        group.start("recorder", "recorder", {"output_dir": str(tmp_path / "bags"), "bag_name": "fuzz"})
        group.start("teacher", "teacher", {"world": "valley"})
        _fuzz.wait_service(client, _srv("ChangeState"), "/executor/change_state", 60, check=group.check_alive)
        assert _transition(client, Transition.TRANSITION_CONFIGURE), "executor: configure with a valid policy"
        assert _transition(client, Transition.TRANSITION_ACTIVATE), "executor: activate"
        for name in ("/recorder/start", "/lmc_teacher/start", "/executor/start"):
            _fuzz.wait_service(client, _srv("Trigger"), name, 60, check=group.check_alive)
            ok, msg = _trigger(client, name, 30.0)
            assert ok, f"{name}: {msg}"
        # executor, teacher and recorder on the feedback topics; the recorder alone on the others
        pub.wait_matched({**{t: 3 for t in feedback}, **{t: 1 for t in recorder_only}}, 60,
                         check=group.check_alive)
        # rounds: ~/start the executor and the teacher again, then feedback sets with one defect each
        sets_per_round = N_MESSAGES_PER_NODE // (len(feedback) * len(ROUND_DEFECTS)) + 1
        rng = np.random.default_rng([SEED, 2])
        deaths = {}
        t0 = time.monotonic()
        rounds = []
        for r, defect in enumerate(ROUND_DEFECTS):
            for name in ("/executor/stop", "/executor/start", "/lmc_teacher/start"):
                key = "executor" if "executor" in name else "teacher"
                if group.procs[key].poll() is None:
                    try:
                        _trigger(client, name)
                    except Exception as exc:  # noqa: BLE001
                        problems.append(f"{key}: {name} unanswered before round {r} ({defect}): {exc}")
            items = [(t, m) for k in range(sets_per_round) for t, m in feedback_set(defect, rng, k).items()]
            pub.send(items)
            time.sleep(0.1)
            st = client.latest("/executor/status")
            st = json.loads(st.data) if st is not None else {}
            rounds.append(f"{defect}: {st.get('state')} ({st.get('last_fault')})")
            for key, p in group.procs.items():
                if p.poll() is not None and key not in deaths:
                    deaths[key] = f"round {r} ({defect}: {sets_per_round} feedback sets, seed {SEED}, 2)"
        plan = {t: 300 for t in recorder_only}
        pub.fuzz(plan, [SEED, 5], raw=False)
        time.sleep(0.2)
        for key, p in group.procs.items():
            if p.poll() is not None and key not in deaths:
                deaths[key] = f"the malformed messages on {list(recorder_only)} (seed {SEED}, 5)"

        def after_raw(topic):
            time.sleep(0.2)
            for key, p in group.procs.items():
                if p.poll() is not None and key not in deaths:
                    deaths[key] = (f"the {N_RAW_PER_TOPIC} raw byte strings on {topic} (seed {SEED}, 2: "
                                   f"random bytes, CDR cut short, a string length of 2**31, 8-byte headers, "
                                   f"empty, bit flips)")
        pub.send_raw(feedback + recorder_only, rng, after_raw)
        seconds = time.monotonic() - t0
        for key, when in deaths.items():
            problems.append(f"{key}: died (exit code {group.procs[key].returncode}), first seen dead after "
                            f"{when} (its log's traceback: below)")
        time.sleep(1.0)
        what = (f"after {sum(pub.sent.values())} malformed messages and {sum(pub.raw.values())} raw byte "
                f"strings on {list(feedback + recorder_only)} (seed {SEED}, 2)")
        problems += _alive(group, logs, what, skip=deaths)
        dead_before = {k for k, p in group.procs.items() if p.poll() is not None}
        answered = {}
        for key, call in (("executor", lambda: _state(client)),
                          ("recorder", lambda: _trigger(client, "/recorder/stop", 30.0)),
                          ("teacher", lambda: _trigger(client, "/lmc_teacher/stop"))):
            if group.procs[key].poll() is not None:
                continue
            try:
                answered[key] = call()
            except Exception as exc:  # noqa: BLE001
                problems.append(f"{key}: no answer to a service call {what}: {type(exc).__name__}: {exc}")
        status = client.latest("/executor/status")
        status = json.loads(status.data) if status is not None else None
        print(f"\nfeedback fuzz: {pub.sent} messages + {pub.raw} raw (rmw refused {pub.raw_refused}) in "
              f"{seconds:.1f} s; executor status "
              f"{status}; {len(commands)} wrench_commands; answers {answered}\nexecutor after each round: "
              + "; ".join(rounds))
        if "executor" in answered:
            if answered["executor"] != "active":
                problems.append(f"executor: lifecycle state {answered['executor']!r} {what} "
                                f"(expected 'active')")
            if status is None or status.get("state") not in ("fault", "idle", "stopped"):
                problems.append(f"executor: run state {status and status.get('state')!r} {what}, expected "
                                f"fault, idle or stopped (status {status})")
            if not commands:
                problems.append("executor: no wrench_command heard at all")
            else:
                last = commands[-1].wrench
                lw = [last.force.x, last.force.y, last.force.z, last.torque.x, last.torque.y, last.torque.z]
                if any(v != 0.0 for v in lw):
                    problems.append(f"executor: last wrench_command {lw} {what}, expected zero")
                f_lim, t_lim = DEFAULT_EXECUTION["force_limit"], DEFAULT_EXECUTION["torque_limit"]
                for k, m in enumerate(commands):
                    w = m.wrench
                    f = [w.force.x, w.force.y, w.force.z]
                    t = [w.torque.x, w.torque.y, w.torque.z]
                    if not all(math.isfinite(v) for v in f + t) or np.linalg.norm(f) > f_lim * 1.001 or \
                            np.linalg.norm(t) > t_lim * 1.001:
                        problems.append(f"executor: wrench_command {k} of {len(commands)} is {f + t} "
                                        f"(non-finite or beyond the {f_lim} N / {t_lim} N m limits) during "
                                        f"the fuzz")
                        break
        if "recorder" in answered:
            ok, msg = answered["recorder"]
            if not ok:
                problems.append(f"recorder: ~/stop after the fuzz refused: {msg}")
            else:
                res = _fuzz.run_cli(["bag-info", str(tmp_path / "bags" / "fuzz")], 60)
                if res.exc or "Traceback" in res.err or (res.rc != 0 and len(res.err_lines()) != 1):
                    problems.append(f"recorder: `lmc bag-info` of the fuzzed bag: exit {res.rc}, "
                                    f"{res.exc or res.err[-1500:]}")
        problems += _alive(group, logs, "after the service calls", skip=dead_before)
    problems += _log_tracebacks(logs)
    assert sum(pub.sent[t] for t in feedback) >= N_MESSAGES_PER_NODE, pub.sent
    assert not problems, failure_report(problems, 10)


def _srv(name):
    if name == "ChangeState":
        from lifecycle_msgs.srv import ChangeState
        return ChangeState
    from std_srvs.srv import Trigger
    return Trigger


# ================================================================================================ lifecycle

_LIFECYCLE = {  # (state label, transition id) -> next state label, the ROS 2 lifecycle state machine
    ("unconfigured", 1): "inactive", ("unconfigured", 5): "finalized",
    ("inactive", 2): "unconfigured", ("inactive", 3): "active", ("inactive", 6): "finalized",
    ("active", 4): "inactive", ("active", 7): "finalized",
}
_NAMES = {1: "configure", 2: "cleanup", 3: "activate", 4: "deactivate", 5: "unconfigured_shutdown",
          6: "inactive_shutdown", 7: "active_shutdown", 0: "id 0 (create)", 8: "id 8 (destroy)",
          99: "id 99 (unknown)", 255: "id 255"}


def _actions(rng, n):
    """Random actions: transition ids (valid or not, shutdowns rare), ~/start, ~/stop, get_state."""
    pool = [1, 2, 3, 4, 1, 2, 3, 4, 0, 8, 99, 255, "start", "stop", "start", "stop", "get_state"]
    out = []
    for _ in range(n):
        rare = rng.random() < 0.03
        out.append(int(rng.choice([5, 6, 7])) if rare else pool[int(rng.integers(0, len(pool)))])
    return out


def test_executor_random_lifecycle_and_service_calls(client, tmp_path):
    from lmc.procs import NodeGroup

    logs = tmp_path / "logs"
    policy = _policy_file(tmp_path)
    problems, counts = [], {"answered": 0, "refused": 0, "starts": 0, "shutdown: stays finalized": 0,
                            "shutdown: process exits": 0}
    group = NodeGroup(log_dir=logs)
    n_seq = N_LIFECYCLE_STEPS // LIFECYCLE_SEQUENCE

    def start():
        counts["starts"] += 1
        key = f"executor{counts['starts']}"
        group.start(key, "executor", {"policy": str(policy)}, name="executor")
        _fuzz.wait_service(client, _srv("ChangeState"), "/executor/change_state", 60, check=group.check_alive)
        return key

    try:
        key = start()
        for seq in range(n_seq):
            rng = np.random.default_rng([SEED, 3, seq])
            actions = _actions(rng, LIFECYCLE_SEQUENCE)
            try:
                state = _state(client)
            except Exception as exc:  # noqa: BLE001
                problems.append(f"executor: get_state unanswered at the start of sequence {seq}: {exc}")
                break
            done = []
            for step, act in enumerate(actions):
                name = _NAMES.get(act, act)
                where = (f"sequence (seed {SEED}, 3, {seq}) step {step}: {name} in state {state!r} "
                         f"(after {done[-6:]})")
                try:
                    if isinstance(act, int):
                        ok = _transition(client, act)
                        expect = _LIFECYCLE.get((state, act))
                        if ok and expect is None:
                            problems.append(f"executor: {where}: accepted an invalid transition")
                        if not ok and expect is not None:
                            problems.append(f"executor: {where}: refused a valid transition")
                        counts["answered" if ok else "refused"] += 1
                        new = _state(client) if not (ok and expect == "finalized") else None
                        if ok and expect == "finalized":
                            # shutdown: the node may stay in finalized or exit; both are fine
                            time.sleep(0.3)
                            if group.procs[key].poll() is None:
                                new = _state(client)
                                counts["shutdown: stays finalized"] += 1
                                if new != "finalized":
                                    problems.append(f"executor: {where}: state {new!r} after shutdown")
                            else:
                                new = "exited"
                                counts["shutdown: process exits"] += 1
                                if group.procs[key].returncode != 0:
                                    problems.append(f"executor: {where}: exited with code "
                                                    f"{group.procs[key].returncode} after shutdown")
                        elif new != (expect if ok else state):
                            problems.append(f"executor: {where}: state {new!r}, expected "
                                            f"{(expect if ok else state)!r} (answer success={ok})")
                        state = new
                    elif act in ("start", "stop"):
                        ok, msg = _trigger(client, f"/executor/{act}")
                        counts["answered" if ok else "refused"] += 1
                        if act == "start" and ok and state != "active":
                            problems.append(f"executor: {where}: ~/start answered success={ok} ({msg!r})")
                        if not ok and not msg.strip():
                            problems.append(f"executor: {where}: ~/{act} refused without a message")
                    else:
                        got = _state(client)
                        if got != state:
                            problems.append(f"executor: {where}: get_state says {got!r}")
                        state = got
                except Exception as exc:  # noqa: BLE001 -- no answer: dead or mute
                    dead = group.procs[key].poll() is not None
                    if not (dead and state in ("finalized", "exited")):
                        tail = (logs / f"{key}.log").read_text(errors="replace")[-1500:]
                        problems.append(f"executor: {where}: {'process died' if dead else 'no answer'} "
                                        f"({type(exc).__name__}: {last_line(exc)}); log tail:\n{tail}")
                    state = "exited" if dead else state
                    if not dead:
                        break
                done.append(name)
                if state == "exited" or group.procs[key].poll() is not None:
                    if state not in ("finalized", "exited"):
                        tail = (logs / f"{key}.log").read_text(errors="replace")[-1500:]
                        problems.append(f"executor: {where}: the process exited (code "
                                        f"{group.procs[key].returncode}); log tail:\n{tail}")
                    break
            if state in ("finalized", "exited") or group.procs[key].poll() is not None:
                group.stop()
                key = start()
    finally:
        group.stop()
    print(f"\nexecutor lifecycle fuzz: {counts}")
    problems += _log_tracebacks(logs)
    assert counts["answered"] + counts["refused"] >= N_LIFECYCLE_STEPS // 2, counts
    assert not problems, failure_report(problems, 15)


# ================================================================================================ services

def test_random_service_calls_on_sim_recorder_teacher_learner(client, tmp_path):
    from std_srvs.srv import SetBool

    from lmc.procs import NodeGroup

    logs = tmp_path / "logs"
    bad_bag = tmp_path / "not_a_bag"
    bad_bag.mkdir()
    (bad_bag / "metadata.yaml").write_text("rosbag2_bagfile_information: {version: 9}\n")
    params = {  # node -> parameter values to set before a call (bad and good)
        "/lmc_sim": [("start_pose", [0.0] * 7), ("start_pose", [math.nan] * 7),
                     ("start_pose", [0.6, 0.0, 0.2]),
                     ("start_pose", [1e308, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]),
                     ("start_pose", [0.6, 0.0, 0.2, 0.0, 0.0, 0.0, 0.0])],
        "/recorder": [("bag_name", "../escape"), ("bag_name", "x" * 300), ("bag_name", "b"), ("bag_name", ""),
                      ("output_dir", "/proc/no_such_dir"), ("output_dir", str(tmp_path / "rec")),
                      ("max_rate_hz", -1.0), ("max_rate_hz", math.nan), ("max_rate_hz", 0.0)],
        "/lmc_learner": [("bags", [""]), ("bags", ["/no/such/bag"]), ("bags", [str(bad_bag)]),
                         ("phases", "abc"), ("phases", "0"), ("phases", "1"), ("output", "/proc/x/p.yaml"),
                         ("output", str(tmp_path / "p.yaml")),
                         ("bags", [str(_fuzz.BAGS / "peg_hole_search_5")])],
    }
    services = ["/lmc_sim/reset", "/recorder/start", "/recorder/stop", "/recorder/status", "/lmc_teacher/start",
                "/lmc_teacher/stop", "/lmc_learner/learn"]
    problems, answers = [], {}
    rng = np.random.default_rng([SEED, 4])
    from lmc.ros_client import RosClient

    wrong = RosClient("fuzz_wrong_types")
    with NodeGroup(log_dir=logs) as group:
        group.start("sim", "sim", {"world": "valley"})
        group.start("recorder", "recorder", {"output_dir": str(tmp_path / "rec")})
        group.start("teacher", "teacher", {"world": "valley"})
        group.start("learner", "learner", {"bags": [""]})
        for s in services:
            _fuzz.wait_service(client, _srv("Trigger"), s, 60, check=group.check_alive)
        for i in range(N_SERVICE_CALLS):
            node_of = {"/lmc_sim": "sim", "/recorder": "recorder", "/lmc_teacher": "teacher",
                       "/lmc_learner": "learner"}
            svc = services[int(rng.integers(0, len(services)))]
            node = svc.rsplit("/", 1)[0]
            where = f"call {i} (seed {SEED}, 4)"
            try:
                if node in params and rng.random() < 0.5:
                    name, value = params[node][int(rng.integers(0, len(params[node])))]
                    where += f" after {node}.{name} := {value!r}"[:160]
                    try:
                        client.set_params(node, {name: value}, ANSWER_TIMEOUT)
                    except RuntimeError as exc:  # a parameter refused: fine, it must say why
                        if "refused" not in str(exc):
                            raise
                if rng.random() < 0.1:  # the wrong service type on the same name: answered or not, no harm
                    # (from a node of its own: one participant cannot have two types on one topic)
                    cli = wrong.node.create_client(SetBool, svc)
                    fut = cli.call_async(SetBool.Request(data=True))
                    time.sleep(0.3)
                    if not fut.done():
                        cli.remove_pending_request(fut)
                    wrong.node.destroy_client(cli)
                ok, msg = _trigger(client, svc, 120.0 if "learn" in svc else ANSWER_TIMEOUT)
                answers.setdefault(svc, {"ok": 0, "refused": 0})["ok" if ok else "refused"] += 1
                if svc == "/recorder/status" and (not ok or set(json.loads(msg)) != {"recording", "bag",
                                                                                      "newest_ns"}):
                    problems.append(f"recorder: {where}: ~/status answered {ok} {msg!r}")
                if not ok and (not msg.strip() or "Traceback" in msg):
                    problems.append(f"{node_of[node]}: {where}: {svc} refused with {msg!r}")
            except Exception as exc:  # noqa: BLE001
                problems.append(f"{node_of[node]}: {where}: {svc}: {type(exc).__name__}: {last_line(exc)}")
            dead = _alive(group, logs, f"at {where} ({svc})")
            if dead:
                problems += dead
                break
    wrong.close()
    problems += _log_tracebacks(logs)
    print(f"\nservice fuzz: {answers}")
    assert sum(sum(d.values()) for d in answers.values()) >= N_SERVICE_CALLS // 2 or problems, answers
    assert not problems, failure_report(problems, 15)
