"""The simulator's behaviour apart from ROS: what ``lmc-sim`` does with one physics World.

:class:`SimCore` holds

* **real-time pacing**: a physics thread steps the world at ``real_time_factor`` sim seconds per wall second
  (a backlog beyond 0.2 s is forgotten, not raced through) and publishes every ``1 / publish_rate`` s;
* **the job queue**: in real time only the physics thread touches the world; :meth:`SimCore.in_physics`
  hands it work and waits for the answer;
* **lockstep**: the world advances ``steps_per_command`` steps only for an answer to the *newest* published
  state (the answer carries that state's stamp), and only once every robot whose controller is active (and
  every robot in ``lockstep_wait``) has answered it, so exactly one step cycle circulates and a run is
  deterministic, with one controller per robot too;
* **the command-hold state machine**: a robot whose controller went silent for ``command_timeout`` s holds
  its pose until the next command; a teacher_wrench silent as long is let go (zeroed), so a teacher that
  died mid-push leaves no force on the arm;
* **the peak-force filter** (:class:`PeakForce`) and the status of every robot;
* **the command limits**: a wrench_command or teacher_wrench beyond the robot's ``max_command_force`` /
  ``max_command_torque`` (:class:`~lmc_sim_bridge.physics.RobotSpec`) is scaled down to them, counted per
  robot in the status (``clamped_commands``, ``clamped_teacher_wrenches``) and warned about at most once a
  second per robot and input; a twist_command (velocity robots) likewise to ``max_command_speed`` /
  ``max_command_angular_speed`` (``clamped_twist_commands``).

A velocity robot's twist_command (:meth:`SimCore.twist`) is a controller's command like a wrench_command: it
advances the world in lockstep (``lockstep_topic`` ``wrench_command`` = a controller's command), and its
silence makes the robot hold (a zero twist).

Publishing is the caller's: after every state update the core calls ``on_publish(sec, nsec)``, the stamp of
the new state. The sim node turns that into messages; :func:`lmc.bench.trials.run_lockstep` runs the same
lockstep protocol in one process.
"""
from __future__ import annotations

import math
import queue
import threading
import time

from lmc_msgs_py import names
from lmc_msgs_py.frames import sensor_pose_tuple, tcp_world_to_frame_tuple

#: s of sim time a real-time loop may fall behind the wall clock before it forgets the backlog
MAX_BACKLOG = 0.2
#: s the real-time loop sleeps at most while it is ahead of the wall clock
MAX_SLEEP = 0.005
#: s of wall time between two warnings about clamped inputs of one robot and input
CLAMP_WARN_INTERVAL = 1.0


class PeakForce:
    """Largest |force| (N) held for two consecutive samples: a one-sample impact spike of rigid contact is no
    load. :meth:`reset` clears the peak (not the previous sample)."""

    def __init__(self):
        self.peak = 0.0
        self._prev = 0.0

    def update(self, force3):
        """Take one sample (force, N, 3 components); returns the peak so far."""
        f = force3
        fn = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
        self.peak = max(self.peak, min(fn, self._prev))
        self._prev = fn
        return self.peak

    def reset(self):
        self.peak = 0.0


