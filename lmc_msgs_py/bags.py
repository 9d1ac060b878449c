"""Demonstration bags: read them into :class:`~lmc_msgs_py.demo.Demo`, write synthetic ones, describe and
repair them.

Bags are standard rosbag2 directories (``metadata.yaml`` + one MCAP file, metadata version 9, ros2msg
schemas, CDR messages), readable by Jazzy's ``ros2 bag``, ``rosbags``, the ``mcap`` tools and Foxglove.
Time stamps come from the message headers; the bag's log time equals the header stamp (messages without a
header, such as ``teacher/phase``, carry their receive time).

The messages we read most (PoseStamped, WrenchStamped, TwistStamped, Vector3Stamped, Int32) are decoded by a
small CDR reader of our own (~1 µs a message; ``rosbags``' generic deserializer is the fallback), and
written the same way. Nothing here imports rclpy.

``python -m lmc_msgs_py.bags BAG [--repair]`` prints what a bag holds (``lmc bag-info`` does the same).
"""
from __future__ import annotations

import math
import os
import shutil
import struct
from pathlib import Path

import numpy as np

from . import names
from .demo import Demo

NS = 1_000_000_000
CONTACT_FORCE_N = 1.0
"""|F| above which a wrench sample counts as contact, N."""

T_POSE = "geometry_msgs/msg/PoseStamped"
T_TWIST = "geometry_msgs/msg/TwistStamped"
T_WRENCH = "geometry_msgs/msg/WrenchStamped"
T_VECTOR3 = "geometry_msgs/msg/Vector3Stamped"
T_INT32 = "std_msgs/msg/Int32"

N_DOUBLES = {T_POSE: 7, T_TWIST: 6, T_WRENCH: 6, T_VECTOR3: 3}
"""Message types laid out as a std_msgs/Header followed by only float64 fields."""

MCAP_MAGIC = b"\x89MCAP0\r\n"


class BagError(ValueError):
    """A path is not a readable bag, or the bag does not hold what is asked of it."""


# ============================================================================================ CDR fast path

_CDR_LE = b"\x00\x01\x00\x00"
_HDR = struct.Struct("<iII")  # sec, nanosec, frame_id length (incl. NUL)
_DOUBLES = {n: struct.Struct(f"<{n}d") for n in (3, 6, 7)}
_I32 = struct.Struct("<i")


def decode_stamped(data, n_doubles: int):
    """Decode a little-endian CDR message laid out as std_msgs/Header + ``n_doubles`` float64.

    Returns
    -------
    stamp_ns : int
    frame_id : str
    values : tuple of float, length n_doubles
    """
    if data[1] != 1:
        raise ValueError("not little-endian CDR")
    sec, nsec, slen = _HDR.unpack_from(data, 4)
    end = 16 + slen  # 4 (encapsulation) + 12 + string bytes
    frame = bytes(data[16:end - 1]).decode()
    off = 4 + ((end - 4 + 7) & ~7)  # doubles aligned to 8 relative to the payload start
    return sec * NS + nsec, frame, _DOUBLES[n_doubles].unpack_from(data, off)


def encode_stamped(stamp_ns: int, frame_id: str, values) -> bytes:
    """Inverse of :func:`decode_stamped`: little-endian CDR for a Header + float64 fields message."""
    sec, nsec = divmod(int(stamp_ns), NS)
    fb = frame_id.encode() + b"\x00"
    head = _CDR_LE + _HDR.pack(sec, nsec, len(fb)) + fb
    pad = (-(len(head) - 4)) % 8
    return head + b"\x00" * pad + struct.pack(f"<{len(values)}d", *values)


def encode_int32(value: int) -> bytes:
    """Little-endian CDR for std_msgs/Int32."""
    return _CDR_LE + _I32.pack(int(value))


def decode_int32(data) -> int:
    """std_msgs/Int32 from CDR."""
    if data[1] != 1:
        raise ValueError("not little-endian CDR")
    return _I32.unpack_from(data, 4)[0]


def _typestore():
    from .bag_writer import typestore
    return typestore()


