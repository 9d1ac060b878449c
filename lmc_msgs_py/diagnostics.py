"""Node health on ``/diagnostics`` (diagnostic_msgs/DiagnosticArray), the topic ``rqt_robot_monitor`` and
the diagnostic aggregator read.

Each node keeps a few named entries (level, one-line message, key-value details) in a
:class:`DiagnosticsPublisher`. All of them go out every ``period`` s; an entry whose level or message
changes goes out at once, from the call that changed it, so a fault reaches ``/diagnostics`` after one
message delivery, not after the next period (``benchmarks/bench_diagnostics.py`` measures it).

The rules that turn a node's state into a level are pure functions here (:func:`rate_entry`) or in the
node's core (``RecorderCore.health``); diagnostic_msgs is imported only when a publisher is made.
"""
from __future__ import annotations

import math
from typing import NamedTuple

OK, WARN, ERROR, STALE = 0, 1, 2, 3
"""diagnostic_msgs/DiagnosticStatus levels."""
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}
TOPIC = "/diagnostics"


class Entry(NamedTuple):
    """One DiagnosticStatus: ``level`` (OK..STALE), ``message`` (one line), ``values`` {key: plain value}."""

    level: int
    message: str
    values: dict


def rate_entry(sim_dt, wall_dt, steps, target_factor, tolerance=0.1):
    """The simulator's step-rate entry over one window.

    Parameters
    ----------
    sim_dt : float
        Sim seconds advanced in the window.
    wall_dt : float
        Wall seconds the window lasted (> 0).
    steps : int
        Physics steps taken in the window.
    target_factor : float or None
        Sim seconds per wall second asked for (real time: 1.0); None or 0 when there is no target
        (lockstep, as fast as possible): the rate is reported, never judged.
    tolerance : float
        Fraction below the target that still counts as on time.

    Returns
    -------
    Entry
        WARN when the achieved factor is below ``(1 - tolerance) * target_factor``, else OK.
    """
    if not wall_dt > 0 or not math.isfinite(wall_dt):
        return Entry(STALE, "no time has passed", {})
    factor = sim_dt / wall_dt
    values = {"steps_per_s": steps / wall_dt, "real_time_factor": factor, "window_s": wall_dt}
    if target_factor:
        values["target_real_time_factor"] = float(target_factor)
        if factor < (1.0 - tolerance) * target_factor:
            return Entry(WARN, f"behind: {factor:.3g}x real time, asked {target_factor:g}x "
                               f"({steps / wall_dt:.0f} steps/s)", values)
    return Entry(OK, f"{steps / wall_dt:.0f} steps/s ({factor:.3g}x real time)", values)


def executor_entry(status):
    """The executor's entry from its status dict (the ``executor/status`` JSON: ``state``, ``last_fault``,
    ``holding``, ``phase_name``, ...).

    ERROR: the run faulted (``state == "fault"``), a safety stop latched (``state == "stopped"`` with a
    ``last_fault``, e.g. the measured force above ``max_force``), or the last configure was refused; WARN:
    holding a zero command on stale feedback; else OK (``last_fault`` stays in the values: the status keeps
    it after the fault is over, into later runs).
    """
    state, fault = status.get("state"), status.get("last_fault")
    keys = ("state", "phase", "phase_name", "time_in_phase", "holding", "saturated", "stale_count",
            "switches", "run", "last_fault", "refused")
    values = {k: status[k] for k in keys if k in status and status[k] is not None}
    if state == "fault":
        return Entry(ERROR, f"fault: {fault}", values)
    if state == "stopped" and fault:
        return Entry(ERROR, f"stopped: {fault}", values)
    if state == "unconfigured" and fault:
        return Entry(ERROR, str(fault), values)
    if status.get("holding"):
        return Entry(WARN, f"holding a zero command: stale feedback ({status.get('stale_count', 0)} times)",
                     values)
    phase = f", phase {status.get('phase_name')}" if status.get("phase_name") else ""
    return Entry(OK, f"{state}{phase}", values)


def _text(v):
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


class DiagnosticsPublisher:
    """A node's entries on ``/diagnostics``.

    Parameters
    ----------
    node : rclpy.node.Node
    hardware_id : str
        What the entries are about (e.g. the robot namespace, or the node's name).
    period : float
        s between full publications.
    prefix : str, optional
        Start of every entry's name (default: the node's fully qualified name), as ``"<prefix>: <name>"``.
    """

    def __init__(self, node, hardware_id, period=1.0, prefix=None):
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        self._msg_types = (DiagnosticArray, DiagnosticStatus, KeyValue)
        self.node = node
        self.hardware_id = str(hardware_id)
        self.prefix = prefix if prefix is not None else node.get_fully_qualified_name()
        self.entries = {}
        self.published = 0
        self.pub = node.create_publisher(DiagnosticArray, TOPIC, 10)
        self.timer = node.create_timer(float(period), self.publish)

    def update(self, name, entry: Entry) -> bool:
        """Set entry ``name``; publish it at once when its level or message changed. True if published."""
        old = self.entries.get(name)
        self.entries[name] = entry
        if old is None or old.level != entry.level or old.message != entry.message:
            self.publish([name])
            return True
        return False

    def publish(self, names=None):
        """Publish the entries ``names`` (default: all) in one DiagnosticArray."""
        DiagnosticArray, DiagnosticStatus, KeyValue = self._msg_types
        msg = DiagnosticArray()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        for name in (names if names is not None else list(self.entries)):
            e = self.entries[name]
            msg.status.append(DiagnosticStatus(
                level=bytes([e.level]), name=f"{self.prefix}: {name}", message=e.message[:500],
                hardware_id=self.hardware_id,
                values=[KeyValue(key=str(k), value=_text(v)) for k, v in e.values.items()]))
        if msg.status:
            self.pub.publish(msg)
            self.published += 1