class RobotChannel:
    """What the simulator keeps about one robot besides its physics: command state, dropped messages, peak
    force and the last published pose."""

    def __init__(self, robot):
        self.robot = robot
        self.index = robot.index
        ns = robot.spec.namespace
        self.prefix = f"{ns}/" if ns else ""  # of the robot's topics
        self.active = self.holding = False  # a controller is commanding; the robot holds its pose
        self.last_cmd_wall = 0.0  # perf_counter of the latest wrench_command or teacher_wrench
        self.last_teacher_wall = 0.0  # perf_counter of the latest teacher_wrench
        self.teacher_pushing = False  # the latest teacher_wrench was not zero
        self.dropped = 0
        self.clamped = {names.WRENCH_COMMAND: 0, names.TEACHER_WRENCH: 0,
                        names.TWIST_COMMAND: 0}  # inputs beyond the robot's limits
        self._clamp_warned = {}  # input -> monotonic time of its last warning
        self.peak = PeakForce()  # of |ft_wrench force| since the last reset
        self.last_position = self.last_quat = None

    @property
    def peak_force(self):
        return self.peak.peak

    def count_clamp(self, topic, wrench6, warn):
        """Count one ``topic`` input that was clamped; ``warn`` at most every CLAMP_WARN_INTERVAL s."""
        self.clamped[topic] += 1
        now = time.monotonic()
        if now - self._clamp_warned.get(topic, -math.inf) >= CLAMP_WARN_INTERVAL:
            self._clamp_warned[topic] = now
            spec = self.robot.spec
            f, t = (math.hypot(*(float(v) for v in part)) for part in (wrench6[:3], wrench6[3:]))
            if topic == names.TWIST_COMMAND:
                what = (f"|v| {f:.4g} m/s, |w| {t:.4g} rad/s beyond the robot's limits "
                        f"({spec.max_command_speed:g} m/s, {spec.max_command_angular_speed:g} rad/s)")
            else:
                what = (f"|force| {f:.4g} N, |torque| {t:.4g} N m beyond the robot's limits "
                        f"({spec.max_command_force:g} N, {spec.max_command_torque:g} N m)")
            warn(f"{self.prefix}{topic}: {what}: clamped to them ({self.clamped[topic]} clamped so far, sim "
                 f"t {self.robot.world.t:.3f} s)")

    def observe(self, position, quat_xyzw, wrench):
        """Track a state about to be published (plain floats: TCP position, orientation, measured wrench)."""
        self.peak.update(wrench)
        self.last_position, self.last_quat = position, quat_xyzw


def parse_start_pose(values):
    """The ``start_pose`` parameter as a pose: None for all zeros (each robot's default start), else
    ``[x, y, z, qx, qy, qz, qw]`` with the quaternion normalised. ValueError when not 7 finite numbers or the
    quaternion's norm is below 1e-6."""
    pose = [float(v) for v in values]
    if len(pose) == 7 and not any(abs(v) > 0 for v in pose):
        return None
    big = max((abs(q) for q in pose[3:]), default=0.0)
    # scaled by the largest component first: the norm of a 1e308 quaternion would overflow
    n = big * math.sqrt(sum((q / big) ** 2 for q in pose[3:])) if 0 < big < math.inf else big
    if len(pose) != 7 or not all(math.isfinite(v) for v in pose) or n < 1e-6:
        raise ValueError(f"start_pose: expected 7 numbers x y z qx qy qz qw (finite, quaternion norm > 0), "
                         f"got {pose}")
    return pose[:3] + [q / big / (n / big) for q in pose[3:]]


def parse_start_poses(values, n_robots):
    """The ``start_pose`` parameter for ``n_robots`` robots: 7 numbers (one pose for every robot, see
    :func:`parse_start_pose`) or 7 per robot (all zeros for a robot: its default start).

    Returns
    -------
    None (every robot its default), or a list of one pose (7 floats) or None per robot.

    Raises
    ------
    ValueError
        The wrong count or a bad pose, in one line naming ``start_pose`` (and the robot).
    """
    vals = [float(v) for v in values]
    if len(vals) == 7:
        pose = parse_start_pose(vals)
        return None if pose is None else [pose] * n_robots
    if len(vals) != 7 * n_robots:
        raise ValueError(f"start_pose: expected 7 numbers x y z qx qy qz qw (every robot) or 7 per robot "
                         f"({7 * n_robots} for {n_robots}), got {len(vals)}")
    out = []
    for i in range(n_robots):
        try:
            out.append(parse_start_pose(vals[7 * i:7 * i + 7]))
        except ValueError as exc:
            raise ValueError(f"robot {i}: {exc}") from None
    return None if all(p is None for p in out) else out