def _decode_generic_stamped(data, msgtype):
    from .convert import pose_to_array, stamp_to_ns, twist_to_numpy, vector3_to_numpy, wrench_to_numpy
    msg = _typestore().deserialize_cdr(bytes(data), msgtype)
    vals = {T_POSE: pose_to_array, T_TWIST: twist_to_numpy, T_WRENCH: wrench_to_numpy,
            T_VECTOR3: vector3_to_numpy}[msgtype](msg)
    return stamp_to_ns(msg.header.stamp), msg.header.frame_id, tuple(float(v) for v in vals)


def _decode(data, msgtype):
    try:
        return decode_stamped(data, N_DOUBLES[msgtype])
    except ValueError:
        return _decode_generic_stamped(data, msgtype)


# ============================================================================================ opening

def _open_reader(bag_path):
    """Open ``bag_path`` (a rosbag2 directory or an .mcap file) with rosbags, or raise BagError."""
    from rosbags.rosbag2 import Reader
    path = Path(bag_path)
    if not path.exists():
        raise BagError(f"{path}: no such bag (neither a directory nor a file)")
    if path.is_dir() and not (path / "metadata.yaml").exists():
        mcaps = sorted(path.glob("*.mcap"))
        if mcaps:
            raise BagError(f"{path}: metadata.yaml is missing (was the recorder killed?); "
                           f"rebuild it with `lmc bag-info --repair {path}`")
        raise BagError(f"{path}: not a rosbag2 bag (no metadata.yaml, no .mcap file)")
    if path.is_file():
        if path.suffix != ".mcap":
            raise BagError(f"{path}: not a bag (expected a rosbag2 directory or an .mcap file)")
        with path.open("rb") as f:
            if f.read(8) != MCAP_MAGIC:
                raise BagError(f"{path}: not an MCAP file (bad magic)")
    try:
        reader = Reader(path)
        reader.open()
    except Exception as exc:
        hint = f"; try `lmc bag-info --repair {path}`" if path.is_dir() else ""
        raise BagError(f"{path}: cannot read bag: {exc}{hint}") from exc
    return reader


def _topic_list(reader) -> str:
    conns = sorted({(c.topic, c.msgtype) for c in reader.connections})
    return ", ".join(f"{t} ({m})" for t, m in conns) or "none"


def _matches(topic: str, suffix: str) -> bool:
    suffix = suffix.strip("/")
    return topic.strip("/") == suffix or topic.endswith("/" + suffix)


def _find_topic(reader, given, suffix, required, what, path):
    conns = reader.connections
    if given is not None:
        want = "/" + given.strip("/")
        found = [c for c in conns if c.topic == want or c.topic == given]
        if not found:
            raise BagError(f"{path}: no {what} topic {given!r}; topics present: {_topic_list(reader)}")
    else:
        topics = sorted({c.topic for c in conns if _matches(c.topic, suffix)})
        if not topics:
            if not required:
                return None
            raise BagError(f"{path}: no {what} topic (a name ending in {suffix!r}); "
                           f"topics present: {_topic_list(reader)}")
        if len(topics) > 1:
            raise BagError(f"{path}: several {what} topics {topics}; say which one to use")
        found = [c for c in conns if c.topic == topics[0]]
    return found


def _read_raw(reader, conn_lists):
    """One pass over the bag: {topic: [(log_time, data), ...]} for the connections in ``conn_lists``."""
    wanted = [c for conns in conn_lists if conns for c in conns]
    raw = {c.topic: [] for c in wanted}
    for conn, ts, data in reader.messages(wanted):
        raw[conn.topic].append((ts, data))
    return raw


def _read_stamped(raw, conns, path, frame=names.WORLD_FRAME):
    """Stamps (ns, int64, sorted, unique) and values (m, k) of a Header+float64 topic; NaN rows dropped."""
    msgtype = conns[0].msgtype
    if msgtype not in N_DOUBLES:
        raise BagError(f"{path}: topic {conns[0].topic} has type {msgtype}, expected one of "
                       f"{sorted(N_DOUBLES)}")
    stamps, rows, frames = [], [], set()
    for _, data in raw[conns[0].topic]:
        st, fr, vals = _decode(data, msgtype)
        stamps.append(st)
        rows.append(vals)
        frames.add(fr)
    topic = conns[0].topic
    bad = {f for f in frames if f.lstrip("/") != frame}
    if bad:
        raise BagError(f"{path}: topic {topic} is in frame(s) {sorted(bad)}, expected {frame!r}")
    n_doubles = N_DOUBLES[msgtype]
    st = np.asarray(stamps, dtype=np.int64)
    vals = np.asarray(rows, dtype=float).reshape(-1, n_doubles)
    ok = np.isfinite(vals).all(axis=1)
    dropped = int((~ok).sum())
    st, vals = st[ok], vals[ok]
    order = np.argsort(st, kind="stable")
    st, vals = st[order], vals[order]
    if len(st):
        keep = np.concatenate([[True], np.diff(st) > 0])
        st, vals = st[keep], vals[keep]
    return st, vals, dropped


