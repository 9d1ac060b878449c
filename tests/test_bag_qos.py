"""Offered QoS profiles in the bags, as rosbag2 v9 writes them: in metadata.yaml and in the MCAP channel's
metadata, read back by rosbags and mcap, CRCs intact; bags without them (the shipped ones) still read."""
from pathlib import Path

import yaml

from lmc_msgs_py.bag_writer import ThreadedBagWriter, qos_fields, rosbags_qos

ROOT = Path(__file__).resolve().parents[1]
INF = 2**63 - 1  # rmw's infinite duration, ns


class _D:
    def __init__(self, ns):
        self.nanoseconds = ns


class _Profile:  # what rclpy's TopicEndpointInfo.qos_profile holds (attribute names and int enums)
    def __init__(self, reliability, durability):
        self.history, self.depth, self.reliability, self.durability = 3, 0, reliability, durability
        self.deadline = self.lifespan = self.liveliness_lease_duration = _D(INF)
        self.liveliness, self.avoid_ros_namespace_conventions = 1, False


def _write(bag, qos):
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Bool

    w = ThreadedBagWriter(bag, offered_qos=qos)
    m = PoseStamped()
    m.header.frame_id = "world"
    m.pose.orientation.w = 1.0
    for i in range(3):
        m.header.stamp.sec = i + 1
        w.put("/tcp_pose", "geometry_msgs/msg/PoseStamped", serialize_message(m), (i + 1) * 10**9)
    w.put("/teacher/done", "std_msgs/msg/Bool", serialize_message(Bool(data=True)), 4 * 10**9)
    return w.close()


def test_profiles_in_metadata_and_channels(tmp_path):
    from mcap.reader import make_reader
    from rosbags.interfaces import QosDurability, QosReliability
    from rosbags.rosbag2 import Reader

    latched = qos_fields(_Profile(reliability=1, durability=1))  # reliable, transient local
    stream = qos_fields(_Profile(reliability=2, durability=2))  # best effort, volatile
    bag = tmp_path / "b"
    _write(bag, {"/teacher/done": [latched], "/tcp_pose": [stream, latched]})
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9
    by_topic = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
                for t in meta["topics_with_message_count"]}
    done, = by_topic["/teacher/done"]
    assert (done["reliability"], done["durability"], done["history"], done["depth"]) == \
        ("reliable", "transient_local", "unknown", 0)
    assert done["deadline"] == {"sec": 9223372036, "nsec": 854775807}  # rosbag2's form of "infinite"
    assert [p["reliability"] for p in by_topic["/tcp_pose"]] == ["best_effort", "reliable"]
    with Reader(bag) as r:  # from metadata.yaml
        q = {c.topic: c.ext.offered_qos_profiles for c in r.connections}
    assert q["/teacher/done"][0].durability == QosDurability.TRANSIENT_LOCAL
    assert q["/tcp_pose"][0].reliability == QosReliability.BEST_EFFORT
    with open(bag / "b.mcap", "rb") as f:  # the channel metadata too, CRCs checked
        reader = make_reader(f, validate_crcs=True)
        channels = {c.topic: c.metadata for c in reader.get_summary().channels.values()}
        assert sum(1 for _ in reader.iter_messages()) == 4
    assert "transient_local" in channels["/teacher/done"]["offered_qos_profiles"]


def test_repair_keeps_the_profiles(tmp_path):
    from lmc_msgs_py.bag_repair import repair_bag

    bag = tmp_path / "r"
    _write(bag, {"/teacher/done": [qos_fields(_Profile(1, 1))]})
    mcap = bag / "r.mcap"
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) - 200])  # the summary cut off, as by a kill
    (bag / "metadata.yaml").unlink()
    repair_bag(bag)
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    done = next(t for t in meta["topics_with_message_count"] if t["topic_metadata"]["name"] == "/teacher/done")
    assert done["topic_metadata"]["offered_qos_profiles"][0]["durability"] == "transient_local"


def test_enum_values_outside_rosbags_become_unknown():
    q = rosbags_qos(dict(qos_fields(_Profile(1, 1)), reliability=99))
    assert q.reliability.name == "UNKNOWN" and q.durability.name == "TRANSIENT_LOCAL"
    assert q.deadline == (9223372036, 854775807)


def test_bags_without_profiles_still_read():
    from rosbags.rosbag2 import Reader

    from lmc_msgs_py.bags import read_demo

    bag = ROOT / "bags" / "valley_0"
    with Reader(bag) as r:
        assert all(c.ext.offered_qos_profiles == [] for c in r.connections)
    assert len(read_demo(bag)) > 100
