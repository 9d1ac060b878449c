"""``lmc watch``: a read-only live view of any run, in the browser.

The same page as ``lmc teach`` without the handle or the buttons: the world in 3-D, the tool following
``tcp_pose``, its recent path, the contact force (``ft_wrench`` in whatever frame it arrives, moved to world
axes with the frame's pose, :mod:`lmc_msgs_py.frames`), and, from the executor's status and the policy file,
the current phase with its learned desired direction (blue arrow) and compliant axes (yellow lines through
the tool; purple for rotational ones). It only listens: nothing it does can move the robot.

It follows a run over loopback DDS (``lmc demo --watch``, the executor on a robot, ``lmc execute``), and an
in-process benchmark run with ``--watch`` publishes its trials' states on the same topics
(:class:`StatePublisher`). The policy file is read again when it changes (``lmc demo`` writes it after the
demonstrations). Bound to 127.0.0.1 unless ``--host`` says otherwise; the address is printed.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from lmc_msgs_py import names

PATH_POINTS = 1500
"""Points of the tool's recent path kept on the page."""

AXIS_LENGTH = 0.04
"""m, half-length of a drawn compliant axis and length of the direction arrow."""


def phase_axes(policy, phase):
    """What the page draws for one phase of a policy.

    Parameters
    ----------
    policy : dict or None
        A validated lmc-policy/1 dict.
    phase : int or None
        Index of the current phase (the executor's status); None or out of range: phase 0.

    Returns
    -------
    dict
        ``name`` (str), ``direction`` (array (3,) unit, world, or None), ``translational`` and
        ``rotational`` (arrays (k, 3) of unit compliant axes, world), ``kind``.
    """
    empty = {"name": "", "direction": None, "translational": np.zeros((0, 3)), "rotational": np.zeros((0, 3)),
             "kind": ""}
    if not policy:
        return empty
    phases = policy["phases"]
    i = phase if isinstance(phase, int) and 0 <= phase < len(phases) else 0
    ph = phases[i]
    out = dict(empty, name=str(ph.get("name", f"phase {i}")), kind=str(ph.get("kind", "lmc")))
    tr, rot = ph.get("translation") or {}, ph.get("rotation") or {}
    if tr.get("desired_direction") is not None:
        d = np.asarray(tr["desired_direction"], float)
        out["direction"] = d / np.linalg.norm(d)
    for key, block in (("translational", tr), ("rotational", rot)):
        axes = np.asarray(block.get("compliant_axes") or np.zeros((0, 3)), float).reshape(-1, 3)
        out[key] = axes / np.linalg.norm(axes, axis=1, keepdims=True) if len(axes) else axes
    return out


def axis_segments(position, axes, length=AXIS_LENGTH):
    """Line segments through ``position`` along each axis: shape (k, 2, 3), world, m."""
    p = np.asarray(position, float)
    axes = np.asarray(axes, float).reshape(-1, 3)
    return np.stack([np.stack([p - length * a, p + length * a]) for a in axes]) if len(axes) else np.zeros((0, 2, 3))


class PolicyFile:
    """A policy file read again whenever it changes; a missing or bad file is no policy (told once)."""

    def __init__(self, path, say):
        self.path = Path(path) if path else None
        self.say = say
        self.policy = None
        self._stamp = None

    def poll(self):
        if self.path is None:
            return self.policy
        try:
            st = self.path.stat()
        except OSError:
            return self.policy
        stamp = (st.st_mtime_ns, st.st_size)
        if stamp != self._stamp:
            self._stamp = stamp
            from lmc_msgs_py.policy import load_policy

            try:
                self.policy = load_policy(self.path)
                self.say(f"[watch] policy {self.path}: {len(self.policy['phases'])} phase(s)")
            except (ValueError, OSError) as exc:
                self.say(f"[watch] policy {self.path} not shown: {' '.join(str(exc).split())[:200]}")
                self.policy = None
        return self.policy


