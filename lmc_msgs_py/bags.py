"""Demonstration bags: read them into :class:`~lmc_msgs_py.demo.Demo`, write synthetic ones, describe and
repair them.

Bags are standard rosbag2 directories (``metadata.yaml`` + one MCAP file, metadata version 9, ros2msg
schemas, CDR messages), readable by Jazzy's ``ros2 bag``, ``rosbags``, the ``mcap`` tools and Foxglove.
Time stamps come from the message headers; the bag's log time equals the header stamp (messages without a
header, such as ``teacher/phase``, carry their receive time).

The messages we read most (PoseStamped, WrenchStamped, TwistStamped, Vector3Stamped, Int32) are decoded by a
small CDR reader of our own (~1 µs a message; ``rosbags``' generic deserializer is the fallback), and
written the same way. Nothing here imports rclpy.

Before a bag is read, its MCAP file is checked against its CRC32s (:mod:`.mcap_crc`; bags written here carry
them); the samples must then pass the time rule and the plausibility bounds of :mod:`.bag_checks`. Every
failure is a :class:`BagError` naming the bag, the byte offset or the sample, and what was expected.
``lmc bag-info BAG [--repair]`` (:mod:`.bag_cli`) prints what a bag holds; :mod:`.bag_repair` rebuilds one.
"""
from __future__ import annotations

import math
import os
import struct
from pathlib import Path

import numpy as np

from . import names
from .bag_checks import SampleError, check_pose_samples, check_time_order, check_wrench_samples
from .demo import Demo
from .mcap_crc import add_crcs, check_mcap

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
    hint = f"; `lmc bag-info --repair {path}` rebuilds it from the intact parts" if path.is_dir() else ""
    for mcap in (sorted(path.glob("*.mcap")) if path.is_dir() else [path]):
        problems = check_mcap(mcap)
        if problems:
            more = f" (and {len(problems) - 1} more damaged place(s))" if len(problems) > 1 else ""
            raise BagError(f"{path}: {mcap.name} is damaged at {problems[0]}{more}{hint}")
    try:
        reader = Reader(path)
        reader.open()
    except Exception as exc:  # noqa: BLE001 -- rosbags raises many types for a bad file; all mean the same
        raise BagError(f"{path}: cannot read bag: {' '.join(str(exc).split()) or type(exc).__name__}{hint}") \
            from exc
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


def _read_raw(reader, conn_lists, path):
    """One pass over the bag: {topic: [(log_time, data), ...]} for the connections in ``conn_lists``."""
    wanted = [c for conns in conn_lists if conns for c in conns]
    raw = {c.topic: [] for c in wanted}
    try:
        for conn, ts, data in reader.messages(wanted):
            raw[conn.topic].append((ts, data))
    except Exception as exc:  # noqa: BLE001 -- an index or record that does not parse, whatever the type
        n = sum(len(v) for v in raw.values())
        raise _unreadable(path, n, exc) from exc
    return raw


def _unreadable(path, n, exc):
    return BagError(f"{path}: cannot read past message {n} ({type(exc).__name__}: "
                    f"{' '.join(str(exc).split())[:160]}); `lmc bag-info --repair {path}` keeps what is intact")


def _decode_rows(raw, conns, path):
    """Stamps (ns), value rows and frame ids of every message of a Header+float64 topic, as recorded."""
    msgtype = conns[0].msgtype
    topic = conns[0].topic
    if msgtype not in N_DOUBLES:
        raise BagError(f"{path}: topic {topic} has type {msgtype}, expected one of {sorted(N_DOUBLES)}")
    stamps, rows, frames = [], [], []
    for i, (_, data) in enumerate(raw[topic]):
        try:
            st, fr, vals = _decode(data, msgtype)
        except Exception as exc:  # noqa: BLE001 -- CDR that does not parse, whichever decoder noticed it
            raise BagError(f"{path}: {topic} message {i} does not decode as {msgtype} ({type(exc).__name__}: "
                           f"{' '.join(str(exc).split())[:120]})") from exc
        stamps.append(st)
        rows.append(vals)
        frames.append(fr)
    return (np.asarray(stamps, dtype=np.int64), np.asarray(rows, dtype=float).reshape(-1, N_DOUBLES[msgtype]),
            frames)


