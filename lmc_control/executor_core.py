"""The executor's logic without ROS: watchdog + phase runner + run state, driven by plain calls.

``lmc_control.nodes.executor_node`` is a thin rclpy shell around :class:`ExecutorCore`; an in-process
benchmark can drive the same object directly with the simulator's numbers and get the same wrenches.

Run states (``ExecutorCore.state``): ``idle`` (not started), ``waiting`` (started, not all feedback heard
yet), ``running``, ``done`` (the last phase ended; the equilibrium is held), ``fault`` (latched: bad or
missing feedback), ``stopped`` (by request or because the measured force passed ``max_force``). Every state
other than ``running``/``done`` commands a zero wrench, and so does stale feedback. The feedback rules are
:class:`~lmc_control.safety.Watchdog`'s; a controller that fails on numbers anyway (an error it raises)
faults the run with its message instead of ending the process.

``command_interface``: ``wrench`` (the default) commands the controllers' wrench (eq. 2.3 through eq. 2.5);
``velocity`` turns the same wrench into the twist of eq. 2.4 (:func:`lmc_control.velocity.velocity_reference`,
every phase's damping must then be positive definite), for a robot that takes velocity commands. The safe
command is the zero of whichever it is (a zero twist holds a velocity-controlled robot still); the fail-safe
rules do not change.
"""
from __future__ import annotations

import time

import numpy as np

from lmc_control.execution import parse_overrides
from lmc_control.runner import PolicyRunner
from lmc_control.safety import FAULT, OK, STOP, ZERO, Watchdog
from lmc_control.velocity import check_damping, check_interface, controller_damping, velocity_reference
from lmc_msgs_py.frames import (FramePoses, centre_offset, command_at_tcp, state_at_centre,
                                 wrench_to_tcp_world)
from lmc_msgs_py.rotations import quat_to_matrix
from lmc_msgs_py.names import FT_WRENCH, TCP_POSE, TCP_TWIST, WORLD_FRAME
from lmc_msgs_py.policy import load_policy

FEEDBACK_TOPICS = (TCP_POSE, TCP_TWIST, FT_WRENCH)
ZERO_WRENCH = np.zeros(6)

SETTINGS = {
    "policy": ("", "path of the lmc-policy/1 YAML file"),
    "rate": (500.0, "control rate in real time, Hz"),
    "max_force": (50.0, "measured force norm that stops execution, N"),
    "stale_timeout": (0.05, "feedback (arrival or stamp) older than this, or stamps ahead by more -> zero, s"),
    "startup_timeout": (1.0, "no message on a feedback topic this long after start -> fault, s"),
    "frame": (WORLD_FRAME, "required header.frame_id of all feedback"),
    "lockstep": (False, "one update and one wrench_command per complete feedback set"),
    "execution": ("", "YAML mapping overriding the policy's execution settings, e.g. '{leash: 0.01}'"),
    "command_interface": ("wrench", "what the robot takes: wrench (wrench_command, eq. 2.3) or velocity "
                                    "(twist_command, eq. 2.4; every phase's damping positive definite)"),
    "wrist_offset": ([0.0, 0.0, 0.0], "TCP -> wrist (flange, F/T sensor origin) in the tool frame, x y z m, for "
                                      "a policy whose centre_of_compliance is wrist; all zeros = the origin of "
                                      "ft_wrench's frame (its pose on ft_sensor_pose)"),
}
"""The executor node's parameters, ``name: (default, description)``: what :meth:`ExecutorCore.from_settings`
takes (``rate`` and ``lockstep`` are the node's, checked here too)."""


def policy_centre(policy, wrist_offset=None):
    """The one centre of compliance of a policy's phases and the checked wrist offset.

    Parameters
    ----------
    policy : dict
        A validated lmc-policy/1 dict.
    wrist_offset : sequence of 3 floats, optional
        TCP -> wrist, tool frame, m.

    Returns
    -------
    centre : str or tuple
        ``"tooltip"``, ``"wrist"`` or the offset (3 floats, m, tool frame).
    wrist_offset : array, shape (3,), or None

    Raises
    ------
    ValueError
        Phases with different centres (one run moves one point), or a bad ``wrist_offset``.
    """
    centres = []
    for ph in policy["phases"]:
        c = ph.get("centre_of_compliance", "tooltip")
        c = c if isinstance(c, str) else tuple(float(v) for v in c)
        if c not in centres:
            centres.append(c)
    if len(centres) > 1:
        raise ValueError(f"centre_of_compliance: expected one centre for all phases, got {centres}")
    if wrist_offset is not None:
        wrist_offset = centre_offset("wrist", wrist_offset)
    return centres[0], wrist_offset


