"""lmc_msgs_py.rotations against scipy's Rotation on 10,000 seeded random cases per function."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lmc_msgs_py import rotations as rot

N = 10_000


@pytest.fixture(scope="module")
def quats():
    rng = np.random.default_rng(7)
    q = rng.normal(size=(N, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


@pytest.fixture(scope="module")
def quats2():
    rng = np.random.default_rng(8)
    q = rng.normal(size=(N, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _same_rotation(q1, q2, atol=1e-12):
    """q and -q are one rotation: compare up to the sign, row by row."""
    d = np.minimum(np.abs(q1 - q2).max(axis=-1), np.abs(q1 + q2).max(axis=-1))
    return np.all(d < atol)


def test_multiply_matches_scipy_single_and_batched(quats, quats2):
    ref = (Rotation.from_quat(quats) * Rotation.from_quat(quats2)).as_quat()
    assert _same_rotation(rot.quat_multiply(quats, quats2), ref)
    single = np.array([rot.quat_multiply(a, b) for a, b in zip(quats, quats2)])
    assert _same_rotation(single, ref)
    tup = np.array([rot.quat_multiply_tuple(tuple(a), tuple(b)) for a, b in zip(quats, quats2)])
    np.testing.assert_array_equal(tup, single)  # same arithmetic, same bits


def test_matrix_round_trip_matches_scipy(quats):
    R_ref = Rotation.from_quat(quats).as_matrix()
    R = np.array([rot.quat_to_matrix(q) for q in quats])
    np.testing.assert_allclose(R, R_ref, atol=1e-12)
    R_tup = np.array([rot.quat_to_matrix_tuple(tuple(q)) for q in quats])
    np.testing.assert_allclose(R_tup, R_ref, atol=1e-12)
    back = np.array([rot.matrix_to_quat(m) for m in R_ref])
    assert np.all(back[:, 3] >= 0)
    assert _same_rotation(back, quats, atol=1e-10)


def test_rotvec_round_trip_matches_scipy(quats):
    rv_ref = Rotation.from_quat(quats).as_rotvec()
    rv = np.array([rot.quat_to_rotvec(q) for q in quats])
    np.testing.assert_allclose(rv, rv_ref, atol=1e-10)
    back = np.array([rot.quat_from_rotvec(v) for v in rv_ref])
    assert _same_rotation(back, quats, atol=1e-10)
    # the small-angle branch stays accurate
    tiny = np.array([[3e-10, -2e-10, 1e-10]])
    assert _same_rotation(rot.quat_from_rotvec(tiny[0])[None], Rotation.from_rotvec(tiny).as_quat())


def test_orientation_error_is_the_rotvec_of_Rd_Rt(quats, quats2):
    ref = (Rotation.from_quat(quats2) * Rotation.from_quat(quats).inv()).as_rotvec()
    err = np.array([rot.orientation_error(qd, q) for qd, q in zip(quats2, quats)])
    np.testing.assert_allclose(err, ref, atol=1e-10)


def test_rotate_world_and_axis_angle_match_scipy(quats):
    rng = np.random.default_rng(9)
    rv = rng.normal(scale=0.5, size=(N, 3))
    ref = (Rotation.from_rotvec(rv) * Rotation.from_quat(quats)).as_quat()
    out = np.array([rot.rotate_world(q, v) for q, v in zip(quats, rv)])
    assert _same_rotation(out, ref, atol=1e-10)
    ang = np.linalg.norm(rv, axis=1)
    aa = np.array([rot.quat_from_axis_angle(v * 3.0, a) for v, a in zip(rv, ang)])  # axis length ignored
    assert _same_rotation(aa, Rotation.from_rotvec(rv).as_quat(), atol=1e-10)


def test_quat_from_axes_covers_every_branch(quats):
    R = Rotation.from_quat(quats).as_matrix()
    q = np.array([rot.quat_from_axes_tuple(m[:, 0], m[:, 1], m[:, 2]) for m in R])
    assert _same_rotation(q, quats, atol=1e-10)
    # every branch of Shepperd's method was taken: trace > 0, and each diagonal element largest
    tr = np.trace(R, axis1=1, axis2=2)
    big = np.argmax(np.diagonal(R, axis1=1, axis2=2), axis=1)
    assert (tr > 0).any() and all(((tr <= 0) & (big == k)).any() for k in range(3))


def test_yaw_matches_the_x_axis_heading(quats):
    x_axis = Rotation.from_quat(quats).apply([1.0, 0.0, 0.0])
    ref = np.arctan2(x_axis[:, 1], x_axis[:, 0])
    np.testing.assert_allclose(rot.yaw_of(quats), ref, atol=1e-12)
    np.testing.assert_allclose([rot.yaw_of(q) for q in quats[:100]], ref[:100], atol=1e-12)
    np.testing.assert_allclose(rot.tool_yaw(quats * 2.0), np.unwrap(ref), atol=1e-12)  # not unit: normalised
    yaws = np.linspace(-3, 3, 50)
    np.testing.assert_allclose(rot.yaw_of(rot.yaw_quat(yaws)), yaws, atol=1e-12)


def test_conjugate_cross_and_continuity(quats):
    ident = rot.quat_multiply(quats, rot.quat_conjugate(quats))
    assert _same_rotation(ident, np.tile([0, 0, 0, 1.0], (N, 1)), atol=1e-12)
    rng = np.random.default_rng(10)
    a, b = rng.normal(size=(2, 100, 3))
    np.testing.assert_allclose([rot.cross(x, y) for x, y in zip(a, b)], np.cross(a, b), atol=1e-12)
    np.testing.assert_allclose([rot.cross_tuple(x, y) for x, y in zip(a, b)], np.cross(a, b), atol=1e-12)
    flipped = quats[:50] * np.where(rng.random(50) < 0.5, -1.0, 1.0)[:, None]
    cont = rot.continuous_quaternions(flipped)
    assert np.all(np.einsum("ij,ij->i", cont[1:], cont[:-1]) >= 0)
    assert _same_rotation(cont, quats[:50])


@pytest.mark.parametrize("bad", [[0, 0, 0, 0], [np.nan, 0, 0, 1], [np.inf, 0, 0, 1]])
def test_zero_or_non_finite_quaternion_is_refused(bad):
    with pytest.raises(ValueError, match="quaternion must be finite and non-zero"):
        rot.quat_normalize(bad)
    with pytest.raises(ValueError):
        rot.quat_to_rotvec(bad)
