"""A lifecycle node's ChangeState service that refuses what cannot be done instead of ending the process.

rclpy's own handler (Jazzy 7.1) lets the ``RCLError`` of a transition that is not possible from the current
state (activate twice, configure while active, ...) escape from the service callback, and with it from
``spin``: the node process dies (upstream ros2/rclpy#1209). :func:`guard_transitions` puts a handler in its
place that

* resolves the request (id, or label when one is given) among the transitions of the current state and
  answers success=false, with the reason in ``node.refused``, when it is not one of them;
* refuses a request while an earlier one is still in progress;
* for configure, runs ``prepare()`` (e.g. reading and checking a policy file, however long that takes) on a
  thread of its own and awaits it, so the node's other callbacks (a stop service, the status) go on
  meanwhile; ``prepare``'s result or exception is handed to the node as ``node.prepared``, which its
  ``on_configure`` uses;
* then triggers the transition through the public ``trigger_*`` calls of ``LifecycleNode``.

The handler's callback group is reentrant so that awaiting does not hold up the node's other callbacks;
under a SingleThreadedExecutor that lets nothing run at the same time, it only lets the others run while the
handler waits. Under the EventsExecutor (the executor node's, ``run_node``) the handler runs as a task of
the executor (``lmc_msgs_py.ros_main.serve_coroutines``), with the same effect.
"""
from __future__ import annotations

import threading
import weakref

from lifecycle_msgs.msg import Transition
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.task import Future

from lmc_msgs_py.ros_main import serve_coroutines

NAMES = {Transition.TRANSITION_CONFIGURE: "configure", Transition.TRANSITION_CLEANUP: "cleanup",
         Transition.TRANSITION_ACTIVATE: "activate", Transition.TRANSITION_DEACTIVATE: "deactivate",
         Transition.TRANSITION_UNCONFIGURED_SHUTDOWN: "unconfigured_shutdown",
         Transition.TRANSITION_INACTIVE_SHUTDOWN: "inactive_shutdown",
         Transition.TRANSITION_ACTIVE_SHUTDOWN: "active_shutdown"}
"""The primary transitions by id; rcl labels the three shutdowns alike ("shutdown")."""


def _trigger(node, tid):
    if tid == Transition.TRANSITION_CONFIGURE:
        return node.trigger_configure()
    if tid == Transition.TRANSITION_CLEANUP:
        return node.trigger_cleanup()
    if tid == Transition.TRANSITION_ACTIVATE:
        return node.trigger_activate()
    if tid == Transition.TRANSITION_DEACTIVATE:
        return node.trigger_deactivate()
    return node.trigger_shutdown()  # the one of the current state (checked to be the one asked for)


def resolve(node, tid, label=""):
    """(transition id, None) if the request is possible from the node's current state, else (None, reason)."""
    _, state = node._state_machine.current_state
    # (id, label, start id, start label, goal id, goal label) of the transitions out of the current state
    possible = {t[0]: t[1] for t in node._state_machine.available_transitions if t[0] in NAMES}
    if label:
        ids = [i for i, lab in possible.items() if lab == label]
        tid = ids[0] if ids else None
        asked = label
    else:
        asked = f"{NAMES.get(tid, 'unknown')} ({tid})"
    if tid in possible:
        return tid, None
    options = ", ".join(f"{NAMES[i]} ({i})" for i in sorted(possible)) or "none"
    return None, f"transition {asked} refused: not possible from state '{state}' (possible: {options})"


def guard_transitions(node, prepare=None):
    """Replace ``node``'s (an rclpy LifecycleNode's) ChangeState handler with the guarded one above.

    Parameters
    ----------
    node : rclpy.lifecycle.LifecycleNode
        Gets ``refused`` (str or None: the last refusal), ``transition_busy`` (str or None: what is in
        progress) and ``prepared`` (``(result, exception)`` of ``prepare``, or None) attributes.
    prepare : callable () -> object, optional
        Run on a thread before configure.
    """
    node.refused = node.transition_busy = node.prepared = None

    def refuse(response, reason):
        node.refused = reason
        node.get_logger().warning(reason)
        response.success = False
        return response

    async def change_state(request, response):
        tid, reason = resolve(node, request.transition.id, request.transition.label)
        if reason is None and node.transition_busy:
            reason = f"transition {NAMES[tid]} ({tid}) refused: {node.transition_busy} in progress"
        if reason is not None:
            return refuse(response, reason)
        node.transition_busy = NAMES[tid]
        try:
            if tid == Transition.TRANSITION_CONFIGURE and prepare is not None:
                node.prepared = await _in_thread(node, prepare)
            try:
                result = _trigger(node, tid)
            except RuntimeError as exc:  # rclpy's RCLError: the state changed under us after all
                return refuse(response, f"transition {NAMES[tid]} ({tid}) refused: {exc}")
        finally:
            node.transition_busy = node.prepared = None
        response.success = result == TransitionCallbackReturn.SUCCESS
        return response

    srv = node._service_change_state
    srv.callback = change_state
    serve_coroutines(node, srv)  # the handler is a coroutine: answered under the EventsExecutor too
    # a group of its own: a handler awaiting ``prepare`` holds its group, and the node's default group (the
    # one rclpy gives the lifecycle services) is every other callback's
    srv.callback_group.entities.discard(weakref.ref(srv))
    srv.callback_group = ReentrantCallbackGroup()
    srv.callback_group.add_entity(srv)


def attempt(fn):
    """``(fn(), None)``, or ``(None, exception)`` if it raised one (any: it is handed over, never lost)."""
    try:
        return fn(), None
    except BaseException as exc:  # noqa: BLE001
        return None, exc


def _in_thread(node, fn):
    """An rclpy Future done with ``(fn(), None)`` or ``(None, exception)`` once ``fn`` ran on a daemon thread
    (daemon: a process told to stop does not wait for a policy file still being read)."""
    executor = node.executor
    fut = Future(executor=executor)

    def run():
        fut.set_result(attempt(fn))
        if executor is not None:
            executor.wake()  # the awaiting handler resumes now, not at the next callback of the node
    threading.Thread(target=run, name="lifecycle-prepare", daemon=True).start()
    return fut