def _clean(st, vals, topic, path):
    """Rows with NaN/inf dropped (counted), then the time rule (repeats dropped and counted)."""
    ok = np.isfinite(vals).all(axis=1)
    dropped = int((~ok).sum())
    try:
        st, vals, repeated = check_time_order(st[ok], vals[ok], topic)
    except SampleError as exc:
        raise BagError(f"{path}: {exc}") from None
    return st, vals, dropped, repeated


def _read_stamped(raw, conns, path, frame=names.WORLD_FRAME):
    """Stamps (ns, int64, strictly increasing) and values (m, k) of a Header+float64 topic in ``frame``.

    Rows with NaN/inf are dropped (counted in the third return value), then the time rule of
    :func:`~lmc_msgs_py.bag_checks.check_time_order` applies (repeats dropped and counted in the fourth).
    """
    st, vals, frames = _decode_rows(raw, conns, path)
    bad = {f for f in frames if f.lstrip("/") != frame}
    if bad:
        raise BagError(f"{path}: topic {conns[0].topic} is in frame(s) {sorted(bad)}, expected {frame!r}")
    return _clean(st, vals, conns[0].topic, path)


def _wrench_rows_tcp_world(raw, wconns, frame_pose_conns, tp, pose, path):
    """The wrench topic's rows in world axes about the TCP, whatever frame each was recorded in.

    A row in ``world`` is taken as it is (world axes, torque about the TCP: the bags' convention); a row in
    a frame F is transformed with the pose of F on the bag's topic ``/F_pose``
    (:func:`lmc_msgs_py.frames.pose_topic_of`) and the TCP position (``tp``, ``pose``), both interpolated to
    the row's stamp. Rows in a frame without a pose topic are left out.

    Returns
    -------
    stamps : array of int64, shape (m,)
    values : array, shape (m, 6)
    unknown : dict
        {frame: rows left out} for the frames without a pose topic.
    frames_seen : list of str
    offsets_tool : dict
        {frame: [x, y, z]}: the median offset of each posed frame's origin from the TCP, tool frame, m (where
        the sensor sits on the tool; a wrist centre of compliance is there).
    """
    from .frames import interpolate_poses, is_world, pose_topic_of, wrench_to_tcp_world
    from .rotations import quat_to_matrix
    st, vals, row_frames = _decode_rows(raw, wconns, path)
    frame_arr = np.asarray(row_frames, dtype=object)
    keep = np.ones(len(st), dtype=bool)
    unknown, offsets = {}, {}
    for fr in sorted(set(row_frames)):
        if is_world(fr):
            continue
        rows = np.flatnonzero(frame_arr == fr)
        conns = frame_pose_conns.get(pose_topic_of(fr))
        tf, fpose = (np.zeros(0, dtype=np.int64), None) if conns is None else _read_stamped(raw, conns, path)[:2]
        if len(tf):
            try:  # the same bounds as the TCP pose's (unit quaternions, positions within reach)
                check_pose_samples(tf, fpose, conns[0].topic)
            except SampleError as exc:
                raise BagError(f"{path}: {exc}") from None
        if len(tf) == 0:
            keep[rows] = False
            unknown[fr] = len(rows)
            continue
        t0 = int(tp[0])
        ts = (st[rows] - t0) / NS  # float seconds near 0: nanosecond stamps as floats would lose precision
        at = interpolate_poses((tf - t0) / NS, fpose, ts)
        tcp_pose = interpolate_poses((tp - t0) / NS, pose, ts)
        tcp = tcp_pose[:, :3]
        vals[rows] = wrench_to_tcp_world(vals[rows], at[:, :3], at[:, 3:], tcp)
        R_tcp = np.stack([quat_to_matrix(q) for q in tcp_pose[:, 3:]])
        offsets[fr] = np.median(np.einsum("nji,nj->ni", R_tcp, at[:, :3] - tcp), axis=0).tolist()
    return st[keep], vals[keep], unknown, sorted(set(row_frames)), offsets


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
        All stamps are header stamps, except the phase's (Int32 has no header: bag log time). The wrench is
        in world axes about the TCP: a wrench recorded in ``world`` is that already (the convention of our
        bags); one recorded in another frame F (an F/T sensor's) is transformed with F's pose on the bag's
        ``/F_pose`` topic (:mod:`.frames`), and samples in a frame without one are left out and counted.
        ``meta`` holds ``bag``, ``topics``, ``stamp0_ns`` (absolute stamp of t = 0), ``dropped_nan``
        (samples dropped for NaN/inf, all topics), ``dropped_nan_by_topic``, ``dropped_repeated`` (messages
        sent twice, same stamp and values), ``dropped_repeated_by_topic``, ``n_wrench``, ``rate_hz`` (pose
        rate), ``wrench_frames`` (the frames the wrench was recorded in), ``dropped_unknown_frame`` and
        ``dropped_unknown_frame_by_frame`` (wrench samples in a frame without a pose topic),
        ``wrench_frame_offsets_tool`` ({frame: [x, y, z]}, where each such frame sits from the TCP, tool frame).

    Raises
    ------
    BagError
        Not a bag; a damaged MCAP file (byte offset and topics); no pose or wrench topic (the message names
        the topics present); a pose in a frame other than ``world``, or every wrench sample in frames without
        a pose topic; no finite pose or wrench sample; a message that
        does not decode; stamps against the time rule or a sample beyond the plausibility bounds
        (:mod:`.bag_checks`; the sample is named).
    """
    path = Path(bag_path)
    reader = _open_reader(path)
    try:
        pconns = _find_topic(reader, pose_topic, names.TCP_POSE, True, "pose", path)
        wconns = _find_topic(reader, wrench_topic, names.FT_WRENCH, True, "wrench", path)
        iconns = _find_topic(reader, intent_topic, names.TEACHER_INTENT, False, "intent", path)
        phconns = _find_topic(reader, phase_topic, names.TEACHER_PHASE, False, "phase", path)
        ptopic, wtopic = pconns[0].topic, wconns[0].topic
        # poses of other frames (e.g. /ft_sensor_pose), for a wrench recorded in one of them
        frame_pose_conns = {}
        for c in reader.connections:
            if c.msgtype == T_POSE and c.topic != ptopic and c.topic.endswith("_pose"):
                frame_pose_conns.setdefault(c.topic, []).append(c)
        raw = _read_raw(reader, [pconns, wconns, iconns, phconns, *frame_pose_conns.values()], path)
        frame_pose_conns[ptopic] = pconns  # a wrench in the TCP frame itself (e.g. /tcp_pose: frame "tcp")
        dropped, repeated = {}, {}
        tp, pose, dropped[ptopic], repeated[ptopic] = _read_stamped(raw, pconns, path)
        if len(tp) == 0:
            raise BagError(f"{path}: pose topic {ptopic} has no finite message")
        tw, wrench, unknown_frames, wrench_frames, frame_offsets = _wrench_rows_tcp_world(
            raw, wconns, frame_pose_conns, tp, pose, path)
        if unknown_frames and len(tw) == 0:
            raise BagError(f"{path}: topic {wtopic} is in frame(s) {sorted(unknown_frames)}, expected 'world' or "
                           f"a frame F whose pose the bag holds (topic /F_pose, PoseStamped in world)")
        tw, wrench, dropped[wtopic], repeated[wtopic] = _clean(tw, wrench, wtopic, path)
        if len(tw) == 0:
            raise BagError(f"{path}: wrench topic {wtopic} has no finite message")
        try:
            check_pose_samples(tp, pose, ptopic)
            check_wrench_samples(tw, wrench, wtopic)
        except SampleError as exc:
            raise BagError(f"{path}: {exc}") from None
        t0 = int(tp[0])
        t = (tp - t0) / NS
        tw_s = (tw - t0) / NS
        wrench_on_pose = np.column_stack([np.interp(t, tw_s, wrench[:, k]) for k in range(6)])

        intent = None
        if iconns:
            itopic = iconns[0].topic
            ti, iv, dropped[itopic], repeated[itopic] = _read_stamped(raw, iconns, path)
            if len(ti):
                intent = _hold(ti, iv, tp)
        phase = None
        if phconns:
            stamps, vals = [], []
            for i, (ts, data) in enumerate(raw[phconns[0].topic]):
                stamps.append(ts)
                try:
                    vals.append(decode_int32(data) if data[1] == 1
                                else int(_typestore().deserialize_cdr(bytes(data), T_INT32).data))
                except Exception as exc:  # noqa: BLE001 -- CDR that does not parse
                    raise BagError(f"{path}: {phconns[0].topic} message {i} does not decode as {T_INT32} "
                                   f"({type(exc).__name__})") from exc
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
            "dropped_nan_by_topic": dropped, "dropped_repeated": sum(repeated.values()),
            "dropped_repeated_by_topic": repeated, "n_wrench": int(len(tw)), "rate_hz": float(rate),
            "wrench_frames": wrench_frames, "dropped_unknown_frame": int(sum(unknown_frames.values())),
            "dropped_unknown_frame_by_frame": unknown_frames, "wrench_frame_offsets_tool": frame_offsets}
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


def read_demos(paths, progress=None, **topics) -> list[Demo]:
    """:func:`read_demo` on each path (a directory of bags counts as its bags); ``topics`` as read_demo's.
    ``progress(done, total)``, if given, is called after each bag (the app draws a bar with it)."""
    paths = expand_bag_paths(paths)
    demos = []
    for p in paths:
        demos.append(read_demo(p, **topics))
        if progress is not None:
            progress(len(demos), len(paths))
    return demos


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
                   stamp0_ns: int | None = None, ft_sensor_offset=None) -> Path:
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
    ft_sensor_offset : (position (3,), quat_xyzw (4,)), optional
        Write ``ft_wrench`` as an F/T sensor in this pose relative to the TCP (TCP coordinates, m) reads it:
        in frame ``<namespace>/ft_sensor``, torque about its origin, with the frame's world pose on
        ``ft_sensor_pose`` (what the simulator publishes with ``ft_frame:=sensor``). None: world axes, torque
        about the TCP.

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
    frames = {}  # stream name -> frame id other than world
    if ft_sensor_offset is not None:
        from .frames import FT_SENSOR, robot_frame, sensor_pose, tcp_world_to_frame
        ps, qs = sensor_pose(demo.position_world, demo.quat_xyzw, *ft_sensor_offset)
        streams[1] = (names.FT_WRENCH, T_WRENCH,
                      tcp_world_to_frame(demo.wrench_world, demo.position_world, ps, qs).tolist())
        streams.append((names.FT_SENSOR_POSE, T_POSE, np.hstack([ps, qs]).tolist()))
        frames[names.FT_WRENCH] = robot_frame(namespace, FT_SENSOR)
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
            for conn, (name, mt, rows) in zip(conns, streams):
                data = (encode_int32(rows[i]) if mt == T_INT32
                        else encode_stamped(st, frames.get(name, frame), rows[i]))
                writer.write(conn, st, data)
    finally:
        writer.close()
    add_crcs(bag_dir / f"{bag_dir.name}.mcap")
    return bag_dir


# ============================================================================================ info

def _messages(reader, path):
    """``reader.messages()``, with any error of the reader as a :class:`BagError` naming the bag."""
    n = 0
    it = iter(reader.messages())
    while True:
        try:
            item = next(it)
        except StopIteration:
            return
        except Exception as exc:  # noqa: BLE001 -- an index or record that does not parse, whatever the type
            raise _unreadable(path, n, exc) from exc
        n += 1
        yield item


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
        for conn, ts, data in _messages(reader, path):
            key = conn.topic
            counts[key] = counts.get(key, 0) + 1
            if key not in first or ts < first[key]:
                first[key] = ts
            if key not in last or ts > last[key]:
                last[key] = ts
            if conn.msgtype == T_WRENCH:
                try:
                    _, _, v = _decode(data, T_WRENCH)
                except Exception as exc:  # noqa: BLE001 -- CDR that does not parse
                    raise BagError(f"{path}: {key} message {counts[key] - 1} does not decode as {T_WRENCH} "
                                   f"({type(exc).__name__})") from exc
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
