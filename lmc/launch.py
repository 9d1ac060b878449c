"""``lmc launch FILE.launch.yaml [name:=value ...]``: run a ROS 2 YAML launch file through the project's
process runner (:class:`lmc.procs.NodeGroup`), for installs without ``ros2 launch`` (the PyPI wheels have
none).

The same files run under ``ros2 launch lmc FILE.launch.yaml`` in a Jazzy install. This runner takes a
subset of the format, and refuses anything else with the file, the line and what it expected (exit 2), so
a file never runs differently here than under ``ros2 launch``:

- the file is a mapping with the one key ``launch``, a list of entities;
- ``arg``: ``name``, ``default``, ``description``; set from the command line as ``name:=value``
  (an argument without a default must be given; an undeclared one is refused);
- ``node``: ``pkg`` (``lmc``), ``exec`` (an executable of the package: see :data:`lmc.procs.NODE_MODULES`),
  ``name``, ``namespace``, ``param`` (a list of ``{name, value}``), ``output`` (``screen`` or ``log``:
  here every node logs to its file in the log folder), ``on_exit`` (``shutdown``: when that node exits,
  every other node is stopped and its exit code is the command's);
- substitution ``$(var NAME)`` only, in any string value. A ``param`` value that holds a substitution
  is read as YAML after substituting (``"$(var seed)"`` with ``seed:=3`` is the integer 3), as launch_ros
  does.

Nodes start in the order of the file, DDS on loopback unless the user chose a range, in the caller's
``ROS_DOMAIN_ID``. Ctrl-C / SIGTERM stop every node (``lmc.cli``); so does the exit of an ``on_exit:
shutdown`` node. Without one, the command runs until interrupted or until every node has exited.
"""
from __future__ import annotations

import os
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

ARG_KEYS = ("name", "default", "description")
NODE_KEYS = ("pkg", "exec", "name", "namespace", "param", "output", "on_exit")
PARAM_KEYS = ("name", "value")
PACKAGE = "lmc"
_SUBST = re.compile(r"\$\(\s*([A-Za-z0-9_-]+)((?:\s+[^)]*)?)\)")


class LaunchFileError(ValueError):
    """A launch file (or a command-line argument) this runner cannot run; the message names the line."""


@dataclass
class NodeEntry:
    """One ``node`` entity, substitutions resolved."""

    exec: str
    name: str | None
    namespace: str | None
    params: dict = field(default_factory=dict)
    shutdown_on_exit: bool = False
    line: int = 0

    @property
    def key(self):
        """A unique, file-name-safe key for the node's log."""
        full = f"{(self.namespace or '').strip('/')}/{self.name or self.exec}".strip("/")
        return full.replace("/", "_")


def parse_overrides(items):
    """``["a:=1", "b:=x"]`` -> ``{"a": "1", "b": "x"}``; LaunchFileError for an item without ``:=``."""
    out = {}
    for item in items:
        name, sep, value = item.partition(":=")
        if not sep or not name.strip():
            raise LaunchFileError(f"launch argument {item!r}: expected name:=value")
        out[name.strip()] = value
    return out


