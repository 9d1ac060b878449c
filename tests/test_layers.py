"""Import layers of the project, checked statically with ``ast`` on every module (function-local imports
included, relative imports resolved):

* lmc_msgs_py imports no other project package; lmc_sim_bridge and lmc_learning import only lmc_msgs_py;
  lmc_control only lmc_msgs_py and lmc_learning; the app ``lmc`` may import every package;
* a core module (any module of the four packages not under a ``nodes`` package) imports no ``nodes`` module;
* no import circles between modules.

The checker functions take a root directory, so the planted-violation tests below run them on a scratch tree.
"""
from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
APP = "lmc"
PACKAGES = ["lmc_msgs_py", "lmc_sim_bridge", "lmc_learning", "lmc_control"]
# which other project packages each package may import (its own package is always allowed)
ALLOWED = {
    "lmc_msgs_py": set(),
    "lmc_sim_bridge": {"lmc_msgs_py"},
    "lmc_learning": {"lmc_msgs_py"},
    "lmc_control": {"lmc_msgs_py", "lmc_learning"},
    APP: set(PACKAGES),
}
PROJECT = set(ALLOWED)


@dataclass(frozen=True)
class Import:
    importer: str   # module doing the import
    target: str     # absolute dotted module name (``from a import b``: ``a.b`` if that is a module)
    path: str       # importer's file, relative to the root
    line: int

    def where(self) -> str:
        return f"{self.path}:{self.line}"


# ---------------------------------------------------------------- collecting modules and imports

def find_modules(root: Path, packages=tuple(ALLOWED)) -> dict[str, tuple[Path, bool]]:
    """Dotted module name -> (file, is_package) for every .py file under the given top-level packages."""
    mods = {}
    for pkg in packages:
        base = root / pkg
        if not base.is_dir():
            continue
        for f in sorted(base.rglob("*.py")):
            rel = f.relative_to(root)
            if any(part.startswith(".") or part == "__pycache__" for part in rel.parts):
                continue
            parts = list(rel.with_suffix("").parts)
            is_pkg = parts[-1] == "__init__"
            if is_pkg:
                parts.pop()
            mods[".".join(parts)] = (f, is_pkg)
    return mods


def _resolve_relative(modname: str, is_pkg: bool, level: int, module: str | None) -> str:
    """The absolute name of ``from <level dots><module> import ...`` written in module ``modname``."""
    if level == 0:
        return module or ""
    package = modname if is_pkg else modname.rpartition(".")[0]
    parts = package.split(".")
    if level - 1 >= len(parts):
        raise ValueError(f"relative import beyond the top-level package in {modname}")
    base = ".".join(parts[: len(parts) - (level - 1)])
    return f"{base}.{module}" if module else base


