"""Feedback watchdog: the pure logic behind the executor's fail-safe behaviour (no ROS, no clocks of its own).

Rules (times are the caller's monotonic seconds, ``now``):

* **stale** -- a feedback topic last heard more than ``stale_timeout`` (default 0.05 s) ago: zero wrench and a
  fault. Transient: control resumes as soon as all feedback is fresh again (DDS has stalls of tens of ms; a
  robot should hold rather than be shut down by one). The fault stays in ``last_fault``.
* **bad** -- a non-finite value, a header frame other than ``frame`` (a leading '/' ignored, as tf2 and
  ``lmc_msgs_py.convert.has_frame`` do), or a pose quaternion whose norm is off 1 by more than
  :data:`QUAT_NORM_TOLERANCE`: zero wrench and a latched fault (until the next :meth:`Watchdog.start`).
* **stamps** (given ``stamp``; from the start on) -- a stamp older than the one before on the same topic, or,
  given the node's ``clock`` (real time), more than ``stale_timeout`` ahead of it: latched fault (clocks or a
  driver that cannot be trusted). Given the clock, a stamp more than ``stale_timeout`` old (delivery delay),
  or a stamp unchanged for longer than ``stale_timeout`` while its messages keep arriving (a stuck driver
  repeating itself): zero wrench, transient like the stale rule.
* **jump** (given ``pose``; from the start on; real time only, as the clock rules) -- the position moved more than :data:`JUMP_MARGIN` +
  :data:`JUMP_SPEED` x (stamp difference) since the previous pose, or the orientation turned more than
  :data:`JUMP_ANGLE_MARGIN` + :data:`JUMP_ANGULAR_SPEED` x (stamp difference): latched fault; no arm moves
  like that, a tracker or frame switch does, and the impedance law would answer with a full-leash push.
* **over force** -- measured force norm above ``max_force`` on two ft_wrench samples in a row: stop (latched,
  zero wrench). One-sample spikes (the impact of a rigid contact in the simulator: tens of N for one step,
  measured) are not a load; a load that lasts two samples (2 ms at 500 Hz) is.
* **silent** -- a topic with no message at all ``startup_timeout`` (default 1 s) after :meth:`Watchdog.start`:
  latched fault ``"no messages on <topic>"``. Before that the executor waits (zero wrench, no fault).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

OK, WAIT, ZERO, FAULT, STOP = "ok", "wait", "zero", "fault", "stop"
"""Verdicts: run the controller / not all feedback yet / zero wrench for now / latched fault / latched stop."""


class Verdict(NamedTuple):
    action: str
    fault: str | None = None


QUAT_NORM_TOLERANCE = 1e-3
"""|norm - 1| a pose quaternion may have. Drivers normalise in float32 (errors of 1e-7) or float64; a norm off
by more than 0.1 % is not rounding but a wrong or empty field (an all-zero quaternion has norm 0)."""
JUMP_SPEED, JUMP_MARGIN = 2.0, 0.01
"""m/s and m: twice the fastest motion a policy may ask for (1 m/s), plus 1 cm for noise and timing."""
JUMP_ANGULAR_SPEED, JUMP_ANGLE_MARGIN = 2 * np.pi, 0.1
"""rad/s and rad: the fastest rotation a policy may ask for (one turn a second), plus 0.1 rad."""


def check_frame(topic, frame_id, frame):
    """Fault message if ``frame_id`` is not ``frame`` (a leading '/' on either is ignored), else None."""
    if frame_id.lstrip("/") != frame.lstrip("/"):
        return f"wrong frame on {topic}: {frame_id!r}, expected {frame!r}"
    return None


def _norm(v):
    """Euclidean norm of a short vector (plain floats: numpy costs more than the arithmetic here)."""
    return math.sqrt(sum(x * x for x in v))


def check_quat(topic, quat):
    """Fault message if ``quat`` (x, y, z, w) is not a unit quaternion within :data:`QUAT_NORM_TOLERANCE`."""
    n = _norm(quat)
    if not abs(n - 1.0) <= QUAT_NORM_TOLERANCE:
        return (f"{topic}: quaternion norm {n:.6g}, expected a unit quaternion "
                f"(|norm - 1| <= {QUAT_NORM_TOLERANCE:g})")
    return None


def check_jump(topic, previous, stamp, position, quat):
    """Fault message if the pose moved implausibly far since ``previous`` = (stamp, position, quat), else None."""
    t0, p0, q0 = previous
    dt = max(float(stamp) - t0, 0.0)
    d = math.dist(position, p0)  # inf, not OverflowError, for the extreme values a fuzzer sends
    limit = JUMP_MARGIN + JUMP_SPEED * dt
    if d > limit:
        return (f"{topic} jumped {1000 * d:.0f} mm in {1000 * dt:.1f} ms, expected at most {1000 * limit:.0f} mm "
                f"({JUMP_SPEED:g} m/s + {1000 * JUMP_MARGIN:.0f} mm)")
    # angle between unit quaternions; |dot| so that q and -q are the same orientation
    cos_half = min(abs(sum(a * b for a, b in zip(quat, q0))) / (_norm(quat) * _norm(q0)), 1.0)
    angle = 2.0 * math.acos(cos_half)
    limit = JUMP_ANGLE_MARGIN + JUMP_ANGULAR_SPEED * dt
    if angle > limit:
        return (f"{topic} jumped {angle:.2f} rad in {1000 * dt:.1f} ms, expected at most {limit:.2f} rad "
                f"({JUMP_ANGULAR_SPEED:.2f} rad/s + {JUMP_ANGLE_MARGIN:g} rad)")
    return None


def check_finite(topic, *arrays):
    """Fault message if any value is NaN or infinite, else None."""
    for a in arrays:
        values = a if isinstance(a, tuple) else np.ravel(a).tolist()
        if not all(math.isfinite(v) for v in values):
            return f"non-finite value on {topic}"
    return None


def check_force(force, max_force):
    """Stop message if the measured force norm (N) exceeds ``max_force`` (N), else None."""
    n = _norm(force)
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
        s; 0 or None turns the staleness rules off, those on stamps against the clock included (lockstep:
        the simulator waits for us).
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
        self._stamps = {}  # topic -> (newest stamp, arrival time it first came with)
        self._held = {}  # topic -> why its newest message may not be used now (transient)
        self._pose = None  # (stamp, position, quat) of the previous pose

    def start(self, now):
        """Arm the watchdog: clears latched faults and the record of heard topics, stamps and poses."""
        self.started_at = now
        self._latched = None
        self._was_stale = False
        self._last_force = 0.0
        self.last_seen = dict.fromkeys(self.topics)
        self._stamps, self._held, self._pose = {}, {}, None

    def stop(self):
        """Disarm: until the next :meth:`start` stamps and poses are not judged (a simulator reset between two
        runs moves the robot at once; that is not a jump within a run)."""
        self.started_at = None

    def latch(self, action, fault):
        """Latch a fault (``FAULT``) or stop (``STOP``); the first one wins."""
        if self._latched is None:
            self._latched = Verdict(action, fault)
            self.last_fault = fault

    def observe(self, topic, now, frame_id, *arrays, force=None, stamp=None, clock=None, pose=None):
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
        stamp : float, optional
            Header stamp, s (checked for order; against ``clock`` if given).
        clock : float, optional
            The receiver's clock at arrival, s, in the stamps' time base (real time); None: not compared.
        pose : (position (3,), quat_xyzw (4,)), optional
            For the pose topic: the quaternion must be unit, the pose must not jump.
        """
        msg = check_frame(topic, frame_id, self.frame) or check_finite(topic, *arrays)
        if msg is None and pose is not None:
            msg = check_quat(topic, pose[1])
        if msg is None and stamp is not None and self.started_at is not None:
            msg = self._check_stamp(topic, now, float(stamp), clock)
            if msg is None and pose is not None:
                # lockstep (no stale_timeout) is a simulator that waits for us: a feedback set from before its
                # reset can still arrive after the start, and the step to the reset pose is no jump of the arm
                if self._pose is not None and self.stale_timeout:
                    msg = check_jump(topic, self._pose, stamp, *pose)
                self._pose = (float(stamp), tuple(pose[0]), tuple(pose[1]))
        if msg:
            self.latch(FAULT, msg)
            return self._latched
        if force is not None:
            n = _norm(force)
            msg = check_force(force, self.max_force) if self._last_force > self.max_force else None
            self._last_force = n
            if msg:
                self.latch(STOP, msg)
                return self._latched
        self.last_seen[topic] = now
        return None

    def _check_stamp(self, topic, now, stamp, clock):
        """Latched-fault message for a stamp out of order or ahead of the clock; records transient holds."""
        previous = self._stamps.get(topic)
        if previous is not None and stamp < previous[0]:
            return f"stamp on {topic} went back {1000 * (previous[0] - stamp):.1f} ms, expected stamps in order"
        if previous is None or stamp > previous[0]:
            self._stamps[topic] = previous = (stamp, now)
        self._held.pop(topic, None)
        if not self.stale_timeout:
            return None
        limit = 1000 * self.stale_timeout
        if clock is not None and stamp - clock > self.stale_timeout:
            return (f"stamp on {topic} {1000 * (stamp - clock):.0f} ms ahead of the clock, expected at most "
                    f"{limit:.0f} ms (stale_timeout)")
        if clock is not None and now - previous[1] > self.stale_timeout:
            self._held[topic] = (f"stamp on {topic} frozen for {1000 * (now - previous[1]):.0f} ms while "
                                 f"messages arrive, expected a new stamp within {limit:.0f} ms")
        elif clock is not None and clock - stamp > self.stale_timeout:
            self._held[topic] = (f"stamp on {topic} {1000 * (clock - stamp):.0f} ms old, expected at most "
                                 f"{limit:.0f} ms (stale_timeout)")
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
            fault = None
            if stale:
                age = max(now - self.last_seen[k] for k in stale)
                fault = f"stale feedback on {', '.join(stale)} ({1000 * age:.0f} ms old)"
            elif self._held:
                fault = "; ".join(self._held[k] for k in sorted(self._held))
            if fault:
                if not self._was_stale:
                    self.stale_count += 1
                self._was_stale, self.last_fault = True, fault
                return Verdict(ZERO, fault)
        self._was_stale = False
        return Verdict(OK)
