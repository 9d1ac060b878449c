"""A rosbag2 (metadata v9, MCAP) writer that runs on its own thread and takes serialized CDR messages.

The recorder node's subscription callbacks only ``put`` the raw CDR bytes and a time stamp; this thread
registers topics, writes and flushes. No rclpy here.

Crash safety: the ``rosbags`` MCAP writer keeps up to 1 MiB of messages in an in-memory chunk until the
chunk fills. We close the chunk and flush the file at least every ``flush_interval`` seconds (and whenever
the queue runs dry), so after a SIGKILL the file holds everything received up to ~``flush_interval`` before
the kill; ``lmc_msgs_py.bag_repair.repair_bag`` then rebuilds the summary and metadata.yaml.

Checksums: once the bag is closed, every chunk, the data section and the summary get their CRC32
(:func:`lmc_msgs_py.mcap_crc.add_crcs`), so a reader can tell a damaged file from a good one.

Offered QoS: each topic's ``offered_qos_profiles`` (one profile per publisher, as the recorder found them on
the graph) go into metadata.yaml and the MCAP channel's metadata, in the form rosbag2 v9 writes
(``history: keep_last``, ``deadline: {sec, nsec}``, ...), so ``ros2 bag play`` offers the recorded QoS
(a transient-local topic stays latched). A topic without them gets an empty list, as before: readers of
either kind of bag are unaffected.

Compression: ``compression="zstd"`` compresses every MCAP chunk with zstd (MCAP's own chunk compression,
the kind the MCAP storage plugin's ``zstd_fast``/``zstd_small`` presets write; metadata.yaml says no
rosbag2 file/message compression). Each flush closes a chunk, so short flushes give small chunks that
compress worse: use a ``flush_interval`` of ~1 s with zstd. A SIGKILL then loses up to that much (a
compressed chunk cut short cannot be recovered); complete compressed chunks are recovered by repair.
"""
from __future__ import annotations

import math
import queue
import struct
import threading
import time
from pathlib import Path

from .mcap_crc import add_crcs

_STAMP = struct.Struct("<iI")
_STAMP_BE = struct.Struct(">iI")
_STOP = object()

COMPRESSIONS = ("none", "zstd")
"""Valid ``compression`` values of :class:`ThreadedBagWriter` (and of the recorder's parameter)."""


def check_compression(compression) -> str:
    """``compression`` if it is one of :data:`COMPRESSIONS`, else ValueError naming it and the valid ones."""
    if not isinstance(compression, str) or compression not in COMPRESSIONS:
        raise ValueError(f"compression: expected one of {', '.join(repr(c) for c in COMPRESSIONS)}, "
                         f"got {compression!r}")
    return compression


def check_max_rate(rate) -> float:
    """``rate`` (Hz) as a float if it is a finite number >= 0 (0: no limit), else ValueError naming it."""
    ok = isinstance(rate, (int, float)) and not isinstance(rate, bool) and math.isfinite(rate) and rate >= 0
    if not ok:
        raise ValueError(f"max_rate_hz: expected a finite number >= 0 (Hz; 0 records every message), "
                         f"got {rate!r}")
    return float(rate)


class RateLimiter:
    """Per-topic decimation to at most ``max_rate_hz``: a message is kept if its stamp is at least one period
    (1/``max_rate_hz``) after the last one kept on its topic.

    The first message of a topic is always kept; so is one stamped earlier than the last kept one (the clock
    jumped back, e.g. a simulator reset). A gap short of the period by less than 1e-3 of it still counts as a
    period (rounding of the stamps). ``max_rate_hz`` 0 keeps everything. ``dropped``: {topic: messages
    dropped}. Not thread-safe (the recorder calls it from its single executor thread).
    """

    TOLERANCE = 1e-3

    def __init__(self, max_rate_hz=0.0):
        rate = check_max_rate(max_rate_hz)
        self.max_rate_hz = rate
        self.period_ns = round(1e9 / rate) if rate > 0 else 0
        self._min_gap = self.period_ns - int(self.period_ns * self.TOLERANCE)
        self._last = {}
        self.dropped = {}

    def keep(self, topic, stamp_ns) -> bool:
        """True if the message of ``topic`` stamped ``stamp_ns`` (ns) is to be written (and remember it)."""
        if not self.period_ns:
            return True
        last = self._last.get(topic)
        if last is None or stamp_ns - last >= self._min_gap or stamp_ns < last:
            self._last[topic] = stamp_ns
            return True
        self.dropped[topic] = self.dropped.get(topic, 0) + 1
        return False


QOS_FIELDS = ("history", "depth", "reliability", "durability", "deadline_ns", "lifespan_ns", "liveliness",
              "liveliness_lease_duration_ns", "avoid_ros_namespace_conventions")
