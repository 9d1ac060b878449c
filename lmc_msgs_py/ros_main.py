"""The one ``main`` every node uses (Jazzy form): ``--help`` without starting DDS, a clean shutdown on
Ctrl-C / SIGTERM, DDS kept on loopback unless the user chose a range, a bad parameter refused in one line
(exit code 2). rclpy is imported only when a node is run, so this module stays importable without ROS."""
from __future__ import annotations

import os
import signal
import sys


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
        ``single``: SingleThreadedExecutor; ``multi``: MultiThreadedExecutor (for nodes whose callbacks
        block); ``events``: rclpy.experimental.EventsExecutor, polled with a timeout (its ``spin()`` and
        ``spin_once()`` without one never run a callback with the Jazzy 7.1 wheels). ``events`` is for the
        recorder: ~5x the message rate of the SingleThreadedExecutor (docs: RCLPY_PERF). Other nodes keep
        the other two: under EventsExecutor a node with these wheels left service requests unanswered
        (measured: a Trigger call timed out, the same node answered under SingleThreadedExecutor).

    A ``ValueError``, ``RuntimeError`` or rclpy ``ParameterException`` (a parameter of the wrong type) raised
    while the node is created is printed as ``prog: message`` on stderr and gives exit code 2.
    """
    if executor not in ("single", "multi", "events"):
        raise ValueError(f"executor: expected 'single', 'multi' or 'events', got {executor!r}")
    argv = sys.argv[1:] if args is None else list(args)
    user_args = argv[:argv.index("--ros-args")] if "--ros-args" in argv else argv
    if "-h" in user_args or "--help" in user_args:
        print_help(prog, description, parameters)
        return 0
    ensure_loopback_env()
    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor
    from rclpy.experimental import EventsExecutor

    rclpy.init(args=[prog] + argv)
    signal.signal(signal.SIGTERM, lambda *_: rclpy.try_shutdown())
    node = None
    try:
        node = factory()
        if executor == "events":
            ex = EventsExecutor()
            ex.add_node(node)
            while rclpy.ok():
                ex.spin_once(timeout_sec=0.2)
        else:
            ex = SingleThreadedExecutor() if executor == "single" else MultiThreadedExecutor(num_threads=4)
            ex.add_node(node)
            ex.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, RuntimeError, ParameterException) as exc:
        if node is None:  # a bad parameter refused at start: say why, no traceback
            print(f"{prog}: {exc}", file=sys.stderr)
            return 2
        raise
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if close is not None:
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
