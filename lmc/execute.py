"""Execute a policy through the real nodes: ``lmc-sim`` in lockstep and ``lmc-executor`` over loopback DDS."""
from __future__ import annotations

import json
import sys
import time

import numpy as np

from lmc.progress import bar
from lmc_msgs_py import names

CONFIGURE, ACTIVATE, DEACTIVATE = 1, 3, 4  # lifecycle_msgs/Transition ids


def change_state(client, node, transition, timeout=20.0):
    """Ask a lifecycle node for a transition; returns its success flag."""
    from lifecycle_msgs.srv import ChangeState

    cli = client.node.create_client(ChangeState, f"{node}/change_state")
    if not cli.wait_for_service(timeout_sec=timeout):
        raise RuntimeError(f"{node}/change_state not available after {timeout} s")
    req = ChangeState.Request()
    req.transition.id = transition
    fut = cli.call_async(req)
    client._wait(fut, timeout, f"{node} transition {transition}")
    return bool(fut.result().success)


def run_status(msg, run):
    """The executor status in ``msg`` (std_msgs/String JSON, or None) if it is of run ``run``, else None.

    A status published before ``~/start`` can arrive after it (DDS delivers the two services and the topic
    independently): only the run counter the start answered with tells this run's status from the last one.
    """
    if msg is None:
        return None
    status = json.loads(msg.data)
    return status if status.get("run") == run else None


def execute_over_dds(policy_path, world, starts, *, object_offset=(0.0, 0.0, 0.0), max_time=20.0,
                     settle_time=0.3, log_dir=None, progress=True, wall_timeout=180.0):
    """Run the executor node against the sim node from each start pose; judge each run on the world.

    Parameters
    ----------
    policy_path : str or Path
        lmc-policy/1 file (the executor validates it at ``configure``).
    world : str
    starts : list of (position (3,), quat_xyzw (4,))
    object_offset : (dx, dy, dyaw)
        Task object perturbation, unknown to the executor.

    Returns
    -------
    list of dict
        Per start: start, success, time (sim s), peak_force (N), final_position, state, reason, path.
    """
    from std_msgs.msg import String

    from lmc.procs import NodeGroup
    from lmc.ros_client import RosClient
    from lmc_sim_bridge.worlds import get_world, goal_test

    spec = get_world(world, object_offset=tuple(object_offset))
    say = (lambda m: print(m, file=sys.stderr, flush=True)) if progress else (lambda m: None)
    results = []
    with NodeGroup(log_dir=log_dir) as group:
        group.start("sim_exec", "sim", {"world": world, "lockstep": True, "steps_per_command": 2,
                                        "object_offset": [float(v) for v in object_offset]})
        group.start("executor", "executor", {"policy": str(policy_path), "lockstep": True}, name="lmc_executor")
        client = RosClient("lmc_cli_exec")
        pb = None
        try:
            client.subscribe_latest(String, "/" + names.EXECUTOR_STATUS)
            client.subscribe_latest(String, "/" + names.SIM_STATUS)
            if not change_state(client, "/lmc_executor", CONFIGURE):
                client.wait_for(lambda: client.latest("/" + names.EXECUTOR_STATUS) is not None, 5.0,
                                "the executor's status")
                st = json.loads(client.latest("/" + names.EXECUTOR_STATUS).data)
                raise RuntimeError(f"executor refused the policy: {st.get('last_fault')}")
            if not change_state(client, "/lmc_executor", ACTIVATE):
                raise RuntimeError("executor did not activate")
            pb = bar(len(starts) if progress else 0, "execute", "start")
            tell = pb.write if pb.drawn else say
            for i, (position, quat) in enumerate(starts):
                group.check_alive()
                client.set_params("/lmc_sim", {"start_pose": [float(v) for v in (*position, *quat)]})
                ok, msg = client.trigger("/lmc_sim/reset", 30.0)
                if not ok:
                    raise RuntimeError(f"sim reset failed: {msg}")
                t_reset = json.loads(msg)["t"]
                ok, msg = client.trigger("/lmc_executor/start")
                if not ok:
                    raise RuntimeError(f"executor refused to start: {msg}")
                run = json.loads(msg)["run"]
                path, status, sim = [], None, None
                finished_at, wall0 = None, time.monotonic()
                while True:
                    time.sleep(0.05)
                    group.check_alive()
                    s_msg = client.latest("/" + names.SIM_STATUS)
                    e_status = run_status(client.latest("/" + names.EXECUTOR_STATUS), run)
                    if s_msg is None or e_status is None:  # an older run's status is no answer
                        if time.monotonic() - wall0 > wall_timeout:
                            raise RuntimeError(f"no status of run {run} from the executor after {wall_timeout} s")
                        continue
                    sim, status = json.loads(s_msg.data), e_status
                    robot = sim["robots"].get("/") or next(iter(sim["robots"].values()))
                    if robot["tcp_position"] is not None:
                        path.append(robot["tcp_position"])
                    t_run = sim["t"] - t_reset
                    if status["state"] in ("done", "stopped", "fault") and finished_at is None:
                        finished_at = sim["t"]
                    if finished_at is not None and (status["state"] != "done" or sim["t"] - finished_at >= settle_time):
                        break
                    if t_run >= max_time or time.monotonic() - wall0 > wall_timeout:
                        break
                client.trigger("/lmc_executor/stop")
                final = np.asarray(robot["tcp_position"], float)
                # "settled" is the executor's own verdict: done = stalled (slower than stall_speed for
                # stall_time) or goal; then the position must pass the world's test
                success = status["state"] == "done" and goal_test(spec, final, 0.0, robot["tcp_quat_xyzw"])
                r = {"start": [float(v) for v in position], "success": bool(success),
                     "time": float((finished_at or sim["t"]) - t_reset), "peak_force": float(robot["peak_force"]),
                     "final_position": final.round(5).tolist(), "state": status["state"],
                     "reason": status.get("reason") or status.get("last_fault"), "path": path}
                results.append(r)
                tell(f"[demo] start {i + 1}/{len(starts)}: {'success' if success else 'FAILED'} "
                     f"({r['reason']}), {r['time']:.2f} s, peak force {r['peak_force']:.1f} N")
                pb.update()
            change_state(client, "/lmc_executor", DEACTIVATE)
        finally:
            if pb is not None:
                pb.close()
            client.close()
    return results
