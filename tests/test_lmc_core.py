"""Unit tests of the LMC learner's pure functions, each against an answer known by construction."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lmc_learning import lmc, preprocess as pp, synthetic
from lmc_msgs_py.policy import validate_policy


def _deg(a, b):
    return np.rad2deg(np.arccos(np.clip(np.dot(a, b), -1, 1)))


# ------------------------------------------------------------------------------------ preprocess
def test_savgol_velocity_exact_on_quadratic_with_jitter_and_gap():
    rng = np.random.default_rng(0)
    t = np.cumsum(np.full(1000, 0.002) + rng.uniform(-2e-4, 2e-4, 1000))
    t = np.delete(t, [300, 301, 302])  # a gap (dropped samples)
    x = np.column_stack([0.5 * t ** 2, 3.0 * t, np.ones_like(t)])
    xs, v = pp.savgol_velocity(t, x, window_s=0.1, polyorder=2)
    inner = slice(30, -30)
    np.testing.assert_allclose(v[inner, 0], t[inner], atol=2e-4)
    np.testing.assert_allclose(v[inner, 1], 3.0, atol=1e-9)
    np.testing.assert_allclose(v[:, 2], 0.0, atol=1e-9)
    np.testing.assert_allclose(xs[inner], x[inner], atol=1e-5)


def test_angular_velocity_from_quat_constant_rotation_and_sign_flips():
    t = np.arange(600) * 0.002
    w_true = np.array([0.1, -0.3, 0.5])
    R0 = Rotation.from_euler("xyz", [0.3, -0.2, 1.0])
    q = (Rotation.from_rotvec(t[:, None] * w_true) * R0).as_quat()
    q[::7] *= -1.0  # q and -q are the same rotation
    w = pp.angular_velocity_from_quat(t, q, window_s=0.1)
    np.testing.assert_allclose(w[20:-20], np.tile(w_true, (560, 1)), atol=1e-4)


def test_drop_nan_counts():
    t = np.arange(5.0)
    x = np.zeros((5, 3))
    x[1, 2] = np.nan
    f = np.zeros((5, 3))
    f[3, 0] = np.inf
    keep, n = pp.drop_nan(t, x, f)
    assert n == 2 and keep.tolist() == [True, False, True, False, True]


def test_classify_samples_and_transition_mask():
    v = np.array([[0, 0, 0], [0.01, 0, 0], [0.01, 0, 0], [0.0005, 0, 0]], float)
    f = np.array([[0, 0, 5], [0, 0, 0.5], [0, 0, 5], [0, 0, 5]], float)
    lab = pp.classify_samples(v, f, speed_threshold=0.003, contact_threshold=1.5)
    assert lab.tolist() == [pp.STATIONARY, pp.FREE, pp.CONTACT, pp.STATIONARY]
    t = np.arange(100) * 0.002
    c = t >= 0.1
    ex = pp.transition_mask(t, c, before_s=0.01, after_s=0.02)
    assert ex[np.searchsorted(t, 0.095)] and ex[np.searchsorted(t, 0.115)]
    assert not ex[np.searchsorted(t, 0.05)] and not ex[np.searchsorted(t, 0.13)]


# ------------------------------------------------------------------------------------ pitch, work
def test_pitch_is_path_over_angle():
    n = 100
    v = np.tile([0.0, 0.0, -0.02], (n, 1))
    w = np.tile([0.0, 0.0, 0.5], (n, 1))
    mv = np.ones(n, bool)
    p, nu, lam = lmc.pitch(v, w, mv, mv, np.full(n, 0.002))
    assert p == pytest.approx(0.04) and nu == pytest.approx(0.02) and lam == pytest.approx(0.5)
    assert lmc.pitch(v, np.zeros((n, 3)), mv, np.zeros(n, bool), np.full(n, 0.002))[0] is None


def test_virtual_work_signs_and_min_work():
    n = 500
    dt = np.full(n, 0.002)
    v = np.tile([0.03, 0.0, 0.0], (n, 1))
    # sliding: friction opposes motion, the normal force does no work -> the teacher did the work
    f_slide = np.tile([-2.0, 0.0, 10.0], (n, 1))
    three, env, teach = lmc.three_dof_test(lmc.virtual_work(f_slide, v, dt), 0.02)
    assert not three and teach == pytest.approx(2.0 * 0.03 * 1.0) and env == 0.0
    # contact force along the motion (table edge): the environment moved the tool
    three, env, teach = lmc.three_dof_test(lmc.virtual_work(-f_slide * [1, 0, 0] + [0, 0, 3.0], v, dt), 0.02)
    assert three and env == pytest.approx(0.06)
    # free space: tiny noise work both ways never counts
    rng = np.random.default_rng(1)
    w = lmc.virtual_work(rng.normal(0, 0.2, (n, 3)), v, dt)
    assert not lmc.three_dof_test(w, 0.02)[0]


# ------------------------------------------------------------------------------ sectors and disc
def test_sector_bounding_vectors_free_sample_is_square_of_half_width_eps():
    a = np.array([[0.0, 0.0, -1.0]])
    eps = np.deg2rad(5.0)
    c = lmc.sector_bounding_vectors(a, a, eps)[0]
    np.testing.assert_allclose(np.linalg.norm(c, axis=1), 1.0)
    ang = [_deg(ci, a[0]) for ci in c]
    # each corner is eps off in-plane and tan(eps) out of plane: about sqrt(2) eps from the centre
    np.testing.assert_allclose(ang, np.rad2deg(np.arctan(np.sqrt(2) * np.tan(eps))), atol=0.1)


def test_sector_pyramid_contains_both_ends_and_the_push():
    a = lmc.unit(np.array([[1.0, 0.0, -1.0]]))  # sliding down a 45 deg plate
    b = lmc.unit(np.array([[-0.8, 0.0, -1.2]]))  # -F_m with mu 0.2
    push = np.array([[0.0, 0.0, -1.0]])
    corners = lmc.sector_bounding_vectors(a, b, np.deg2rad(3.0))
    basis = lmc.projection_basis(np.vstack([a, b]))
    H = lmc.quads_to_halfplanes(lmc.project_to_disc(corners, basis))
    pts = lmc.project_to_disc(np.vstack([a, b, push, [[0.0, 1.0, 0.0]]]), basis)
    inside = lmc.points_in_polygons(H, pts)[0]
    assert inside.tolist() == [True, True, True, False]


def test_projection_lift_round_trip():
    rng = np.random.default_rng(2)
    v = lmc.unit(rng.normal(size=(50, 3)) * [0.3, 0.3, 0.3] + [0, 0, -1.0])
    basis = lmc.projection_basis(v)
    np.testing.assert_allclose(basis @ basis.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(lmc.lift_from_disc(lmc.project_to_disc(v, basis), basis), v, atol=1e-12)


def test_quads_to_halfplanes_drops_reflex_vertex():
    quads = np.array([[[0, 0], [2, 0], [0, 2], [0.3, 0.3]]], float)  # last point inside the triangle
    H = lmc.quads_to_halfplanes(quads)
    ins = lmc.points_in_polygons(H, np.array([[0.2, 0.2], [0.1, 0.05], [1.5, 1.5], [-0.1, 0.5]]))[0]
    assert ins.tolist() == [True, True, False, False]


def test_chebyshev_center_known_polygons():
    sq = np.array([[1, 0, 1], [-1, 0, 1], [0, 1, 1], [0, -1, 1]], float)
    c, r = lmc.chebyshev_center(sq)
    np.testing.assert_allclose(c, 0.0, atol=1e-9)
    assert r == pytest.approx(1.0)
    # right triangle (0,0), (3,0), (0,4): inradius 1 at (1, 1)
    tri = np.array([[0, -1, 0], [-1, 0, 0], [4, 3, 12]], float)
    tri[2] /= 5.0
    c, r = lmc.chebyshev_center(tri)
    np.testing.assert_allclose(c, [1.0, 1.0], atol=1e-9)
    assert r == pytest.approx(1.0)
    c, r = lmc.chebyshev_center(np.array([[1, 0, -1], [-1, 0, -1]], float))  # x <= -1 and x >= 1
    assert r == 0.0 and np.all(np.isnan(c))
    v = lmc.polygon_vertices(sq)
    assert len(v) == 4 and np.allclose(np.abs(v), 1.0)


def test_vote_rejects_outlier_and_weights_demos_equally():
    def square(cx, cy, h):
        return [[cx - h, cy - h], [cx + h, cy - h], [cx + h, cy + h], [cx - h, cy + h]]

    # demo 0: 10 squares near (0, 0); demo 1: 2 squares near (0.05, 0) and 1 far outlier
    quads = np.array([square(0.0, 0.0, 0.05)] * 10 + [square(0.05, 0.0, 0.05)] * 2 + [square(0.6, 0.6, 0.05)])
    demo = np.array([0] * 10 + [1] * 3)
    w = np.where(demo == 0, 1 / 10, 1 / 3) / 2
    H = lmc.quads_to_halfplanes(quads)
    winner, votes, gx, gy, cell = lmc.vote_on_grid(quads, H, w, grid_size=64)
    assert 0.0 <= winner[0] <= 0.05 and abs(winner[1]) <= 0.05
    ins = lmc.points_in_polygons(H, winner[None], tol=1e-9)[:, 0]
    assert ins[:12].all() and not ins[12]
    assert w[ins].sum() == pytest.approx(0.5 + 1 / 3)


def test_vote_weights_demo_equal_and_free_contact_halves():
    demo = np.array([0, 0, 0, 0, 1, 1])
    free = np.array([True, False, False, False, False, False])
    w, n = lmc.vote_weights(demo, free, np.array([0.5, 0.0]), np.array([2.0, 1.0]))
    assert n == 2 and w.sum() == pytest.approx(1.0)
    assert w[0] == pytest.approx(0.25) and w[1:4].sum() == pytest.approx(0.25) and w[4:].sum() == pytest.approx(0.5)


def test_desired_direction_by_sectors_two_plates_plus_free_descent():
    """Exact Coulomb sectors of both valley plates (mu 0.2) plus free samples give the intention -z."""
    rng = np.random.default_rng(3)
    a_list, b_list, demo, free = [], [], [], []
    for j, side in enumerate((1.0, -1.0)):
        n_ = np.array([-side * np.sqrt(0.5), 0.0, np.sqrt(0.5)])
        t_ = lmc.unit(np.array([-side * np.sqrt(0.5), 0.0, -np.sqrt(0.5)]))  # down the slope
        for _ in range(100):
            a_list.append(t_)
            b_list.append(lmc.unit(-(n_ - 0.2 * t_)))
            demo.append(j), free.append(False)
        for _ in range(40):
            d = lmc.unit(np.array([0, 0, -1.0]) + rng.normal(0, 0.01, 3))
            a_list.append(d), b_list.append(d), demo.append(j), free.append(True)
    demo, free = np.array(demo), np.array(free)
    w, _ = lmc.vote_weights(demo, free, np.array([1.0, 1.0]), np.array([2.0, 2.0]))
    vote = lmc.desired_direction_by_sectors(np.array(a_list), np.array(b_list), w, demo, free, np.deg2rad(4.0))
    assert _deg(vote.direction, [0, 0, -1.0]) < 1.5
    assert vote.inlier_fraction > 0.9
    poly = vote.intersection_polygon()
    assert len(poly) >= 3


# ---------------------------------------------------------------------------------- PCA + BIC
@pytest.mark.parametrize("psi, d, expect", [
    ([[0.5, 0.01, -0.8], [-0.5, -0.01, -0.8]], [0, 0, -1.0], 1),          # valley
    ([[0.5, 0, -0.8], [0, 0.5, -0.8], [-0.5, 0, -0.8], [0, -0.5, -0.8]], [0, 0, -1.0], 2),  # funnel
    ([[0.01, 0.0, -1.0], [-0.01, 0.02, -1.0], [0.0, -0.01, -1.0]], [0, 0, -1.0], 0),        # free space
    ([[0.7, 0.0, 0.0], [-0.6, 0.0, 0.02]], None, 1),                       # no direction, one line
])
def test_compliant_axes_bic_counts(psi, d, expect):
    fit = lmc.compliant_axes_bic(np.array(psi), None if d is None else np.array(d), sigma=0.1)
    assert fit.n_axes == expect
    assert set(fit.bic) == ({0, 1, 2} if d is not None else {0, 1, 2, 3})
    if d is not None and expect:
        np.testing.assert_allclose(fit.axes @ np.array(d), 0.0, atol=1e-12)  # condition 3
    if expect == 1:
        assert abs(fit.axes[0, 0]) > 0.99


def test_bic_parameter_count():
    assert [lmc.bic_parameter_count(d, 3) for d in range(4)] == [0, 3, 5, 6]
    assert [lmc.bic_parameter_count(d, 2) for d in range(3)] == [0, 2, 3]


def test_stiffness_damping_psd_zero_on_axes_critical_elsewhere():
    axes = lmc.unit(np.array([[1.0, 1.0, 0.0]]))
    K, D = lmc.stiffness_damping(axes, 400.0, 2.0, 15.0)
    for M in (K, D):
        np.testing.assert_allclose(M, M.T, atol=1e-12)
        assert np.linalg.eigvalsh(M).min() > -1e-9
    np.testing.assert_allclose(K @ axes[0], 0.0, atol=1e-9)
    other = lmc.unit(np.array([1.0, -1.0, 0.0]))
    assert other @ K @ other == pytest.approx(400.0)
    assert other @ D @ other == pytest.approx(2 * np.sqrt(400.0 * 2.0))
    assert axes[0] @ D @ axes[0] == pytest.approx(15.0)


# ---------------------------------------------------------------------------------- estimator
def test_learner_params_unchanged_and_phase_dict_valid():
    L = lmc.LMCLearner(eps_deg=5.0, stiffness=300.0)
    assert L.get_params()["eps_deg"] == 5.0 and L.get_params()["stiffness"] == 300.0
    assert L.fit(synthetic.free_space(seed=0, n_demos=2)) is L
    assert L.eps_deg == 5.0
    ph = L.to_phase_dict("approach")
    assert ph["name"] == "approach" and ph["translation"]["desired_direction"] is not None
    assert ph["rotation"]["desired_direction"] is None and ph["pitch"] is None
    validate_policy(L.to_policy("approach"))
    assert "translation:" in L.summary() and "BIC" in L.summary()


def test_plots_write_pngs(tmp_path):
    from lmc_learning import plots  # loads matplotlib: only this test needs it

    demos = synthetic.valley(seed=0)
    L = lmc.LMCLearner().fit(demos)
    paths = plots.save_plots(L, demos, tmp_path)
    assert [p.name for p in paths] == ["lmc_disc_translation.png", "lmc_demos_3d.png"]
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000
