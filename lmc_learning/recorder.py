"""The recorder's logic without ROS: one bag at a time, opened on start, fed serialized messages, closed on
stop.

``lmc_learning.nodes.recorder_node`` is the rclpy shell (subscriptions, services, parameters) around
:class:`RecorderCore`; the bytes go through :class:`lmc_msgs_py.bag_writer.ThreadedBagWriter` (rosbag2 v9,
MCAP) and, with a ``max_rate_hz``, :class:`lmc_msgs_py.bag_writer.RateLimiter` first.
"""
from __future__ import annotations

import datetime
import struct
from pathlib import Path

from lmc_msgs_py.bag_writer import (RateLimiter, ThreadedBagWriter, cdr_header_stamp_ns, check_compression,
                                    check_max_rate)
from lmc_msgs_py.diagnostics import ERROR, OK, WARN, Entry
from lmc_msgs_py.frames import frame_of_pose_topic, is_world, pose_topic_of

WRENCH_TYPE = "geometry_msgs/msg/WrenchStamped"


def make_limiter(max_rate_hz) -> RateLimiter:
    """The per-topic rate limiter of ``max_rate_hz`` (0 = every message); ValueError names the setting."""
    try:
        return RateLimiter(check_max_rate(max_rate_hz))
    except ValueError as exc:
        raise ValueError(f"recorder: {exc}") from None


MAX_BAG_NAME_BYTES = 255
"""The longest file name Linux file systems take (NAME_MAX), in UTF-8 bytes."""


def check_bag_name(bag_name) -> str:
    """``bag_name`` without surrounding blanks, if it is a plain folder name: no ``/`` or ``\\``, not ``.``
    or ``..``, no control character (NUL, newline, ...), at most :data:`MAX_BAG_NAME_BYTES` bytes; "" stays
    "" (an automatic name). So a bag can only be made inside the output folder, whoever set the name.

    Raises
    ------
    ValueError
        One line naming what is wrong (the name shortened to 60 characters).
    """
    name = str(bag_name).strip()
    why = None
    if "/" in name or "\\" in name:
        why = "has a path separator"
    elif name in (".", ".."):
        why = "is a relative folder"
    elif any(ord(c) < 32 or ord(c) == 127 for c in name):
        why = "has a control character"
    elif len(name.encode("utf-8", "surrogatepass")) > MAX_BAG_NAME_BYTES:
        why = f"is longer than {MAX_BAG_NAME_BYTES} bytes"
    if why:
        shown = repr(name[:60]) + ("..." if len(name) > 60 else "")
        raise ValueError(f"bag_name {shown} {why}; expected a plain folder name (no '/', not '.' or '..', no "
                         f"control characters, at most {MAX_BAG_NAME_BYTES} bytes), made inside output_dir")
    return name


def next_bag_path(output_dir, bag_name="", now=None) -> Path:
    """``output_dir/bag_name``, or for an empty name ``output_dir/demo_<date>_<time>`` (``_2``, ``_3``, ... if
    that exists already); ``now`` (datetime) defaults to the current local time. ValueError for a name that
    :func:`check_bag_name` refuses."""
    out = Path(output_dir).expanduser()
    name = check_bag_name(bag_name)
    if name:
        return out / name
    stem = "demo_" + (now or datetime.datetime.now()).strftime("%Y%m%d_%H%M%S")
    path, k = out / stem, 2
    while path.exists():
        path, k = out / f"{stem}_{k}", k + 1
    return path


def header_stamp_ns(data):
    """The header stamp (ns) of a serialized message whose first field is a std_msgs/Header, or None when the
    bytes cannot be one: not plain CDR (encapsulation 0x0000 / 0x0001), too short for the stamp and the
    frame_id's length, or a frame_id running past the end."""
    if len(data) < 16 or data[0] != 0 or data[1] not in (0, 1):
        return None
    (n,) = struct.unpack_from("<I" if data[1] else ">I", data, 12)  # frame_id length, NUL included
    if n < 1 or 16 + n > len(data):
        return None
    return cdr_header_stamp_ns(data)


def header_frame_id(data):
    """The header frame_id of a serialized message whose first field is a std_msgs/Header (bytes checked by
    :func:`header_stamp_ns` first), or None when it does not decode as text."""
    (n,) = struct.unpack_from("<I" if data[1] else ">I", data, 12)
    try:
        return bytes(data[16:16 + n - 1]).decode()
    except UnicodeDecodeError:
        return None


def plain_cdr(data) -> bool:
    """True when ``data`` starts with a plain CDR encapsulation header (what every ROS 2 message has)."""
    return len(data) >= 4 and data[0] == 0 and data[1] in (0, 1)