class ExecutorCore:
    """Supervises a :class:`~lmc_control.runner.PolicyRunner` with a :class:`~lmc_control.safety.Watchdog`.

    Parameters
    ----------
    policy : dict
        A validated lmc-policy/1 dict.
    max_force : float
        N, measured force norm that stops execution.
    stale_timeout : float
        s. In real time: feedback older than this (arrival time) -> zero wrench. In lockstep: the stamps of
        one feedback set further apart than this (sim time) -> zero wrench.
    startup_timeout : float
        s after :meth:`start` by which every feedback topic must have been heard.
    frame : str
        Required frame of every feedback message.
    lockstep : bool
        Staleness judged by stamps within a feedback set, not by arrival time.
    controller_factory : callable, optional
        Phase controller factory (default by phase kind); see PolicyRunner.
    command_interface : {"wrench", "velocity"}
        What :meth:`step` returns: the wrench, or the twist of eq. 2.4 (ValueError naming the phase's damping
        when it is not positive definite).
    warn : callable (str) -> None, optional
        Told (at most once a second) when an ft_wrench sample is skipped for a frame without a known pose.
    **overrides
        Execution settings for every phase (``lmc_control.execution.DEFAULT_EXECUTION`` keys).

    Notes
    -----
    The ft_wrench may come in ``frame`` (world axes, torque about the TCP, as the simulator publishes it by
    default) or in any frame whose world pose the core is fed (:meth:`feed_frame_pose`, e.g. an F/T sensor's
    frame from ``ft_sensor_pose``): it is then expressed in world axes about the TCP at each :meth:`step`
    (:func:`lmc_msgs_py.frames.wrench_to_tcp_world`) with the frame's pose of the wrench's stamp (the newest
    one if that stamp is not kept). A sample in a frame without a pose is skipped and counted
    (``skipped_wrenches`` in the status): the step commands zero. The over-force rule reads the force norm,
    the same in every frame.
    """

    def __init__(self, policy, *, max_force=50.0, stale_timeout=0.05, startup_timeout=1.0, frame="world",
                 lockstep=False, controller_factory=None, command_interface="wrench", warn=None,
                 wrist_offset=None, **overrides):
        self.runner = PolicyRunner(policy, controller_factory, **overrides)
        self.centre, self.wrist_offset = policy_centre(policy, wrist_offset)
        self.command_interface = check_interface(command_interface)
        self._damping = None  # per phase (D_f, D_o), checked positive definite, in velocity mode
        if command_interface == "velocity":
            self._damping = []
            for i, c in enumerate(self.runner.controllers):
                d_f, d_o = controller_damping(c)
                self._damping.append((check_damping(d_f, f"phases[{i}].translation.damping"),
                                      check_damping(d_o, f"phases[{i}].rotation.damping")))
        self.lockstep = bool(lockstep)
        self.stale_timeout = stale_timeout
        self.watchdog = Watchdog(FEEDBACK_TOPICS, 0.0 if lockstep else stale_timeout, startup_timeout,
                                 max_force, frame)
        self.state = "idle"
        self.holding = False  # the last step commanded zero because of stale feedback
        self.feedback = dict.fromkeys(FEEDBACK_TOPICS)  # topic -> (stamp, a, b)
        self._fresh = set()
        self.frames = FramePoses()  # world poses of the frames a wrench may come in
        self.wrench_frame = frame  # frame of the newest ft_wrench
        self.skipped_wrenches = 0
        self.warn = warn or (lambda text: None)
        self._warned_at = None

    @property
    def last_fault(self):
        return self.watchdog.last_fault

    @classmethod
    def from_settings(cls, settings, warn=None):
        """The core the executor node's parameters describe, its policy loaded from the file they name.

        Parameters
        ----------
        settings : dict
            ``policy`` (path), ``rate`` (Hz, only checked here), ``max_force``, ``stale_timeout``,
            ``startup_timeout``, ``frame``, ``lockstep``, ``execution`` (YAML overrides, see
            :func:`~lmc_control.execution.parse_overrides`) and ``command_interface`` (default wrench).
        warn : callable (str) -> None, optional
            As the constructor's.

        Raises
        ------
        ValueError
            Whatever went wrong, in one line that names the policy file (also for an error that is not a
            ValueError, e.g. a MemoryError while reading: its type is named then).
        """
        path = str(settings.get("policy") or "")
        try:
            if not path:
                raise ValueError("policy: parameter not set (path of an lmc-policy/1 file)")
            if not settings["rate"] > 0 or not settings["max_force"] > 0 or settings["stale_timeout"] < 0:
                raise ValueError("rate and max_force must be > 0, stale_timeout >= 0")
            overrides = parse_overrides(settings["execution"])
            wrist = [float(v) for v in settings.get("wrist_offset") or []]
            if len(wrist) != 3:
                raise ValueError(f"wrist_offset: expected 3 numbers x y z (m, tool frame), got {wrist}")
            wrist = wrist if any(wrist) else None
            return cls(load_policy(path), max_force=settings["max_force"], stale_timeout=settings["stale_timeout"],
                       startup_timeout=settings["startup_timeout"], frame=settings["frame"],
                       lockstep=settings["lockstep"], wrist_offset=wrist,
                       command_interface=settings.get("command_interface", "wrench"), warn=warn, **overrides)
        except Exception as exc:  # noqa: BLE001 -- any failure is a refusal that names the file
            text = " ".join(str(exc).split())
            if not isinstance(exc, ValueError):  # YAMLError, MemoryError, RecursionError, ...
                text = f"{type(exc).__name__}: {text}" if text else type(exc).__name__
            if not path or path not in text:
                text = f"{path or '(no policy)'}: {text}"
            raise ValueError(text) from None

    def start(self, now):
        """Begin (again) from phase 0 at the next feedback; ``now`` monotonic s."""
        self.watchdog.start(now)
        self.feedback = dict.fromkeys(FEEDBACK_TOPICS)
        self._fresh.clear()
        self.skipped_wrenches = 0
        self.state = "waiting"

    def stop(self, fault=None):
        """Stop commanding (zero wrench); ``fault`` is recorded as the last fault if given."""
        if fault:
            self.watchdog.last_fault = fault
        self.watchdog.stop()
        self.state = "stopped"

    def feed(self, topic, now, frame_id, stamp, a, b, clock=None):
        """One feedback message.

        Parameters
        ----------
        topic : str
            ``TCP_POSE`` (a = position (3,), b = quat_xyzw (4,)), ``TCP_TWIST`` (linear, angular velocity,
            world) or ``FT_WRENCH`` (force, torque: world axes about the TCP when ``frame_id`` is the core's
            ``frame``, else in ``frame_id`` about its origin; see the class notes).
        now : float
            Arrival time, monotonic s.
        frame_id : str
        stamp : float
            Header stamp, s.
        clock : float, optional
            The node's clock at arrival, s (real time: stamps are judged against it); None in lockstep.
        """
        if topic == FT_WRENCH:  # its frame is resolved at the step; the force norm is the same in any frame
            self.wrench_frame = frame_id
            frame_id = self.watchdog.frame
        # the watchdog takes the numbers as they came (plain floats from the node are cheapest to check)
        self.watchdog.observe(topic, now, frame_id, a, b, force=a if topic == FT_WRENCH else None, stamp=stamp,
                              clock=clock, pose=(a, b) if topic == TCP_POSE else None)
        self.feedback[topic] = (float(stamp), np.asarray(a, dtype=float), np.asarray(b, dtype=float))
        self._fresh.add(topic)

    def refuse(self, topic, why):
        """A feedback message that could not be read at all (``why``): a latched fault naming ``topic``."""
        self.watchdog.latch(FAULT, f"unreadable message on {topic}: {why}")

    def feed_frame_pose(self, frame, stamp, position, quat_xyzw, frame_id=WORLD_FRAME):
        """The world pose of ``frame`` (e.g. ``robot1/ft_sensor`` from ``robot1/ft_sensor_pose``) at ``stamp``
        (s); a pose not in the world frame (``frame_id``, its header's) or not finite is ignored: the wrench in
        ``frame`` stays without a pose and is skipped."""
        position, quat = np.asarray(position, dtype=float), np.asarray(quat_xyzw, dtype=float)
        if (frame_id.lstrip("/") == self.watchdog.frame.lstrip("/") and np.all(np.isfinite(position))
                and np.all(np.isfinite(quat)) and np.linalg.norm(quat) > 1e-6):
            self.frames.update(frame, stamp, position, quat)

    def _in_frame(self):
        return self.wrench_frame.lstrip("/") == self.watchdog.frame.lstrip("/")

    def set_complete(self):
        """True once every feedback topic has a message newer than the last :meth:`step` (lockstep trigger),
        all of one stamp (one state of the robot: a state sent again while the next one arrives must not mix
        with it; stamps further apart than ``stale_timeout`` complete the set, and :meth:`step` then refuses
        it naming the gap), and, for a wrench in a frame whose pose is known, that frame's pose of the
        wrench's stamp."""
        if len(self._fresh) != len(FEEDBACK_TOPICS):
            return False
        stamps = [self.feedback[t][0] for t in FEEDBACK_TOPICS]
        if 1e-9 < max(stamps) - min(stamps) <= (self.stale_timeout or 0.0):
            return False  # parts of two consecutive states: the rest of the newer one is on its way
        if self._in_frame() or not self.frames.knows(self.wrench_frame):
            return True
        return self.frames.has_stamp(self.wrench_frame, self.feedback[FT_WRENCH][0])

    def _wrench_tcp_world(self, position_tcp):
        """(force, torque) of the newest ft_wrench in world axes about the TCP; None when its frame has no
        pose (counted, told)."""
        stamp, force, torque = self.feedback[FT_WRENCH]
        if self._in_frame():
            return force, torque
        pose = self.frames.pose(self.wrench_frame, stamp)
        if pose is None:
            self.skipped_wrenches += 1
            now = time.monotonic()
            if self._warned_at is None or now - self._warned_at >= 1.0:
                self._warned_at = now
                frame = self.wrench_frame[:60]
                self.warn(f"ft_wrench in frame {frame!r} skipped ({self.skipped_wrenches} so far): no pose of "
                          f"that frame; expected {self.watchdog.frame!r} or a frame whose world pose arrives "
                          f"(e.g. on ft_sensor_pose)")
            return None
        w = wrench_to_tcp_world(np.concatenate([force, torque]), pose[0], pose[1], position_tcp)
        return w[:3], w[3:]

    def _centre_tool(self, position_tcp, quat_tcp):
        """TCP -> centre of compliance, tool frame (m); None when the wrist is asked for and not known."""
        if self.centre != "wrist" or self.wrist_offset is not None:
            return centre_offset(self.centre, self.wrist_offset)
        if self._in_frame() or not self.frames.knows(self.wrench_frame):
            return None
        pose = self.frames.pose(self.wrench_frame, self.feedback[FT_WRENCH][0])
        if pose is None:
            return None
        return quat_to_matrix(np.asarray(quat_tcp, float)).T @ (np.asarray(pose[0], float) - position_tcp)

    def _verdict(self, now):
        v = self.watchdog.check(now)
        if v.action == OK and self.lockstep and self.stale_timeout:
            stamps = [fb[0] for fb in self.feedback.values()]
            if max(stamps) - min(stamps) > self.stale_timeout:
                self.watchdog.last_fault = f"feedback stamps {1000 * (max(stamps) - min(stamps)):.0f} ms apart"
                return v._replace(action=ZERO, fault=self.watchdog.last_fault)
        return v

    def supervise(self, now):
        """Apply latched watchdog verdicts (e.g. "no messages on ...") to the state without a control update."""
        if self.state in ("waiting", "running", "done"):
            v = self.watchdog.check(now)
            if v.action in (STOP, FAULT):
                self.state = "stopped" if v.action == STOP else "fault"

    def step(self, now, t=None):
        """One control update; returns the command (shape (6,), world, at the TCP): the wrench (N, N m), or
        in velocity mode the twist (m/s, rad/s). Zero whenever the run may not command.

        Parameters
        ----------
        now : float
            Monotonic s (watchdog clock).
        t : float, optional
            Controller time, s; default the newest ``tcp_pose`` stamp.
        """
        self._fresh.clear()
        self.holding = False
        if self.state not in ("waiting", "running", "done"):
            return ZERO_WRENCH.copy()
        v = self._verdict(now)
        if v.action in (STOP, FAULT):
            self.state = "stopped" if v.action == STOP else "fault"
            return ZERO_WRENCH.copy()
        if v.action != OK:  # WAIT or ZERO
            self.holding = v.action == ZERO
            return ZERO_WRENCH.copy()
        stamp, position, quat = self.feedback[TCP_POSE]
        _, lin, ang = self.feedback[TCP_TWIST]
        wrench = self._wrench_tcp_world(position)
        if wrench is None:  # skipped: nothing to act on
            self.holding = True
            return ZERO_WRENCH.copy()
        force, torque = wrench
        t = stamp if t is None else float(t)
        r_tool = self._centre_tool(position, quat)
        if r_tool is None:
            self.watchdog.latch(FAULT, "centre_of_compliance 'wrist': the wrist's pose is not known; expected "
                                       "the executor's wrist_offset or ft_wrench in the F/T sensor frame with "
                                       "its pose (ft_sensor_pose)")
            self.state = "fault"
            return ZERO_WRENCH.copy()
        try:
            # the controllers act on the centre of compliance; the robot takes the command at the TCP
            p_c, lin_c, torque_c = state_at_centre(position, quat, lin, ang, force, torque, r_tool)
            if self.state == "waiting":
                self.runner.reset(p_c, quat, t)
                self.state = "running"
            w = self.runner.update(t, p_c, quat, lin_c, ang, force, torque_c)
            if self._damping is not None:
                w = velocity_reference(w, lin_c, ang, force, torque_c, *self._damping[self.runner.phase])
            w = command_at_tcp(w, quat, r_tool, "wrench" if self._damping is None else "twist")
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            self.watchdog.latch(FAULT, f"controller failed: {exc}")
            self.state = "fault"
            return ZERO_WRENCH.copy()
        if not np.all(np.isfinite(w)):
            what = "wrench" if self._damping is None else "twist"
            self.watchdog.latch(FAULT, f"controller commanded a non-finite {what} {np.round(w, 3).tolist()}")
            self.state = "fault"
            return ZERO_WRENCH.copy()
        if self.runner.done:
            self.state = "done"
        return w

    def status(self):
        """Plain dict for the status topic.

        Keys: ``state`` (run state), ``command_interface`` (wrench or velocity), ``phase`` (index),
        ``phase_name``, ``time_in_phase`` (s), ``last_fault`` (str or None, kept after a transient fault),
        ``holding`` (zero command now because of stale feedback), ``reason`` (why the phase ended),
        ``saturated``, ``stale_count``, ``skipped_wrenches`` (ft_wrench samples in a frame without a pose),
        ``switches`` (phase changes since the start, int) and
        ``last_switch`` (``{"t": s, "from": phase, "to": phase, "source": "filter" | "sequence" | "fallback" |
        "resume"}`` or None; see :class:`~lmc_control.runner.PolicyRunner`).
        """
        r = self.runner
        last = r.last_switch
        return {"state": self.state, "command_interface": self.command_interface, "phase": r.phase,
                "phase_name": r.phase_name,
                "time_in_phase": round(float(r.phase_time), 4), "last_fault": self.last_fault,
                "reason": r.current.reason if self.state in ("running", "done") else None,
                "holding": self.holding, "saturated": bool(getattr(r.current, "saturated", False)),
                "stale_count": self.watchdog.stale_count, "skipped_wrenches": self.skipped_wrenches,
                "switches": len(r.switches),
                "last_switch": None if last is None else {"t": round(float(last["t"]), 4),
                                                          "from": int(last["from"]), "to": int(last["to"]),
                                                          "source": last["source"]}}

