"""Multi-phase learning: segment_demos / segment_bags / learn_multiphase on synthetic and sim demos."""
import json
import warnings

import numpy as np
import pytest

from lmc_learning.hmm import InputDrivenARHMM
from lmc_learning.multiphase import (SegmentationError, active_window, check_phases, learn_multiphase,
                                     segment_bags, segment_demos, slice_demo)
from lmc_learning.synthetic_phases import valley_slide_demos
from lmc_msgs_py.bags import write_demo_bag
from lmc_msgs_py.demo import Demo
from lmc_msgs_py.policy import load_policy, save_policy

TOL_S = 0.1


def _bottom_time(demo):
    """True plate -> bottom switch (the last phase change of the teacher), s."""
    ch = np.flatnonzero(np.diff(demo.phase) != 0) + 1
    return float(demo.t[ch[-1]])


def _boundary_error(segs, t_true):
    starts = np.array([s["t_start"] for s in segs[1:]])
    return float(np.min(np.abs(starts - t_true))) if len(starts) else np.inf


@pytest.fixture(scope="module")
def synth():
    return valley_slide_demos(2, seed=3)


@pytest.fixture(scope="module")
def synth_bags(tmp_path_factory, synth):
    root = tmp_path_factory.mktemp("synth_bags")
    return [write_demo_bag(d, root / f"valley_slide_{i}") for i, d in enumerate(synth)]


def test_slice_demo_own_time(synth):
    d = synth[0]
    sub = slice_demo(d, 0.5, 1.0)
    assert sub.t[0] == 0.0 and sub.meta["t_offset"] == pytest.approx(0.5, abs=1e-2)
    assert np.allclose(sub.position_world[0], d.position_world[np.searchsorted(d.t, 0.5)])


def test_segment_synthetic_finds_intention_change(synth):
    res = segment_demos(synth, "auto", seed=0)
    assert res["n_phases"] in (2, 3)
    labels = [[s["phase"] for s in sg] for sg in res["segments"]]
    assert labels[0] == labels[1]
    for d, sg in zip(synth, res["segments"]):
        assert 2 <= len(sg) <= 3
        assert _boundary_error(sg, _bottom_time(d)) < TOL_S
        assert sg[0]["t_start"] == pytest.approx(d.t[0]) and sg[-1]["t_end"] == pytest.approx(d.t[-1])


def test_segment_bags_json_form(synth_bags, synth):
    out = segment_bags(synth_bags, phases="auto", seed=0)
    assert set(out) == {"bags", "n_phases", "criterion"}
    assert list(out["bags"]) == [str(p) for p in synth_bags]
    for p, d in zip(synth_bags, synth):
        segs = out["bags"][str(p)]
        assert all(set(s) == {"phase", "t_start", "t_end"} for s in segs)
        assert segs[0]["t_start"] == 0.0  # from the bag's first pose message
        assert _boundary_error(segs, _bottom_time(d)) < TOL_S
    crit = out["criterion"]
    # why each merge was made: the pair's statistic against the criterion's threshold, and the two BICs
    assert crit["name"] == "bic" and "dof * ln(n_eff)" in crit["rule"]
    for rec in crit["merged"]:
        assert rec["statistic"] <= rec["threshold"] and rec["bic_pooled"] <= rec["bic_separate"]
    assert crit["stop"]["statistic"] > crit["stop"]["threshold"]
    # clean synthetic demos: EM converges for every K tried and the final model; a False would come with
    # an "EM did not converge" entry in the warnings
    assert crit["converged"] is True and crit["warnings"] == []
    assert crit["converged_per_k"] and all(v is True for v in crit["converged_per_k"].values())
    assert crit["n_phases"] == out["n_phases"]
    assert json.loads(json.dumps(out)) == out  # plain JSON types throughout


def test_learn_multiphase_policy_roundtrip(tmp_path, synth, synth_bags):
    policy, summary, model = learn_multiphase(synth, "auto", bags=synth_bags, seed=0)
    path = save_policy(policy, tmp_path / "p.yaml")
    pol = load_policy(path)
    assert len(pol["phases"]) >= 2
    assert [p["name"] for p in pol["phases"]] == [f"phase{i}" for i in range(len(pol["phases"]))]
    for p in pol["phases"]:
        assert p["diagnostics"]["segments"], p["name"]
    m = InputDrivenARHMM.from_dict(pol["hmm"])
    assert m.n_phases_ == model.n_phases_
    assert len(pol["hmm"]["online"]["phase_to_policy"]) == m.n_phases_
    assert "phase0" in summary