def describe_result(result: dict) -> str:
    """One log line for what :meth:`RecorderCore.stop` returned."""
    return (f"closed {result['bag']}: {result['total']} messages {result['counts']}"
            + (f", dropped by max_rate_hz {result['decimated']}" if "decimated" in result else "")
            + (f", skipped for a negative stamp {result['negative_stamps']}" if "negative_stamps" in result
               else "")
            + (f", skipped as malformed {result['malformed']}" if "malformed" in result else "")
            + (f", skipped for a frame without a recorded pose {result['unknown_frames']}"
               if "unknown_frames" in result else "")
            + (f", lost in transport {result['lost']}" if "lost" in result else ""))


class RecorderCore:
    """The open bag (if any) and the rate limiter of a recorder.

    Parameters
    ----------
    topics : sequence of str
        Topics to record, absolute names (checked to be non-empty; the node subscribes). Their ``*_pose``
        topics name the frames a wrench may be recorded in.
    queue_depth : int
        Subscription queue depth, >= 1 (checked here).
    flush_interval : float
        s between MCAP chunk flushes, > 0.
    compression : str
        One of :data:`lmc_msgs_py.bag_writer.COMPRESSIONS`.
    max_rate_hz : float
        Per topic, at most one message per ``1/max_rate_hz`` s of stamps; 0 = every message.
    warn : callable (str) -> None, optional
        Told the first time a topic has a message a bag cannot hold: a negative stamp (MCAP log times are
        unsigned) or bytes that are no CDR message (:func:`header_stamp_ns`, :func:`plain_cdr`); such
        messages are skipped and counted (``negative_stamps`` and ``malformed`` of :meth:`stop`); and a
        WrenchStamped in a frame that is neither ``world`` nor one whose pose is among ``topics`` (frame F:
        topic ``/F_pose``, :mod:`lmc_msgs_py.frames`): no reader could put it in the world
        (``unknown_frames``).

    Raises
    ------
    ValueError
        A setting out of range, with ``recorder:`` and its name in the message.
    """

    def __init__(self, topics, queue_depth, flush_interval, compression, max_rate_hz=0.0, warn=None):
        self.flush_interval = float(flush_interval)
        if not topics or int(queue_depth) < 1 or self.flush_interval <= 0:
            raise ValueError("recorder: need topics, queue_depth >= 1 and flush_interval > 0")
        try:
            self.compression = check_compression(compression)
        except ValueError as exc:
            raise ValueError(f"recorder: {exc}") from None
        self.limiter = make_limiter(max_rate_hz)
        self.writer: ThreadedBagWriter | None = None
        self.warn = warn or (lambda text: None)
        self.negative_stamps = {}  # topic -> messages of the open bag skipped for a negative stamp
        self.malformed = {}  # topic -> messages of the open bag skipped as no CDR message
        self.unknown_frames = {}  # topic -> wrenches of the open bag skipped for a frame without a pose
        self.pose_frames = {f for f in (frame_of_pose_topic("/" + str(t).strip("/")) for t in topics) if f}
        self.lost = {}  # topic -> messages the transport reported lost while the bag was open
        self.newest = {}  # topic -> newest log time (ns) received, bag open or not
        self.last_bag = None

    @property
    def recording(self) -> bool:
        return self.writer is not None

    def rate_text(self) -> str:
        rate = self.limiter.max_rate_hz
        return f"at most {rate:g} Hz per topic" if rate else "every message"

    def start(self, path, max_rate_hz, offered_qos=None) -> Path:
        """Open a bag at ``path`` (refuses to overwrite one) with a fresh limiter of ``max_rate_hz``;
        ``offered_qos``: {topic: [QoS profile dicts]} of the publishers (see ThreadedBagWriter).

        Raises
        ------
        RuntimeError
            A bag is open already.
        OSError, ValueError
            The bag cannot be created (FileExistsError: it exists), or ``max_rate_hz`` is bad; nothing
            changed then.
        """
        if self.writer is not None:
            raise RuntimeError(f"already recording to {self.writer.path}")
        path = Path(path)
        limiter = make_limiter(max_rate_hz)
        path.parent.mkdir(parents=True, exist_ok=True)
        self.writer = ThreadedBagWriter(path, flush_interval=self.flush_interval,
                                        compression=self.compression, offered_qos=offered_qos)
        self.limiter = limiter
        self.negative_stamps, self.malformed, self.lost, self.unknown_frames = {}, {}, {}, {}
        return path

    def note_lost(self, topic, count):
        """The transport lost ``count`` messages of ``topic`` (a DDS message-lost event) while recording."""
        if self.writer is not None and count > 0:
            self.lost[topic] = self.lost.get(topic, 0) + int(count)

    BACKLOG_WARN = 10000
    """Messages queued for the writer beyond which the recorder reports it is falling behind."""

    def health(self) -> Entry:
        """The recorder's ``/diagnostics`` entry: ERROR when the writer failed; WARN when messages of the open
        bag were dropped (lost in transport, or skipped: negative stamp, malformed) or the writer falls
        behind; else OK. Messages thinned by ``max_rate_hz`` are asked for, not dropped: counted only."""
        w = self.writer
        if w is None:
            return Entry(OK, "idle" + (f"; last bag {self.last_bag}" if self.last_bag else ""),
                         {"recording": False})
        skipped = (sum(self.negative_stamps.values()) + sum(self.malformed.values())
                   + sum(self.unknown_frames.values()))
        lost = sum(self.lost.values())
        values = {"recording": True, "bag": str(w.path), "written": sum(w.counts.values()),
                  "queued": w.qsize(),
                  "lost_in_transport": lost, "skipped_negative_stamp": sum(self.negative_stamps.values()),
                  "skipped_malformed": sum(self.malformed.values()),
                  "skipped_unknown_frame": sum(self.unknown_frames.values()),
                  "thinned_by_max_rate": sum(self.limiter.dropped.values())}
        if w.error is not None:
            return Entry(ERROR, f"bag writer failed: {w.error!r}", values)
        if lost or skipped:
            where = sorted(set(self.lost) | set(self.negative_stamps) | set(self.malformed)
                           | set(self.unknown_frames))
            return Entry(WARN, f"dropped {lost + skipped} message(s) of {', '.join(where)} "
                               f"({lost} lost in transport, {skipped} skipped)", values)
        if values["queued"] > self.BACKLOG_WARN:
            return Entry(WARN, f"writer {values['queued']} messages behind", values)
        return Entry(OK, f"recording to {w.path}", values)

    def _skip(self, counts, topic, text):
        n = counts[topic] = counts.get(topic, 0) + 1
        if n == 1:
            self.warn(f"{topic}: {text}")

    def write(self, topic, msgtype, data, stamp_ns=None):
        """Queue one serialized message for the open bag, if the limiter keeps it; log time ``stamp_ns``, or
        for None the message's header stamp. Skipped and counted: bytes that are no CDR message (a reader
        could not decode them) and a negative stamp (written, it would stop the writer, and the rest of the
        bag with it)."""
        writer = self.writer
        if writer is None:
            return
        if stamp_ns is None:
            stamp_ns = header_stamp_ns(data)
        if stamp_ns is None or not plain_cdr(data):
            return self._skip(self.malformed, topic, f"skipping malformed messages ({len(data)} bytes that "
                                                     f"are no CDR message of {msgtype})")
        if stamp_ns < 0:
            return self._skip(self.negative_stamps, topic, f"skipping messages stamped before 0 (first: "
                                                           f"{stamp_ns / 1e9:.9g} s); bags hold stamps >= 0")
        self.seen(topic, stamp_ns)
        if msgtype == WRENCH_TYPE:
            frame = header_frame_id(data)
            if frame is None or not (is_world(frame) or frame.strip("/") in self.pose_frames):
                shown = repr(frame[:60]) if frame is not None else "(not text)"
                return self._skip(self.unknown_frames, topic,
                                  f"skipping wrenches in frame {shown}: no pose of that frame is recorded; "
                                  f"expected 'world' or a frame F whose pose topic is recorded (for "
                                  f"{shown}: {pose_topic_of(frame or '?')[:70]})")
        if self.limiter.keep(topic, stamp_ns):
            writer.put(topic, msgtype, data, stamp_ns)

    def seen(self, topic, stamp_ns):
        """A message of ``topic`` with log time ``stamp_ns`` (ns) arrived (recorded or not)."""
        if stamp_ns is not None and stamp_ns > self.newest.get(topic, -1):
            self.newest[topic] = stamp_ns

    def status(self) -> dict:
        """What the recorder has: ``recording``, ``bag`` (the open bag's path, or None) and ``newest_ns``
        ({topic: the newest log time received, bag open or not}). DDS delivers each publisher's messages in
        order but may resend what a stalled recorder missed much later, so a driver waits until every topic it
        cares about has reached a time before it starts a bag (else the bag gets older messages after its
        start) or stops one (else the bag misses the last ones)."""
        w = self.writer
        return {"recording": w is not None, "bag": None if w is None else str(w.path),
                "newest_ns": dict(self.newest)}

    def stop(self) -> dict:
        """Close the open bag; the writer's result (``bag``, ``total``, ``counts``, ...) plus ``decimated``
        (messages dropped per topic) when a rate limit was set. RuntimeError when not recording, or from the
        writer."""
        if self.writer is None:
            raise RuntimeError("not recording")
        writer, self.writer = self.writer, None
        self.last_bag = writer.path
        result = writer.close()
        if self.limiter.period_ns:
            result["decimated"] = dict(self.limiter.dropped)
        if self.negative_stamps:
            result["negative_stamps"] = dict(self.negative_stamps)
        if self.malformed:
            result["malformed"] = dict(self.malformed)
        if self.unknown_frames:
            result["unknown_frames"] = dict(self.unknown_frames)
        if self.lost:
            result["lost"] = dict(self.lost)
        return result
