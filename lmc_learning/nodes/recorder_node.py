"""Recorder node ``lmc-recorder``: records topics into rosbag2 (v9, MCAP) bags between ``~/start`` and
``~/stop``; ``~/status`` answers (JSON) whether a bag is open and the newest log time each topic has
brought, so a driver can wait for the topics to reach a time before it calls ``~/start`` or ``~/stop``.

Subscriptions take the serialized CDR bytes (``raw=True``: no deserialization in Python) with reliable QoS
and deep queues, on the EventsExecutor; the callbacks only read the header stamp and hand the bytes to
:class:`lmc_learning.recorder.RecorderCore`, which queues them for the writer thread
(``lmc_msgs_py.bag_writer``). Log time = header stamp; messages without a header get the node clock's receive
time (use ``use_sim_time:=true`` with the simulator).

Each bag's metadata holds the QoS profiles the topic's publishers offered at ``~/start``, as rosbag2
records them. Health goes to ``/diagnostics`` (``RecorderCore.health``): dropped messages of the open bag
(lost in transport, reported by DDS message-lost events; skipped for a negative stamp or as malformed) are a
WARN, a failed writer an ERROR, sent at once when the level changes and every ``diagnostics_period`` s.

``output_dir`` and ``bag_name`` ("" gives ``demo_<date>_<time>``) are read at every ``~/start``, so they can
be changed between bags, and so is ``max_rate_hz`` (0.0 = every message; else, per topic, a message is
written only if its header stamp, or receive time without a header, is at least 1/``max_rate_hz`` after the
last one written on that topic). Anyone on the DDS domain can set them: a ``bag_name`` that is not a plain
folder name (``../x``, ``/tmp/x``; :func:`lmc_learning.recorder.check_bag_name`) or a bad ``max_rate_hz``
is refused by the parameter set, so every bag is made inside ``output_dir``. A message stamped before 0
(MCAP log times are unsigned) is skipped and counted in the ``~/stop`` answer. ``flush_interval`` bounds
what a SIGKILL loses (see ``lmc bag-info --repair``) and sets the MCAP chunk length; with ``compression``
"zstd" use ~1 s (short chunks compress poorly).

Run: ``python -m lmc_learning.nodes.recorder_node --ros-args -p output_dir:=bags``
"""
from __future__ import annotations

import importlib
import json
import sys

from rcl_interfaces.msg import SetParametersResult
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

from lmc_learning.recorder import (RecorderCore, check_bag_name, describe_result, header_stamp_ns,
                                   next_bag_path)
from lmc_msgs_py import names
from lmc_msgs_py.bag_writer import COMPRESSIONS, check_max_rate, has_header, known_type, qos_fields
from lmc_msgs_py.diagnostics import DiagnosticsPublisher
from lmc_msgs_py.params import Param, declare_from_table, help_rows
from lmc_msgs_py.ros_main import run_node

PARAMS = [  # read-only: read once at start (subscriptions, writer settings)
    Param("topics", list(names.DEFAULT_RECORD_TOPICS), "topics to record; relative names resolve in the "
                                                       "node's namespace", read_only=True),
    Param("output_dir", "bags", "directory under which bags are created; read at every ~/start"),
    Param("bag_name", "", "name of the next bag; '' gives demo_<date>_<time>; read at every ~/start"),
    Param("queue_depth", 10000, "subscription queue depth (reliable, keep last)", (1, 10**7), read_only=True),
    Param("flush_interval", 0.01, "s between MCAP chunk flushes to disk", (1e-4, 3600.0), read_only=True),
    Param("compression", "none", f"MCAP chunk compression, one of {', '.join(COMPRESSIONS)}", read_only=True),
    # dynamic typing: `-p max_rate_hz:=100` (an integer) is accepted too; check_max_rate checks the value
    Param("max_rate_hz", 0.0, "per topic, write a message only if stamped >= 1/max_rate_hz after the last "
                              "written one (Hz; 0 = every message); read at every ~/start", (0.0, 1e9),
          dynamic_typing=True),
    Param("diagnostics_period", 1.0, "s between recorder status entries on /diagnostics (a change of level "
                                     "is sent at once)", (0.01, 3600.0), read_only=True),
]


def _msg_class(msgtype: str):
    """'geometry_msgs/msg/PoseStamped' -> the rclpy message class."""
    pkg, sub, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{sub}"), name)