def _hold(t_src_ns, values, t_ns):
    """Zero-order hold of ``values`` (stamped ``t_src_ns``, sorted) at ``t_ns``; the first value before it."""
    idx = np.searchsorted(t_src_ns, t_ns, side="right") - 1
    return values[np.clip(idx, 0, len(t_src_ns) - 1)]


# ============================================================================================ reading

def read_demo(bag_path, pose_topic=None, wrench_topic=None, intent_topic=None, phase_topic=None) -> Demo:
    """Read one demonstration bag into a Demo resampled on the pose stamps.

    Parameters
    ----------
    bag_path : str or Path
        A rosbag2 directory (or a bare .mcap file).
    pose_topic, wrench_topic, intent_topic, phase_topic : str, optional
        Topic names; by default the one topic whose name ends in ``tcp_pose``, ``ft_wrench``,
        ``teacher/intent``, ``teacher/phase`` (the last two optional).

    Returns
    -------
    Demo
        ``t`` in s from the first (finite) pose message; the wrench linearly interpolated to the pose stamps
        (held constant outside its range); intent and phase held from their last message (zero-order hold).
        All stamps are header stamps, except the phase's (Int32 has no header: bag log time). ``meta`` holds
        ``bag``, ``topics``, ``stamp0_ns`` (absolute stamp of t = 0), ``dropped_nan`` (samples dropped for
        NaN/inf, all topics), ``dropped_nan_by_topic``, ``n_wrench``, ``rate_hz`` (pose rate).

    Raises
    ------
    BagError
        Not a bag; no pose or wrench topic (the message names the topics present); a frame other than
        ``world``; no finite pose or wrench sample.
    """
    path = Path(bag_path)
    reader = _open_reader(path)
    try:
        pconns = _find_topic(reader, pose_topic, names.TCP_POSE, True, "pose", path)
        wconns = _find_topic(reader, wrench_topic, names.FT_WRENCH, True, "wrench", path)
        iconns = _find_topic(reader, intent_topic, names.TEACHER_INTENT, False, "intent", path)
        phconns = _find_topic(reader, phase_topic, names.TEACHER_PHASE, False, "phase", path)
        raw = _read_raw(reader, [pconns, wconns, iconns, phconns])
        dropped = {}
        tp, pose, dropped[pconns[0].topic] = _read_stamped(raw, pconns, path)
        tw, wrench, dropped[wconns[0].topic] = _read_stamped(raw, wconns, path)
        if len(tp) == 0:
            raise BagError(f"{path}: pose topic {pconns[0].topic} has no finite message")
        if len(tw) == 0:
            raise BagError(f"{path}: wrench topic {wconns[0].topic} has no finite message")
        t0 = int(tp[0])
        t = (tp - t0) / NS
        tw_s = (tw - t0) / NS
        wrench_on_pose = np.column_stack([np.interp(t, tw_s, wrench[:, k]) for k in range(6)])

        intent = None
        if iconns:
            ti, iv, dropped[iconns[0].topic] = _read_stamped(raw, iconns, path)
            if len(ti):
                intent = _hold(ti, iv, tp)
        phase = None
        if phconns:
            stamps, vals = [], []
            for ts, data in raw[phconns[0].topic]:
                stamps.append(ts)
                vals.append(decode_int32(data) if data[1] == 1
                            else int(_typestore().deserialize_cdr(bytes(data), T_INT32).data))
            if stamps:
                st = np.asarray(stamps, dtype=np.int64)
                order = np.argsort(st, kind="stable")
                phase = _hold(st[order], np.asarray(vals, dtype=int)[order], tp)
        topics = {"pose": pconns[0].topic, "wrench": wconns[0].topic,
                  "intent": iconns[0].topic if iconns else None,
                  "phase": phconns[0].topic if phconns else None}
    finally:
        reader.close()
    rate = (len(tp) - 1) / t[-1] if len(tp) > 1 and t[-1] > 0 else float("nan")
    meta = {"bag": str(path), "topics": topics, "stamp0_ns": t0, "dropped_nan": sum(dropped.values()),
            "dropped_nan_by_topic": dropped, "n_wrench": int(len(tw)), "rate_hz": float(rate)}
    return Demo(t=t, position_world=pose[:, :3], quat_xyzw=pose[:, 3:7], force_world=wrench_on_pose[:, :3],
                torque_world=wrench_on_pose[:, 3:], intent_world=intent, phase=phase, name=str(path),
                meta=meta)


