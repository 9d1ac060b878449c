"""Accuracy of the LMC learner on synthetic demonstrations with a known intention, over 5 seeds each.

Required accuracy: valley -> direction within 3 deg, exactly 1 compliant axis across the valley; funnel (4 demos)
-> 3 deg, 2 axes; free space -> 3 deg, 0 axes; table edge -> translation 3-DoF compliant, no direction;
twist -> rotational desired direction, pitch within 10 %; stiffness symmetric PSD and zero on every compliant
axis; the policy round-trips through save_policy / load_policy.
"""
import numpy as np
import pytest

from lmc_learning import synthetic
from lmc_learning.lmc import LMCLearner
from lmc_msgs_py.policy import load_policy, new_policy, save_policy

SEEDS = range(5)


def _deg(a, b):
    return float(np.rad2deg(np.arccos(np.clip(np.dot(a, b), -1.0, 1.0))))


def _check_stiffness(part):
    K = np.asarray(part.stiffness_)
    np.testing.assert_allclose(K, K.T, atol=1e-12)
    assert np.linalg.eigvalsh(K).min() > -1e-9
    for a in part.compliant_axes_:
        assert np.linalg.norm(K @ a) < 1e-9
    if part.desired_direction_ is not None:
        for a in part.compliant_axes_:
            assert abs(a @ part.desired_direction_) < 1e-9


def _roundtrip(learner, tmp_path, name):
    path = save_policy(new_policy([learner.to_phase_dict(name)], bags=["synthetic"]), tmp_path / f"{name}.yaml")
    pol = load_policy(path)
    ph = pol["phases"][0]
    for key, part in (("translation", learner.translation_), ("rotation", learner.rotation_)):
        assert len(ph[key]["compliant_axes"]) == len(part.compliant_axes_)
        np.testing.assert_allclose(ph[key]["stiffness"], part.stiffness_)
        if part.desired_direction_ is None:
            assert ph[key]["desired_direction"] is None
        else:
            np.testing.assert_allclose(ph[key]["desired_direction"], part.desired_direction_)
    return ph


@pytest.mark.parametrize("seed", SEEDS)
def test_valley(seed, tmp_path):
    demos = synthetic.valley(seed=seed)
    L = LMCLearner().fit(demos)
    tr = L.translation_
    d = tr.desired_direction_
    assert d is not None and _deg(d, [0, 0, -1]) < 3.0
    # per component: along the valley (pinned by the plates) and across it (pinned by the free descent)
    assert abs(np.rad2deg(np.arctan2(d[1], -d[2]))) < 3.0
    assert abs(np.rad2deg(np.arctan2(d[0], -d[2]))) < 3.0
    assert len(tr.compliant_axes_) == 1 and abs(tr.compliant_axes_[0][0]) > np.cos(np.deg2rad(5.0))
    assert not tr.three_dof_ and not L.rotation_.moved_ and L.pitch_ is None
    _check_stiffness(tr), _check_stiffness(L.rotation_)
    _roundtrip(L, tmp_path, "valley")


@pytest.mark.parametrize("seed", SEEDS)
def test_funnel(seed, tmp_path):
    L = LMCLearner().fit(synthetic.funnel(seed=seed, n_demos=4))
    tr = L.translation_
    assert tr.desired_direction_ is not None and _deg(tr.desired_direction_, [0, 0, -1]) < 3.0
    assert len(tr.compliant_axes_) == 2
    # the two axes span the horizontal plane
    assert np.all(np.abs(tr.compliant_axes_[:, 2]) < np.sin(np.deg2rad(5.0)))
    _check_stiffness(tr)
    _roundtrip(L, tmp_path, "funnel")


@pytest.mark.parametrize("seed", SEEDS)
def test_free_space(seed, tmp_path):
    demos = synthetic.free_space(seed=seed)
    L = LMCLearner().fit(demos)
    tr = L.translation_
    truth = demos[0].meta["truth"]["translation"]["direction"]
    assert tr.desired_direction_ is not None and _deg(tr.desired_direction_, truth) < 3.0
    assert len(tr.compliant_axes_) == 0 and not tr.three_dof_
    _check_stiffness(tr)
    _roundtrip(L, tmp_path, "free")


@pytest.mark.parametrize("seed", SEEDS)
def test_table_edge(seed, tmp_path):
    L = LMCLearner().fit(synthetic.table_edge(seed=seed))
    tr, ro = L.translation_, L.rotation_
    assert tr.three_dof_ and tr.desired_direction_ is None and len(tr.compliant_axes_) == 3
    assert tr.work_environment_ > tr.work_teacher_
    np.testing.assert_allclose(tr.stiffness_, 0.0)
    assert ro.desired_direction_ is not None and _deg(ro.desired_direction_, [0, 1, 0]) < 3.0
    _check_stiffness(tr), _check_stiffness(ro)
    ph = _roundtrip(L, tmp_path, "edge")
    assert ph["translation"]["speed"] == 0.0


@pytest.mark.parametrize("seed", SEEDS)
def test_twist(seed, tmp_path):
    demos = synthetic.twist(seed=seed)
    L = LMCLearner().fit(demos)
    tr, ro = L.translation_, L.rotation_
    assert ro.desired_direction_ is not None and _deg(ro.desired_direction_, [0, 0, 1]) < 3.0
    assert tr.desired_direction_ is not None and _deg(tr.desired_direction_, [0, 0, -1]) < 3.0
    true_pitch = demos[0].meta["truth"]["pitch"]
    assert L.pitch_ == pytest.approx(true_pitch, rel=0.10)
    ph = _roundtrip(L, tmp_path, "twist")
    assert ph["pitch"] == pytest.approx(L.pitch_)
    assert ph["rotation"]["speed"] == pytest.approx(ph["translation"]["speed"] / ph["pitch"])
    _check_stiffness(tr), _check_stiffness(ro)


def test_teleoperation_like_noise_degrades_gracefully():
    """Teleoperation-like demonstrations (oscillation, stop-and-go, 4-5x sensor noise): still close."""
    errs = []
    for seed in range(3):
        L = LMCLearner().fit(synthetic.valley(seed=seed, teleop=1.0))
        assert L.translation_.desired_direction_ is not None and len(L.translation_.compliant_axes_) == 1
        errs.append(_deg(L.translation_.desired_direction_, [0, 0, -1]))
    assert max(errs) < 8.0