def _raw_imports(modname: str, path: Path, is_pkg: bool):
    """(line, absolute module, [(imported name, bound name)] or None) for every import statement anywhere
    in the file (function bodies, ``if`` / ``try`` blocks included), and for ``importlib.import_module`` /
    ``__import__`` calls with a constant name."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name, None
        elif isinstance(node, ast.ImportFrom):
            base = _resolve_relative(modname, is_pkg, node.level, node.module)
            yield node.lineno, base, [(a.name, a.asname or a.name) for a in node.names]
        elif (isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant)
              and isinstance(node.args[0].value, str)
              and ((isinstance(node.func, ast.Attribute) and node.func.attr == "import_module")
                   or (isinstance(node.func, ast.Name) and node.func.id == "__import__"))):
            yield node.lineno, node.args[0].value, None


def _reexports(mods) -> dict[str, dict[str, str]]:
    """For each package ``__init__``: bound name -> its own submodule the name is imported from
    (``from .sub import name`` / ``from pkg.sub import name as bound``)."""
    out = {}
    for modname, (path, is_pkg) in mods.items():
        if not is_pkg:
            continue
        table = {}
        for _, base, names in _raw_imports(modname, path, True):
            if names is None or not base.startswith(modname + "."):
                continue
            for n, bound in names:
                if n != "*" and f"{base}.{n}" not in mods:
                    table[bound] = base
        out[modname] = table
    return out


def collect_imports(root: Path) -> tuple[dict, list[Import]]:
    """All imports of project packages made by project modules under ``root``.

    ``import a.b`` is an import of module ``a.b`` (a package's name stands for its ``__init__``);
    ``from a import b`` is an import of ``a.b`` when that is a module, else of ``a``. A name a package
    ``__init__`` only re-exports from one of its own submodules is taken from that submodule: the
    ``__init__`` is a facade, the dependency is on the module that defines the name.
    """
    mods = find_modules(root)
    reexp = _reexports(mods)
    out = []
    for modname, (path, is_pkg) in sorted(mods.items()):
        rel = str(path.relative_to(root))
        for line, base, names in _raw_imports(modname, path, is_pkg):
            if base.split(".")[0] not in PROJECT:
                continue
            if names is None:
                targets = [base]
            else:
                targets = []
                for n, _ in names:
                    t = f"{base}.{n}" if f"{base}.{n}" in mods else base
                    for _ in range(len(mods)):  # follow re-exports down to the defining module
                        if n not in reexp.get(t, {}) or reexp[t][n] == modname:
                            break
                        t = reexp[t][n]
                    targets.append(t)
            for t in dict.fromkeys(targets):
                out.append(Import(modname, t, rel, line))
    return mods, out


def _top(name: str) -> str:
    return name.split(".")[0]


def _is_nodes(name: str) -> bool:
    return "nodes" in name.split(".")[1:]


def is_core(name: str) -> bool:
    """A module of the four packages that is not a ROS node module (the app ``lmc`` is not core)."""
    return _top(name) in PACKAGES and not _is_nodes(name)


# ---------------------------------------------------------------- the rules

def layer_violations(root: Path) -> list[str]:
    """One line per import of a project package the importer's package may not import."""
    _, imports = collect_imports(root)
    bad = []
    for imp in imports:
        src, dst = _top(imp.importer), _top(imp.target)
        if src != dst and dst not in ALLOWED[src]:
            may = ", ".join(sorted(ALLOWED[src])) or "no other project package"
            bad.append(f"{imp.importer} -> {imp.target} ({imp.where()}): {src} may import only {may}")
    return sorted(set(bad))


def core_imports_nodes(root: Path) -> list[str]:
    """One line per import of a ``nodes`` module by a core module."""
    _, imports = collect_imports(root)
    return sorted({f"{i.importer} -> {i.target} ({i.where()}): core module imports a nodes module"
                   for i in imports if is_core(i.importer) and _is_nodes(i.target)})


def _sccs(nodes, edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components (Tarjan, iterative)."""
    index, low, on_stack, stack, out = {}, {}, set(), [], []
    counter = 0
    for start in sorted(nodes):
        if start in index:
            continue
        work = [(start, iter(sorted(edges.get(start, ()))))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(edges.get(w, ())))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                out.append(sorted(comp))
    return out


def _shortest_path(src: str, dst: str, comp: set[str], edges) -> list[str]:
    """A shortest import path src -> ... -> dst inside a component (breadth-first)."""
    prev, frontier = {src: None}, [src]
    while frontier and dst not in prev:
        nxt = []
        for v in frontier:
            for w in sorted(edges.get(v, ())):
                if w in comp and w not in prev:
                    prev[w] = v
                    nxt.append(w)
        frontier = nxt
    path = [dst]
    while prev[path[-1]] is not None:
        path.append(prev[path[-1]])
    return path[::-1]


def _covering_cycles(comp: set[str], edges) -> list[list[str]]:
    """Circles (a -> ... -> a) that together use every import inside a strongly connected component: for
    each import a -> b not on a circle listed yet, the shortest way back b -> ... -> a."""
    cycles, covered = [], set()
    for a in sorted(comp):
        for b in sorted(edges.get(a, ())):
            if b not in comp or (a, b) in covered:
                continue
            cyc = [a] + _shortest_path(b, a, comp, edges)
            i = cyc.index(min(cyc[:-1]))
            cyc = cyc[i:-1] + cyc[:i] + [cyc[i]]
            covered.update(zip(cyc, cyc[1:]))
            cycles.append(cyc)
    return cycles


def _init_to_own_child(a: str, b: str, mods) -> bool:
    return mods[a][1] and b.startswith(a + ".")


def import_circles(root: Path) -> tuple[list[str], list[str]]:
    """(circles, ignored): one line per circle of the module import graph (for each strongly connected
    component, circles that together use every import inside it).

    An edge from a package ``__init__`` to one of its own submodules (a re-export) is special: Python
    runs ``pkg/__init__`` before any ``pkg.sub`` anyway, so a submodule always sees its package
    partially initialised and a facade ``__init__`` importing its parts adds no new ordering between
    separate modules. A component is therefore examined without those edges first: if it still has a
    circle, that circle is reported. If every circle in it runs through such an edge and the whole
    component lies inside that one package (the package's parts using names from its own ``__init__``),
    it is listed as ignored: whether it works depends only on the order of lines in that ``__init__``,
    which importing the package exercises. A circle through such an edge that leaves the package
    (``pkg -> pkg.sub -> other -> pkg``) is a real circle and is reported.
    """
    mods, imports = collect_imports(root)
    edges: dict[str, set[str]] = {}
    lines: dict[tuple[str, str], set[int]] = {}
    for i in imports:
        if i.target in mods and i.target != i.importer:
            edges.setdefault(i.importer, set()).add(i.target)
            lines.setdefault((i.importer, i.target), set()).add(i.line)

    def where(a, b):
        return f"{mods[a][0].relative_to(root)}:{','.join(map(str, sorted(lines[(a, b)])))}"

    def describe(comp, es, note=""):
        return [f"circle: {' -> '.join(cyc)} ({', '.join(where(a, b) for a, b in zip(cyc, cyc[1:]))}){note}"
                for cyc in _covering_cycles(set(comp), es)]

    circles, ignored = [], []
    for comp in _sccs(mods, edges):
        if len(comp) < 2:
            continue
        cs = set(comp)
        inner = {a: {b for b in edges.get(a, ()) if b in cs and not _init_to_own_child(a, b, mods)}
                 for a in comp}
        real = [c for c in _sccs(comp, inner) if len(c) > 1]
        for c in real:
            circles += describe(c, inner)
        if real:
            continue
        pkgs = [p for p in comp if mods[p][1] and all(m == p or m.startswith(p + ".") for m in comp)]
        if pkgs:
            ignored += describe(comp, edges, f": only package {pkgs[0]} and its own submodules")
        else:
            circles += describe(comp, edges)
    return sorted(circles), sorted(ignored)


# ---------------------------------------------------------------- the real tree

def _report(title, lines):
    print(f"{title}: {len(lines)}")
    for line in lines:
        print("  " + line)
    return f"{title}: {len(lines)}\n" + "\n".join(lines)


def test_real_tree_is_parsed():
    mods, imports = collect_imports(ROOT)
    assert {"lmc_msgs_py", "lmc_control.nodes.executor_node", "lmc.cli"} <= set(mods)
    assert any(i.importer == "lmc_control.nodes.executor_node" and _top(i.target) == "lmc_msgs_py"
               for i in imports)


def test_project_imports_name_existing_modules():
    """Every ``import a.b`` / ``from a.b import c`` of a project package names a module of the tree (an
    import left behind by a move fails here, with its line, before it fails at run time)."""
    mods, imports = collect_imports(ROOT)
    bad = sorted({f"{i.importer} -> {i.target} ({i.where()}): no such module" for i in imports
                  if i.target not in mods})
    if bad:
        pytest.fail(_report("imports of missing modules", bad), pytrace=False)


def test_packages_import_only_lower_layers():
    bad = layer_violations(ROOT)
    if bad:
        pytest.fail(_report("imports across layers", bad), pytrace=False)


def test_core_modules_do_not_import_nodes():
    bad = core_imports_nodes(ROOT)
    if bad:
        pytest.fail(_report("core modules importing nodes modules", bad), pytrace=False)


def test_no_import_circles():
    circles, ignored = import_circles(ROOT)
    _report("ignored package-internal circles", ignored)
    if circles:
        pytest.fail(_report("import circles", circles), pytrace=False)


# ---------------------------------------------------------------- the checker on planted violations

def _tree(root: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        f = root / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(text)
    return root


def _planted(tmp_path):
    return _tree(tmp_path, {
        "lmc_msgs_py/__init__.py": "__version__ = '0'\n",
        "lmc_msgs_py/names.py": "X = 1\n",
        # a core module of the simulator importing the controllers
        "lmc_sim_bridge/__init__.py": "",
        "lmc_sim_bridge/physics.py": "from lmc_msgs_py import names\nimport lmc_control.safety\n",
        "lmc_sim_bridge/nodes/__init__.py": "",
        "lmc_sim_bridge/nodes/sim_node.py": "import rclpy\nfrom ..physics import *\n",
        "lmc_learning/__init__.py": "",
        "lmc_learning/hmm.py": "from lmc_msgs_py.names import X\n",
        # a node module is held to its package's layer too
        "lmc_learning/nodes/__init__.py": "",
        "lmc_learning/nodes/learner_node.py": "import rclpy\nfrom lmc_sim_bridge.worlds import get_world\n",
        "lmc_control/__init__.py": "",
        "lmc_control/safety.py": "from lmc_learning import hmm\n",
        # a function-local, relative import of a nodes module by a core module
        "lmc_control/executor_core.py": "def f():\n    from .nodes import executor_node\n",
        "lmc_control/nodes/__init__.py": "",
        "lmc_control/nodes/executor_node.py": "from lmc_control.safety import *\n",
        # a two-module circle
        "lmc_control/a.py": "from lmc_control.b import g\ndef f(): pass\n",
        "lmc_control/b.py": "def g():\n    from . import a\n",
        # a facade package: the __init__ re-exports its parts, a part uses a re-exported name: no circle
        "lmc_control/pol/__init__.py": "from .core import Runner\nfrom .gains import K as GAIN\n",
        "lmc_control/pol/core.py": "from lmc_control.pol import GAIN\nclass Runner: pass\n",
        "lmc_control/pol/gains.py": "K = 1\n",
        # the app imports everything, nodes included
        "lmc/__init__.py": "",
        "lmc/cli.py": "import lmc_sim_bridge.nodes.sim_node\nfrom lmc_control import executor_core\n",
    })


def test_checker_reports_a_core_module_importing_a_higher_package(tmp_path):
    root = _planted(tmp_path)
    assert layer_violations(root) == [
        "lmc_learning.nodes.learner_node -> lmc_sim_bridge.worlds (lmc_learning/nodes/learner_node.py:2): "
        "lmc_learning may import only lmc_msgs_py",
        "lmc_sim_bridge.physics -> lmc_control.safety (lmc_sim_bridge/physics.py:2): "
        "lmc_sim_bridge may import only lmc_msgs_py"]


def test_checker_reports_a_function_local_import_of_a_nodes_module(tmp_path):
    root = _planted(tmp_path)
    assert core_imports_nodes(root) == [
        "lmc_control.executor_core -> lmc_control.nodes.executor_node (lmc_control/executor_core.py:2): "
        "core module imports a nodes module"]


def test_checker_reports_a_two_module_circle_and_not_a_facade(tmp_path):
    root = _planted(tmp_path)
    circles, ignored = import_circles(root)
    print(f"circles: {len(circles)}", *circles, sep="\n")
    assert circles == ["circle: lmc_control.a -> lmc_control.b -> lmc_control.a "
                       "(lmc_control/a.py:1, lmc_control/b.py:2)"]
    assert ignored == []


def test_checker_ignores_only_a_circle_inside_one_package(tmp_path):
    """A part using a name the ``__init__`` defines itself is listed as ignored; the same circle through a
    module outside the package is reported."""
    root = _tree(tmp_path, {
        "lmc_learning/__init__.py": "",
        "lmc_learning/pkg/__init__.py": "V = 1\nfrom .part import P\n",
        "lmc_learning/pkg/part.py": "from lmc_learning.pkg import V\nP = V\n",
        "lmc_learning/q/__init__.py": "from .part import P\nV = 1\n",
        "lmc_learning/q/part.py": "from lmc_learning import other\nP = 1\n",
        "lmc_learning/other.py": "from lmc_learning.q import V\n",
    })
    circles, ignored = import_circles(root)
    assert ignored == ["circle: lmc_learning.pkg -> lmc_learning.pkg.part -> lmc_learning.pkg "
                       "(lmc_learning/pkg/__init__.py:2, lmc_learning/pkg/part.py:1): "
                       "only package lmc_learning.pkg and its own submodules"]
    assert circles == ["circle: lmc_learning.other -> lmc_learning.q -> lmc_learning.q.part "
                       "-> lmc_learning.other "
                       "(lmc_learning/other.py:1, lmc_learning/q/__init__.py:1, lmc_learning/q/part.py:1)"]


def test_relative_imports_resolve_to_absolute_names(tmp_path):
    root = _tree(tmp_path, {
        "lmc_control/__init__.py": "from . import x\n",
        "lmc_control/x.py": "from .sub.y import z\n",
        "lmc_control/sub/__init__.py": "from ..x import *\nfrom . import y\n",
        "lmc_control/sub/y.py": "z = 1\n",
    })
    _, imports = collect_imports(root)
    assert {(i.importer, i.target) for i in imports} == {
        ("lmc_control", "lmc_control.x"), ("lmc_control.x", "lmc_control.sub.y"),
        ("lmc_control.sub", "lmc_control.x"), ("lmc_control.sub", "lmc_control.sub.y")}


def test_every_circle_of_a_component_is_listed(tmp_path):
    """a <-> b and b <-> c form one strongly connected component: both circles are listed, one line each;
    a three-module ring is one circle."""
    root = _tree(tmp_path, {
        "lmc_learning/__init__.py": "",
        "lmc_learning/a.py": "def f():\n    import lmc_learning.b\n",
        "lmc_learning/b.py": "from lmc_learning import a, c\n",
        "lmc_learning/c.py": "from .b import x\n",
        "lmc_learning/r1.py": "from . import r2\n",
        "lmc_learning/r2.py": "from . import r3\n",
        "lmc_learning/r3.py": "from . import r1\n",
    })
    circles, ignored = import_circles(root)
    assert circles == [
        "circle: lmc_learning.a -> lmc_learning.b -> lmc_learning.a "
        "(lmc_learning/a.py:2, lmc_learning/b.py:1)",
        "circle: lmc_learning.b -> lmc_learning.c -> lmc_learning.b "
        "(lmc_learning/b.py:1, lmc_learning/c.py:1)",
        "circle: lmc_learning.r1 -> lmc_learning.r2 -> lmc_learning.r3 -> lmc_learning.r1 "
        "(lmc_learning/r1.py:1, lmc_learning/r2.py:1, lmc_learning/r3.py:1)"]
    assert ignored == []