def expand_bag_paths(paths) -> list[Path]:
    """Paths as given, except that a directory which is not itself a bag but holds bags becomes those bags
    (sorted by name)."""
    out = []
    for p in ([paths] if isinstance(paths, (str, os.PathLike)) else paths):
        p = Path(p)
        if p.is_dir() and not (p / "metadata.yaml").exists() and not any(p.glob("*.mcap")):
            subs = sorted(d for d in p.iterdir() if d.is_dir() and (d / "metadata.yaml").exists())
            if subs:
                out.extend(subs)
                continue
        out.append(p)
    return out


def read_demos(paths, **topics) -> list[Demo]:
    """:func:`read_demo` on each path (a directory of bags counts as its bags); ``topics`` as read_demo's."""
    return [read_demo(p, **topics) for p in expand_bag_paths(paths)]


# ============================================================================================ writing

def _resample(demo: Demo, rate_hz: float):
    from scipy.spatial.transform import Rotation, Slerp
    t = np.arange(0.0, demo.t[-1] - demo.t[0] + 0.5 / rate_hz, 1.0 / rate_hz) + demo.t[0]
    t = t[t <= demo.t[-1] + 1e-12]
    lin = lambda a: np.column_stack([np.interp(t, demo.t, a[:, k]) for k in range(a.shape[1])])  # noqa: E731
    quat = Slerp(demo.t, Rotation.from_quat(demo.quat_xyzw))(np.clip(t, demo.t[0], demo.t[-1])).as_quat()
    intent = None if demo.intent_world is None else _hold(demo.t, np.asarray(demo.intent_world), t)
    phase = None if demo.phase is None else _hold(demo.t, np.asarray(demo.phase), t)
    return Demo(t=t, position_world=lin(demo.position_world), quat_xyzw=quat,
                force_world=lin(demo.force_world),
                torque_world=lin(demo.torque_world), intent_world=intent, phase=phase, name=demo.name,
                meta=dict(demo.meta))


def _ns_topic(namespace: str, name: str) -> str:
    ns = namespace.strip("/")
    return f"/{ns}/{name}" if ns else f"/{name}"