class RecorderNode(Node):
    """Subscribes to ``topics`` from the start and writes what arrives while a bag is open."""

    def __init__(self, **kwargs):
        super().__init__("recorder", **kwargs)
        declare_from_table(self, PARAMS)
        check_bag_name(self._param("bag_name"))  # ValueError: refused at start-up in one line
        self.add_on_set_parameters_callback(self._on_set_parameters)
        topics = list(self._param("topics"))
        depth = int(self._param("queue_depth"))
        self.core = RecorderCore([self.resolve_topic_name(t) for t in topics], depth,  # absolute: frames
                                 self._param("flush_interval"), self._param("compression"),
                                 self._param("max_rate_hz"), warn=self._warn)
        self.diag = DiagnosticsPublisher(self, self.get_fully_qualified_name(),
                                         self._param("diagnostics_period"))
        self.create_timer(self._param("diagnostics_period"), self._health)
        self._qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                               reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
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
        self.create_service(Trigger, names.SRV_STATUS, self._on_status)
        self.get_logger().info(f"recording {sorted(self._subs)} (compression {self.core.compression}, "
                               f"flush every {self.core.flush_interval:g} s, {self.core.rate_text()})"
                               + (f"; waiting for types of {self._pending}" if self._pending else ""))

    def _param(self, name):
        return self.get_parameter(name).value

    def _warn(self, text):
        """A message the bag cannot hold (first of its topic): logged, and on /diagnostics at once."""
        self.get_logger().warn(text)
        self._health()

    def _health(self, *_):
        """The /diagnostics entry; it names the topics no publisher is matched to yet (a bag started now would
        miss their first messages), so a driver can wait for them."""
        entry = self.core.health()
        unmatched = sorted(t for t, s in self._subs.items() if s.get_publisher_count() == 0) + self._pending
        if unmatched:
            entry.values["unmatched"] = ",".join(unmatched)
            entry = entry._replace(message=f"{entry.message}; no publisher yet for {', '.join(unmatched)}")
        self.diag.update("bag", entry)

    def _lost(self, topic, status):
        self.core.note_lost(topic, status.total_count_change)
        self._health()

    def _on_set_parameters(self, params):
        """Refuse a ``bag_name`` outside ``output_dir`` and a bad ``max_rate_hz`` when they are set."""
        checks = {"bag_name": check_bag_name, "max_rate_hz": check_max_rate}
        for p in params:
            try:
                if p.name in checks:
                    checks[p.name](p.value)
            except ValueError as exc:  # the message starts with the parameter's name
                self.get_logger().warn(f"refused: {exc}")
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------------------ subscriptions
    def _subscribe(self, topic: str, msgtype: str):
        try:
            cls = _msg_class(msgtype)
        except (ImportError, AttributeError, ValueError) as exc:
            self.get_logger().error(f"cannot record {topic}: no message class for {msgtype} ({exc})")
            return
        stamped = has_header(msgtype)
        clock, core = self.get_clock(), self.core

        def callback(data, topic=topic, msgtype=msgtype, stamped=stamped):
            if core.writer is not None:  # None: the header's stamp
                core.write(topic, msgtype, data, None if stamped else clock.now().nanoseconds)
            else:  # how far the topic has come (~/status), for a driver about to start a bag
                core.seen(topic, header_stamp_ns(data) if stamped else clock.now().nanoseconds)

        events = SubscriptionEventCallbacks(message_lost=lambda st, topic=topic: self._lost(topic, st),
                                            matched=self._health)
        self._subs[topic] = self.create_subscription(cls, topic, callback, self._qos, raw=True,
                                                     event_callbacks=events)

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
    def _on_start(self, request, response):
        if self.core.recording:
            response.success, response.message = False, f"already recording to {self.core.writer.path}"
            return response
        try:
            path = next_bag_path(self._param("output_dir"), self._param("bag_name"))
            offered = {t: [qos_fields(i.qos_profile) for i in self.get_publishers_info_by_topic(t)]
                       for t in self._subs}
            self.core.start(path, self._param("max_rate_hz"), offered)
        except (OSError, ValueError) as exc:  # FileExistsError: refuse to overwrite
            response.success, response.message = False, f"cannot start: {exc}"
            return response
        self.get_logger().info(f"recording to {path} ({self.core.rate_text()})")
        self._health()
        response.success, response.message = True, str(path.resolve())
        return response

    def _on_stop(self, request, response):
        try:
            result = self.core.stop()
        except RuntimeError as exc:  # not recording, or the writer failed
            response.success, response.message = False, str(exc)
            return response
        self.get_logger().info(describe_result(result))
        self._health()
        response.success, response.message = True, json.dumps(result)
        return response

    def _on_status(self, request, response):
        response.success, response.message = True, json.dumps(self.core.status())
        return response

    def close(self):
        """Close the open bag, if any (on Ctrl-C / SIGTERM, while the context is still valid)."""
        if self.core.recording:
            try:
                self.get_logger().info(describe_result(self.core.stop()))
            except RuntimeError as exc:
                self.get_logger().error(str(exc))

    def destroy_node(self):
        self.close()  # a no-op when run_node closed it already
        return super().destroy_node()


def main(args=None):
    """``lmc-recorder`` / ``python -m lmc_learning.nodes.recorder_node``: spin until Ctrl-C / SIGTERM."""
    return run_node(RecorderNode, "lmc-recorder", __doc__.strip(), help_rows(PARAMS), args=args,
                    executor="events")


if __name__ == "__main__":
    sys.exit(main())