class WatchPage:
    """The read-only page; :meth:`show` puts one state on it (only what changed visibly is sent)."""

    def __init__(self, server, spec):
        from lmc.teach import add_world

        self.server = server
        add_world(server.scene, spec)
        tool = spec.tool
        self.tool = server.scene.add_icosphere("/tool", radius=float(getattr(tool, "radius", 0.01)),
                                               color=(60, 110, 200))
        self.status = server.gui.add_markdown("waiting for tcp_pose ...")
        self.path = []
        self.path_handle = None
        self.arrows = None
        self.axes_handle = None
        self._shown = {}

    def _lines(self, name, segments, colors):
        if len(segments) == 0:
            segments, colors = np.zeros((1, 2, 3)), np.zeros((1, 2, 3), dtype=np.uint8)
        return self.server.scene.add_line_segments(name, points=segments.astype(np.float32), colors=colors,
                                                   line_width=3.0)

    def show(self, position, quat_xyzw, force_world, status=None, policy=None):
        """Draw one state.

        Parameters
        ----------
        position : array, shape (3,)
            TCP, world, m.
        quat_xyzw : array, shape (4,)
        force_world : array, shape (3,) or None
            Contact force on the tool, world axes, N.
        status : dict or None
            The executor's status (``state``, ``phase``, ``phase_name``, ``reason``, ``last_fault`` ...).
        policy : dict or None
        """
        from lmc.teach import ARROW_SCALE, _wxyz

        p = np.asarray(position, float)
        f = np.zeros(3) if force_world is None else np.asarray(force_world, float)
        key = tuple(np.round(p / 5e-4).astype(int))
        if key != self._shown.get("pose"):
            self._shown["pose"] = key
            self.tool.position, self.tool.wxyz = tuple(p), _wxyz(quat_xyzw)
            if not self.path or np.linalg.norm(p - self.path[-1]) > 1e-3:
                self.path = (self.path + [p])[-PATH_POINTS:]
                if len(self.path) >= 2:
                    pts = np.asarray(self.path)
                    seg = np.stack([pts[:-1], pts[1:]], axis=1)
                    col = np.tile(np.array([40, 40, 40], np.uint8), (len(seg), 2, 1))
                    if self.path_handle is not None:
                        self.path_handle.remove()
                    self.path_handle = self._lines("/path", seg, col)
        points = np.array([[p, p + ARROW_SCALE * f]])
        arrow_key = tuple(np.round(points.ravel() / 1e-3).astype(int))
        if arrow_key != self._shown.get("arrow"):
            self._shown["arrow"] = arrow_key
            if self.arrows is None:
                self.arrows = self.server.scene.add_arrows("/contact_force", points=points,
                                                           colors=np.array([[220, 30, 30]]), shaft_radius=0.003,
                                                           head_radius=0.007, head_length=0.012)
            else:
                self.arrows.points = points
        phase = None if status is None else status.get("phase")
        axes = phase_axes(policy, phase)
        segs, cols = [], []
        if axes["direction"] is not None:
            segs.append(np.stack([p, p + AXIS_LENGTH * axes["direction"]]))
            cols.append([[30, 80, 220]] * 2)
        for kind, colour in (("translational", [230, 190, 20]), ("rotational", [150, 60, 200])):
            for s in axis_segments(p, axes[kind]):
                segs.append(s)
                cols.append([colour] * 2)
        axes_key = (tuple(np.round(np.asarray(segs).ravel() / 1e-3).astype(int)) if segs else (), phase)
        if axes_key != self._shown.get("axes"):
            self._shown["axes"] = axes_key
            if self.axes_handle is not None:
                self.axes_handle.remove()
            self.axes_handle = self._lines("/policy_axes", np.asarray(segs, float).reshape(-1, 2, 3),
                                           np.asarray(cols, np.uint8).reshape(-1, 2, 3))
        fn = float(np.linalg.norm(f))
        lines = [f"{'**contact**' if fn > 1.0 else 'free'}: |F| {fn:.1f} N",
                 f"tool at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m"]
        if status is not None:
            lines.append(f"executor **{status.get('state')}**, phase {status.get('phase')} "
                         f"{status.get('phase_name') or ''} ({status.get('time_in_phase', 0):.1f} s)")
            if status.get("reason"):
                lines.append(f"reason: {status['reason']}")
            if status.get("last_fault"):
                lines.append(f"last fault: {status['last_fault']}")
        if policy is not None:
            n_t, n_r = len(axes["translational"]), len(axes["rotational"])
            lines.append(f"policy phase {axes['name']!r}: direction "
                         f"{'-' if axes['direction'] is None else np.round(axes['direction'], 2).tolist()}, "
                         f"{n_t} translational and {n_r} rotational compliant axes")
        text = "  \n".join(lines)
        if text != self._shown.get("text"):
            self._shown["text"] = text
            self.status.content = text


def world_force(wrench_msg, sensor_pose_msg, position_tcp):
    """The contact force in world axes from an ``ft_wrench`` message in ``world`` or in a frame whose pose
    message is given; None when the frame's pose is not known."""
    from lmc_msgs_py import convert
    from lmc_msgs_py.frames import is_world, wrench_to_tcp_world

    if wrench_msg is None:
        return None
    w = convert.wrench_to_numpy(wrench_msg)
    if is_world(wrench_msg.header.frame_id):
        return w[:3]
    if sensor_pose_msg is None:
        return None
    ps, qs = convert.pose_to_numpy(sensor_pose_msg)
    return wrench_to_tcp_world(w, ps, qs, position_tcp)[:3]


