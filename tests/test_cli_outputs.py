"""Commands that write files never delete or overwrite a user's files: an existing output is refused in one
line (exit 2) unless ``--force`` asks for it, a folder where a file is expected (or a file where a folder is)
is named in one line, and ``lmc demo`` writes only into a new or empty folder."""
import hashlib
import subprocess
import sys
from pathlib import Path

import pytest

from lmc_learning import synthetic
from lmc_msgs_py.bags import write_demo_bag
from lmc_msgs_py.policy import load_policy


def _lmc(*args, timeout=180, cwd=None):
    return subprocess.run([sys.executable, "-m", "lmc", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, cwd=cwd)


def _hashes(root):
    """sha256 of every file under ``root`` (relative path -> digest), and the set of folders."""
    root = Path(root)
    files = {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
             for p in sorted(root.rglob("*")) if p.is_file()}
    dirs = {str(p.relative_to(root)) for p in root.rglob("*") if p.is_dir()}
    return files, dirs


def _one_error_line(res, command, *words):
    """Exit 2, no traceback, exactly one line on stderr naming ``words``."""
    assert res.returncode == 2, (res.returncode, res.stdout[-2000:], res.stderr[-2000:])
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith(f"lmc {command}: error:"), lines[0]
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    d = tmp_path_factory.mktemp("outputs_bags")
    return [write_demo_bag(demo, d / f"valley_{i}") for i, demo in enumerate(synthetic.valley(seed=4))]


@pytest.fixture
def user_folder(tmp_path, bags):
    """A folder of a user's: a bags/ subfolder with a bag and a note, and files beside it."""
    user = tmp_path / "mine"
    write_demo_bag(synthetic.valley(seed=1, n_demos=1)[0], user / "bags" / "shipped_0")
    (user / "bags" / "README.txt").write_text("my 42 bags\n")
    (user / "notes.txt").write_text("do not touch\n")
    (user / "policy.yaml").write_text("my policy\n")
    (user / "logs").mkdir()
    (user / "logs" / "sim.log").write_text("an old log\n")
    return user


# ------------------------------------------------------------------------------------------- lmc demo
def test_demo_refuses_a_folder_with_files_and_changes_nothing(user_folder):
    before = _hashes(user_folder)
    res = _lmc("demo", "--out", user_folder, timeout=120)
    line = _one_error_line(res, "demo", "--out", str(user_folder), "not empty")
    assert "new" in line  # says what is expected instead
    assert _hashes(user_folder) == before


def test_demo_refuses_a_file_as_out(tmp_path):
    f = tmp_path / "a_file"
    f.write_text("x")
    res = _lmc("demo", "--out", f, timeout=120)
    _one_error_line(res, "demo", "--out", "not a folder")
    assert f.read_text() == "x"


def test_demo_default_out_is_a_new_folder(tmp_path, monkeypatch):
    from lmc.demo import DEFAULT_OUT, demo_out_dir

    monkeypatch.chdir(tmp_path)
    assert demo_out_dir(None) == Path(DEFAULT_OUT)
    (tmp_path / DEFAULT_OUT).mkdir()
    assert demo_out_dir(None) == Path(DEFAULT_OUT)  # empty: used
    (tmp_path / DEFAULT_OUT / "results.json").write_text("{}")
    assert demo_out_dir(None) == Path(f"{DEFAULT_OUT}-2")  # a previous run's output is kept
    (tmp_path / f"{DEFAULT_OUT}-2").mkdir()
    (tmp_path / f"{DEFAULT_OUT}-2" / "x").write_text("")
    assert demo_out_dir(None) == Path(f"{DEFAULT_OUT}-3")
    assert demo_out_dir(tmp_path / "fresh") == tmp_path / "fresh"
    with pytest.raises(FileExistsError, match="not empty"):
        demo_out_dir(tmp_path / DEFAULT_OUT)


def test_demo_help_says_where_it_writes():
    res = _lmc("demo", "--help")
    assert res.returncode == 0
    text = " ".join(res.stdout.split())
    assert "new or empty" in text and "lmc-demo-out-2" in text


# ------------------------------------------------------------------------------------------ lmc learn
def test_learn_output_is_a_directory(bags, tmp_path):
    d = tmp_path / "a_dir"
    d.mkdir()
    res = _lmc("learn", *bags, "-o", d)
    _one_error_line(res, "learn", "-o", str(d), "folder")
    assert list(d.iterdir()) == []


def test_learn_refuses_an_existing_file_unless_forced(bags, tmp_path):
    out = tmp_path / "policy.yaml"
    out.write_text("a user's file\n")
    res = _lmc("learn", *bags, "-o", out)
    _one_error_line(res, "learn", str(out), "--force")
    assert out.read_text() == "a user's file\n"
    res = _lmc("learn", *bags, "-o", out, "--force")
    assert res.returncode == 0, res.stderr
    load_policy(out)


def test_learn_plot_refuses_to_replace_plots_unless_forced(bags, tmp_path):
    plots = tmp_path / "plots"
    plots.mkdir()
    (plots / "lmc_demos_3d.png").write_bytes(b"mine")
    (plots / "holiday.png").write_bytes(b"mine too")
    res = _lmc("learn", *bags, "-o", tmp_path / "p.yaml", "--plot", plots)
    _one_error_line(res, "learn", "--plot", "lmc_demos_3d.png", "--force")
    assert not (tmp_path / "p.yaml").exists()  # refused before anything was written
    assert (plots / "lmc_demos_3d.png").read_bytes() == b"mine"
    res = _lmc("learn", *bags, "-o", tmp_path / "p.yaml", "--plot", plots, "--force")
    assert res.returncode == 0, res.stderr
    assert (plots / "lmc_demos_3d.png").read_bytes()[:4] == b"\x89PNG"
    assert (plots / "holiday.png").read_bytes() == b"mine too"  # --force replaces only its own names
    f = tmp_path / "a_file"
    f.write_text("x")
    res = _lmc("learn", *bags, "-o", tmp_path / "q.yaml", "--plot", f)
    _one_error_line(res, "learn", "--plot", "not a folder")


# -------------------------------------------------------------------- plot-demo, segment, bench
def test_plot_demo_refuses_to_overwrite(bags, tmp_path):
    png = tmp_path / "demo.png"
    png.write_bytes(b"mine")
    res = _lmc("plot-demo", bags[0], "-o", png)
    _one_error_line(res, "plot-demo", str(png), "--force")
    assert png.read_bytes() == b"mine"
    res = _lmc("plot-demo", bags[0], "-o", png, "--force")
    assert res.returncode == 0, res.stderr
    assert png.read_bytes()[:4] == b"\x89PNG"
    res = _lmc("plot-demo", bags[0], "-o", tmp_path)
    _one_error_line(res, "plot-demo", "-o", "folder")


def test_segment_plot_refuses_to_replace_plots(bags, tmp_path):
    plots = tmp_path / "seg"
    plots.mkdir()
    (plots / "segments_00_valley_0.png").write_bytes(b"mine")
    res = _lmc("segment", *bags, "--phases", "1", "--plot", plots)
    _one_error_line(res, "segment", "--plot", "segments_00_valley_0.png", "--force")
    assert (plots / "segments_00_valley_0.png").read_bytes() == b"mine"


@pytest.mark.parametrize("bench,flag,target", [("convergence", "--json", "file"), ("convergence", "--plot", "file"),
                                               ("search", "--json", "file"), ("search", "--plot", "dir")])
def test_bench_outputs_are_checked_before_it_runs(tmp_path, bench, flag, target):
    if target == "file":
        out = tmp_path / "result.out"
        out.write_text("mine")
    else:
        out = tmp_path / "plots"
        out.mkdir()
        (out / "search_peg_hole_search_trial00.png").write_text("mine")
    res = _lmc("bench", bench, flag, out, timeout=60)
    _one_error_line(res, "bench", flag, "--force")
    assert "[bench]" not in res.stdout + res.stderr  # refused before a single trial ran
    files = [out] if target == "file" else list(out.iterdir())
    assert all(f.read_text() == "mine" for f in files)
    # a folder where a file is expected, a file where a folder is
    wrong = tmp_path if target == "file" else tmp_path / "plots" / "search_peg_hole_search_trial00.png"
    res = _lmc("bench", bench, flag, wrong, "--force", timeout=60)
    _one_error_line(res, "bench", flag, "folder")
