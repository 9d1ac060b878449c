"""lmc.execute's client side of a run: only the executor statuses of the run it started count.

The nodes are replaced by fakes that reproduce the race seen under load: a status published before
``~/start`` (the previous run's "stopped") is delivered after it. Read as this run's result it made a good
run a failure.
"""
import json

import pytest

pytest.importorskip("rclpy")
from lmc import execute  # noqa: E402
from lmc_msgs_py import names  # noqa: E402
from lmc_sim_bridge.worlds import get_world, goal_test  # noqa: E402

EXEC, SIM = "/" + names.EXECUTOR_STATUS, "/" + names.SIM_STATUS
GOAL = [0.6, 0.0, 0.1 + get_world("valley").geometry["rest_height"]]  # the valley bottom, at rest


class _Msg:
    def __init__(self, data):
        self.data = json.dumps(data)


class FakeNodes:
    """Stands for the NodeGroup and the RosClient: a sim whose time runs 0.1 s a poll, an executor that
    runs 1 s to "done" after each start and whose previous "stopped" status comes late."""

    def __init__(self, *a, **kw):
        self.t, self.run, self.polls, self.latest_status = 0.0, 0, 0, None

    # NodeGroup
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def start(self, *a, **kw):
        pass

    def check_alive(self):
        pass

    # RosClient
    def subscribe_latest(self, *a, **kw):
        pass

    def set_params(self, *a, **kw):
        pass

    def clear(self, topic):
        if topic == EXEC:
            self.latest_status = None

    def trigger(self, service, timeout=10.0):
        if service.endswith("/reset"):
            return True, json.dumps({"t": self.t})
        if service.endswith("/start"):
            self.run += 1
            self.started, self.polls = self.t, 0
            return True, json.dumps({"run": self.run})
        return True, "stopped"

    def latest(self, topic):
        if topic == SIM:
            self.t += 0.1
            return _Msg({"t": self.t, "robots": {"/": {"tcp_position": GOAL, "tcp_quat_xyzw": [1, 0, 0, 0],
                                                       "peak_force": 3.0}}})
        self.polls += 1
        if self.polls <= 2:  # the previous run's last status, delivered after the start
            return _Msg({"state": "stopped" if self.run > 1 else "inactive", "run": self.run - 1,
                         "reason": None, "last_fault": None})
        done = self.t - self.started >= 1.0
        return _Msg({"state": "done" if done else "running", "run": self.run,
                     "reason": "stalled" if done else None, "last_fault": None})

    def close(self):
        pass


def test_a_late_status_of_the_previous_run_is_not_this_runs_result(monkeypatch):
    import lmc.procs
    import lmc.ros_client

    fake = FakeNodes()
    monkeypatch.setattr(lmc.procs, "NodeGroup", lambda *a, **kw: fake)
    monkeypatch.setattr(lmc.ros_client, "RosClient", lambda *a, **kw: fake)
    monkeypatch.setattr(execute, "change_state", lambda *a, **kw: True)
    monkeypatch.setattr(execute.time, "sleep", lambda s: None)  # the fake's time is the poll count
    assert goal_test(get_world("valley"), GOAL, 0.0, [1, 0, 0, 0])
    starts = [([0.6, 0.0, 0.185], [1.0, 0.0, 0.0, 0.0])] * 3
    results = execute.execute_over_dds("unused.yaml", "valley", starts, progress=False, settle_time=0.3)
    assert [r["state"] for r in results] == ["done"] * 3, [(r["state"], r["time"]) for r in results]
    assert all(r["success"] and r["time"] >= 1.0 for r in results), results


def test_run_status_filters_by_run():
    assert execute.run_status(None, 1) is None
    assert execute.run_status(_Msg({"state": "stopped", "run": 1}), 2) is None
    assert execute.run_status(_Msg({"state": "done", "run": 2}), 2)["state"] == "done"
    assert execute.run_status(_Msg({"state": "done"}), 2) is None  # an executor without a run counter