class StatePublisher:
    """What an in-process benchmark publishes for ``lmc watch``: its trial's ``tcp_pose``, ``ft_wrench``
    (world) and a status in the executor's form, at most ``rate`` Hz of wall time, over loopback DDS; the
    trial's policy goes to ``policy_path`` (the file the page reads) whenever it changes."""

    def __init__(self, rate=20.0, policy_path=None):
        self.policy_path = None if policy_path is None else Path(policy_path)
        self._policy_id = None
        import rclpy
        from geometry_msgs.msg import PoseStamped, WrenchStamped
        from std_msgs.msg import String

        from lmc_msgs_py.ros_main import ensure_loopback_env

        ensure_loopback_env()
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("lmc_bench_watch", context=self.context)
        self.pubs = {names.TCP_POSE: self.node.create_publisher(PoseStamped, "/" + names.TCP_POSE, 1),
                     names.FT_WRENCH: self.node.create_publisher(WrenchStamped, "/" + names.FT_WRENCH, 1),
                     names.EXECUTOR_STATUS: self.node.create_publisher(String, "/" + names.EXECUTOR_STATUS, 1)}
        self.period = 1.0 / float(rate)
        self._last = 0.0

    def __call__(self, t, state, status, policy=None):
        """One sample: sim time ``t`` s, a RobotState, the executor's status (a dict, or a callable giving
        one: called only for a sample that goes out) and the policy run."""
        now = time.monotonic()
        if now - self._last < self.period:
            return
        self._last = now
        if policy is not None and self.policy_path is not None and id(policy) != self._policy_id:
            from lmc_msgs_py.policy import save_policy

            self._policy_id = id(policy)
            tmp = self.policy_path.with_name(self.policy_path.name + ".tmp")
            save_policy(policy, tmp)
            tmp.replace(self.policy_path)  # the page never reads a half-written file
        from std_msgs.msg import String

        from lmc_msgs_py import convert

        ns = int(round(float(t) * 1e9))
        pose = convert.fill_pose(convert.new_pose_stamped(), state.position_world, state.quat_xyzw, ns)
        wrench = convert.fill_wrench(convert.new_wrench_stamped(), state.force_world, state.torque_world, ns)
        self.pubs[names.TCP_POSE].publish(pose)
        self.pubs[names.FT_WRENCH].publish(wrench)
        status = status() if callable(status) else status
        self.pubs[names.EXECUTOR_STATUS].publish(String(data=json.dumps(status)))

    def close(self):
        import rclpy

        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def run_watch(world, policy=None, host="127.0.0.1", port=8090, duration=None):
    """Serve the read-only page until Ctrl-C / SIGTERM (or ``duration`` s)."""
    try:
        import viser
    except ImportError:
        raise ValueError("lmc watch serves its page with viser, which is not installed: pip install "
                         "'lmc[teach]' (or pip install viser)") from None
    from geometry_msgs.msg import PoseStamped, WrenchStamped
    from std_msgs.msg import String

    from lmc.ros_client import RosClient
    from lmc.teach import Sampler, set_camera
    from lmc_msgs_py import convert
    from lmc_sim_bridge.worlds import get_world

    spec = get_world(world)
    if not 0 <= int(port) <= 65535:
        raise ValueError(f"--port: expected 0 to 65535, got {port}")

    def say(msg):
        print(msg, file=sys.stderr, flush=True)
    pfile = PolicyFile(policy, say)
    client = RosClient("lmc_watch")
    topics = {"pose": ("/" + names.TCP_POSE, PoseStamped), "ft": ("/" + names.FT_WRENCH, WrenchStamped),
              "sensor": ("/" + names.FT_SENSOR_POSE, PoseStamped),
              "status": ("/" + names.EXECUTOR_STATUS, String)}
    sampler = Sampler(client.context, list(topics.values()))
    server = None
    try:
        server = viser.ViserServer(host=host, port=int(port), label="lmc watch", verbose=False)
        set_camera(server, spec)
        page = WatchPage(server, spec)
        say(f"[watch] open http://{host}:{server.get_port()} in a browser (read-only; Ctrl-C to stop)")
        t_end = None if duration is None else time.monotonic() + float(duration)
        while t_end is None or time.monotonic() < t_end:
            pose = sampler.take(topics["pose"][0])
            if pose is not None:
                p, q = convert.pose_to_numpy(pose)
                status_msg = sampler.take(topics["status"][0])
                try:
                    status = None if status_msg is None else json.loads(status_msg.data)
                except ValueError:
                    status = None
                f = world_force(sampler.take(topics["ft"][0]), sampler.take(topics["sensor"][0]), p)
                page.show(p, q, f, status if isinstance(status, dict) else None, pfile.poll())
            time.sleep(0.1)  # the page's refresh period
    finally:
        if server is not None:
            server.stop()
        sampler.close()
        client.close()
    return 0
