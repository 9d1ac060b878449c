"""The Foxglove layout shipped in docs/ against a shipped bag: every panel the layout arranges is
configured, every plotted message path resolves to a number in the bag's messages (read with rosbags and
with the mcap reader, the two readers a Foxglove user's bag meets), and the 3-D panel's topics are poses."""
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYOUT = ROOT / "docs" / "foxglove_layout.json"
BAG = ROOT / "bags" / "valley_slide_0"
OPTIONAL = {"/ft_sensor_pose"}  # only in bags recorded with the wrench in the sensor frame


def _panels(node):
    if isinstance(node, str):
        return [node]
    return _panels(node["first"]) + _panels(node["second"])


def _paths(layout):
    out = []
    for pid, cfg in layout["configById"].items():
        if pid.startswith("Plot!"):
            out += [p["value"] for p in cfg["paths"]]
            if cfg.get("xAxisVal") == "custom":
                out.append(cfg["xAxisPath"]["value"])
    return out


def _split(path):
    """'/teacher/phase.data' -> ('/teacher/phase', ['data'])."""
    head, _, rest = path.partition(".")
    return head, rest.split(".")


def _first_messages_rosbags():
    from rosbags.highlevel import AnyReader

    with AnyReader([BAG]) as reader:
        first, types = {}, {}
        for conn, _, raw in reader.messages():
            if conn.topic not in first:
                first[conn.topic] = reader.deserialize(raw, conn.msgtype)
                types[conn.topic] = conn.msgtype
        return first, types


def test_every_panel_is_configured_and_every_path_resolves():
    layout = json.loads(LAYOUT.read_text())
    panels = _panels(layout["layout"])
    assert sorted(panels) == sorted(layout["configById"]), "layout and configById disagree"
    first, types = _first_messages_rosbags()
    paths = _paths(layout)
    assert len(paths) >= 8
    for path in paths:
        topic, fields = _split(path)
        assert topic in first, f"{path}: topic not in {BAG.name} ({sorted(first)})"
        value = first[topic]
        for f in fields:
            value = getattr(value, f)
        assert isinstance(value, (int, float)), f"{path}: {type(value).__name__}, expected a number"
    three_d = next(cfg for pid, cfg in layout["configById"].items() if pid.startswith("3D!"))
    for topic in three_d["topics"]:
        if topic in OPTIONAL and topic not in types:
            continue
        assert types[topic] == "geometry_msgs/msg/PoseStamped", topic


def test_the_mcap_reader_sees_the_same_topics():
    mcap = pytest.importorskip("mcap.reader")
    layout = json.loads(LAYOUT.read_text())
    with open(next(BAG.glob("*.mcap")), "rb") as f:
        summary = mcap.make_reader(f).get_summary()
    topics = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    for path in _paths(layout):
        assert _split(path)[0] in topics, path
    assert topics["/ft_wrench"] == "geometry_msgs/msg/WrenchStamped"
