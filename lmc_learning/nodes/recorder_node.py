"""Recorder node ``lmc-recorder``: records topics into rosbag2 (v9, MCAP) bags between ``~/start`` and
``~/stop``.

Subscriptions take the serialized CDR bytes (``raw=True``: no deserialization in Python) with reliable QoS
and deep queues, on the EventsExecutor; the callbacks only read the header stamp and queue the bytes for
the writer thread (``lmc_msgs_py.bag_writer``). Log time = header stamp; messages without a header get the
node clock's receive time (use ``use_sim_time:=true`` with the simulator).

Parameters: ``topics`` (relative names resolve in the node's namespace), ``output_dir``, ``bag_name`` (""
gives ``demo_<date>_<time>``; both read at every ``~/start``, so they can be changed between bags),
``queue_depth``, ``flush_interval`` (s; bounds what a SIGKILL loses, see ``lmc bag-info --repair``, and sets
the MCAP chunk length), ``compression`` ("none", or "zstd": zstd-compressed MCAP chunks; use a
``flush_interval`` of ~1 s with it, short chunks compress poorly), ``max_rate_hz`` (0.0 = every message;
else, per topic, a message is written only if its header stamp, or receive time without a header, is at
least 1/``max_rate_hz`` after the last one written on that topic: :class:`lmc_msgs_py.bag_writer.RateLimiter`;
read at every ``~/start``).

Run: ``python -m lmc_learning.nodes.recorder_node --ros-args -p output_dir:=bags``
"""
from __future__ import annotations

import datetime
import importlib
import json
import sys
from pathlib import Path

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

from lmc_msgs_py import names
from lmc_msgs_py.bag_writer import (COMPRESSIONS, RateLimiter, ThreadedBagWriter, cdr_header_stamp_ns,
                                    check_compression, check_max_rate, has_header, known_type)


def _msg_class(msgtype: str):
    """'geometry_msgs/msg/PoseStamped' -> the rclpy message class."""
    pkg, sub, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{sub}"), name)


