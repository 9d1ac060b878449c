"""The recorder's logic without ROS: one bag at a time, opened on start, fed serialized messages, closed on
stop.

``lmc_learning.nodes.recorder_node`` is the rclpy shell (subscriptions, services, parameters) around
:class:`RecorderCore`; the bytes go through :class:`lmc_msgs_py.bag_writer.ThreadedBagWriter` (rosbag2 v9,
MCAP) and, with a ``max_rate_hz``, :class:`lmc_msgs_py.bag_writer.RateLimiter` first.
"""
from __future__ import annotations

import datetime
from pathlib import Path

from lmc_msgs_py.bag_writer import RateLimiter, ThreadedBagWriter, check_compression, check_max_rate


def make_limiter(max_rate_hz) -> RateLimiter:
    """The per-topic rate limiter of ``max_rate_hz`` (0 = every message); ValueError names the setting."""
    try:
        return RateLimiter(check_max_rate(max_rate_hz))
    except ValueError as exc:
        raise ValueError(f"recorder: {exc}") from None


def next_bag_path(output_dir, bag_name="", now=None) -> Path:
    """``output_dir/bag_name``, or for an empty name ``output_dir/demo_<date>_<time>`` (``_2``, ``_3``, ... if
    that exists already); ``now`` (datetime) defaults to the current local time."""
    out = Path(output_dir).expanduser()
    name = str(bag_name).strip()
    if name:
        return out / name
    stem = "demo_" + (now or datetime.datetime.now()).strftime("%Y%m%d_%H%M%S")
    path, k = out / stem, 2
    while path.exists():
        path, k = out / f"{stem}_{k}", k + 1
    return path


def describe_result(result: dict) -> str:
    """One log line for what :meth:`RecorderCore.stop` returned."""
    return (f"closed {result['bag']}: {result['total']} messages {result['counts']}"
            + (f", dropped by max_rate_hz {result['decimated']}" if "decimated" in result else ""))


class RecorderCore:
    """The open bag (if any) and the rate limiter of a recorder.

    Parameters
    ----------
    topics : sequence of str
        Topics to record (only checked to be non-empty here; the node subscribes).
    queue_depth : int
        Subscription queue depth, >= 1 (checked here).
    flush_interval : float
        s between MCAP chunk flushes, > 0.
    compression : str
        One of :data:`lmc_msgs_py.bag_writer.COMPRESSIONS`.
    max_rate_hz : float
        Per topic, at most one message per ``1/max_rate_hz`` s of stamps; 0 = every message.

    Raises
    ------
    ValueError
        A setting out of range, with ``recorder:`` and its name in the message.
    """

    def __init__(self, topics, queue_depth, flush_interval, compression, max_rate_hz=0.0):
        self.flush_interval = float(flush_interval)
        if not topics or int(queue_depth) < 1 or self.flush_interval <= 0:
            raise ValueError("recorder: need topics, queue_depth >= 1 and flush_interval > 0")
        try:
            self.compression = check_compression(compression)
        except ValueError as exc:
            raise ValueError(f"recorder: {exc}") from None
        self.limiter = make_limiter(max_rate_hz)
        self.writer: ThreadedBagWriter | None = None

    @property
    def recording(self) -> bool:
        return self.writer is not None

    def rate_text(self) -> str:
        rate = self.limiter.max_rate_hz
        return f"at most {rate:g} Hz per topic" if rate else "every message"

    def start(self, path, max_rate_hz) -> Path:
        """Open a bag at ``path`` (refuses to overwrite one) with a fresh limiter of ``max_rate_hz``.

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
                                        compression=self.compression)
        self.limiter = limiter
        return path

    def write(self, topic, msgtype, data, stamp_ns):
        """Queue one serialized message for the open bag (log time ``stamp_ns``), if the limiter keeps it."""
        writer = self.writer
        if writer is not None and self.limiter.keep(topic, stamp_ns):
            writer.put(topic, msgtype, data, stamp_ns)

    def stop(self) -> dict:
        """Close the open bag; the writer's result (``bag``, ``total``, ``counts``, ...) plus ``decimated``
        (messages dropped per topic) when a rate limit was set. RuntimeError when not recording, or from the
        writer."""
        if self.writer is None:
            raise RuntimeError("not recording")
        writer, self.writer = self.writer, None
        result = writer.close()
        if self.limiter.period_ns:
            result["decimated"] = dict(self.limiter.dropped)
        return result
