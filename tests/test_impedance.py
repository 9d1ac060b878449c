"""Cartesian impedance (eq. 2.3) and the rotation helpers: known answers, scipy as the reference."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lmc_control import impedance as imp

RNG = np.random.default_rng(7)


def _random_quats(n):
    return Rotation.random(n, random_state=3).as_quat()  # scipy is (x, y, z, w) too


def test_quaternion_helpers_match_scipy():
    qs = _random_quats(20)
    for q1, q2 in zip(qs[:10], qs[10:]):
        ref = (Rotation.from_quat(q1) * Rotation.from_quat(q2)).as_quat()
        got = imp.quat_multiply(q1, q2)
        assert min(np.abs(got - ref).max(), np.abs(got + ref).max()) < 1e-12
        np.testing.assert_allclose(imp.quat_to_matrix(q1), Rotation.from_quat(q1).as_matrix(), atol=1e-12)
        np.testing.assert_allclose(imp.quat_to_rotvec(q1), Rotation.from_quat(q1).as_rotvec(), atol=1e-10)
        rv = Rotation.from_quat(q2).as_rotvec()
        np.testing.assert_allclose(imp.quat_to_rotvec(imp.quat_from_rotvec(rv)), rv, atol=1e-10)
    # q and -q are the same rotation; tiny angles stay accurate
    np.testing.assert_allclose(imp.quat_to_rotvec(-qs[0]), imp.quat_to_rotvec(qs[0]), atol=1e-12)
    tiny = np.array([1e-11, -2e-11, 3e-11])
    np.testing.assert_allclose(imp.quat_to_rotvec(imp.quat_from_rotvec(tiny)), tiny, rtol=1e-6)


def test_orientation_error_is_rotvec_of_Rd_RT():
    for q, q_d in zip(_random_quats(10), _random_quats(10)[::-1]):
        R, R_d = imp.quat_to_matrix(q), imp.quat_to_matrix(q_d)
        expected = Rotation.from_matrix(R_d @ R.T).as_rotvec()
        np.testing.assert_allclose(imp.orientation_error(q_d, q), expected, atol=1e-9)
    # turning the current orientation by e about world axes gives the desired one
    q = _random_quats(1)[0]
    e = np.array([0.1, -0.2, 0.3])
    q_d = imp.rotate_world(q, e)
    np.testing.assert_allclose(imp.orientation_error(q_d, q), e, atol=1e-12)


def test_force_with_full_stiffness_known_answer():
    K = np.array([[300.0, 50.0, 0.0], [50.0, 200.0, 10.0], [0.0, 10.0, 100.0]])
    D = np.diag([10.0, 20.0, 30.0])
    x, x_d, v = np.array([0.1, 0.2, 0.3]), np.array([0.11, 0.18, 0.3]), np.array([0.5, 0.0, -1.0])
    f = imp.impedance_force(x, v, x_d, K, D, force_ff=[1.0, 2.0, 3.0])
    expected = K @ (x_d - x) - D @ v + np.array([1.0, 2.0, 3.0])
    np.testing.assert_allclose(f, expected)
    np.testing.assert_allclose(f, [300 * 0.01 - 50 * 0.02 - 5 + 1, 50 * 0.01 - 200 * 0.02 + 2, -10 * 0.02 + 30 + 3])


def test_damping_opposes_motion():
    D = imp.check_gain(np.array([[20.0, 5.0, 0.0], [5.0, 10.0, 0.0], [0.0, 0.0, 5.0]]))
    q = np.array([0.0, 0.0, 0.0, 1.0])
    for _ in range(20):
        v, w = RNG.normal(size=3), RNG.normal(size=3)
        wr = imp.impedance_wrench(np.zeros(3), q, v, w, np.zeros(3), q, np.zeros((3, 3)), D, np.zeros((3, 3)), D)
        assert wr[:3] @ v < 0 and wr[3:] @ w < 0


def test_torque_turns_towards_desired_orientation():
    """Integrating w = T (a first-order plant) drives the error to zero from a 120 degree start."""
    q_d = _random_quats(1)[0]
    q = imp.rotate_world(q_d, np.array([0.0, 2.0, 0.5]) * 0.9)
    K = np.array([[3.0, 0.5, 0.0], [0.5, 2.0, 0.0], [0.0, 0.0, 1.0]])
    for _ in range(2000):
        t = imp.impedance_torque(q, np.zeros(3), q_d, K, np.zeros((3, 3)), torque_ff=None)
        q = imp.rotate_world(q, 0.01 * t)
    assert np.linalg.norm(imp.orientation_error(q_d, q)) < 1e-3


def test_feed_forward_torque_and_zero_stiffness_axis():
    q = np.array([0.0, 0.0, 0.0, 1.0])
    q_d = imp.quat_from_rotvec([0.3, 0.0, 0.0])
    K = np.diag([0.0, 5.0, 5.0])  # free about x
    t = imp.impedance_torque(q, np.zeros(3), q_d, K, np.zeros((3, 3)), torque_ff=[0.0, 0.0, 0.7])
    np.testing.assert_allclose(t, [0.0, 0.0, 0.7], atol=1e-12)


@pytest.mark.parametrize("bad, what", [(np.diag([1.0, -1.0, 1.0]), "positive semi-definite"),
                                       (np.array([[1.0, 2.0, 0], [0, 1.0, 0], [0, 0, 1.0]]), "symmetric"),
                                       (np.ones(2), "3x3")])
def test_check_gain_refuses(bad, what):
    with pytest.raises(ValueError, match=what):
        imp.check_gain(bad, "K_f")


def test_saturate_and_projector():
    v, sat = imp.saturate(np.array([30.0, 40.0, 0.0]), 10.0)
    assert sat and np.allclose(v, [6.0, 8.0, 0.0])
    v, sat = imp.saturate(np.array([3.0, 4.0, 0.0]), 10.0)
    assert not sat and np.allclose(v, [3.0, 4.0, 0.0])
    P = imp.nullspace_projector([[2.0, 0.0, 0.0], [1.0, 1.0, 0.0]])
    np.testing.assert_allclose(P, np.diag([1.0, 1.0, 0.0]), atol=1e-12)
    assert not imp.nullspace_projector(np.zeros((0, 3))).any()