def write_demo_bag(demo: Demo, bag_dir, rate_hz: float | None = None, namespace: str = "", *,
                   stamp0_ns: int | None = None) -> Path:
    """Write a Demo as a rosbag2 v9 MCAP bag, as the recorder would have recorded it.

    Parameters
    ----------
    demo : Demo
        Written sample by sample: ``tcp_pose`` (PoseStamped), ``ft_wrench`` (WrenchStamped), and
        ``teacher/intent`` (Vector3Stamped) / ``teacher/phase`` (Int32) when the demo has them; all in frame
        ``world``, log time = header stamp.
    bag_dir : str or Path
        The bag directory to create; must not exist.
    rate_hz : float, optional
        Resample the demo onto a uniform grid at this rate first (linear; slerp for the orientation;
        zero-order hold for intent and phase). None: write the demo's own samples.
    namespace : str
        Robot namespace prefixed to the topic names ("" gives ``/tcp_pose`` ...).
    stamp0_ns : int, optional
        Header stamp of t = 0 in ns; default ``demo.meta['stamp0_ns']`` or 1 000 s.

    Returns
    -------
    Path
        ``bag_dir``.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer
    bag_dir = Path(bag_dir)
    if bag_dir.exists():
        raise BagError(f"{bag_dir} exists already, not overwriting")
    if rate_hz is not None:
        demo = _resample(demo, float(rate_hz))
    if stamp0_ns is None:
        stamp0_ns = int(demo.meta.get("stamp0_ns", 1000 * NS))
    ts = _typestore()
    stamps = [stamp0_ns + round(x * NS) for x in np.asarray(demo.t, dtype=float)]
    frame = names.WORLD_FRAME
    streams = [(names.TCP_POSE, T_POSE, np.hstack([demo.position_world, demo.quat_xyzw]).tolist()),
               (names.FT_WRENCH, T_WRENCH, np.hstack([demo.force_world, demo.torque_world]).tolist())]
    if demo.intent_world is not None:
        streams.append((names.TEACHER_INTENT, T_VECTOR3, np.asarray(demo.intent_world, dtype=float).tolist()))
    if demo.phase is not None:
        streams.append((names.TEACHER_PHASE, T_INT32, np.asarray(demo.phase).astype(int).tolist()))
    writer = Writer(bag_dir, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    try:
        conns = [writer.add_connection(_ns_topic(namespace, name), mt, typestore=ts)
                 for name, mt, _ in streams]
        for i, st in enumerate(stamps):
            for conn, (_, mt, rows) in zip(conns, streams):
                data = encode_int32(rows[i]) if mt == T_INT32 else encode_stamped(st, frame, rows[i])
                writer.write(conn, st, data)
    finally:
        writer.close()
    return bag_dir


# ============================================================================================ info

def bag_info(bag_path) -> dict:
    """What a bag holds.

    Returns
    -------
    dict
        ``path``; ``storage``; ``start_ns``; ``duration_s`` (first to last message); ``message_count``;
        ``topics``: list of ``{name, type, count, rate_hz}`` (rate from the log times: (count - 1) / span)
        plus, for WrenchStamped topics, ``contact_fraction`` (share of samples with |F| > 1 N);
        ``contact_fraction`` of the ``ft_wrench`` topic (None without one).

    Raises
    ------
    BagError
        Not a bag, or not readable (the message says whether ``--repair`` can help).
    """
    path = Path(bag_path)
    reader = _open_reader(path)
    try:
        conns = list(reader.connections)
        first, last, counts, contact = {}, {}, {}, {}
        for conn, ts, data in reader.messages():
            key = conn.topic
            counts[key] = counts.get(key, 0) + 1
            if key not in first or ts < first[key]:
                first[key] = ts
            if key not in last or ts > last[key]:
                last[key] = ts
            if conn.msgtype == T_WRENCH:
                _, _, v = _decode(data, T_WRENCH)
                c = contact.setdefault(key, [0, 0])
                c[1] += 1
                if math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) > CONTACT_FORCE_N:
                    c[0] += 1
        topics = []
        for name, mt in sorted({(c.topic, c.msgtype) for c in conns}):
            n = counts.get(name, 0)
            span = (last[name] - first[name]) / NS if n else 0.0
            entry = {"name": name, "type": mt, "count": n,
                     "rate_hz": (n - 1) / span if n > 1 and span > 0 else 0.0}
            if name in contact:
                entry["contact_fraction"] = contact[name][0] / contact[name][1]
            topics.append(entry)
        start = min(first.values()) if first else 0
        end = max(last.values()) if last else 0
        wrench = [t for t in topics if _matches(t["name"], names.FT_WRENCH) and "contact_fraction" in t]
        info = {"path": str(path), "storage": "mcap", "start_ns": int(start),
                "duration_s": (end - start) / NS, "message_count": sum(counts.values()), "topics": topics,
                "contact_fraction": wrench[0]["contact_fraction"] if wrench else None}
    finally:
        reader.close()
    return info


def format_bag_info(info: dict) -> str:
    """A short table of :func:`bag_info`'s result, for people."""
    lines = [f"bag:       {info['path']}",
             f"duration:  {info['duration_s']:.3f} s    messages: {info['message_count']}",
             "contact:   " + ("-" if info["contact_fraction"] is None
                              else f"{100 * info['contact_fraction']:.1f} % of wrench samples (|F| > 1 N)")]
    width = max([len(t["name"]) for t in info["topics"]] + [5])
    twidth = max([len(t["type"]) for t in info["topics"]] + [4])
    lines.append(f"  {'topic':<{width}}  {'type':<{twidth}}  {'count':>7}  {'rate Hz':>8}")
    for t in info["topics"]:
        extra = f"  contact {100 * t['contact_fraction']:.1f} %" if "contact_fraction" in t else ""
        lines.append(f"  {t['name']:<{width}}  {t['type']:<{twidth}}  {t['count']:>7}  {t['rate_hz']:>8.1f}"
                     + extra)
    return "\n".join(lines)


