"""The executor's lifecycle and run services refuse what is not possible and keep the node alive.

A real executor node and a fake simulator over loopback DDS (the Rig of test_executor_node): every invalid
transition from every primary state is answered success=false with the reason on the status, a second
``~/start`` is refused while a run goes on, and configure never leaves an old fault text or blocks ``~/stop``.
"""
import threading
import time

import pytest

rclpy = pytest.importorskip("rclpy")
from lifecycle_msgs.msg import Transition  # noqa: E402
from lifecycle_msgs.srv import ChangeState, GetState  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from _helpers import wait_until  # noqa: E402
from test_executor_node import Rig, pushing  # noqa: E402

pytestmark = pytest.mark.ros

T = Transition
ALL = {"configure": T.TRANSITION_CONFIGURE, "cleanup": T.TRANSITION_CLEANUP, "activate": T.TRANSITION_ACTIVATE,
       "deactivate": T.TRANSITION_DEACTIVATE, "unconfigured_shutdown": T.TRANSITION_UNCONFIGURED_SHUTDOWN,
       "inactive_shutdown": T.TRANSITION_INACTIVE_SHUTDOWN, "active_shutdown": T.TRANSITION_ACTIVE_SHUTDOWN}
VALID = {"unconfigured": {"configure", "unconfigured_shutdown"},
         "inactive": {"cleanup", "activate", "inactive_shutdown"},
         "active": {"deactivate", "active_shutdown"}}
# the way into each primary state from unconfigured
PATH = {"unconfigured": [], "inactive": ["configure"], "active": ["configure", "activate"]}


@pytest.fixture
def rig(tmp_path):
    r = Rig(tmp_path)
    yield r
    r.close()


def _state(rig):
    return rig.call(GetState, "/executor/get_state", GetState.Request()).current_state.label


def _change(rig, tid=0, label=""):
    return rig.call(ChangeState, "/executor/change_state",
                    ChangeState.Request(transition=Transition(id=tid, label=label))).success


def test_every_invalid_transition_is_refused_and_the_node_lives(rig):
    for state, path in PATH.items():
        for name in path:
            assert _change(rig, ALL[name]), f"{name} on the way to {state}"
        assert _state(rig) == state
        for name in sorted(set(ALL) - VALID[state]):
            assert not _change(rig, ALL[name]), f"{name} from {state} answered success"
            assert _state(rig) == state, f"{name} from {state} changed the state"
            wait_until(lambda: ((rig.sim.status or {}).get("refused") or "").startswith(
                       f"transition {name} ({ALL[name]}) refused"), 3.0,
                       lambda: f"the refusal of {name} from {state} on the status, got {rig.sim.status}")
            assert f"from state '{state}'" in rig.sim.status["refused"]
        if state != "unconfigured":  # back down for the next round
            if state == "active":
                assert _change(rig, ALL["deactivate"])
            assert _change(rig, ALL["cleanup"])
    # an unknown id and an unknown label are refused too
    assert not _change(rig, 99) and not _change(rig, label="fly")
    assert _state(rig) == "unconfigured"
    # and a valid run still works
    rig.bring_up()
    wait_until(lambda: pushing(rig), 5.0, "the executor pushing after the refusals")
    assert _change(rig, label="deactivate") and _state(rig) == "inactive"


def test_start_while_running_is_refused_and_the_run_goes_on(rig):
    rig.bring_up()
    wait_until(lambda: pushing(rig) and rig.status_is("running"), 5.0, "a running executor")
    run = rig.sim.status["run"]
    t_before = rig.sim.status["time_in_phase"]
    res = rig.call(Trigger, "/executor/start", Trigger.Request())
    assert not res.success and "already running" in res.message and "~/stop first" in res.message
    wait_until(lambda: rig.sim.status["time_in_phase"] > t_before + 0.2, 5.0, "the phase time going on")
    assert rig.status_is("running") and rig.sim.status["run"] == run  # not restarted
    assert "already running" in rig.sim.status["refused"]
    assert rig.call(Trigger, "/executor/stop", Trigger.Request()).success
    wait_until(lambda: rig.status_is("stopped"), 3.0, "stopped")
    assert rig.call(Trigger, "/executor/start", Trigger.Request()).success  # after a stop: a new run
    wait_until(lambda: rig.sim.status["run"] == run + 1 and rig.status_is("running"), 3.0, "run counted up")


def test_configure_failure_names_this_file_and_replaces_the_old_text(rig, tmp_path, monkeypatch):
    from lmc_control import executor_core

    bomb = tmp_path / "bomb.yaml"  # a 2 kB "billion laughs" file: refused at once, by name
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, 9)]
    bomb.write_text("\n".join(lines) + "\n")
    rig.node.set_parameters([rclpy.parameter.Parameter("policy", value=str(bomb))])
    t0 = time.monotonic()
    assert not _change(rig, ALL["configure"])
    assert time.monotonic() - t0 < 3.0
    wait_until(lambda: str(bomb) in ((rig.sim.status or {}).get("last_fault") or ""), 3.0, "the bomb named")
    assert "aliases" in rig.sim.status["last_fault"]
    other = tmp_path / "other.yaml"
    other.write_text("{}")

    def no_memory(path):
        raise MemoryError()
    monkeypatch.setattr(executor_core, "load_policy", no_memory)
    rig.node.set_parameters([rclpy.parameter.Parameter("policy", value=str(other))])
    assert not _change(rig, ALL["configure"])
    wait_until(lambda: str(other) in (rig.sim.status["last_fault"] or ""), 3.0,
               lambda: f"the status naming {other}, got {rig.sim.status}")
    assert "MemoryError" in rig.sim.status["last_fault"] and str(bomb) not in rig.sim.status["last_fault"]
    assert _state(rig) == "unconfigured"


def test_a_long_configure_does_not_block_stop(rig, monkeypatch):
    """However long the policy takes to load, ``~/stop``, get_state and the status answer meanwhile."""
    from lmc_control import executor_core

    real, release, entered = executor_core.load_policy, threading.Event(), threading.Event()

    def slow_load(path):
        entered.set()
        assert release.wait(20.0)
        return real(path)
    monkeypatch.setattr(executor_core, "load_policy", slow_load)
    answer = {}
    th = threading.Thread(target=lambda: answer.setdefault("ok", _change(rig, ALL["configure"])), daemon=True)
    th.start()
    assert entered.wait(5.0)
    t0 = time.monotonic()
    assert rig.call(Trigger, "/executor/stop", Trigger.Request()).success
    stop_latency = time.monotonic() - t0
    assert _state(rig) == "unconfigured"
    wait_until(lambda: rig.status_is("configuring"), 3.0, lambda: f"state configuring, got {rig.sim.status}")
    assert not _change(rig, ALL["configure"])  # one configure at a time
    wait_until(lambda: "configure in progress" in (rig.sim.status["refused"] or ""), 3.0, "the busy refusal")
    release.set()
    th.join(10.0)
    assert answer.get("ok") is True and _state(rig) == "inactive"
    assert stop_latency < 1.0, stop_latency
