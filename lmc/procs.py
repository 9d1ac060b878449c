"""Start the project's nodes as separate processes and shut every one down cleanly, even on Ctrl-C.

Each node runs in a session of its own (a Ctrl-C in the terminal reaches the CLI only, which stops the nodes
in order) and is asked by the kernel to terminate if the CLI itself dies, even by SIGKILL (Linux
``PR_SET_PDEATHSIG``), so no node outlives the command that started it.
"""
from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

NODE_MODULES = {
    "sim": "lmc_sim_bridge.nodes.sim_node",
    "teacher": "lmc_sim_bridge.nodes.teacher_node",
    "handle_teacher": "lmc_sim_bridge.nodes.handle_teacher_node",
    "recorder": "lmc_learning.nodes.recorder_node",
    "learner": "lmc_learning.nodes.learner_node",
    "executor": "lmc_control.nodes.executor_node",
    "demo_driver": "lmc_sim_bridge.nodes.demo_driver_node",
}


def ros_env(extra=None):
    """The environment for child nodes: DDS on loopback unless the user chose a range."""
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("MPLBACKEND", "Agg")
    env.setdefault("PYTHONUNBUFFERED", "1")
    if extra:
        env.update(extra)
    return env


def _param_arg(name, value):
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, (list, tuple)):
        inner = ", ".join(_param_text(v) for v in value)
        text = f"[{inner}]"
    else:
        text = _param_text(value)
    return ["-p", f"{name}:={text}"]


def _param_text(v):
    if isinstance(v, str):
        return f"'{v}'" if v == "" or any(c in v for c in " ,[]:") else v
    if isinstance(v, float):
        return repr(float(v))
    return str(v)


_PR_SET_PDEATHSIG = 1


def _die_with_parent():
    """In the child before exec: SIGTERM when the parent process dies (a no-op where prctl is missing)."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


_STOPPING = []  # the NodeGroups stopping their nodes right now
_PENDING = []  # signals held until every NodeGroup has stopped its nodes


def defer_interrupt(signum):
    """For a SIGINT / SIGTERM handler: True (hold the signal) while a NodeGroup is stopping its nodes, so an
    interrupt cannot cut that short and leave a node running; :meth:`NodeGroup.stop` raises the signal again
    when it is done. False: handle it now."""
    if _STOPPING:
        _PENDING.append(signum)
        return True
    return False


class NodeGroup:
    """A set of node processes; a context manager that always stops them (SIGINT, then TERM, then KILL)."""

    def __init__(self, log_dir=None):
        self.procs = {}
        self.log_dir = Path(log_dir) if log_dir else None
        self._logs = []

    def start(self, key, node, params=None, name=None, namespace=None):
        cmd = [sys.executable, "-m", NODE_MODULES[node], "--ros-args"]
        for k, v in (params or {}).items():
            cmd += _param_arg(k, v)
        if name:
            cmd += ["-r", f"__node:={name}"]
        if namespace:
            cmd += ["-r", f"__ns:={namespace}"]
        if self.log_dir:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            # appended to, never replaced: the log of an earlier run (or any file of that name) is kept
            out = open(self.log_dir / f"{key}.log", "a")
            if out.tell():
                out.write(f"\n--- {time.strftime('%Y-%m-%d %H:%M:%S')}: {NODE_MODULES[node]} again ---\n")
                out.flush()
            self._logs.append(out)
        else:
            out = subprocess.DEVNULL
        self.procs[key] = subprocess.Popen(cmd, env=ros_env(), stdout=out, stderr=subprocess.STDOUT,
                                           start_new_session=True,
                                           preexec_fn=_die_with_parent if sys.platform == "linux" else None)
        return self.procs[key]

    def check_alive(self):
        """Raise RuntimeError naming a node that died (with the tail of its log)."""
        for key, p in self.procs.items():
            if p.poll() is not None:
                tail = ""
                if self.log_dir and (self.log_dir / f"{key}.log").exists():
                    tail = (self.log_dir / f"{key}.log").read_text(errors="replace")[-1500:]
                raise RuntimeError(f"node {key!r} exited with code {p.returncode}\n{tail}")

    def stop(self, timeout=5.0):
        """Stop every node (SIGINT to its session, TERM after ``timeout`` s, KILL 2 s later). A signal that
        :func:`defer_interrupt` holds meanwhile is raised again once every node is stopped."""
        _STOPPING.append(self)
        try:
            self._stop(timeout)
        finally:
            _STOPPING.remove(self)
            if not _STOPPING and _PENDING:
                signum = _PENDING.pop(0)
                _PENDING.clear()
                signal.raise_signal(signum)

    def _stop(self, timeout):
        for p in self.procs.values():
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + timeout
        for p in self.procs.values():
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                    p.wait(2.0)
                except (ProcessLookupError, subprocess.TimeoutExpired):
                    try:
                        os.killpg(p.pid, signal.SIGKILL)
                    except ProcessLookupError:
                        pass
        for f in self._logs:
            f.close()
        self.procs.clear()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()
        return False