class _Reader:
    """Walks the composed YAML nodes of one file, so every error can name its line."""

    def __init__(self, source):
        self.source = source
        self._loader = yaml.SafeLoader("")
        self.args = {}  # name -> value (str)
        self.declared = {}  # name -> description

    def fail(self, node, text):
        raise LaunchFileError(f"{self.source}:{node.start_mark.line + 1}: {text}")

    def value(self, node):
        return self._loader.construct_object(node, deep=True)

    def mapping(self, node, what, allowed):
        if not isinstance(node, yaml.MappingNode):
            self.fail(node, f"{what}: expected a mapping of {', '.join(allowed)}")
        out = {}
        for k, v in node.value:
            key = self.value(k)
            if key not in allowed:
                self.fail(k, f"{what}: key {key!r} is not supported here (supported: {', '.join(allowed)}; "
                             f"see `lmc launch --help`)")
            out[key] = v
        return out

    def text(self, node, what):
        """A scalar as a string, substitutions resolved."""
        if not isinstance(node, yaml.ScalarNode):
            self.fail(node, f"{what}: expected a string")
        v = self.value(node)
        return self.substitute(node, v if isinstance(v, str) else str(v), what)

    def substitute(self, node, text, what):
        def one(m):
            kind, rest = m.group(1), m.group(2).strip()
            if kind != "var":
                self.fail(node, f"{what}: substitution $({kind} ...) is not supported (only $(var NAME))")
            if rest not in self.args:
                self.fail(node, f"{what}: $(var {rest}) names no launch argument declared before it "
                                f"(declared: {', '.join(self.args) or 'none'})")
            return self.args[rest]
        return _SUBST.sub(one, text)

    def param_value(self, node, what):
        if isinstance(node, yaml.ScalarNode):
            v = self.value(node)
            if isinstance(v, str) and _SUBST.search(v):
                return yaml.safe_load(self.substitute(node, v, what))
            return v
        if isinstance(node, yaml.SequenceNode):
            return [self.param_value(n, what) for n in node.value]
        self.fail(node, f"{what}: expected a scalar or a list of scalars")

    def arg(self, node, overrides):
        m = self.mapping(node, "arg", ARG_KEYS)
        if "name" not in m:
            self.fail(node, "arg: needs a name")
        name = self.text(m["name"], "arg name")
        if name in overrides:
            value = overrides[name]
        elif "default" in m:
            value = self.text(m["default"], f"arg {name} default")
        else:
            self.fail(node, f"arg {name}: has no default; give it on the command line as {name}:=VALUE")
        self.args[name] = value
        self.declared[name] = self.text(m["description"], "description") if "description" in m else ""

    def node(self, node, modules):
        m = self.mapping(node, "node", NODE_KEYS)
        for key in ("pkg", "exec"):
            if key not in m:
                self.fail(node, f"node: needs {key!r}")
        pkg, exe = self.text(m["pkg"], "pkg"), self.text(m["exec"], "exec")
        if pkg != PACKAGE:
            self.fail(m["pkg"], f"node: pkg {pkg!r} is not run here; expected {PACKAGE!r}")
        if exe not in modules:
            self.fail(m["exec"], f"node: exec {exe!r} is not an executable of {PACKAGE} (expected one of "
                                 f"{', '.join(modules)})")
        entry = NodeEntry(exe, None, None, line=node.start_mark.line + 1)
        if "name" in m:
            entry.name = self.text(m["name"], "name")
        if "namespace" in m:  # relative: under the root, as launch_ros makes it
            ns = self.text(m["namespace"], "namespace").strip()
            entry.namespace = ("/" + ns.lstrip("/")).rstrip("/") or None
        if "output" in m and self.text(m["output"], "output") not in ("screen", "log", "both"):
            self.fail(m["output"], "node: output: expected screen, log or both")
        if "on_exit" in m:
            if self.text(m["on_exit"], "on_exit") != "shutdown":
                self.fail(m["on_exit"], "node: on_exit: expected shutdown (the only value of the format)")
            entry.shutdown_on_exit = True
        if "param" in m:
            if not isinstance(m["param"], yaml.SequenceNode):
                self.fail(m["param"], "node: param: expected a list of {name, value}")
            for pn in m["param"].value:
                p = self.mapping(pn, "param", PARAM_KEYS)
                if set(p) != set(PARAM_KEYS):
                    self.fail(pn, "param: expected both name and value")
                pname = self.text(p["name"], "param name")
                if pname in entry.params:
                    self.fail(pn, f"param {pname!r} given twice")
                entry.params[pname] = self.param_value(p["value"], f"param {pname}")
        return entry


