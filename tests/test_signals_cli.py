"""SIGINT and SIGTERM to an ``lmc`` command mid-run: the nodes it started are stopped (no process left), the
bag being recorded is closed (or repairable), the finished bags read, one line says it was interrupted, and
the exit code is 128 + the signal (130, 143)."""
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from _helpers import wait_until
from lmc_msgs_py.bags import bag_info, read_demo

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def _children(pid):
    """PIDs whose parent is ``pid`` (from /proc)."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(d.name))
    return out


def _running(pid):
    """True while ``pid`` exists and is not a zombie."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _cpu_ticks(pid):
    """User + system CPU time of ``pid`` in clock ticks (0 once it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0
    return int(fields[11]) + int(fields[12])


def _cmdline(pid):
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def _left(pids, marker):
    """The given PIDs still running, and any process whose command line names ``marker``."""
    named = [int(p) for p in subprocess.run(["pgrep", "-f", marker], capture_output=True, text=True).stdout.split()]
    return sorted({p for p in pids if _running(p)} | {p for p in named if p != os.getpid() and _running(p)})


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_record_demos_stops_on_a_signal(tmp_path, sig):
    out = tmp_path / f"demos_{sig.name}"
    cmd = [sys.executable, "-m", "lmc", "record-demos", "--world", "valley", "--count", "6", "--out", str(out)]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # the second demonstration is being recorded: one bag finished, one open
        wait_until(lambda: (out / "valley_1").exists() or p.poll() is not None, 240,
                   "the second bag to be opened", interval=0.1)
        assert p.poll() is None, p.communicate()[1][-3000:]
        nodes = _children(p.pid)
        modules = {m for pid in nodes for m in ("sim_node", "teacher_node", "recorder_node") if m in _cmdline(pid)}
        assert modules == {"sim_node", "teacher_node", "recorder_node"}, [_cmdline(x) for x in nodes]
        p.send_signal(sig)
        stdout, stderr = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 128 + sig, (p.returncode, stderr[-3000:])
    lines = [ln for ln in stderr.splitlines() if "interrupted" in ln and str(out) not in ln]
    assert len(lines) == 1 and sig.name in lines[0], stderr[-3000:]
    assert "Traceback" not in stderr
    wait_until(lambda: not _left(nodes, str(out)), 10.0,
               lambda: f"every node to exit; left: {[_cmdline(x) for x in _left(nodes, str(out))]}", interval=0.1)
    finished = [ln for ln in stdout.splitlines() if "messages" in ln]  # one summary line per closed bag
    bags = sorted(b for b in out.iterdir() if b.is_dir() and not b.name.startswith("."))
    assert 1 <= len(finished) < 6 and len(bags) in (len(finished), len(finished) + 1), (finished, bags)
    for bag in bags[:len(finished)]:
        assert len(read_demo(bag)) > 100
    if len(bags) > len(finished):  # the bag being recorded: closed by the recorder, or repairable
        open_bag = bags[-1]
        if not (open_bag / "metadata.yaml").exists():
            res = subprocess.run([sys.executable, "-m", "lmc", "bag-info", "--repair", str(open_bag)],
                                 capture_output=True, text=True, timeout=60)
            assert res.returncode == 0, res.stderr
        assert bag_info(open_bag)["message_count"] >= 0


def test_bench_sigterm_stops_the_pool_workers(tmp_path):
    """A benchmark's trial workers end with the command instead of finishing every queued trial."""
    cmd = [sys.executable, "-m", "lmc", "bench", "convergence", "--world", "valley", "--starts", "16",
           "--workers", "2", "--json", str(tmp_path / "b.json")]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        workers = wait_until(lambda: (len(w := _children(p.pid)) >= 2 and w) or p.poll() is not None, 240,
                             "the pool's worker processes", interval=0.1)
        assert p.poll() is None, p.communicate()[1][-3000:]
        # mid-trial: the workers have been computing for a while
        wait_until(lambda: sum(_cpu_ticks(w) for w in workers) >= 100 or p.poll() is not None, 120,
                   "the workers to run trials", interval=0.1)
        p.send_signal(signal.SIGTERM)
        stdout, stderr = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 143, stderr[-3000:]
    assert "interrupted by SIGTERM" in stderr and "Traceback" not in stderr
    assert not (tmp_path / "b.json").exists()
    wait_until(lambda: not [w for w in workers if _running(w)], 10.0, "the pool workers to exit", interval=0.1)


def test_a_signal_while_the_nodes_stop_waits_until_they_have(monkeypatch):
    """An interrupt that arrives while a NodeGroup stops its nodes cannot cut that short (a node would be
    left running); it is raised once every node is stopped."""
    import lmc.cli as cli
    from lmc.procs import NodeGroup

    done = []

    def stop_nodes(self, timeout):
        os.kill(os.getpid(), signal.SIGTERM)  # delivered at once to this (the main) thread
        for _ in range(1000):  # Python code runs on: the handler would raise in here if it could
            pass
        done.append(True)
    monkeypatch.setattr(NodeGroup, "_stop", stop_nodes)
    restore = cli.install_signal_handlers()
    try:
        with pytest.raises(cli.Interrupted) as exc:
            with NodeGroup():
                pass
    finally:
        restore()
    assert done == [True] and exc.value.signum == signal.SIGTERM
