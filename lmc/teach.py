"""``lmc teach``: kinesthetic teaching from a web page.

The simulator (``lmc-sim``) runs in lockstep with a person's hand, ``lmc-handle-teacher`` (a force-limited
spring-damper between a handle target and the robot's handle, :mod:`lmc_sim_bridge.handle_teacher`, answering
every state with one ``teacher_wrench``), and ``lmc-recorder`` writes the bags; each is its own process
over loopback DDS, as in ``lmc record-demos``.
This process serves the page (``viser``, its client served from the installed wheel: nothing is fetched from
the internet) and talks to the nodes as a client:

* the 3-D world, the tool (following ``tcp_pose``) and a handle gizmo: dragging it publishes
  ``teacher/handle``, so the hand pulls the handle toward it; "Let go" releases it;
* the live contact force (``ft_wrench``, red arrow, what the wrist sensor sees) and the hand's force
  (``teacher_wrench``, green), the contact state and the recording state;
* buttons: start / stop a recording (the recorder's ``~/start`` / ``~/stop``; the recorder names the bag
  ``demo_<date>_<time>``), reset the world to the start pose chosen in the list (the sim's ``~/reset``);
  after a recording, the summary of the bag just written.

Bound to 127.0.0.1 unless ``--host`` says otherwise; the address is printed.
"""
from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

import numpy as np

from lmc_msgs_py import names

TEACH_TOPICS = [names.TCP_POSE, names.TCP_TWIST, names.FT_WRENCH, names.JOINT_STATES, names.TEACHER_WRENCH]
"""Recorded by ``lmc teach``: what ``lmc learn`` reads, plus the hand's wrench."""

ARROW_SCALE = 0.005
"""m per N of the force arrows on the page."""

MODES = ("kinesthetic", "teleoperation")
"""How the page's gizmo drives the robot: it *is* the handle (kinesthetic), or it is a master device whose
motion since the clutch moves the handle (teleoperation, relative mapping, no force feedback)."""

MASTER_OFFSET = np.array([-0.2, 0.0, 0.0])
"""m, where the master gizmo is put beside the handle when teleoperation is engaged (to the left of the robot
in the page's view, so that it is clearly not the handle)."""

CONTACT_FORCE = 1.0
"""N of |ft_wrench force| above which the page shows "contact" (the bags' contact fraction uses the same)."""


def start_poses(world, count=2, seed=0):
    """The start poses the page offers: the world's default start, then the scripted teacher's start of
    demonstrations 0 .. count-1 (seed ``seed``), as ``{label: (position (3,), quat_xyzw (4,))}``."""
    from lmc_sim_bridge.teacher import make_teacher
    from lmc_sim_bridge.teaching import demo_rng
    from lmc_sim_bridge.worlds import get_world

    spec = get_world(world)
    poses = {"world start": (np.asarray(spec.start.center, float), np.asarray(spec.start.quat_xyzw, float))}
    for i in range(count):
        p, q = make_teacher(world, i, demo_rng(seed, i)).start_pose
        poses[f"demonstration {i} start"] = (np.asarray(p, float), np.asarray(q, float))
    return poses


def _wxyz(quat_xyzw):
    x, y, z, w = (float(v) for v in quat_xyzw)
    return (w, x, y, z)


def add_world(scene, spec):
    """The world's static bodies on the page (boxes, cylinders, spheres; capsules as cylinders)."""
    for i, b in enumerate(spec.bodies):
        color = tuple(int(255 * c) for c in b.rgba[:3])
        pose = {"position": tuple(b.position), "wxyz": _wxyz(b.quat_xyzw)}
        if b.shape == "box":
            scene.add_box(f"/world/body_{i}", color=color, dimensions=tuple(2 * s for s in b.size), **pose)
        elif b.shape in ("cylinder", "capsule"):
            scene.add_cylinder(f"/world/body_{i}", radius=float(b.size[0]), height=float(b.size[1]),
                               color=color, **pose)
        elif b.shape == "sphere":
            scene.add_icosphere(f"/world/body_{i}", radius=float(b.size[0]), color=color, **pose)
    scene.add_grid("/world/grid", width=1.0, height=1.0, cell_size=0.05, position=(0.6, 0.0, 0.0))


