"""``lmc record-demos``: sim, teacher and recorder as separate processes over loopback DDS."""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from lmc.progress import bar
from lmc_msgs_py import names
from lmc_sim_bridge.teacher import make_teacher
from lmc_sim_bridge.teaching import demo_rng
from lmc_sim_bridge.worlds import get_world


CATCH_UP_TIMEOUT = 5.0
"""s to wait at the end of a demonstration for the recorder to have every still-flowing topic up to the
sim time the demonstration ended at: longer than Fast DDS's heartbeat period (3 s), after which a writer
resends what a stalled recorder missed (docs/BAGS.md)."""
STOPS_WITH_DEMO = (names.TEACHER_INTENT, names.TEACHER_PHASE)
"""Recorded topics the teacher publishes only while it demonstrates: not waited for at the end."""
MATCH_TIMEOUT = 20.0
"""s to wait before the first bag for the recorder to have a publisher for every topic it records."""
COMPRESSED_FLUSH_INTERVAL = 1.0
"""s; MCAP chunk length of a ``compress`` recording (zstd on 10 ms chunks saves much less)."""


def _sim_time_ns(client):
    """The newest sim time (ns) the simulator has told (``sim_status``), or None."""
    msg = client.latest("/" + names.SIM_STATUS)
    try:
        return int(round(float(json.loads(msg.data)["t"]) * 1e9))
    except (AttributeError, KeyError, TypeError, ValueError):
        return None


def recorder_catch_up(client, recorder, t_ns, timeout, skip=()):
    """Wait up to ``timeout`` s until every topic that has brought the recorder anything (less ``skip``) has
    brought a message at log time ``t_ns`` or later (its ``~/status``); returns the topics still behind. The
    samples a stalled recorder missed come again only once their writer hears from it (a heartbeat), so a bag
    started at once would get older ones, and one closed at once would lack the last. ``t_ns`` None: nothing
    to wait for."""
    if t_ns is None:
        return []
    behind = []

    def caught_up():
        nonlocal behind
        ok, msg = client.trigger(recorder + "/status", 5.0)
        newest = json.loads(msg).get("newest_ns", {}) if ok else {}
        behind = sorted(t for t, ns in newest.items() if t not in skip and ns < t_ns)
        return ok and not behind
    try:
        client.wait_for(caught_up, timeout, "the recorder to catch up")
    except TimeoutError:
        pass
    return behind


