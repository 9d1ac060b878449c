"""Bad input to the LMC learner: clear errors that name the problem, NaNs dropped and counted, one demo."""
import copy

import numpy as np
import pytest

from lmc_learning import synthetic
from lmc_learning.lmc import DemoError, LearningError, LMCLearner
from lmc_msgs_py.demo import Demo
from lmc_msgs_py.policy import PolicyError, validate_policy


def _still_demo(name="still", n=1000):
    rng = np.random.default_rng(0)
    return Demo(t=np.arange(n) * 0.002, position_world=np.tile([0.1, 0.2, 0.3], (n, 1)) + rng.normal(0, 5e-5, (n, 3)),
                quat_xyzw=np.tile([1.0, 0, 0, 0], (n, 1)), force_world=rng.normal(0, 0.2, (n, 3)),
                torque_world=np.zeros((n, 3)), name=name)


def test_no_demonstrations():
    with pytest.raises(LearningError, match="no demonstrations"):
        LMCLearner().fit([])


def test_not_a_demo():
    with pytest.raises(LearningError, match="demonstration 0 is not a Demo"):
        LMCLearner().fit([{"t": [0, 1]}])


def test_demonstration_without_motion_is_named():
    demos = synthetic.valley(seed=0)
    with pytest.raises(DemoError, match=r"demonstration 1 \('still'\) has no motion"):
        LMCLearner().fit([demos[0], _still_demo()])


def test_wrong_frame():
    d = synthetic.free_space(seed=0, n_demos=1)[0]
    d.meta["frame"] = "tool0"
    with pytest.raises(DemoError, match="frame 'tool0', expected 'world'"):
        LMCLearner().fit([d])


def test_nan_samples_dropped_and_counted():
    demos = synthetic.valley(seed=1)
    rng = np.random.default_rng(5)
    bad = copy.deepcopy(demos)
    idx = rng.choice(np.arange(100, len(bad[0]) - 100), 25, replace=False)
    bad[0].force_world[idx[:10], 1] = np.nan
    bad[0].position_world[idx[10:20], 0] = np.nan
    bad[1].quat_xyzw[50:55] = np.nan
    L = LMCLearner().fit(bad)
    assert L.n_dropped_nan_ == 25 and L.dropped_nan_per_demo_ == [20, 5]
    assert "25 NaN samples dropped" in L.summary()
    assert L.to_phase_dict()["diagnostics"]["dropped_nan"] == 25
    ref = LMCLearner().fit(demos).translation_.desired_direction_
    d = L.translation_.desired_direction_
    assert np.rad2deg(np.arccos(np.clip(d @ ref, -1, 1))) < 1.0
    assert len(L.translation_.compliant_axes_) == 1


def test_all_nan_demo():
    d = _still_demo()
    d.position_world[:] = np.nan
    with pytest.raises(DemoError, match="too few valid samples"):
        LMCLearner().fit([d])


def test_time_not_increasing():
    d = synthetic.free_space(seed=0, n_demos=1)[0]
    d.t[100] = d.t[99]
    with pytest.raises(DemoError, match="not strictly increasing"):
        LMCLearner().fit([d])


def test_single_demonstration_direction_learned_axes_undetermined():
    d = synthetic.valley(seed=2, n_demos=1)
    L = LMCLearner().fit(d)
    tr = L.translation_
    assert tr.desired_direction_ is not None
    assert np.rad2deg(np.arccos(-tr.desired_direction_[2])) < 5.0
    assert not tr.compliant_axes_determined_
    text = L.summary()
    assert "single demonstration: translation compliant axes undetermined because" in text
    assert L.to_phase_dict()["diagnostics"]["translation"]["compliant_axes_determined"] is False
    validate_policy(L.to_policy())


def test_bad_parameters():
    with pytest.raises(LearningError, match="stiffness must be a positive number"):
        LMCLearner(stiffness=-1.0).fit(synthetic.free_space(seed=0, n_demos=1))
    with pytest.raises(LearningError, match="min_inlier_fraction"):
        LMCLearner(min_inlier_fraction=1.5).fit(synthetic.free_space(seed=0, n_demos=1))


def test_not_fitted():
    with pytest.raises(LearningError, match="not fitted"):
        LMCLearner().summary()


def test_policy_failing_schema_names_the_field():
    L = LMCLearner().fit(synthetic.valley(seed=0))
    pol = L.to_policy("valley")
    pol["phases"][0]["translation"]["stiffness"] = [[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]  # not zero on the axis
    with pytest.raises(PolicyError, match=r"phases\[0\]\.translation\.stiffness"):
        validate_policy(pol)


def test_opposite_rotations_have_no_rotational_direction():
    """Two demonstrations rotating the opposite way (hose coupler from two sides): no common direction."""
    a = synthetic.twist(seed=0, n_demos=1)[0]
    b = synthetic.twist(seed=1, n_demos=1)[0]
    # mirror b's rotation: turn the other way about z, with the friction torque mirrored too
    from scipy.spatial.transform import Rotation

    r = Rotation.from_quat(b.quat_xyzw)
    rv = r.as_rotvec()
    b.quat_xyzw = Rotation.from_rotvec(rv * [1, 1, -1]).as_quat()
    b.torque_world = b.torque_world * [1, 1, -1]
    L = LMCLearner().fit([a, b])
    assert L.rotation_.desired_direction_ is None
    assert L.translation_.desired_direction_ is not None
