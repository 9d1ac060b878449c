"""Feedback watchdog: the pure logic behind the executor's fail-safe behaviour (no ROS, no clocks of its own).

Rules (times are the caller's monotonic seconds, ``now``):

* **stale** -- a feedback topic last heard more than ``stale_timeout`` (default 0.05 s) ago: zero wrench and a
  fault. Transient: control resumes as soon as all feedback is fresh again (DDS has stalls of tens of ms; a
  robot should hold rather than be shut down by one). The fault stays in ``last_fault``.
* **bad** -- a non-finite value, or a header frame other than ``frame``: zero wrench and a latched fault
  (until the next :meth:`Watchdog.start`).
* **over force** -- measured force norm above ``max_force`` on two ft_wrench samples in a row: stop (latched,
  zero wrench). One-sample spikes (the impact of a rigid contact in the simulator: tens of N for one step,
  measured) are not a load; a load that lasts two samples (2 ms at 500 Hz) is.
* **silent** -- a topic with no message at all ``startup_timeout`` (default 1 s) after :meth:`Watchdog.start`:
  latched fault ``"no messages on <topic>"``. Before that the executor waits (zero wrench, no fault).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

OK, WAIT, ZERO, FAULT, STOP = "ok", "wait", "zero", "fault", "stop"
"""Verdicts: run the controller / not all feedback yet / zero wrench for now / latched fault / latched stop."""


class Verdict(NamedTuple):
    action: str
    fault: str | None = None


def check_frame(topic, frame_id, frame):
    """Fault message if ``frame_id`` is not ``frame``, else None."""
    if frame_id != frame:
        return f"wrong frame on {topic}: {frame_id!r}, expected {frame!r}"
    return None


def check_finite(topic, *arrays):
    """Fault message if any value is NaN or infinite, else None."""
    for a in arrays:
        if not np.all(np.isfinite(np.asarray(a, dtype=float))):
            return f"non-finite value on {topic}"
    return None


def check_force(force, max_force):
    """Stop message if the measured force norm (N) exceeds ``max_force`` (N), else None."""
    n = float(np.linalg.norm(force))
    if n > max_force:
        return f"measured force {n:.1f} N above max_force {max_force:.1f} N"
    return None


def stale_topics(last_seen, now, stale_timeout):
    """Topics of ``last_seen`` ({topic: time or None}) heard, but longer than ``stale_timeout`` ago."""
    return [k for k, v in last_seen.items() if v is not None and now - v > stale_timeout]


def silent_topics(last_seen):
    """Topics of ``last_seen`` never heard since the start."""
    return [k for k, v in last_seen.items() if v is None]


class Watchdog:
    """State over the rules above: feed it every feedback message, ask it before every control update.

    Parameters
    ----------
    topics : sequence of str
        Feedback topics to watch.
    stale_timeout : float
        s; 0 or None turns the staleness rule off (lockstep: the simulator waits for us).
    startup_timeout : float
        s after :meth:`start` by which every topic must have been heard.
    max_force : float
        N, measured force norm that stops the executor.
    frame : str
        Required ``header.frame_id``.
    """

    def __init__(self, topics, stale_timeout=0.05, startup_timeout=1.0, max_force=50.0, frame="world"):
        self.topics = list(topics)
        self.stale_timeout = stale_timeout
        self.startup_timeout = startup_timeout
        self.max_force = max_force
        self.frame = frame
        self.started_at = None
        self.last_fault = None
        self.stale_count = 0
        self._latched = None
        self._was_stale = False
        self._last_force = 0.0
        self.last_seen = dict.fromkeys(self.topics)

    def start(self, now):
        """Arm the watchdog: clears latched faults and the record of heard topics."""
        self.started_at = now
        self._latched = None
        self._was_stale = False
        self._last_force = 0.0
        self.last_seen = dict.fromkeys(self.topics)

    def latch(self, action, fault):
        """Latch a fault (``FAULT``) or stop (``STOP``); the first one wins."""
        if self._latched is None:
            self._latched = Verdict(action, fault)
            self.last_fault = fault

    def observe(self, topic, now, frame_id, *arrays, force=None):
        """Record one feedback message; returns the latched verdict it caused, or None.

        Parameters
        ----------
        topic : str
        now : float
            Arrival time, s (monotonic).
        frame_id : str
            The message's ``header.frame_id``.
        *arrays : array_like
            Its numbers (checked to be finite).
        force : array, shape (3,), optional
            Measured force, N (checked against ``max_force`` together with the previous sample).
        """
        msg = check_frame(topic, frame_id, self.frame) or check_finite(topic, *arrays)
        if msg:
            self.latch(FAULT, msg)
            return self._latched
        if force is not None:
            n = float(np.linalg.norm(force))
            msg = check_force(force, self.max_force) if self._last_force > self.max_force else None
            self._last_force = n
            if msg:
                self.latch(STOP, msg)
                return self._latched
        self.last_seen[topic] = now
        return None

    def check(self, now):
        """What the executor may do now: a :class:`Verdict`."""
        if self._latched is not None:
            return self._latched
        if self.started_at is None:
            return Verdict(WAIT)
        silent = silent_topics(self.last_seen)
        if silent:
            if now - self.started_at > self.startup_timeout:
                self.latch(FAULT, "no messages on " + ", ".join(silent))
                return self._latched
            return Verdict(WAIT)
        if self.stale_timeout:
            stale = stale_topics(self.last_seen, now, self.stale_timeout)
            if stale:
                age = max(now - self.last_seen[k] for k in stale)
                fault = f"stale feedback on {', '.join(stale)} ({1000 * age:.0f} ms old)"
                if not self._was_stale:
                    self.stale_count += 1
                self._was_stale, self.last_fault = True, fault
                return Verdict(ZERO, fault)
        self._was_stale = False
        return Verdict(OK)