CAMERA_FOV = 0.7
"""rad, vertical field of view of the page's initial camera."""


def camera_pose(spec):
    """The page's initial camera: ``(position (3,), look_at (3,))``, world frame, m. From in front of the
    task (-y side), a little above it, looking at the tool's start with the handle in view."""
    c = np.asarray(spec.start.center, float)
    look = c + np.array([0.0, 0.0, 0.05 + 0.5 * spec.tool.tcp_offset])
    return look + np.array([0.0, -0.95, 0.12]), look


def set_camera(server, spec):
    position, look_at = camera_pose(spec)
    server.initial_camera.position = tuple(position)
    server.initial_camera.look_at = tuple(look_at)
    server.initial_camera.fov = CAMERA_FOV


class Sampler:
    """The newest message of a few fast topics, taken when asked, never in a callback.

    The simulator publishes at 500 Hz; three such topics in rclpy callbacks keep a Python process busy and
    starve the page's server of the GIL (a click then waited ~40 s on a loaded machine). Here a node that no
    executor spins keeps one sample per topic (keep-last 1, in the middleware's own threads) and
    :meth:`take` reads it out.
    """

    def __init__(self, context, topics):
        import rclpy
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        self.node = rclpy.create_node("lmc_teach_sampler", context=context)
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.subs = {t: self.node.create_subscription(kind, t, lambda m: None, qos) for t, kind in topics}
        self.latest = dict.fromkeys(self.subs)

    def take(self, topic):
        """The newest message on ``topic`` so far (None before the first)."""
        sub = self.subs[topic]
        with sub.handle:
            while (got := sub.handle.take_message(sub.msg_type, sub.raw)) is not None:
                self.latest[topic] = got[0]
        return self.latest[topic]

    def close(self):
        self.node.destroy_node()