def parse_launch(text, source="<launch>", overrides=None, modules=None):
    """The nodes of a YAML launch file, substitutions resolved.

    Parameters
    ----------
    text : str
        The file's content.
    source : str
        Its name, shown in every error.
    overrides : dict, optional
        ``{arg name: value}`` from the command line.
    modules : mapping, optional
        Executable name -> module; default :data:`lmc.procs.NODE_MODULES`.

    Returns
    -------
    nodes : list of NodeEntry
    args : dict
        ``{name: (value, description)}`` of the declared arguments.

    Raises
    ------
    LaunchFileError
        ``source:line: what is wrong`` for anything outside the supported subset (module docstring).
    """
    if modules is None:
        from lmc.procs import NODE_MODULES as modules
    overrides = dict(overrides or {})
    r = _Reader(source)
    try:
        root = yaml.compose(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f":{mark.line + 1}" if mark is not None else ""
        raise LaunchFileError(f"{source}{line}: not YAML: {getattr(exc, 'problem', exc)}") from None
    if root is None:
        raise LaunchFileError(f"{source}:1: empty; expected a mapping with the key 'launch'")
    top = r.mapping(root, "launch file", ("launch",))
    if "launch" not in top or not isinstance(top["launch"], yaml.SequenceNode):
        r.fail(root, "expected 'launch:' followed by a list of entities")
    nodes = []
    for ent in top["launch"].value:
        if not isinstance(ent, yaml.MappingNode) or len(ent.value) != 1:
            r.fail(ent, "expected one entity per list item, e.g. '- node: {...}'")
        kind_node, body = ent.value[0]
        kind = r.value(kind_node)
        if kind == "arg":
            r.arg(body, overrides)
        elif kind == "node":
            nodes.append(r.node(body, modules))
        else:
            r.fail(kind_node, f"entity {kind!r} is not supported (supported: arg, node; see `lmc launch "
                              f"--help`)")
    unknown = sorted(set(overrides) - set(r.args))
    if unknown:
        raise LaunchFileError(f"{source}: no launch argument {unknown[0]!r} (declared: "
                              f"{', '.join(r.args) or 'none'})")
    if not nodes:
        raise LaunchFileError(f"{source}: starts no node")
    keys = [n.key for n in nodes]
    dup = next((k for k in keys if keys.count(k) > 1), None)
    if dup:
        raise LaunchFileError(f"{source}: two nodes named {dup!r}; give each a name or namespace of its own")
    return nodes, {k: (v, r.declared[k]) for k, v in r.args.items()}


def find_launch_file(name):
    """``name`` as a path if it exists, else a file of that name shipped with the package
    (``share/lmc/launch`` of the install, or ``launch/`` of a source checkout)."""
    path = Path(name)
    if path.exists() or os.sep in name:
        return path
    for folder in (Path(sys.prefix) / "share" / PACKAGE / "launch",
                   Path(__file__).resolve().parents[1] / "launch"):
        if (folder / name).is_file():
            return folder / name
    return path


def default_log_dir():
    """``$ROS_LOG_DIR`` (or ``~/.ros/log``) / ``lmc_launch_<date>-<time>-<pid>``, as ros2 launch names its
    runs."""
    base = Path(os.environ.get("ROS_LOG_DIR") or Path.home() / ".ros" / "log")
    return base / f"lmc_launch_{time.strftime('%Y-%m-%d-%H-%M-%S')}-{os.getpid()}"


def run_launch(path, overrides=None, log_dir=None, say=None, poll=0.05):
    """Start every node of the launch file ``path`` and supervise them; returns the exit code.

    Returns
    -------
    int
        The exit code of the first ``on_exit: shutdown`` node to exit; without such a node, 0 when every node
        exited with 0, else 1. Ctrl-C / SIGTERM raise out of here (``lmc.cli``), after every node is stopped.

    Raises
    ------
    LaunchFileError, OSError
        A file this runner cannot run, or cannot read; nothing was started.
    """
    from lmc.procs import NodeGroup

    say = say or (lambda text: print(text, file=sys.stderr, flush=True))
    path = Path(path)
    if path.is_dir():
        raise LaunchFileError(f"{path} is a folder; expected a .launch.yaml file")
    nodes, _ = parse_launch(path.read_text(), str(path), overrides)
    log_dir = Path(log_dir) if log_dir else default_log_dir()
    with NodeGroup(log_dir=log_dir) as group:
        for n in nodes:
            p = group.start(n.key, n.exec, n.params, name=n.name, namespace=n.namespace)
            say(f"[launch] {n.exec} as {n.key} (pid {p.pid})")
        say(f"[launch] {len(nodes)} node(s) started; logs in {log_dir}")
        reported = set()
        while True:
            for n in nodes:
                code = group.procs[n.key].poll()
                if code is None or n.key in reported:
                    continue
                reported.add(n.key)
                say(f"[launch] {n.key} exited with code {code}" + ("" if code == 0 else
                                                                   f" (log: {log_dir / (n.key + '.log')})"))
                if n.shutdown_on_exit:
                    say("[launch] stopping the other nodes (on_exit: shutdown)")
                    return code
            if len(reported) == len(nodes):
                return 0 if all(group.procs[n.key].returncode == 0 for n in nodes) else 1
            time.sleep(poll)
