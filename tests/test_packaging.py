"""Packaging: the numerical core does not import rclpy; the ROS package layout is what `ros2 run` expects."""
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ["lmc_msgs_py", "lmc_learning", "lmc_control", "lmc_sim_bridge"]
NODES = ["sim", "teacher", "recorder", "learner", "executor"]


def package_modules(pkg):
    """Every module of a package, found on disk (subpackages at any depth, nothing imported)."""
    mods = []
    for f in sorted((ROOT / pkg).rglob("*.py")):
        parts = list(f.relative_to(ROOT).with_suffix("").parts)
        if "__pycache__" in parts or parts[-1] == "__main__":
            continue
        if parts[-1] == "__init__":
            parts.pop()
        mods.append(".".join(parts))
    return mods


def is_node_module(mod):
    return "nodes" in mod.split(".")[1:]


def core_modules():
    """Every module of the four packages except the ROS nodes (``<pkg>.nodes``, which import rclpy). The
    app ``lmc`` (the command, orchestration) is not one of them: it may import rclpy."""
    return [m for pkg in PACKAGES for m in package_modules(pkg) if not is_node_module(m)]


def node_entry_modules():
    """The modules of the node entry points in pyproject.toml (``lmc-sim = "pkg.nodes.mod:main"``)."""
    pyproject = (ROOT / "pyproject.toml").read_text()
    return sorted(set(re.findall(r'^lmc-\w+\s*=\s*"([\w.]+):\w+"', pyproject, re.M)))


def test_core_does_not_import_rclpy():
    mods = core_modules()
    assert "lmc_learning" in mods and "lmc_control" in mods and "lmc_sim_bridge" in mods
    assert any(m.startswith("lmc_msgs_py.") for m in mods)
    assert not any(is_node_module(m) or m.split(".")[0] == "lmc" for m in mods)
    code = (
        "import importlib, sys\n"
        f"mods = {mods!r}\n"
        "for m in mods:\n"
        "    importlib.import_module(m)\n"
        "bad = sorted(k for k in sys.modules if k == 'rclpy' or k.startswith('rclpy.'))\n"
        "print(len(mods), bad)\n"
        "sys.exit(1 if bad else 0)\n"
    )
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, f"core imported rclpy: {res.stdout} {res.stderr[-2000:]}"


def test_node_modules_do_import_rclpy_so_the_check_above_can_fail():
    """The detector works: a fresh interpreter has no rclpy, importing a node module (each declared entry
    point's module, in its own interpreter) pulls it in."""
    mods = node_entry_modules()
    assert "lmc_control.nodes.executor_node" in mods and all(is_node_module(m) for m in mods), mods
    code = (
        "import importlib, sys\n"
        "before = 'rclpy' in sys.modules\n"
        "importlib.import_module(sys.argv[1])\n"
        "print(before, 'rclpy' in sys.modules)\n"
    )
    procs = {m: subprocess.Popen([sys.executable, "-c", code, m], cwd=ROOT, stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True) for m in mods}
    for m, p in procs.items():
        out, err = p.communicate(timeout=120)
        assert p.returncode == 0, f"{m}: {err[-2000:]}"
        assert out.split() == ["False", "True"], f"{m}: rclpy before/after import: {out}"


def test_versions_agree():
    pyproject = (ROOT / "pyproject.toml").read_text()
    pkg_xml = (ROOT / "package.xml").read_text()
    v_py = re.search(r'^version\s*=\s*"([^"]+)"', pyproject, re.M).group(1)
    v_xml = re.search(r"<version>([^<]+)</version>", pkg_xml).group(1)
    import lmc_msgs_py

    assert v_py == v_xml == lmc_msgs_py.__version__
    assert "<name>lmc</name>" in pkg_xml
    assert re.search(r'^name\s*=\s*"lmc"', pyproject, re.M)


def test_shims_are_executable_and_declared():
    pyproject = (ROOT / "pyproject.toml").read_text()
    for exe in NODES:
        shim = ROOT / "ros" / "lib" / exe
        assert shim.is_file() and os.access(shim, os.X_OK), shim
        assert f"lmc-{exe}" in shim.read_text()
        assert f'"ros/lib/{exe}"' in pyproject
        assert re.search(rf"^lmc-{exe}\s*=", pyproject, re.M)


@pytest.mark.slow
def test_ros2_run_lookup_with_ament_index(tmp_path):
    """Install into a scratch prefix, then do what `ros2 run lmc <exe>` does: find the prefix holding the
    package marker on AMENT_PREFIX_PATH and run PREFIX/lib/lmc/<exe>."""
    prefix = tmp_path / "prefix"
    # --ignore-installed: never uninstall the copy in this environment (pip would, for --prefix alone)
    cmd = [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation", "--ignore-installed",
           "--prefix", str(prefix), str(ROOT)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    env = dict(os.environ, AMENT_PREFIX_PATH=f"{prefix}{os.pathsep}{os.environ.get('AMENT_PREFIX_PATH', '')}")
    code = (
        "from ament_index_python.packages import get_package_prefix, get_package_share_directory\n"
        "import os\n"
        "p = get_package_prefix('lmc'); print(p); print(get_package_share_directory('lmc'))\n"
    )
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    found_prefix = Path(res.stdout.split()[0])
    assert found_prefix == prefix
    assert (found_prefix / "share" / "lmc" / "package.xml").is_file()
    site = next(prefix.glob("lib/python*/site-packages"))
    run_env = dict(env, PYTHONPATH=str(site))
    for exe in NODES:
        launcher = found_prefix / "lib" / "lmc" / exe
        assert launcher.is_file() and os.access(launcher, os.X_OK), launcher
    # run one launcher end to end: --help must come from our argument parser, not a shell error
    res = subprocess.run([str(found_prefix / "lib" / "lmc" / "sim"), "--help"], env=run_env,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "lmc-sim" in res.stdout