class TeachPage:
    """The page and its link to the nodes; every callback runs in viser's threads."""

    def __init__(self, server, client, sampler, spec, out, poses, say, mode="kinesthetic"):
        from geometry_msgs.msg import PoseStamped

        if mode not in MODES:
            raise ValueError(f"--mode: expected one of {', '.join(MODES)}, got {mode!r}")
        self.mode = mode
        self.clutch = None  # teleoperation: (master position, handle position) when the mapping was engaged
        self.sampler = sampler
        self.server, self.client, self.spec = server, client, spec
        self.out, self.poses, self.say = out, poses, say
        self.tcp_offset = spec.tool.tcp_offset
        self.recording = None  # the bag's path while recording
        self.holding = False
        self.lock = threading.Lock()
        self.handle_pub = client.node.create_publisher(PoseStamped, names.TEACHER_HANDLE, 10)
        self.hmsg = PoseStamped()
        self.hmsg.header.frame_id = names.WORLD_FRAME
        scene, gui = server.scene, server.gui
        scene.configure_default_lights(cast_shadow=False)  # a browser rendering in software keeps up
        add_world(scene, spec)
        tool = spec.tool
        self.tool = scene.add_frame("/tool", show_axes=False)
        scene.add_icosphere("/tool/tip", radius=tool.radius, color=(220, 120, 40))
        scene.add_cylinder("/tool/shaft", radius=tool.shaft_radius or tool.radius, height=tool.tcp_offset,
                           color=(90, 90, 100), position=(0.0, 0.0, -tool.tcp_offset / 2))
        p0, q0 = poses["world start"]
        self.quat = q0
        self.gizmo = scene.add_transform_controls(
            "/handle", scale=0.12, line_width=4.0, disable_rotations=True, position=tuple(self._handle(p0, q0)))
        self.gizmo.on_update(self._on_drag)
        self.arrows = None
        self._shown = {}  # what the page shows now, rounded (see refresh)
        self._rec_t, self._rec_time, self._rec_contact = None, 0.0, 0.0
        gui.add_markdown("**Teach by demonstration**: drag the handle (the gizmo at the wrist); the hand "
                         "follows it with a soft, force-limited spring. Red: contact force on the tool; "
                         "green: your hand's force. **Teleoperation** (Mode): the gizmo is a master device "
                         "beside the robot; the handle moves as the master moved since the clutch (Reset or "
                         "a Mode change), with the same spring and no force feedback.")
        self.status = gui.add_markdown("starting ...")
        self.start_choice = gui.add_dropdown("Start pose", list(poses), initial_value="world start")
        self.mode_choice = gui.add_dropdown("Mode", list(MODES), initial_value=mode)
        self.mode_choice.on_update(lambda _event: self.set_mode(self.mode_choice.value))
        self.bag_text = None
        self.button("Reset world", self.reset)
        self.button("Let go", self.let_go)
        self.button("Start recording", self.start_recording)
        self.button("Stop recording", self.stop_recording)
        self.bag_text = gui.add_markdown("last bag: none yet")

    def _handle(self, p, q):
        from lmc_msgs_py.rotations import quat_to_matrix

        return np.asarray(p, float) - self.tcp_offset * quat_to_matrix(q)[:, 2]

    # --- inputs from the page -------------------------------------------------------------------------
    def set_mode(self, mode):
        """Switch between kinesthetic teaching and teleoperation; the hand lets go and, for teleoperation,
        the master gizmo is put beside the handle and the mapping engaged there (the clutch)."""
        if mode not in MODES:
            raise ValueError(f"mode: expected one of {', '.join(MODES)}, got {mode!r}")
        self.mode = mode
        self.let_go()
        pose = self.sampler.take("/" + names.TCP_POSE)
        if pose is None:
            return
        from lmc_msgs_py import convert

        p, q = convert.pose_to_numpy(pose)
        h = self._handle(p, q)
        self.gizmo.position = tuple(h + MASTER_OFFSET) if mode == "teleoperation" else tuple(h)
        self.clutch = (h + MASTER_OFFSET, h) if mode == "teleoperation" else None
        self.say(f"[teach] mode {mode}")

    def _on_drag(self, _event):
        p = np.asarray(self.gizmo.position, float)
        if not np.all(np.isfinite(p)):
            return
        from lmc_msgs_py import convert
        from lmc_sim_bridge.handle_teacher import relative_handle_target

        if self.mode == "teleoperation":
            if self.clutch is None:
                return
            p = relative_handle_target(p, *self.clutch)
        self.hmsg.header.stamp = self.client.node.get_clock().now().to_msg()
        convert.fill_pose(self.hmsg, p, self.quat)
        self.handle_pub.publish(self.hmsg)
        self.holding = True

    def call(self, service, timeout=60.0, each=5.0):
        """``(success, message, attempts)`` of a Trigger service, asked again every ``each`` s without an
        answer: on a loaded machine a request or its answer can be lost before discovery completes (the
        callers handle a repeated request: a second ~/start answers "already recording to PATH")."""
        deadline, attempts = time.monotonic() + timeout, 0
        while True:
            attempts += 1
            try:
                ok, msg = self.client.trigger(service, min(each, max(deadline - time.monotonic(), 0.1)))
                return ok, msg, attempts
            except TimeoutError:
                if time.monotonic() >= deadline:
                    raise TimeoutError(f"{service} did not answer in {timeout:g} s") from None

    def let_go(self):
        self.holding = False
        ok, msg, _ = self.call("/lmc_handle_teacher/stop")
        self.say(f"[teach] let go: {msg}")

    def reset(self):
        label = self.start_choice.value
        p, q = self.poses[label]
        self.let_go()
        self.client.set_params("/lmc_sim", {"start_pose": [float(v) for v in (*p, *q)]}, 60.0)
        ok, msg, _ = self.call("/lmc_sim/reset")
        self.quat = q
        h = self._handle(p, q)
        if self.mode == "teleoperation":  # the clutch: the mapping starts again from the reset pose
            self.clutch = (h + MASTER_OFFSET, h)
            self.gizmo.position = tuple(h + MASTER_OFFSET)
        else:
            self.gizmo.position = tuple(h)
        self.say(f"[teach] reset to {label}: {msg}")

    def start_recording(self):
        with self.lock:
            if self.recording is not None:
                return
            # the recorder names the bag (demo_<date>_<time>) and answers its path: no parameter set, whose
            # services a loaded machine can take tens of seconds to discover
            ok, msg, _ = self.call("/lmc_recorder/start")
            if not ok and msg.startswith("already recording to "):  # an earlier request got through
                ok, msg = True, msg[len("already recording to "):]
            if not ok:
                self.say(f"[teach] the recorder refused to start: {msg}")
                return
            self.recording = Path(msg)
            self._rec_time = self._rec_contact = 0.0  # the page's live estimate of the bag's contact fraction
        self.say(f"[teach] recording {self.recording}")

    def stop_recording(self):
        from lmc_msgs_py.bags import bag_info, summary_line

        with self.lock:
            if self.recording is None:
                return
            path, self.recording = self.recording, None
            ok, msg, attempts = self.call("/lmc_recorder/stop")
        if not ok and attempts > 1 and "not recording" in msg:  # an earlier request closed it
            ok = True
        if not ok:
            self.say(f"[teach] the recorder failed to close {path}: {msg}")
            return
        line = summary_line(bag_info(path))
        self.bag_text.content = f"last bag: `{path.name}`  \n{line}"
        self.say(f"[teach] wrote {path}")
        print(line, flush=True)

    def button(self, label, action):
        """A button running ``action``; a node that does not answer is one line on stderr and on the page."""
        def run(_event):
            try:
                action()
            except (RuntimeError, TimeoutError, ValueError, OSError) as exc:
                self.say(f"[teach] {label}: {exc}")
                self.bag_text.content = f"**{label} failed**: {exc}"
        self.server.gui.add_button(label).on_click(run)

    # --- live view -------------------------------------------------------------------------------------
    def refresh(self):
        """Move the tool, the arrows and the status to the newest messages (called ~10 times a second)."""
        from lmc_msgs_py import convert

        pose = self.sampler.take("/" + names.TCP_POSE)
        ft = self.sampler.take("/" + names.FT_WRENCH)
        hand = self.sampler.take("/" + names.TEACHER_WRENCH)
        if pose is None:
            return
        p, q = convert.pose_to_numpy(pose)
        f_env = convert.wrench_to_numpy(ft)[:3] if ft is not None else np.zeros(3)
        f_hand = convert.wrench_to_numpy(hand)[:3] if hand is not None else np.zeros(3)
        h = self._handle(p, q)
        # only what changed visibly is sent: a page rendering in software falls behind a steady stream
        pose_key = tuple(np.round(np.concatenate([p / 5e-4, q / 1e-3])).astype(int))
        if pose_key != self._shown.get("pose"):
            self._shown["pose"] = pose_key
            self.tool.position, self.tool.wxyz = tuple(p), _wxyz(q)
            if not self.holding and self.mode == "kinesthetic":  # the gizmo waits at the handle
                self.gizmo.position = tuple(h)
        points = np.array([[p, p + ARROW_SCALE * f_env], [h, h + ARROW_SCALE * f_hand]])
        arrow_key = tuple(np.round(points.ravel() / 1e-3).astype(int))
        if arrow_key != self._shown.get("arrows"):
            self._shown["arrows"] = arrow_key
            if self.arrows is None:
                self.arrows = self.server.scene.add_arrows(
                    "/arrows", points=points, colors=np.array([[220, 30, 30], [30, 170, 60]]),
                    shaft_radius=0.003, head_radius=0.007, head_length=0.012)
            else:
                self.arrows.points = points
        fn = float(np.linalg.norm(f_env))
        contact = "**contact**" if fn > CONTACT_FORCE else "free"
        t = convert.stamp_to_sec(pose.header.stamp)
        if self.recording and self._rec_t is not None and t > self._rec_t:  # sim time, sampled ~10 Hz
            self._rec_time += t - self._rec_t
            self._rec_contact += (t - self._rec_t) if fn > CONTACT_FORCE else 0.0
        self._rec_t = t
        rec = "not recording"
        if self.recording:
            rec = (f"recording {self.recording.name}: {self._rec_time:.1f} s, contact "
                   f"{100 * self._rec_contact / max(self._rec_time, 1e-9):.0f} %")
        text = (f"{contact}: |F| {fn:.1f} N, hand {np.linalg.norm(f_hand):.1f} N  \n"
                f"tool at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m  \n{rec}  \n"
                f"hand {'holding' if self.holding else 'off'}")
        if text != self._shown.get("text"):
            self._shown["text"] = text
            self.status.content = text


