"""The one ``main`` every node uses (Jazzy form): ``--help`` without starting DDS, a clean shutdown on
Ctrl-C / SIGTERM, DDS kept on loopback unless the user chose a range, a bad parameter refused in one line
(exit code 2). rclpy is imported only when a node is run, so this module stays importable without ROS.

Signals: rclpy's own handlers are off (they shut the context down first, so a node could no longer publish
the zero wrench that makes it safe). This module's SIGINT / SIGTERM handler only notes the signal; the spin
loop (``spin_once`` with a 10 ms timeout, so it notices within 10 ms even when no callback is due) then
calls the node's ``on_signal()`` if it has one, while the context is still valid and no callback is half
done, and stops spinning; ``close()`` and ``destroy_node()`` follow as on any exit. The exit code of a
shutdown by signal is 0: the node stopped the way it was asked to. Another signal within
``DUPLICATE_SIGNAL_WINDOW`` s of the first is the same request again (``ros2 launch`` forwards the Ctrl-C its
nodes already got) and is ignored; one after it takes the default action (Ctrl-C twice ends a node whose
``close`` hangs).

Executors: :func:`make_executor`. ``events`` (rclpy's EventsExecutor) took a half to a third of the CPU per
callback of the SingleThreadedExecutor in a ping-pong (docs/PERFORMANCE.md); with the Jazzy 7.1 wheels it
mishandles a coroutine callback (it hands the coroutine to ``send_response`` as if it were the answer, and
the spin loop raises), so a node whose service callback is ``async`` wraps that service with
:func:`serve_coroutines`."""
from __future__ import annotations

import gc
import os
import signal
import sys
import time


def ensure_loopback_env():
    """Keep DDS on loopback unless the user set a discovery range (workplace rule; harmless elsewhere)."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def print_help(prog, description, parameters):
    """Print a node's usage: its parameters as ``name (default): description``."""
    print(f"usage: {prog} [--ros-args -p name:=value ...]\n\n{description}\n\nparameters:")
    for name, default, doc in parameters:
        print(f"  {name} (default {default!r}): {doc}")
    print("\nAlso runs as `ros2 run lmc <exe>`; DDS discovery stays on LOCALHOST unless "
          "ROS_AUTOMATIC_DISCOVERY_RANGE is set.")


DUPLICATE_SIGNAL_WINDOW = 1.0
"""s after the first SIGINT / SIGTERM in which another one is the same request again, and is ignored: a
Ctrl-C in the terminal of ``ros2 launch`` reaches the launch and its nodes, and the launch forwards it to
each node a few ms later; a node taking that for "stop now" would die before it let go or closed its bag."""

SPIN_TIMEOUT = 0.01
"""s one ``spin_once`` waits at most: the longest a signal waits for the node to act on it when idle."""


def bytes_publish(publisher):
    """The fastest ``publish(data: bytes)`` rclpy offers for ``publisher``, for a hot path of serialized
    messages (:mod:`lmc_msgs_py.cdr`).

    ``Publisher.publish`` wraps the C publisher's ``publish_raw`` in the handle's context manager and two type
    checks: 4.9 against 2.3 µs a call here (docs/PERFORMANCE.md). The context manager keeps the publisher from
    being destroyed during the call; a node using this function publishes from one thread and stops it
    before ``destroy_node``. Where an rclpy has no such attribute, ``publisher.publish`` itself.

    Parameters
    ----------
    publisher : rclpy.publisher.Publisher

    Returns
    -------
    callable (bytes) -> None
    """
    raw = getattr(getattr(publisher, "_Publisher__publisher", None), "publish_raw", None)
    return raw if callable(raw) else publisher.publish


STREAM_DEPTH = 1000
"""Samples the publisher of a recorded data stream (states, teacher wrench and ground truth) keeps for a
reliable reader that falls behind: 2 s at 500 Hz. What a stalled reader (a loaded machine, a paused process)
missed is resent from them once the writer hears from it again (a heartbeat; 0.6–0.8 s after a 0.6 s stall
here); older ones are gone, and DDS reports no loss for them. With 50, a recorder stopped for 0.5 s lost 122
of every 1 000 samples of each topic; none with 1 000 (tests/test_recorder_stall.py)."""


def stream_qos():
    """The QoS of a recorded data stream's publisher: reliable, keep the last :data:`STREAM_DEPTH` samples.

    Returns
    -------
    rclpy.qos.QoSProfile
    """
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=STREAM_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE)


EXECUTORS = ("single", "multi", "events")
"""The executor kinds :func:`make_executor` builds."""