FT_FRAMES = ("world", "sensor")
"""What ``ft_wrench`` is expressed in: ``world`` (world axes, torque about the TCP) or ``sensor`` (the robot's
``ft_sensor`` frame, torque about its origin, as an F/T driver publishes it; its pose on ``ft_sensor_pose``)."""

DEFAULT_FT_FRAME = "sensor"
"""The simulator's ``ft_frame`` when none is given (its parameter table and ``lmc record-demos`` read it)."""

#: m between two robot bases below which they are taken to overlap (twice the iiwa base's radius)
MIN_BASE_DISTANCE = 0.3


def parse_ft_frame(value):
    """The ``ft_frame`` setting checked: one of :data:`FT_FRAMES`; ValueError naming it otherwise."""
    if value not in FT_FRAMES:
        raise ValueError(f"ft_frame: expected one of {list(FT_FRAMES)}, got {value!r}")
    return value


def parse_ft_sensor_offset(values, tcp_offset):
    """The ``ft_sensor_offset`` setting as the F/T sensor frame's pose in TCP coordinates.

    Parameters
    ----------
    values : sequence of 7 float
        ``x y z qx qy qz qw``: the sensor frame's origin (m) and orientation in the TCP frame. All zeros:
        where the sensor is mounted, at the flange (``0 0 -tcp_offset``, the TCP's axes: the tool frame is the
        flange frame moved along its z).
    tcp_offset : float
        Flange -> TCP along the tool z, m.

    Returns
    -------
    position : tuple of 3 float
    quat_xyzw : tuple of 4 float
        Normalised.

    Raises
    ------
    ValueError
        Not 7 finite numbers, or a quaternion of norm below 1e-6 (the line names ``ft_sensor_offset``).
    """
    pose = [float(v) for v in values]
    if len(pose) == 7 and not any(abs(v) > 0 for v in pose):
        return (0.0, 0.0, -float(tcp_offset)), (0.0, 0.0, 0.0, 1.0)
    try:
        pose = parse_start_pose(pose)
    except ValueError:
        raise ValueError(f"ft_sensor_offset: expected 7 numbers x y z qx qy qz qw (the sensor frame in the "
                         f"TCP frame; finite, quaternion norm > 0; all zeros = at the flange), got {pose}") \
            from None
    return tuple(pose[:3]), tuple(pose[3:])


def ft_sensor_reading(state, offset_position, offset_quat):
    """What a robot's F/T sensor frame gives for one state: its world pose and the wrench in it.

    Parameters
    ----------
    state : lmc_sim_bridge.physics.RobotState
        ``position_world``, ``quat_xyzw`` (the TCP), ``force_world`` and ``torque_world`` (about the TCP).
    offset_position, offset_quat : tuple
        The sensor frame in TCP coordinates (:func:`parse_ft_sensor_offset`).

    Returns
    -------
    position_s : tuple of 3 float
        Sensor frame origin, world frame, m.
    quat_s : tuple of 4 float
        Sensor frame orientation in the world, (x, y, z, w).
    wrench_s : tuple of 6 float
        Force (N) and torque about the sensor origin (N m), sensor axes.
    """
    wrench = _floats(state.force_world) + _floats(state.torque_world)
    return ft_sensor_frame(_floats(state.position_world), _floats(state.quat_xyzw), wrench, offset_position,
                           offset_quat)


def ft_sensor_frame(position_tcp, quat_tcp, wrench, offset_position, offset_quat):
    """:func:`ft_sensor_reading` of plain floats: the TCP position (3), orientation (4, x y z w) and wrench
    (6: force N world, torque N m about the TCP, world axes) -> (position_s, quat_s, wrench_s) as it
    returns."""
    position_s, quat_s = sensor_pose_tuple(position_tcp, quat_tcp, offset_position, offset_quat)
    wrench_s = tcp_world_to_frame_tuple(wrench[:3], wrench[3:], position_tcp, position_s, quat_s)
    return position_s, quat_s, wrench_s