def summary_line(info: dict) -> str:
    """One line for a bag: messages, pose rate, duration, contact fraction."""
    pose = [t for t in info["topics"] if _matches(t["name"], names.TCP_POSE)]
    rate = f"{pose[0]['rate_hz']:.0f} Hz poses" if pose else "no pose topic"
    cf = "-" if info["contact_fraction"] is None else f"{100 * info['contact_fraction']:.0f} %"
    return (f"{info['path']}: {info['message_count']} messages, {rate}, {info['duration_s']:.2f} s, "
            f"contact {cf}")


# ============================================================================================ repair

_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_MSG_HEAD = struct.Struct("<HIQQ")


def _str(buf, off):
    (n,) = _U32.unpack_from(buf, off)
    off += 4
    return bytes(buf[off:off + n]).decode(), off + n


def _bytes(buf, off, width=_U32):
    (n,) = width.unpack_from(buf, off)
    off += width.size
    return bytes(buf[off:off + n]), off + n


class _Scan:
    """Everything recoverable from an MCAP byte string, summary or not."""

    def __init__(self):
        self.schemas = {}  # id -> (name, encoding, data)
        self.channels = {}  # id -> (schema_id, topic, encoding, metadata dict)
        self.messages = []  # (channel_id, log_time, data)
        self.complete = False  # a footer was found
        self.lost_bytes = 0
        self.lost_chunks = 0
        self.compressions = set()  # chunk compressions seen ("" is none)

    def records(self, buf, off, end, top):
        """Parse records in buf[off:end]; returns the offset after the last complete record."""
        while off + 9 <= end:
            op = buf[off]
            (length,) = _U64.unpack_from(buf, off + 1)
            body = off + 9
            if body + length > end:
                if top and op == 0x06:
                    self.partial_chunk(buf, body, end)
                break
            self.record(op, buf, body, body + length)
            off = body + length
            if op == 0x02:
                self.complete = True
                break
        return off

    def record(self, op, buf, off, end):
        if op == 0x03:  # schema
            (sid,) = _U16.unpack_from(buf, off)
            name, o = _str(buf, off + 2)
            enc, o = _str(buf, o)
            data, _ = _bytes(buf, o)
            self.schemas[sid] = (name, enc, data)
        elif op == 0x04:  # channel
            cid, sid = struct.unpack_from("<HH", buf, off)
            topic, o = _str(buf, off + 4)
            enc, o = _str(buf, o)
            (mlen,) = _U32.unpack_from(buf, o)
            o += 4
            meta, mend = {}, o + mlen
            while o < mend:
                k, o = _str(buf, o)
                v, o = _str(buf, o)
                meta[k] = v
            self.channels[cid] = (sid, topic, enc, meta)
        elif op == 0x05:  # message
            cid, _, log_time, _ = _MSG_HEAD.unpack_from(buf, off)
            self.messages.append((cid, log_time, bytes(buf[off + 22:end])))
        elif op == 0x06:  # chunk
            inner = self.chunk_records(buf, off, end)
            if inner is not None:
                self.records(inner, 0, len(inner), False)

    @staticmethod
    def _chunk_head(buf, off):
        o = off + 8 + 8 + 8 + 4
        compression, o = _str(buf, o)
        (rlen,) = _U64.unpack_from(buf, o)
        return compression, o + 8, rlen

    def chunk_records(self, buf, off, end):
        compression, o, rlen = self._chunk_head(buf, off)
        self.compressions.add(compression)
        raw = buf[o:o + rlen]
        if compression == "":
            return raw
        try:
            if compression == "zstd":
                try:
                    from compression import zstd
                except ImportError:
                    from backports import zstd
                return zstd.decompress(bytes(raw))
            if compression == "lz4":
                from lz4.frame import decompress
                return decompress(bytes(raw))
        except Exception:
            pass
        self.lost_chunks += 1
        return None

    def partial_chunk(self, buf, off, end):
        """A chunk cut short by a kill: keep its complete records if it is uncompressed."""
        try:
            compression, o, _ = self._chunk_head(buf, off)
        except (struct.error, UnicodeDecodeError):
            return
        self.compressions.add(compression)
        if compression != "" or o > end:
            self.lost_chunks += 1
            return
        self.records(buf[o:end], 0, end - o, False)