def make_executor(kind, context=None):
    """A new rclpy executor of ``kind`` (one of :data:`EXECUTORS`) on ``context`` (None: the default one).

    ``single``: SingleThreadedExecutor; ``multi``: MultiThreadedExecutor with 4 threads (for nodes whose
    callbacks block); ``events``: rclpy.experimental.EventsExecutor. The EventsExecutor of the Jazzy 7.1
    wheels runs no callback in ``spin()`` or in ``spin_once()`` without a timeout: poll it with
    ``spin_once(timeout_sec=...)`` (:func:`run_node` does). It has no guard conditions and ignores callback
    groups; services with plain callbacks and coroutine tasks (``create_task``) work, services with a
    coroutine callback through :func:`serve_coroutines`.
    """
    if kind not in EXECUTORS:
        raise ValueError(f"executor: expected one of {', '.join(map(repr, EXECUTORS))}, got {kind!r}")
    from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
    from rclpy.experimental import EventsExecutor

    if kind == "events":
        return EventsExecutor(context=context)
    if kind == "single":
        return SingleThreadedExecutor(context=context)
    return MultiThreadedExecutor(num_threads=4, context=context)


def serve_coroutines(node, service):
    """Let ``service`` of ``node`` (an rclpy Service whose callback may be a coroutine function) be answered
    under every executor, the EventsExecutor of the Jazzy 7.1 wheels included.

    That executor calls the callback and passes what it returns, a coroutine for an ``async`` callback, to
    ``service.send_response(result, header)``; the stock method refuses a coroutine (TypeError, out of the
    spin loop: the node dies). The method is replaced on this one service: a coroutine becomes a task of the
    node's executor (it may await futures while other callbacks run) and its result is sent with the request's
    header when it finishes. A response (every other executor awaits the coroutine itself) goes out unchanged.
    Returns ``service``.
    """
    import inspect

    send = service.send_response

    def send_response(result, header):
        if not inspect.iscoroutine(result):
            return send(result, header)

        async def finish():
            response = await result
            if response is not None:
                send(response, header)
        node.executor.create_task(finish)
        return None

    service.send_response = send_response
    return service


def run_node(factory, prog, description, parameters=(), args=None, executor="single"):
    """Create the node with ``factory()`` and spin it until Ctrl-C / SIGTERM / external shutdown.

    Parameters
    ----------
    factory : callable () -> rclpy.node.Node
    prog, description : str
        Shown by ``--help``.
    parameters : sequence of (name, default, description)
        Shown by ``--help``.
    executor : {"single", "multi", "events"}
        See :func:`make_executor`. ``events`` (~5x the message rate of the SingleThreadedExecutor,
        ../shared/docs/RCLPY_PERF.md; docs/PERFORMANCE.md) suits every node whose callbacks do not block
        and whose coroutine service callbacks are wrapped with :func:`serve_coroutines` (without that, such a
        service is not answered and the spin loop raises).

    Returns
    -------
    int
        0 after Ctrl-C, SIGTERM or an external shutdown; 2 for a bad parameter at start.

    A ``ValueError``, ``RuntimeError`` or rclpy ``ParameterException`` (a parameter of the wrong type) raised
    while the node is created is printed as ``prog: message`` on stderr and gives exit code 2. The node's
    ``on_signal()`` (optional) runs on SIGINT / SIGTERM before anything is shut down; its ``close()``
    (optional) runs on every exit, before ``destroy_node()``.
    """
    if executor not in EXECUTORS:
        raise ValueError(f"executor: expected one of {', '.join(map(repr, EXECUTORS))}, got {executor!r}")
    argv = sys.argv[1:] if args is None else list(args)
    user_args = argv[:argv.index("--ros-args")] if "--ros-args" in argv else argv
    if "-h" in user_args or "--help" in user_args:
        print_help(prog, description, parameters)
        return 0
    ensure_loopback_env()
    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=[prog] + argv, signal_handler_options=SignalHandlerOptions.NO)
    signalled, first = [], []

    def on_signal(signum, frame):
        now = time.monotonic()
        if not signalled:
            signalled.append(signum)
            first.append(now)
        elif now - first[0] >= DUPLICATE_SIGNAL_WINDOW:  # asked again: the default action
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    node = ex = None
    try:
        node = factory()
        ex = make_executor(executor)
        ex.add_node(node)
        # what start-up built (modules, the world, the policy) lives as long as the node: the collector need
        # not walk it again in every full collection, a pause in the middle of a control loop
        gc.freeze()
        while not signalled and rclpy.ok():
            ex.spin_once(timeout_sec=SPIN_TIMEOUT)
        if signalled and hasattr(node, "on_signal"):
            node.on_signal()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, RuntimeError, ParameterException) as exc:
        if node is None:  # a bad parameter refused at start: say why, no traceback
            print(f"{prog}: {exc}", file=sys.stderr)
            return 2
        raise
    finally:
        if ex is not None:  # no callback may still run (a worker thread of "multi") on a node being closed
            ex.shutdown(timeout_sec=1.0)
        if node is not None:
            close = getattr(node, "close", None)
            if close is not None:
                close()
            node.destroy_node()
        rclpy.try_shutdown()
        for s, handler in previous.items():  # stopped by a signal: the node is done, the process exits; a
            # forwarded copy arriving now (even during interpreter shutdown) is ignored, not a kill
            signal.signal(s, signal.SIG_IGN if signalled else handler)
    return 0