class RecorderNode(Node):
    """Subscribes to ``topics`` from the start and writes what arrives while a bag is open."""

    def __init__(self, **kwargs):
        super().__init__("recorder", **kwargs)
        self.declare_parameter("topics", list(names.DEFAULT_RECORD_TOPICS),
                               _desc("topics to record; relative names resolve in the node's namespace"))
        self.declare_parameter("output_dir", "bags", _desc("directory under which bags are created"))
        self.declare_parameter("bag_name", "", _desc("name of the next bag; '' gives demo_<date>_<time>"))
        self.declare_parameter("queue_depth", 10000, _desc("subscription queue depth (reliable, keep last)"))
        self.declare_parameter("flush_interval", 0.01, _desc("s between MCAP chunk flushes to disk"))
        self.declare_parameter("compression", "none",
                               _desc(f"MCAP chunk compression, one of {', '.join(COMPRESSIONS)}"))
        # dynamic typing: `-p max_rate_hz:=100` (an integer) is accepted too; check_max_rate checks the value
        self.declare_parameter("max_rate_hz", 0.0,
                               _desc("per topic, write a message only if stamped >= 1/max_rate_hz after the "
                                     "last written one (Hz; 0 = every message)", dynamic_typing=True))
        topics = list(self.get_parameter("topics").value)
        depth = int(self.get_parameter("queue_depth").value)
        self._flush_interval = float(self.get_parameter("flush_interval").value)
        if not topics or depth < 1 or self._flush_interval <= 0:
            raise ValueError("recorder: need topics, queue_depth >= 1 and flush_interval > 0")
        try:
            self._compression = check_compression(self.get_parameter("compression").value)
        except ValueError as exc:
            raise ValueError(f"recorder: {exc}") from None
        self._limiter = self._make_limiter()
        self._qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                               reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
        self._writer: ThreadedBagWriter | None = None
        self._subs = {}
        self._pending = []  # topics whose type is neither known nor yet on the graph
        for name in topics:
            topic = self.resolve_topic_name(name)
            msgtype = known_type(topic)
            if msgtype is None:
                self._pending.append(topic)
            else:
                self._subscribe(topic, msgtype)
        self._graph_timer = self.create_timer(0.5, self._discover) if self._pending else None
        self.create_service(Trigger, names.SRV_START, self._on_start)
        self.create_service(Trigger, names.SRV_STOP, self._on_stop)
        self.get_logger().info(f"recording {sorted(self._subs)} (compression {self._compression}, "
                               f"flush every {self._flush_interval:g} s, {self._rate_text()})"
                               + (f"; waiting for types of {self._pending}" if self._pending else ""))

    # ------------------------------------------------------------------------------ subscriptions
    def _subscribe(self, topic: str, msgtype: str):
        try:
            cls = _msg_class(msgtype)
        except (ImportError, AttributeError, ValueError) as exc:
            self.get_logger().error(f"cannot record {topic}: no message class for {msgtype} ({exc})")
            return
        stamped = has_header(msgtype)
        clock = self.get_clock()

        def callback(data, topic=topic, msgtype=msgtype, stamped=stamped):
            writer = self._writer
            if writer is not None:
                stamp = cdr_header_stamp_ns(data) if stamped else clock.now().nanoseconds
                if self._limiter.keep(topic, stamp):
                    writer.put(topic, msgtype, data, stamp)

        self._subs[topic] = self.create_subscription(cls, topic, callback, self._qos, raw=True)

    def _discover(self):
        graph = dict(self.get_topic_names_and_types())
        for topic in list(self._pending):
            if graph.get(topic):
                self._pending.remove(topic)
                self._subscribe(topic, graph[topic][0])
                self.get_logger().info(f"recording {topic} ({graph[topic][0]})")
        if not self._pending:
            self._graph_timer.cancel()

    # ------------------------------------------------------------------------------ services
    def _next_bag_path(self) -> Path:
        out = Path(self.get_parameter("output_dir").value).expanduser()
        name = str(self.get_parameter("bag_name").value).strip()
        if name:
            return out / name
        stem = "demo_" + datetime.datetime.now().strftime("%Y%m%d_%H%M%S")
        path, k = out / stem, 2
        while path.exists():
            path, k = out / f"{stem}_{k}", k + 1
        return path

    def _on_start(self, request, response):
        if self._writer is not None:
            response.success, response.message = False, f"already recording to {self._writer.path}"
            return response
        path = self._next_bag_path()
        try:
            limiter = self._make_limiter()
            path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = ThreadedBagWriter(path, flush_interval=self._flush_interval,
                                             compression=self._compression)
        except (OSError, ValueError) as exc:  # FileExistsError: refuse to overwrite
            response.success, response.message = False, f"cannot start: {exc}"
            return response
        self._limiter = limiter
        self.get_logger().info(f"recording to {path} ({self._rate_text()})")
        response.success, response.message = True, str(path.resolve())
        return response

    def _on_stop(self, request, response):
        if self._writer is None:
            response.success, response.message = False, "not recording"
            return response
        try:
            result = self._close()
        except RuntimeError as exc:
            response.success, response.message = False, str(exc)
            return response
        response.success, response.message = True, json.dumps(result)
        return response

    def _close(self) -> dict:
        writer, self._writer = self._writer, None
        result = writer.close()
        if self._limiter.period_ns:
            result["decimated"] = dict(self._limiter.dropped)
        self.get_logger().info(f"closed {result['bag']}: {result['total']} messages {result['counts']}"
                               + (f", dropped by max_rate_hz {result['decimated']}" if "decimated" in result
                                  else ""))
        return result

    def _make_limiter(self) -> RateLimiter:
        try:
            return RateLimiter(check_max_rate(self.get_parameter("max_rate_hz").value))
        except ValueError as exc:
            raise ValueError(f"recorder: {exc}") from None

    def _rate_text(self) -> str:
        rate = self._limiter.max_rate_hz
        return f"at most {rate:g} Hz per topic" if rate else "every message"

    def destroy_node(self):
        if self._writer is not None:
            try:
                self._close()
            except RuntimeError as exc:
                self.get_logger().error(str(exc))
        return super().destroy_node()


def _desc(text: str, dynamic_typing=False):
    from rcl_interfaces.msg import ParameterDescriptor
    return ParameterDescriptor(description=text, dynamic_typing=dynamic_typing)


def main(args=None):
    rclpy.init(args=args)
    try:
        node = RecorderNode()
    except (ValueError, ParameterException) as exc:  # a bad parameter (value or type): say so, no traceback
        print(f"lmc-recorder: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    # EventsExecutor: ~5x the message rate of the SingleThreadedExecutor (docs: RCLPY_PERF). Its spin() and
    # spin_once() without a timeout never run a callback in this build (rclpy 7.1 wheels): poll with one.
    executor = EventsExecutor()
    executor.add_node(node)
    try:
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.2)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