def test_fixed_k(synth):
    res = segment_demos(synth, 2, seed=1)
    assert res["n_phases"] == 2 and res["criterion"]["name"] == "fixed"


@pytest.mark.parametrize("bad", [0, 11, -1, "x", 2.5])
def test_bad_phase_counts(synth, bad):
    with pytest.raises(SegmentationError, match="phases"):
        segment_demos(synth, bad)


def test_too_many_phases_for_the_data(synth):
    short = [slice_demo(d, 0.0, 0.6) for d in synth]
    with pytest.raises(ValueError, match="transitions") as exc:
        segment_demos(short, 9)
    assert "support at most" in str(exc.value)


def test_check_phases_counts_in_message(synth):
    with pytest.raises(SegmentationError, match="samples"):
        check_phases(0, synth)
    assert check_phases("auto") == "auto" and check_phases("3") == 3


def test_different_topic_sets_named(tmp_path, synth):
    a = write_demo_bag(synth[0], tmp_path / "a")
    b = write_demo_bag(synth[1], tmp_path / "b", namespace="robot2")
    with pytest.raises(SegmentationError, match="different topic sets") as exc:
        segment_bags([a, b])
    assert str(a) in str(exc.value) and "/robot2/tcp_pose" in str(exc.value)


def test_nonconvergence_reported(synth):
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        res = segment_demos(synth, 3, seed=0, max_iter=2)
    assert res["criterion"]["converged"] is False
    assert res["criterion"]["warnings"]
    assert any("converge" in str(w.message) for w in rec)


def test_empty_phase_is_an_error(synth):
    with pytest.raises(SegmentationError, match="phase"):
        learn_multiphase([slice_demo(synth[0], 0.0, 1.0)], 5, seed=0)


def test_active_window_cuts_the_coast_after_the_teacher_lets_go():
    """Slow trailing samples (the tool rolling out, < idle_fraction of the demo's median speed) are idle."""
    t = np.arange(0.0, 3.0, 0.002)
    speed = np.where(t < 2.0, 0.04, 0.04 * np.exp(-(t - 2.0) / 0.1) + 0.008 * (t < 2.6))  # stop, then a coast
    pos = np.column_stack([np.zeros_like(t), np.cumsum(speed) * 0.002, np.full_like(t, 0.1)])
    d = Demo(t=t, position_world=pos, quat_xyzw=np.tile([0, 0, 0, 1.0], (len(t), 1)),
             force_world=np.zeros((len(t), 3)), torque_world=np.zeros((len(t), 3)), name="coast")
    assert active_window(d, 0.005, 50.0)[1] > 2.5           # an absolute 5 mm/s keeps the 8 mm/s coast
    assert 2.0 < active_window(d, 0.005, 50.0, 0.5)[1] < 2.2  # where it slows below 20 mm/s, ~0.07 s after


@pytest.mark.parametrize("seed", [0, 3])
def test_contact_rule_gives_three_segments_on_synthetic_demos(seed):
    """contact: the free descent is not merged with the plate slide (same law, other contact state)."""
    demos = valley_slide_demos(2, seed=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = segment_demos(demos, "auto", seed=0, contact=True)
    assert [[s["phase"] for s in sg] for sg in res["segments"]] == [[0, 1, 2], [0, 1, 2]]
    for d, sg in zip(demos, res["segments"]):
        for s, t_true in zip(sg[1:], d.meta["t_switch"]):  # first contact, then the intention change
            assert abs(s["t_start"] - t_true) < TOL_S


def test_policy_phases_come_in_the_teachers_order():
    """With one segment per contact formation (contact=True) the shipped bags give free descent, plate slide,
    bottom slide as phases 0, 1, 2 in both demos: the executor's runner and its left-to-right filter rely on
    that order (numbered by the HMM, the clean-up puts the free descent after the plate slide's id)."""
    from pathlib import Path

    from lmc_learning.multiphase import _first_appearance, segment_demos
    from lmc_msgs_py.bags import expand_bag_paths, read_demos

    assert _first_appearance([[{"phase": 1}, {"phase": 0}], [{"phase": 2}]], 4) == [1, 0, 2, 3]
    bags = Path(__file__).resolve().parents[1] / "bags"
    demos = read_demos(expand_bag_paths([bags / "valley_slide_0", bags / "valley_slide_1"]))
    res = segment_demos(demos, "auto", seed=0, contact=True)
    for d, sg in zip(demos, res["segments"]):
        assert [s["phase"] for s in sg] == [0, 1, 2], d.name
        first_contact = d.t[np.flatnonzero(np.asarray(d.phase) >= 1)[0]]
        assert abs(sg[1]["t_start"] - first_contact) < 0.1