def _list(v):
    """:func:`_floats` of ``v``, or None."""
    return None if v is None else _floats(v)


def _floats(v):
    """Plain floats of a small vector (``tolist`` for an array: iterating numpy scalars costs ~10x more)."""
    return v.tolist() if hasattr(v, "tolist") else [float(x) for x in v]


def parse_robot_bases(values, n_robots):
    """The ``robot_bases`` setting as one base pose per robot.

    Parameters
    ----------
    values : sequence of float
        ``x y z qx qy qz qw`` of each robot's base in the world, one after the other (7 * n_robots numbers);
        all zeros (any length): every base at the world origin, as one robot has it.
    n_robots : int

    Returns
    -------
    list of (position tuple (3,), quat_xyzw tuple (4,)), or None for the default

    Raises
    ------
    ValueError
        The wrong count, a bad number or quaternion, or two bases closer than :data:`MIN_BASE_DISTANCE`
        (they would overlap); one line naming ``robot_bases``.
    """
    vals = [float(v) for v in values]
    if not any(abs(v) > 0 for v in vals):
        return None
    if len(vals) != 7 * n_robots:
        raise ValueError(f"robot_bases: expected 7 numbers (x y z qx qy qz qw) per robot, {7 * n_robots} for "
                         f"{n_robots} robot(s), got {len(vals)}")
    bases = []
    for i in range(n_robots):
        try:
            pose = parse_start_pose(vals[7 * i:7 * i + 7])
        except ValueError:
            pose = None
        if pose is None:
            raise ValueError(f"robot_bases: robot {i}: expected finite x y z and a quaternion of norm > 0, got "
                             f"{vals[7 * i:7 * i + 7]}")
        bases.append((tuple(pose[:3]), tuple(pose[3:])))
    for i in range(n_robots):
        for j in range(i):
            d = math.dist(bases[i][0], bases[j][0])
            if d < MIN_BASE_DISTANCE:
                raise ValueError(f"robot_bases: robots {j} and {i} are {d:.3g} m apart, they would overlap; "
                                 f"expected bases at least {MIN_BASE_DISTANCE:g} m apart")
    return bases


def lockstep_indices(values, namespaces):
    """The ``lockstep_wait`` setting (robot namespaces; empty strings ignored) as robot indices; ValueError
    naming it for a namespace no robot has."""
    out = []
    for ns in values:
        if ns == "":
            continue
        if ns not in namespaces:
            raise ValueError(f"lockstep_wait: no robot has namespace {ns!r}; robots: {', '.join(namespaces)}")
        out.append(list(namespaces).index(ns))
    return out


def _check_settings(steps_per_command, lockstep_topic, command_timeout, real_time_factor, publish_rate):
    """ValueError naming the first setting of :class:`SimCore` that cannot work."""
    def finite(v):
        return isinstance(v, (int, float)) and math.isfinite(v)
    if not (isinstance(steps_per_command, int) and steps_per_command >= 1):
        raise ValueError(f"steps_per_command: expected an integer >= 1, got {steps_per_command!r}")
    if lockstep_topic not in (names.WRENCH_COMMAND, names.TEACHER_WRENCH):
        raise ValueError(f"lockstep_topic: expected {names.WRENCH_COMMAND!r} or {names.TEACHER_WRENCH!r}, "
                         f"got {lockstep_topic!r}")
    for name, v, least in (("command_timeout", command_timeout, "> 0"), ("publish_rate", publish_rate, "> 0"),
                           ("real_time_factor", real_time_factor, ">= 0")):
        if not (finite(v) and (v >= 0 if least == ">= 0" else v > 0)):
            raise ValueError(f"{name}: expected a finite number {least}, got {v!r}")


