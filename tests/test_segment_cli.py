"""`lmc segment` and `lmc learn --phases` on bags of the recorder's form (synthetic and simulator demos)."""
import json

import numpy as np
import pytest

import lmc.cli as cli
from lmc_learning.hmm import InputDrivenARHMM
from lmc_learning.synthetic_phases import valley_slide_demos
from lmc_msgs_py.bags import write_demo_bag
from lmc_msgs_py.policy import load_policy
from lmc import segment as segment_cli

TOL_S = 0.1


def test_segment_is_a_subcommand_of_lmc():
    sub = next(a for a in cli.build_parser()._actions if a.dest == "command")
    assert "segment" in sub.choices


def _bottom_time(demo):
    ch = np.flatnonzero(np.diff(demo.phase) != 0) + 1
    return float(demo.t[ch[-1]])


def _run(capsys, argv):
    rc = cli.main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture(scope="module")
def synth_bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth")
    demos = valley_slide_demos(2, seed=5)
    return demos, [str(write_demo_bag(d, root / f"synth_{i}")) for i, d in enumerate(demos)]


def _sim_bags(root, seed):
    from lmc_sim_bridge.teacher import run_demo_inprocess  # the simulator (pybullet) only for the sim tests

    demos = [run_demo_inprocess("valley_slide", i, seed) for i in (0, 1)]
    return demos, [str(write_demo_bag(d, root / f"valley_slide_{seed}_{i}")) for i, d in enumerate(demos)]


@pytest.fixture(scope="module")
def sim_bags(tmp_path_factory):
    """One simulator demo from each side (even / odd index), recorded as bags (~2 s of CPU each)."""
    return _sim_bags(tmp_path_factory.mktemp("sim"), 0)


def _check_segments(result, demos, bags):
    labels = []
    for d, b in zip(demos, bags):
        segs = result["bags"][b]
        assert 2 <= len(segs) <= 3, segs
        starts = np.array([s["t_start"] for s in segs[1:]])
        assert np.min(np.abs(starts - _bottom_time(d))) < TOL_S, (segs, _bottom_time(d))
        labels.append([s["phase"] for s in segs])
    assert labels[0] == labels[1]


def test_segment_json_synthetic(capsys, synth_bags):
    demos, bags = synth_bags
    rc, out, err = _run(capsys, ["segment", *bags, "--phases", "auto", "--json"])
    assert rc == 0, err
    result = json.loads(out)  # exactly one JSON object on stdout
    assert set(result) == {"bags", "n_phases", "criterion"}
    _check_segments(result, demos, bags)


def test_segment_table_and_plots(capsys, tmp_path, synth_bags):
    _, bags = synth_bags
    rc, out, err = _run(capsys, ["segment", *bags, "--plot", str(tmp_path / "plots"), "--seed", "1"])
    assert rc == 0, err
    assert "t_start" in out and bags[0] in out
    # why K is what it is: the rule, each merge's statistic <= threshold, the split kept
    assert "rule: merge phases i, j when" in out and "kept phases" in out
    pngs = sorted((tmp_path / "plots").glob("*.png"))
    assert len(pngs) == 2 and all(p.stat().st_size > 1000 for p in pngs)


@pytest.mark.parametrize("bad", ["0", "11", "two"])
def test_segment_bad_phases(capsys, synth_bags, bad):
    _, bags = synth_bags
    rc, out, err = _run(capsys, ["segment", *bags, "--phases", bad, "--json"])
    assert rc == 2 and out == ""
    assert "phases" in err and len(err.strip().splitlines()) == 1


def test_segment_missing_bag(capsys, tmp_path):
    rc, out, err = _run(capsys, ["segment", str(tmp_path / "nope"), "--json"])
    assert rc == 2 and out == ""


def test_segment_json_sim(capsys, sim_bags):
    demos, bags = sim_bags
    rc, out, err = _run(capsys, ["segment", *bags, "--phases", "auto", "--json"])
    assert rc == 0, err
    _check_segments(json.loads(out), demos, bags)


@pytest.mark.parametrize("sim_seed,em_seed", [(3, 1), (4, 2)])
def test_segment_json_sim_more_seeds(capsys, tmp_path, sim_seed, em_seed):
    """Demo seeds that, with per-phase force gains, had a plate stretch labelled as the bottom slide."""
    demos, bags = _sim_bags(tmp_path, sim_seed)
    rc, out, err = _run(capsys, ["segment", *bags, "--phases", "auto", "--json", "--seed", str(em_seed)])
    assert rc == 0, err
    _check_segments(json.loads(out), demos, bags)


def test_learn_multiphase_sim(capsys, tmp_path, sim_bags):
    _, bags = sim_bags
    rc, out, err = _run(capsys, ["learn", *bags, "--phases", "auto", "-o", str(tmp_path / "p.yaml")])
    assert rc == 0, err
    pol = load_policy(tmp_path / "p.yaml")
    assert len(pol["phases"]) >= 2
    model = InputDrivenARHMM.from_dict(pol["hmm"])
    assert model.n_phases_ == len(pol["hmm"]["online"]["phase_to_policy"])


@pytest.mark.parametrize("bad", ["0", "11"])
def test_learn_bad_phases(capsys, tmp_path, synth_bags, bad):
    _, bags = synth_bags
    rc, out, err = _run(capsys, ["learn", *bags, "--phases", bad, "-o", str(tmp_path / "p.yaml")])
    assert rc == 2 and "phases" in err
    assert not (tmp_path / "p.yaml").exists()
