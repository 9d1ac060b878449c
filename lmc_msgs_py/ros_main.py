"""The one ``main`` every node uses (Jazzy form): ``--help`` without starting DDS, a clean shutdown on
Ctrl-C / SIGTERM, DDS kept on loopback unless the user chose a range. rclpy is imported only when called."""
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
    executor : {"single", "multi"}
        ``single``: SingleThreadedExecutor; ``multi``: MultiThreadedExecutor (for nodes whose callbacks
        block). Not rclpy.experimental.EventsExecutor: faster here, but with the Jazzy 7.1 wheels it left
        service requests unanswered (measured: a Trigger call timed out, the same node answered under
        SingleThreadedExecutor).
    """
    argv = sys.argv[1:] if args is None else list(args)
    user_args = argv[:argv.index("--ros-args")] if "--ros-args" in argv else argv
    if "-h" in user_args or "--help" in user_args:
        print_help(prog, description, parameters)
        return 0
    ensure_loopback_env()
    import rclpy
    from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor

    rclpy.init(args=[prog] + argv)
    signal.signal(signal.SIGTERM, lambda *_: rclpy.try_shutdown())
    node = None
    try:
        node = factory()
        ex = SingleThreadedExecutor() if executor == "single" else MultiThreadedExecutor(num_threads=4)
        ex.add_node(node)
        ex.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, RuntimeError) as exc:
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