def new_bag_dirs(out, names):
    """``out / name`` for each name, after checking ``out`` is (or can be) a folder and none of them exists
    (a bag is never overwritten); ``out`` is created. ValueError / FileExistsError in one line."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out: {out} is not a folder; expected a folder for the bags")
    targets = [out / n for n in names]
    existing = [str(p) for p in targets if p.exists()]
    if existing:
        raise FileExistsError(f"refusing to overwrite existing bag(s): {', '.join(existing)}")
    out.mkdir(parents=True, exist_ok=True)
    return targets


def record_demos(world, count, out, seed=0, gui=False, timeout=60.0, progress=True, log_dir=None, topics=None,
                 compress=False, max_rate=0.0, first=0, ft_frame=None, ft_sensor_offset=None):
    """Record ``count`` demonstrations of ``world`` into ``out/<world>_<i>/``, ``i = first, first + 1, ...``
    (the teacher's demonstration index); returns the bag paths.

    Every node runs in its own process; the CLI drives them through services and parameters:
    per demonstration it puts the robot at the teacher's start pose (sim ``~/reset``), opens a bag
    (recorder ``~/start``), lets the teacher push (teacher ``~/start``) until it latches ``teacher/done``,
    then closes the bag (recorder ``~/stop``). ``topics`` (default: ``names.DEFAULT_RECORD_TOPICS``) are
    the recorded topics. ``compress``: the recorder writes zstd-compressed MCAP chunks of
    ``COMPRESSED_FLUSH_INTERVAL`` s (default: uncompressed, 10 ms flushes). ``max_rate`` (Hz, 0 = every
    message): the recorder's ``max_rate_hz``, per topic at most one message per 1/``max_rate`` s of stamps
    (the sim, teacher and lockstep still run at 500 Hz; only the bag is thinner). ``ft_frame`` (``world`` or
    ``sensor``; default: the sim's) and ``ft_sensor_offset`` (7 numbers, the sensor frame in TCP coordinates)
    are the sim's settings of the same names (docs/FRAMES.md); with the sensor frame ``ft_sensor_pose`` is
    recorded too, so the bags carry what reads their wrench in the world.
    """
    from std_msgs.msg import Bool, String

    from lmc_msgs_py.bag_writer import check_max_rate
    from lmc_msgs_py.bags import bag_info, summary_line
    from lmc_sim_bridge.sim_core import DEFAULT_FT_FRAME, parse_ft_frame, parse_ft_sensor_offset
    from lmc.procs import NodeGroup
    from lmc.ros_client import RosClient

    get_world(world)  # unknown world: the error lists the worlds, before anything starts
    if count < 1:
        raise ValueError(f"--count: expected at least 1, got {count}")
    try:
        max_rate = check_max_rate(max_rate)
    except ValueError as exc:
        raise ValueError(f"--max-rate: {exc}") from None
    ft_frame = parse_ft_frame(DEFAULT_FT_FRAME if ft_frame is None else ft_frame)
    sim = {"world": world, "gui": gui, "lockstep": True, "lockstep_topic": names.TEACHER_WRENCH,
           "steps_per_command": 2, "ft_frame": ft_frame}
    if ft_sensor_offset is not None:
        parse_ft_sensor_offset(ft_sensor_offset, 0.0)  # a bad offset: one line, before anything starts
        sim["ft_sensor_offset"] = [float(v) for v in ft_sensor_offset]
    recorded = [str(t).strip("/") for t in (topics or names.DEFAULT_RECORD_TOPICS)]
    if ft_frame == "sensor" and names.FT_WRENCH in recorded and names.FT_SENSOR_POSE not in recorded:
        topics = [*(topics or names.DEFAULT_RECORD_TOPICS), names.FT_SENSOR_POSE]  # what reads the wrench
    out = Path(out)
    targets = new_bag_dirs(out, [f"{world}_{i}" for i in range(first, first + count)])
    log_dir = Path(log_dir) if log_dir else out / ".logs"
    say = (lambda msg: print(msg, file=sys.stderr, flush=True)) if progress else (lambda msg: None)
    bags = []
    with NodeGroup(log_dir=log_dir) as group:
        # lockstep on the teacher: every teacher_wrench advances 2 ms, so the teacher's 500 Hz loop sees no
        # DDS delay and a (world, seed) gives nearly the same demonstrations on any machine load: re-recorded
        # bags of the non-search worlds agreed within 3e-6 m (1.5e-4 m for peg_hole_1); a blind search, whose
        # contacts amplify such differences, can diverge (one plug_socket demo searched 9.5 s vs 27.5 s)
        group.start("sim", "sim", sim)
        group.start("teacher", "teacher", {"world": world, "seed": int(seed)})
        rec = {"output_dir": str(out.resolve()), "use_sim_time": True}
        if topics:
            rec["topics"] = list(topics)
        if compress:
            rec.update(compression="zstd", flush_interval=COMPRESSED_FLUSH_INTERVAL)
        if max_rate:
            rec["max_rate_hz"] = max_rate
        group.start("recorder", "recorder", rec,
                    name="lmc_recorder")  # sim time for messages without a header (teacher/phase)
        client = RosClient()
        not_flowing = ["/" + t for t in STOPS_WITH_DEMO]

        def catch_up(t_ns, what):
            """The recorder's topics up to ``t_ns`` before a bag starts or closes; one warning line if not."""
            behind = recorder_catch_up(client, "/lmc_recorder", t_ns, CATCH_UP_TIMEOUT, skip=not_flowing)
            if behind:
                print(f"[record-demos] warning: {what} {', '.join(behind)} (still behind after "
                      f"{CATCH_UP_TIMEOUT:g} s)", file=sys.stderr, flush=True)
        current = None  # the bag open at the recorder
        pb = None
        try:
            client.subscribe_latest(Bool, "/" + names.TEACHER_DONE, latched=True)
            client.subscribe_latest(String, "/" + names.SIM_STATUS)
            say(f"[record-demos] starting nodes (logs in {log_dir})")
            # a bag started before the recorder has every publisher would miss their first messages
            unmatched = client.wait_recorder_matched("/lmc_recorder", MATCH_TIMEOUT, check=group.check_alive)
            if unmatched != "":
                print(f"[record-demos] warning: after {MATCH_TIMEOUT:g} s the recorder "
                      + (f"has no publisher for {unmatched}" if unmatched else "has sent no status")
                      + ": recording all the same", file=sys.stderr, flush=True)
            pb = bar(count if progress else 0, "record-demos", "demo")
            tell = pb.write if pb.drawn else say
            for i, target in enumerate(targets, first):
                group.check_alive()
                teacher = make_teacher(world, i, demo_rng(seed, i))  # as the teacher node will build it
                position, quat = teacher.start_pose
                client.set_params("/lmc_sim", {"start_pose": [float(v) for v in (*position, *quat)]}, 30.0)
                ok, msg = client.trigger("/lmc_sim/reset", 30.0)
                if not ok:
                    raise RuntimeError(f"sim: {msg}")
                # states from before the reset that DDS is still resending would land in the new bag
                catch_up(int(round(json.loads(msg)["t"] * 1e9)), f"{target.name} may begin with samples from "
                                                                 f"before the reset of")
                client.set_params("/lmc_recorder", {"bag_name": target.name})
                ok, msg = client.trigger("/lmc_recorder/start", 20.0)
                if not ok:
                    raise RuntimeError(f"recorder refused to start: {msg}")
                current = target
                time.sleep(0.3)  # free-space samples at rest before the push
                client.set_params("/lmc_teacher", {"demo_index": i})
                t0 = time.monotonic()
                client.clear("/" + names.TEACHER_DONE)
                ok, msg = client.trigger("/lmc_teacher/start")
                tell(f"[record-demos] demonstration {i - first + 1}/{count}: {msg}")
                client.wait_for(lambda: (m := client.latest("/" + names.TEACHER_DONE)) is not None and m.data,
                                timeout, f"the teacher to finish demonstration {i}", check=group.check_alive)
                time.sleep(0.2)
                catch_up(_sim_time_ns(client), f"{target.name} may lack the last samples of")
                ok, msg = client.trigger("/lmc_recorder/stop", 20.0)
                if not ok:
                    raise RuntimeError(f"recorder failed to close the bag: {msg}")
                current = None
                info = bag_info(target)
                bags.append(target)
                tell(f"[record-demos] demonstration {i - first + 1}/{count} done in {time.monotonic() - t0:.1f} s")
                pb.update()
                print(summary_line(info), flush=True)
        except KeyboardInterrupt:  # Ctrl-C or SIGTERM (lmc.cli): the recorder closes the open bag as it stops
            if current is not None:
                say(f"[record-demos] {current} holds the part of demonstration {len(bags) + 1} recorded so "
                    f"far")
            raise
        finally:
            if pb is not None:
                pb.close()
            client.close()
    return bags

