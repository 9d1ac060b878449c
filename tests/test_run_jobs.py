"""lmc.bench.trials.run_jobs: the same trials give the same results serially, in a process pool and as Dask
tasks on a LocalCluster (127.0.0.1); the progress bar stays away where no person watches."""
import io
import sys

import numpy as np
import pytest

pytest.importorskip("pybullet")

from lmc import progress  # noqa: E402
from lmc.bench import convergence as cv  # noqa: E402
from lmc.bench.trials import interface_settings, run_jobs, use_dask  # noqa: E402
from lmc_learning import synthetic  # noqa: E402
from lmc_learning.lmc import LMCLearner  # noqa: E402


@pytest.fixture(scope="module")
def jobs():
    """Three short valley trials of a policy learned from synthetic demonstrations (no simulator in them)."""
    policy = LMCLearner().fit(synthetic.valley(seed=4)).to_policy(name="valley")
    starts = cv.start_grid("valley", 3)
    offsets = cv.object_offsets("valley", 3, 1, 1.0, 0.0)
    return [("valley", policy, p.tolist(), list(q), "lmc", None, off, 1.5, *interface_settings(seed=i))
            for i, ((p, q), off) in enumerate(zip(starts, offsets))]


def test_serial_pool_and_dask_agree_trial_by_trial(jobs):
    lines = []
    serial = run_jobs(cv._one, jobs, 1, lines.append, "t")
    assert len(lines) == len(jobs) and lines[-1].startswith(f"[t] {len(jobs)}/{len(jobs)} lmc:")
    pool = run_jobs(cv._one, jobs, 2, lambda m: None, "t")
    assert pool == serial
    pytest.importorskip("distributed", reason="--dask needs dask[distributed]")
    with use_dask(""):
        dask = run_jobs(cv._one, jobs, 2, lambda m: None, "t")
    assert dask == serial
    # the trials differ from each other (a run that returned one result three times would fail here)
    finals = [tuple(r["final_position"]) for r in serial["lmc"]]
    assert len(set(finals)) == len(finals)
    assert all(np.all(np.isfinite(f)) for f in finals)


def test_no_bar_where_no_person_watches(monkeypatch):
    monkeypatch.setattr(progress, "_QUIET", [])  # whatever ran before in this process
    monkeypatch.setattr(sys, "stderr", io.StringIO())  # not a terminal
    assert not progress.active()
    with progress.bar(10, "x") as b:
        assert not b.drawn
        b.update()

    class Tty(io.StringIO):
        def isatty(self):
            return True
    monkeypatch.setattr(sys, "stderr", Tty())
    if pytest.importorskip("tqdm", reason="bars need tqdm"):
        assert progress.active()
        with progress.bar(3, "trials") as b:
            assert b.drawn
            b.update()
        assert "1/3" in sys.stderr.getvalue()
        progress.quiet()
        try:
            assert not progress.active()  # --json to stdout
        finally:
            progress.quiet(False)


def test_learn_and_segment_draw_a_bar_over_their_bags(monkeypatch, tmp_path):
    pytest.importorskip("tqdm", reason="bars need tqdm")
    from pathlib import Path

    from lmc.cli import main

    bags = Path(__file__).resolve().parents[1] / "bags"

    class Tty(io.StringIO):
        def isatty(self):
            return True
    monkeypatch.setattr(progress, "_QUIET", [])
    monkeypatch.setattr(sys, "stderr", Tty())
    assert main(["learn", str(bags / "valley_0"), str(bags / "valley_1"), "-o", str(tmp_path / "p.yaml")]) == 0
    assert "learn: reading bags: 2/2 bags" in sys.stderr.getvalue()
    monkeypatch.setattr(sys, "stderr", Tty())
    assert main(["segment", str(bags / "valley_slide_0"), "--phases", "2"]) == 0
    assert "segment: 3/3 steps" in sys.stderr.getvalue()