def scan_mcap(path) -> _Scan:
    """Read every complete schema, channel and message record of an MCAP file, even one cut short."""
    buf = memoryview(Path(path).read_bytes())
    if bytes(buf[:8]) != MCAP_MAGIC:
        raise BagError(f"{path}: not an MCAP file (bad magic)")
    scan = _Scan()
    off = scan.records(buf, 8, len(buf), True)
    scan.lost_bytes = 0 if scan.complete else len(buf) - off
    return scan


def _msgdef_types(msgdef: str, name: str) -> dict:
    """rosbags type dict from a ros2msg schema text (the type and its dependencies)."""
    from rosbags.typesys import get_types_from_msg
    types = {}
    sep = "=" * 80
    parts = msgdef.split(sep)
    types.update(get_types_from_msg(parts[0].strip() + "\n", name))
    for part in parts[1:]:
        lines = part.strip().splitlines()
        if lines and lines[0].startswith("MSG: "):
            sub = lines[0][5:].strip()
            if "/msg/" not in sub:
                sub = sub.replace("/", "/msg/", 1)
            types.update(get_types_from_msg("\n".join(lines[1:]) + "\n", sub))
    return types


def _bag_healthy(path: Path) -> bool:
    try:
        reader = _open_reader(path)
    except BagError:
        return False
    try:
        n = sum(1 for _ in reader.messages())
        return n == reader.message_count
    except Exception:
        return False
    finally:
        reader.close()