def run_teach(world, out=None, host="127.0.0.1", port=8080, duration=None, log_dir=None, mode="kinesthetic"):
    """Serve the teaching page until Ctrl-C / SIGTERM (or ``duration`` s); returns the bags written."""
    try:
        import viser
    except ImportError:
        raise ValueError("lmc teach serves its page with viser, which is not installed: pip install "
                         "'lmc[teach]' (or pip install viser)") from None

    from lmc.procs import NodeGroup
    from lmc.ros_client import RosClient
    from lmc_sim_bridge.worlds import get_world
    from geometry_msgs.msg import PoseStamped, WrenchStamped

    spec = get_world(world)  # an unknown world: the error lists the worlds, before anything starts
    if mode not in MODES:
        raise ValueError(f"--mode: expected one of {', '.join(MODES)}, got {mode!r}")
    out = Path(out or "lmc-teach-out")
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out: {out} is not a folder; expected a folder for the bags")
    if not 0 <= int(port) <= 65535:
        raise ValueError(f"--port: expected 0 to 65535, got {port}")
    out.mkdir(parents=True, exist_ok=True)
    before = {p.name for p in out.iterdir()}
    log_dir = Path(log_dir) if log_dir else out / ".logs"

    def say(msg):
        print(msg, file=sys.stderr, flush=True)
    poses = start_poses(world)
    with NodeGroup(log_dir=log_dir) as group:
        p0, q0 = poses["world start"]
        # ft_frame world: the page draws the contact force in the world as it arrives
        # lockstep on the hand: the world advances 2 ms per teacher_wrench answering its newest state, so
        # the hand's spring-damper acts on the current state whatever the machine's load (in real time a
        # loaded machine delayed the hand by tens of ms and the damped spring went unstable)
        group.start("sim", "sim", {"world": world, "lockstep": True, "lockstep_topic": names.TEACHER_WRENCH,
                                   "steps_per_command": 2, "ft_frame": "world",
                                   "start_pose": [float(v) for v in (*p0, *q0)]})
        group.start("handle_teacher", "handle_teacher", {"world": world})
        group.start("recorder", "recorder", {"output_dir": str(out.resolve()), "use_sim_time": True,
                                             "topics": TEACH_TOPICS}, name="lmc_recorder")
        client = RosClient("lmc_teach")
        sampler = Sampler(client.context, [("/" + names.TCP_POSE, PoseStamped),
                                           ("/" + names.FT_WRENCH, WrenchStamped),
                                           ("/" + names.TEACHER_WRENCH, WrenchStamped)])
        server = page = None
        try:
            say(f"[teach] starting nodes (logs in {log_dir})")
            client.wait_for(lambda: sampler.take("/" + names.TCP_POSE) is not None, 60.0,
                            "the simulator's first tcp_pose", check=group.check_alive)
            for service in ("/lmc_recorder/start", "/lmc_recorder/stop", "/lmc_sim/reset",
                            "/lmc_handle_teacher/stop"):  # found now, not at the first click
                client.prepare(service, 120.0)
            server = viser.ViserServer(host=host, port=int(port), label="lmc teach", verbose=False)
            set_camera(server, spec)
            page = TeachPage(server, client, sampler, spec, out, poses, say, mode=mode)
            page.reset()  # the robot starts at the world's start pose, not the arm's home pose
            say(f"[teach] open http://{host}:{server.get_port()} in a browser (Ctrl-C to stop)")
            t_end = None if duration is None else time.monotonic() + float(duration)
            while t_end is None or time.monotonic() < t_end:
                group.check_alive()
                page.refresh()
                time.sleep(0.1)  # the page's refresh period
        finally:
            if server is not None:
                if page is not None and page.recording is not None:
                    try:  # the recorder also closes an open bag when it stops
                        page.stop_recording()
                    except (RuntimeError, TimeoutError, ValueError, OSError) as exc:
                        say(f"[teach] closing the open bag: {exc}")
                server.stop()
            sampler.close()
            client.close()
    return sorted(p for p in out.iterdir() if p.name not in before and p.is_dir() and p.name != ".logs")