class SimCore:
    """One world stepped in real time or in lockstep; see the module docstring.

    Parameters
    ----------
    world : lmc_sim_bridge.physics.World
        :meth:`close` closes it.
    lockstep : bool
        Advance only on answers to the newest state (:meth:`command`, :meth:`teacher`), else real time.
    steps_per_command : int
        Physics steps per lockstep answer.
    lockstep_topic : str
        Which input advances the world in lockstep: ``names.WRENCH_COMMAND`` (a controller) or
        ``names.TEACHER_WRENCH`` (the teacher, for recording).
    command_timeout : float
        s without a wrench_command (while a controller was active) before the robot holds its pose, and
        without a teacher_wrench (while it was not zero) before it is zeroed (real time).
    real_time_factor : float
        Sim seconds per wall second in real time; 0 = as fast as possible.
    publish_rate : float
        Hz of sim time between publications in real time.
    on_publish : callable (sec, nsec) -> None
        Called after every state update with the state's stamp.
    warn : callable (str) -> None
        Told when a robot starts holding, and (throttled) when an input is clamped.
    lockstep_wait : iterable of int
        Robots (indices) whose controller's answer the world waits for in lockstep even before their first
        command: with one controller per robot the first step then does not depend on which one starts
        first.
    """

    def __init__(self, world, *, lockstep=False, steps_per_command=2, lockstep_topic=names.WRENCH_COMMAND,
                 command_timeout=0.1, real_time_factor=1.0, publish_rate=500.0, on_publish=None, warn=None,
                 lockstep_wait=()):
        _check_settings(steps_per_command, lockstep_topic, command_timeout, real_time_factor, publish_rate)
        self.world = world
        self.channels = [RobotChannel(r) for r in world.robots]
        self.lockstep = bool(lockstep)
        self.steps_per_command = int(steps_per_command)
        self.lockstep_topic = lockstep_topic
        self.command_timeout = float(command_timeout)
        self.real_time_factor = float(real_time_factor)
        self.publish_rate = float(publish_rate)
        self.on_publish = on_publish or (lambda sec, nsec: None)
        self.warn = warn or (lambda text: None)
        self.jobs = queue.Queue()  # real time: work the physics thread does between steps
        self.last_pub_ns = None  # stamp of the newest published state
        self.lockstep_wait = {int(i) for i in lockstep_wait}
        bad = sorted(i for i in self.lockstep_wait if not 0 <= i < len(self.channels))
        if bad:
            raise ValueError(f"lockstep_wait: robot {bad[0]} does not exist; expected indices below "
                             f"{len(self.channels)}")
        self._answered = set()  # robots whose controller answered the newest state
        self.running = False
        self.thread = None

    # --- running ----------------------------------------------------------------------------------------
    def start(self, ok=lambda: True):
        """Publish the first state; in real time start the physics thread (it runs while ``ok()``)."""
        self.running = True
        self.publish_all()
        if not self.lockstep:
            self.thread = threading.Thread(target=self._real_time_loop, args=(ok,), daemon=True)
            self.thread.start()

    def _real_time_loop(self, ok):
        """The physics thread (real-time mode): it alone touches the world; callbacks leave it work."""
        dt, rtf = self.world.dt, self.real_time_factor
        pub_every = max(1, round(1.0 / (self.publish_rate * dt)))
        wall0, sim0, k = time.perf_counter(), self.world.t, 0
        while self.running and ok():
            while not self.jobs.empty():
                self.jobs.get_nowait()()
            if rtf > 0:
                ahead = (self.world.t - sim0) / rtf - (time.perf_counter() - wall0)
                if ahead > 0:
                    time.sleep(min(ahead, MAX_SLEEP))
                    continue
                if ahead < -MAX_BACKLOG:  # cannot keep up: forget the backlog instead of racing
                    wall0 += -MAX_BACKLOG - ahead
            self._check_command_timeouts()
            self.world.step(1)
            k += 1
            if k % pub_every == 0:
                self.publish_all()

    def in_physics(self, fn, timeout=30.0):
        """Run ``fn()`` where the world may be touched: at once in lockstep, else in the physics thread."""
        if self.lockstep:
            return fn()
        done, box = threading.Event(), {}

        def job():
            try:
                box["value"] = fn()
            except Exception as exc:  # handed back to the caller
                box["error"] = exc
            done.set()
        self.jobs.put(job)
        if not done.wait(timeout):
            raise TimeoutError("physics thread did not answer")
        if "error" in box:
            raise box["error"]
        return box.get("value")

    def close(self):
        """Stop the physics thread and close the world."""
        self.running = False
        if self.thread is not None:
            self.thread.join(timeout=1.0)
        self.world.close()

    # --- inputs -----------------------------------------------------------------------------------------
    def command(self, i, wrench6, stamp_ns):
        """A wrench_command (world frame, checked finite) for robot ``i``, answering the state stamped
        ``stamp_ns`` (None: answers no state); held until the next one, clamped to the robot's limits."""
        self._controller_command(i, names.WRENCH_COMMAND, self.channels[i].robot.set_wrench_command, wrench6,
                                 stamp_ns)

    def twist(self, i, twist6, stamp_ns):
        """A twist_command (world frame, at the TCP, checked finite) for velocity robot ``i``, answering the
        state stamped ``stamp_ns`` (None: answers no state); held until the next one, clamped to the robot's
        speed limits. In lockstep it advances the world as a wrench_command does (a controller's command)."""
        self._controller_command(i, names.TWIST_COMMAND, self.channels[i].robot.set_twist_command, twist6,
                                 stamp_ns)

    def _controller_command(self, i, topic, setter, value, stamp_ns):
        ch = self.channels[i]
        if setter(value):  # True: clamped
            ch.count_clamp(topic, value, self.warn)
        ch.last_cmd_wall = time.perf_counter()
        ch.active = True
        if ch.holding:
            self.in_physics(lambda: ch.robot.hold(False))
            ch.holding = False
        self._lockstep_tick(names.WRENCH_COMMAND, stamp_ns, i)

    def teacher(self, i, wrench6, stamp_ns):
        """A teacher_wrench (world frame, checked finite) for robot ``i``, answering the state
        ``stamp_ns``; held until the next one, clamped to the robot's limits."""
        ch = self.channels[i]
        if ch.robot.set_teacher_wrench(wrench6):
            ch.count_clamp(names.TEACHER_WRENCH, wrench6, self.warn)
        ch.last_cmd_wall = ch.last_teacher_wall = time.perf_counter()
        ch.teacher_pushing = any(wrench6)
        self._lockstep_tick(names.TEACHER_WRENCH, stamp_ns, i)

    def _lockstep_tick(self, topic, stamp_ns, i):
        """Lockstep: advance once the newest published state has been answered by robot ``i`` and by every
        other robot whose controller is active (or that is in ``lockstep_wait``). Answers to an older or
        repeated state (e.g. after an idle re-publish) set the command but do not step."""
        if self.lockstep and topic == self.lockstep_topic and stamp_ns == self.last_pub_ns:
            self._answered.add(i)
            if topic == names.WRENCH_COMMAND:
                waiting = {ch.index for ch in self.channels if ch.active} | self.lockstep_wait
                if not waiting <= self._answered:
                    return
            self.world.step(self.steps_per_command)
            self.publish_all()

    def _check_command_timeouts(self):
        now = time.perf_counter()
        for ch in self.channels:
            if ch.active and not ch.holding and now - ch.last_cmd_wall > self.command_timeout:
                ch.robot.set_wrench_command([0.0] * 6)
                ch.robot.hold(True)
                ch.holding = True
                ch.active = False
                topic = names.TWIST_COMMAND if ch.robot.velocity_mode else names.WRENCH_COMMAND
                self.warn(f"{ch.prefix}{topic} silent for > {self.command_timeout} s: holding the pose")
            if ch.teacher_pushing and now - ch.last_teacher_wall > self.command_timeout:
                ch.robot.set_teacher_wrench([0.0] * 6)
                ch.teacher_pushing = False
                self.warn(f"{ch.prefix}teacher_wrench silent for > {self.command_timeout} s: let go (zero "
                          "wrench) until the next one")

    def publish_if_idle(self, idle=0.2):
        """Re-publish the state when no robot got an input for ``idle`` s (lockstep: a controller can start
        from the state without a command)."""
        now = time.perf_counter()
        if all(now - ch.last_cmd_wall > idle for ch in self.channels):
            self.publish_all()

    # --- outputs ----------------------------------------------------------------------------------------
    def publish_all(self):
        """Stamp the current state, track it (peak force, pose) and hand it to ``on_publish``."""
        t = self.world.t
        sec = int(t)
        nsec = int(round((t - sec) * 1e9))
        if nsec >= 1_000_000_000:
            sec, nsec = sec + 1, nsec - 1_000_000_000
        stamp = sec * 1_000_000_000 + nsec
        if stamp != self.last_pub_ns:  # a new state: nobody has answered it yet (a re-publish keeps the answers)
            self._answered = set()
        self.last_pub_ns = stamp
        for ch in self.channels:
            p, quat, _, _, wrench, _, _ = ch.robot.feedback()
            ch.observe(p, quat, wrench)
        self.on_publish(sec, nsec)

    def status(self):
        """The ``sim_status`` dict: sim time, the wall clock it was read at (``wall_time``, s since the epoch:
        a subscriber judges the pacing without its own delivery delays), world and its builder parameters, and
        per robot (namespace, "/" for none) its state, its dropped messages and its clamped inputs."""
        def robot(ch):
            return {"controller_active": ch.active, "holding": ch.holding, "dropped_messages": ch.dropped,
                    "command_interface": ch.robot.spec.command_interface,
                    "clamped_commands": ch.clamped[names.WRENCH_COMMAND],
                    "clamped_twist_commands": ch.clamped[names.TWIST_COMMAND],
                    "clamped_teacher_wrenches": ch.clamped[names.TEACHER_WRENCH],
                    "peak_force": ch.peak_force, "tcp_position": _list(ch.last_position),
                    "tcp_quat_xyzw": _list(ch.last_quat)}
        return {"t": self.world.t, "wall_time": time.time(), "world": self.world.spec.name,
                "world_params": dict(self.world.spec.params or {}),
                "robots": {ch.prefix.rstrip("/") or "/": robot(ch) for ch in self.channels}}

    def reset(self, pose=None):
        """Every robot to ``pose`` (see :func:`parse_start_pose`; None: each robot's default start; a list of
        one pose or None per robot: :func:`parse_start_poses`), commands cleared, not holding, peak force
        cleared; publishes the new state. Returns the sim time.
        ValueError / RuntimeError / TimeoutError when it fails (e.g. an unreachable pose)."""
        def reset_all():
            self.reset_robots(pose)
            self.publish_all()
            return self.world.t
        return self.in_physics(reset_all)

    def reset_robots(self, pose=None):
        """:meth:`reset` without publishing, where the caller may touch the world (before :meth:`start`, or
        through :meth:`in_physics`)."""
        per_robot = pose is not None and not isinstance(pose[0], (int, float))
        for ch in self.channels:
            mine = pose[ch.index] if per_robot else pose
            position, quat = (mine[:3], mine[3:]) if mine is not None else ch.robot.default_start_pose()
            ch.robot.set_wrench_command([0.0] * 6)
            ch.robot.set_teacher_wrench([0.0] * 6)
            ch.robot.hold(False)
            ch.active = ch.holding = ch.teacher_pushing = False
            ch.peak.reset()
            ch.robot.reset(position, quat)