"""Keys of a plain QoS profile (:func:`qos_fields`); the policy numbers are rmw's enum values (history 1 keep
last, 2 keep all, 3 unknown; reliability 1 reliable, 2 best effort; durability 1 transient local, 2 volatile;
liveliness 1 automatic), durations in ns."""


def qos_fields(profile) -> dict:
    """A plain dict (:data:`QOS_FIELDS`) of an rclpy ``QoSProfile`` (e.g. from
    ``Node.get_publishers_info_by_topic``), read by attribute so this module needs no rclpy. A publisher's
    history and depth are not sent over DDS discovery: rmw reports them as unknown and 0, and rosbag2 writes
    them so too."""
    return {"history": int(profile.history), "depth": int(profile.depth),
            "reliability": int(profile.reliability), "durability": int(profile.durability),
            "deadline_ns": int(profile.deadline.nanoseconds),
            "lifespan_ns": int(profile.lifespan.nanoseconds),
            "liveliness": int(profile.liveliness),
            "liveliness_lease_duration_ns": int(profile.liveliness_lease_duration.nanoseconds),
            "avoid_ros_namespace_conventions": bool(profile.avoid_ros_namespace_conventions)}


def rosbags_qos(fields: dict):
    """The ``rosbags`` Qos of a plain profile (:func:`qos_fields`); an enum value rosbags does not know
    becomes its UNKNOWN. Durations split into (sec, nsec) as rosbag2 writes them (rmw's infinite,
    2^63 - 1 ns, is ``{sec: 9223372036, nsec: 854775807}``)."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    def enum(cls, value):
        try:
            return cls(int(value))
        except ValueError:
            return cls.UNKNOWN

    def duration(ns):
        return QosTime(*divmod(int(ns), 1_000_000_000))
    return Qos(enum(QosHistory, fields["history"]), int(fields["depth"]),
               enum(QosReliability, fields["reliability"]), enum(QosDurability, fields["durability"]),
               duration(fields["deadline_ns"]), duration(fields["lifespan_ns"]),
               enum(QosLiveliness, fields["liveliness"]), duration(fields["liveliness_lease_duration_ns"]),
               bool(fields["avoid_ros_namespace_conventions"]))


def typestore():
    """The rosbags type store for Jazzy (cached)."""
    global _TYPESTORE
    if _TYPESTORE is None:
        from rosbags.typesys import Stores, get_typestore
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


_TYPESTORE = None


def has_header(msgtype: str) -> bool:
    """True when the message type's first field is a std_msgs/msg/Header (so its CDR starts with a stamp).

    ``msgtype`` is in rosbag2 form, e.g. ``geometry_msgs/msg/PoseStamped``; unknown types give False.
    """
    fields = typestore().fielddefs.get(msgtype)
    if not fields or not fields[1]:
        return False
    name, (_, sub) = fields[1][0]
    return sub == "std_msgs/msg/Header"


def cdr_header_stamp_ns(data) -> int:
    """Header stamp (ns) of a CDR-serialized message whose first field is a std_msgs/Header.

    Bytes 0-3 are the encapsulation header (byte 1: 0 big endian, 1 little endian), then int32 sec,
    uint32 nanosec.
    """
    sec, nsec = (_STAMP if data[1] & 1 else _STAMP_BE).unpack_from(data, 4)
    return sec * 1_000_000_000 + nsec


class ThreadedBagWriter:
    """Write serialized messages to a new rosbag2 v9 MCAP bag from a background thread.

    Parameters
    ----------
    bag_dir : str or Path
        The bag directory to create; must not exist (raises ``FileExistsError``).
    flush_interval : float
        s; upper bound on the time a written message stays only in memory (and so the length of an MCAP
        chunk, unless 1 MiB of messages fills it first).
    compression : {"none", "zstd"}
        "zstd": zstd-compressed MCAP chunks (rosbags and mcap read them); anything else raises
        ``ValueError``.
    offered_qos : dict of str -> list of dict, optional
        Per topic, the QoS profiles its publishers offer (:func:`qos_fields`), written with the topic.

    Use ``put(topic, msgtype, data, stamp_ns)`` from any thread, then ``close()``;
    :meth:`set_offered_qos` before a topic's first message.
    """

    def __init__(self, bag_dir, flush_interval: float = 0.01, compression: str = "none", offered_qos=None):
        from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
        self.compression = check_compression(compression)
        self.path = Path(bag_dir)
        if self.path.exists():
            raise FileExistsError(f"{self.path} exists already, not overwriting")
        self.flush_interval = float(flush_interval)
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        if self.compression == "zstd":
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._writer.open()
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._connections: dict[str, object] = {}
        self._offered_qos = {t: [rosbags_qos(f) for f in profiles]
                             for t, profiles in (offered_qos or {}).items()}
        self.counts: dict[str, int] = {}
        self.skipped: dict[str, str] = {}  # topic -> why it could not be written
        self.error: BaseException | None = None
        self._closed = False
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name=f"bag-writer:{self.path.name}", daemon=True)
        self._thread.start()

    @property
    def mcap_path(self) -> Path:
        return self.path / f"{self.path.name}.mcap"

    def set_offered_qos(self, topic: str, profiles) -> None:
        """The offered QoS profiles (:func:`qos_fields` dicts) of ``topic``; effective if no message of
        ``topic`` has been written yet (the topic's connection is made with its first message)."""
        self._offered_qos[topic] = [rosbags_qos(f) for f in profiles]

    def put(self, topic: str, msgtype: str, data, stamp_ns: int) -> None:
        """Queue one serialized (CDR) message; never blocks."""
        self._queue.put((topic, msgtype, data, stamp_ns))

    def qsize(self) -> int:
        return self._queue.qsize()

    # ------------------------------------------------------------------------------------------ thread
    def _connection(self, topic, msgtype):
        conn = self._connections.get(topic)
        if conn is None:
            try:
                conn = self._writer.add_connection(topic, msgtype, typestore=typestore(),
                                                   offered_qos_profiles=self._offered_qos.get(topic, ()))
            except Exception as exc:  # unknown type: skip the topic, say so in the stop answer
                self.skipped[topic] = f"{msgtype}: {exc}"
                conn = False
            self._connections[topic] = conn
            self.counts[topic] = 0
        return conn

    def _flush(self):
        storage = self._writer.storage
        if storage is not None:
            if storage.chunk.bio.tell():
                storage.close_chunk()
            storage.bio.flush()

    def _run(self):
        get = self._queue.get
        write = self._writer.write
        last_flush = time.monotonic()
        dirty = False
        try:
            while True:
                try:
                    item = get(timeout=self.flush_interval)
                except queue.Empty:
                    item = None
                if item is _STOP:
                    break
                if item is not None:
                    topic, msgtype, data, stamp_ns = item
                    conn = self._connection(topic, msgtype)
                    if conn:
                        write(conn, stamp_ns, data)
                        self.counts[topic] += 1
                        dirty = True
                if dirty:
                    now = time.monotonic()
                    if now - last_flush >= self.flush_interval:
                        self._flush()
                        last_flush = now
                        dirty = False
        except BaseException as exc:  # keep the error for close(); the bag is finalised there
            self.error = exc

    # ------------------------------------------------------------------------------------------ close
    def close(self, timeout: float | None = 30.0) -> dict:
        """Write what is queued, finalise the bag (MCAP summary + metadata.yaml) and return the counts.

        Returns
        -------
        dict
            ``{"bag": path, "counts": {topic: n}, "total": n, "skipped": {topic: reason}}``.
        """
        with self._lock:
            if not self._closed:
                self._closed = True
                self._queue.put(_STOP)
                self._thread.join(timeout)
                if self.error is None:
                    self._writer.close()
                    add_crcs(self.mcap_path)
                else:
                    try:
                        self._writer.close()
                    except Exception:
                        pass
        if self.error is not None:
            raise RuntimeError(f"bag writer for {self.path} failed: {self.error!r}") from self.error
        return {"bag": str(self.path), "counts": dict(self.counts), "total": sum(self.counts.values()),
                "skipped": dict(self.skipped)}


KNOWN_TYPES = {
    "tcp_pose": "geometry_msgs/msg/PoseStamped",
    "tcp_twist": "geometry_msgs/msg/TwistStamped",
    "ft_wrench": "geometry_msgs/msg/WrenchStamped",
    "ft_sensor_pose": "geometry_msgs/msg/PoseStamped",
    "joint_states": "sensor_msgs/msg/JointState",
    "object_pose": "geometry_msgs/msg/PoseStamped",
    "wrench_command": "geometry_msgs/msg/WrenchStamped",
    "teacher_wrench": "geometry_msgs/msg/WrenchStamped",
    "teacher/intent": "geometry_msgs/msg/Vector3Stamped",
    "teacher/phase": "std_msgs/msg/Int32",
    "teacher/done": "std_msgs/msg/Bool",
    "sim_status": "std_msgs/msg/String",
    "executor/status": "std_msgs/msg/String",
    "learner/policy": "std_msgs/msg/String",
}
"""Message types of our topics (see ``lmc_msgs_py.names``), by relative name."""


def known_type(topic: str) -> str | None:
    """The message type of one of our topics, matched by name suffix (any namespace), or None."""
    t = topic.strip("/")
    for suffix, msgtype in KNOWN_TYPES.items():
        if t == suffix or t.endswith("/" + suffix):
            return msgtype
    return None