def repair_bag(bag_path, *, force: bool = False) -> dict:
    """Rebuild a bag whose recorder died (SIGKILL, power loss): MCAP without summary/index, metadata.yaml
    missing or stale.

    Every complete message record in the bag's MCAP file(s) is kept (also those in a chunk cut short, if it
    is uncompressed; a compressed chunk cut short is lost and counted in ``lost_chunks``), sorted by log
    time, and written to a fresh rosbag2 v9 MCAP bag in the same directory, zstd-compressed if the
    original had zstd chunks; the original files move to ``BAG/repair-backup[-N]/``.

    Parameters
    ----------
    bag_path : str or Path
        The bag directory.
    force : bool
        Rebuild even a bag that reads back fine.

    Returns
    -------
    dict
        ``bag``, ``repaired`` (False when the bag was healthy and ``force`` is False), ``messages``,
        ``counts`` {topic: n}, ``backup`` (path or None), ``lost_bytes`` (trailing bytes that held no
        complete message), ``lost_chunks`` (compressed chunks that could not be read), ``sources``,
        ``compression`` ("zstd" or "none": that of the rebuilt bag).
    """
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
    from rosbags.rosbag2.metadata import parse_qos
    path = Path(bag_path)
    if not path.is_dir():
        raise BagError(f"{path}: a bag to repair must be a rosbag2 directory")
    mcaps = sorted(path.glob("*.mcap"))
    if not mcaps:
        raise BagError(f"{path}: nothing to repair (no .mcap file)")
    if not force and _bag_healthy(path):
        return {"bag": str(path), "repaired": False, "messages": None, "counts": {}, "backup": None,
                "lost_bytes": 0, "lost_chunks": 0, "sources": [str(m) for m in mcaps], "compression": None}

    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    messages, lost_bytes, lost_chunks, compressions = [], 0, 0, set()
    connections = {}  # (topic, type) -> (msgdef, qos text)
    for seq, m in enumerate(mcaps):
        scan = scan_mcap(m)
        lost_bytes += scan.lost_bytes
        lost_chunks += scan.lost_chunks
        compressions |= scan.compressions
        for cid, log_time, data in scan.messages:
            ch = scan.channels.get(cid)
            if ch is None or ch[0] not in scan.schemas:
                continue
            sname, _, sdata = scan.schemas[ch[0]]
            key = (ch[1], sname)
            connections.setdefault(key, (sdata.decode(), ch[3].get("offered_qos_profiles", "")))
            messages.append((log_time, seq, key, data))
    messages.sort(key=lambda x: (x[0], x[1]))

    tmp_root = path.parent / f".{path.name}.repair-{os.getpid()}"
    if tmp_root.exists():
        shutil.rmtree(tmp_root)
    tmp_root.mkdir()
    new_bag = tmp_root / path.name
    compression = "zstd" if "zstd" in compressions else "none"
    writer = Writer(new_bag, version=9, storage_plugin=StoragePlugin.MCAP)
    if compression == "zstd":
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    writer.open()
    counts = {}
    try:
        conns = {}
        for (topic, msgtype), (msgdef, qos_text) in connections.items():
            if msgtype not in store.fielddefs:
                try:
                    store.register(_msgdef_types(msgdef, msgtype))
                except Exception as exc:
                    raise BagError(f"{path}: cannot rebuild type {msgtype} of {topic}: {exc}") from exc
            try:
                qos = parse_qos(qos_text) if qos_text else []
            except Exception:
                qos = []
            conns[(topic, msgtype)] = writer.add_connection(topic, msgtype, msgdef=msgdef,
                                                            rihs01=store.hash_rihs01(msgtype),
                                                            offered_qos_profiles=qos)
            counts[topic] = 0
        for log_time, _, key, data in messages:
            writer.write(conns[key], log_time, data)
            counts[key[0]] += 1
    except BaseException:
        writer.close()
        shutil.rmtree(tmp_root, ignore_errors=True)
        raise
    writer.close()

    backup = path / "repair-backup"
    k = 2
    while backup.exists():
        backup = path / f"repair-backup-{k}"
        k += 1
    backup.mkdir()
    for f in list(path.iterdir()):
        if f.is_file() and (f.suffix == ".mcap" or f.name == "metadata.yaml"):
            shutil.move(str(f), str(backup / f.name))
    for f in new_bag.iterdir():
        shutil.move(str(f), str(path / f.name))
    shutil.rmtree(tmp_root, ignore_errors=True)
    return {"bag": str(path), "repaired": True, "messages": len(messages), "counts": counts,
            "backup": str(backup), "lost_bytes": lost_bytes, "lost_chunks": lost_chunks,
            "sources": [str(m) for m in mcaps], "compression": compression}


def format_repair(result: dict) -> str:
    """One or two lines for people about :func:`repair_bag`'s result."""
    if not result["repaired"]:
        return f"{result['bag']}: healthy, nothing to repair"
    return (f"{result['bag']}: rebuilt with {result['messages']} messages "
            f"({', '.join(f'{t} {n}' for t, n in sorted(result['counts'].items()))}); "
            f"original kept in {result['backup']}; {result['lost_bytes']} trailing bytes held no complete "
            f"message" + (f"; {result['lost_chunks']} compressed chunk(s) unreadable"
                          if result["lost_chunks"] else ""))


def main(argv=None) -> int:
    """``python -m lmc_msgs_py.bags BAG... [--repair] [--json]``: describe (or repair, then describe) bags."""
    import argparse
    import json
    import sys
    ap = argparse.ArgumentParser(prog="lmc bag-info", description="Describe rosbag2 bags: topics, counts, "
                                 "rates, duration, contact fraction. --repair rebuilds a bag whose recorder "
                                 "was killed.")
    ap.add_argument("bags", nargs="+", help="bag directories")
    ap.add_argument("--repair", action="store_true", help="rebuild MCAP index and metadata.yaml first")
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = ap.parse_args(argv)
    status = 0
    for bag in args.bags:
        try:
            if args.repair:
                res = repair_bag(bag)
                print(json.dumps(res) if args.json else format_repair(res))
            info = bag_info(bag)
            print(json.dumps(info) if args.json else format_bag_info(info))
        except BagError as exc:
            print(f"error: {exc}", file=sys.stderr)
            status = 1
    return status


if __name__ == "__main__":
    raise SystemExit(main())
