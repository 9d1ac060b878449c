"""Learned search (lmc_learning.search): distribution fit, TSP, smoothing, dynamics conditioning, ergodic
coverage, spiral, the kinematic TSHIX-vs-ergodic comparison, bad inputs. Pure numpy, no ROS."""
import numpy as np
import pytest
import yaml

from lmc_learning import search as S
from lmc_learning.search import (SearchDistribution, SearchLearner, condition_gaussian, fit_exploration_distribution,
                                 tsp_open_path)
from lmc_learning.search.plots import plot_search_paths
from lmc_learning.search.synthetic import NOMINAL_HOLE_XY, draw_holes, make_search_demos
from lmc.bench.search_kinematic import compare_methods_kinematic, kinematic_trial
from lmc_msgs_py.demo import Demo

# the kinematic scenario (also docs/SEARCH.md): capture radius 0.5 mm, 10 mm/s, 30 s for every method
CAPTURE_RADIUS = 0.5e-3
SPEED = 0.01
TIME_BUDGET = 30.0


@pytest.fixture(scope="module")
def demos():
    return make_search_demos(12, np.random.default_rng(11))


@pytest.fixture(scope="module")
def learner(demos):
    return SearchLearner().fit(demos)


# ---------------------------------------------------------------- distribution

def test_fit_recovers_known_gaussian():
    rng = np.random.default_rng(0)
    mean = np.array([1e-3, -2e-3])
    cov = np.array([[16e-6, 4e-6], [4e-6, 6e-6]])
    pts = rng.multivariate_normal(mean, cov, size=3000)
    dist, bic = fit_exploration_distribution(pts, rng, max_components=3)
    assert len(dist.weights) == 1, bic  # BIC keeps one Gaussian for Gaussian data
    np.testing.assert_allclose(dist.mean, mean, atol=2e-4)
    np.testing.assert_allclose(dist.cov, cov, atol=1.5e-6)


def test_fit_recovers_known_gaussian_3d():
    rng = np.random.default_rng(1)
    cov = np.diag([9e-6, 4e-6, 0.05 ** 2])
    pts = rng.multivariate_normal(np.zeros(3), cov, size=3000)
    dist, _ = fit_exploration_distribution(pts, rng)
    assert dist.dim == 3 and len(dist.weights) == 1
    np.testing.assert_allclose(np.sqrt(np.diag(dist.cov)), np.sqrt(np.diag(cov)), rtol=0.06)


def test_bic_prefers_mixture_for_two_clusters():
    rng = np.random.default_rng(2)
    a = rng.multivariate_normal([-6e-3, 0], np.eye(2) * 1e-6, size=800)
    b = rng.multivariate_normal([6e-3, 1e-3], np.eye(2) * 2e-6, size=400)
    dist, bic = fit_exploration_distribution(np.vstack([a, b]), rng)
    assert len(dist.weights) == 2, bic
    order = np.argsort(dist.means[:, 0])
    np.testing.assert_allclose(dist.weights[order], [2 / 3, 1 / 3], atol=0.03)
    np.testing.assert_allclose(dist.means[order], [[-6e-3, 0], [6e-3, 1e-3]], atol=2e-4)


def test_learned_distribution_is_start_relative(learner):
    # demos start at hole - offset, offset ~ N(0, diag(4, 2.5 mm)^2): the learned spread is of that order
    std = np.sqrt(np.diag(learner.cov_))
    assert np.all(std > 1.5e-3) and np.all(std < 6e-3), std
    assert np.linalg.norm(learner.mean_) < 2e-3
    assert learner.origins_.shape == (12, 2)
    # origins are the varied starts, not the (fixed) hole
    assert np.std(learner.origins_[:, 0]) > 1e-3


# ---------------------------------------------------------------- TSP and smoothing

def test_tsp_tour_is_permutation_and_shorter_than_random_order():
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(200, 2)) * [4e-3, 2.5e-3]
    order, solver = tsp_open_path(pts, start_index=0)
    assert solver == "lkh"
    assert order[0] == 0 and sorted(order.tolist()) == list(range(200))
    tour = S.open_path_length(pts, order)
    random_len = np.mean([S.open_path_length(pts, np.r_[0, rng.permutation(np.arange(1, 200))]) for _ in range(5)])
    assert tour < 0.2 * random_len, (tour, random_len)
    # the fallback is a valid, much shorter than random, and not far from LKH
    nn = S.nearest_neighbour_2opt(S.distance_matrix(pts, np.ones(2)), 0)
    assert nn[0] == 0 and sorted(nn.tolist()) == list(range(200))
    assert tour <= S.open_path_length(pts, nn) * 1.02 and S.open_path_length(pts, nn) < 1.15 * tour


def test_tsp_falls_back_when_elkai_raises(monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("solver unavailable")

    monkeypatch.setattr(S.tsp, "lkh_tour", broken)  # the module tsp_open_path looks it up in
    pts = np.random.default_rng(4).normal(size=(60, 2))
    order, solver = tsp_open_path(pts, start_index=5)
    assert solver == "nn+2opt" and order[0] == 5 and sorted(order.tolist()) == list(range(60))


def test_smoothing_keeps_endpoints_near():
    rng = np.random.default_rng(5)
    pts = np.vstack([[0, 0], rng.normal(size=(80, 2)) * 3e-3])
    order, _ = tsp_open_path(pts)
    tour = pts[order]
    smooth = S.savgol_smooth_path(tour, spacing=0.25e-3, window=2e-3)
    assert np.linalg.norm(smooth[0] - tour[0]) < 0.2e-3
    assert np.linalg.norm(smooth[-1] - tour[-1]) < 0.2e-3
    # smoother: the bending energy (sum of squared turning angles per step) drops
    def bending(p):
        v = np.diff(p, axis=0)
        v = v[np.linalg.norm(v, axis=1) > 0]
        a = np.arctan2(v[:, 1], v[:, 0])
        return np.sum(np.angle(np.exp(1j * np.diff(a))) ** 2)
    assert bending(smooth) < 0.5 * bending(S.resample_polyline(tour, 0.25e-3))
    # ... while staying close to the tour
    from scipy.spatial import cKDTree
    assert np.max(cKDTree(S.resample_polyline(tour, 0.05e-3)).query(smooth)[0]) < 0.6e-3


def test_tshix_plan_shape_and_info(learner):
    info = {}
    wp = learner.plan("tshix", n_samples=150, rng=np.random.default_rng(6), start_xy=np.array(NOMINAL_HOLE_XY),
                      info=info)
    assert wp.shape[1] == 2 and np.linalg.norm(wp[0] - NOMINAL_HOLE_XY) < 0.3e-3
    assert info["tsp_solver"] == "lkh" and info["samples_world"].shape == (150, 2) and info["n_tours"] == 1
    wp2 = learner.plan("tshix", n_samples=150, rng=np.random.default_rng(6), duration=40.0, speed=SPEED)
    assert S.time_parametrize(wp2, SPEED)[-1] >= 40.0


# ---------------------------------------------------------------- dynamics

def test_condition_gaussian_hand_computed():
    mean = np.array([1.0, 2.0])
    cov = np.array([[2.0, 1.0], [1.0, 3.0]])
    mu, c = condition_gaussian(mean, cov, [3.0], [0])
    # μ = 2 + (1/2)(3 - 1) = 3, σ² = 3 - 1·1/2 = 2.5
    np.testing.assert_allclose(mu, [3.0])
    np.testing.assert_allclose(c, [[2.5]])
    # 3-D: condition on two coordinates
    mean3 = np.array([0.0, 0.0, 1.0])
    cov3 = np.array([[1.0, 0.0, 0.5], [0.0, 2.0, -1.0], [0.5, -1.0, 3.0]])
    mu3, c3 = condition_gaussian(mean3, cov3, [[2.0, 1.0]], [0, 1])
    # gain = [0.5/1, -1/2] -> μ = 1 + 0.5·2 - 0.5·1 = 1.5; σ² = 3 - (0.25 + 0.5) = 2.25
    np.testing.assert_allclose(mu3, [[1.5]])
    np.testing.assert_allclose(c3, [[2.25]])


def test_pose_invariant_dynamics_predicts_feedforward():
    # Δs (2) then a (6): a_x = 100 Δs_x, a_z = -10 constant, exactly linear with small noise
    rng = np.random.default_rng(7)
    ds = rng.normal(size=(2000, 2)) * 1e-3
    a = np.zeros((2000, 6))
    a[:, 0] = 100 * ds[:, 0] + rng.normal(size=2000) * 1e-3
    a[:, 1] = 50 * ds[:, 1] + rng.normal(size=2000) * 1e-3
    a[:, 2] = -10 + rng.normal(size=2000) * 1e-2
    a[:, 3:] = rng.normal(size=(2000, 3)) * 1e-3
    dyn = S.PoseInvariantDynamics.fit(ds, a, dt=0.1)
    force, torque = dyn.predict(np.array([1e-3, -2e-3]))
    np.testing.assert_allclose(force, [0.1, -0.1, -10.0], atol=3e-3)
    np.testing.assert_allclose(torque, 0, atol=1e-3)


def test_learned_dynamics_from_demos(learner):
    # the teacher presses down (-F_z ≈ -10 N) and pushes along the motion against friction (μ = 0.3)
    force, _ = learner.dynamics_.predict(np.array([[1e-3, 0.0], [0.0, -1e-3]]))
    np.testing.assert_allclose(force[:, 2], -10.0, atol=0.5)
    assert force[0, 0] > 1.0 and force[1, 1] < -1.0
    t, states, f_ff, t_ff = learner.feedforward(learner.plan("spiral", start_xy=np.zeros(2)), speed=SPEED)
    assert f_ff.shape == (len(t), 3) and t_ff.shape == (len(t), 3)


# ---------------------------------------------------------------- ergodic, spiral, random

def test_ergodic_metric_decreases_and_beats_a_line(learner):
    info = {}
    traj = S.plan_ergodic(learner.distribution_, np.zeros(2), np.random.default_rng(8), duration=30.0, speed=SPEED,
                          dt=0.05, info=info)
    dom, phi, s = info["domain"], info["phi"], info["sobolev_s"]
    assert s == pytest.approx(1.5)  # Mathew & Mezić's (d + 1) / 2
    metrics = [S.ergodic_metric(traj[:k], phi, dom, s) for k in (75, 150, 300, 600)]
    assert all(b < a for a, b in zip(metrics, metrics[1:])), metrics
    assert np.allclose(np.linalg.norm(np.diff(traj, axis=0), axis=1), SPEED * 0.05, rtol=1e-6, atol=1e-9)
    # a straight sweep of the same duration and speed through the middle of the domain, clipped and bounced
    line = np.column_stack([np.linspace(dom.lo[0], dom.hi[0], len(traj)), np.zeros(len(traj))])
    assert S.ergodic_metric(traj, phi, dom, s) < 0.5 * S.ergodic_metric(line, phi, dom, s)


def test_spiral_spacing():
    pitch = 1e-3
    xy = S.archimedean_spiral(pitch, 10e-3, 0.1e-3)
    r = np.linalg.norm(xy, axis=1)
    theta = np.unwrap(np.arctan2(xy[:, 1], xy[:, 0]))
    slope = np.polyfit(theta[10:], r[10:], 1)[0]
    assert slope * 2 * np.pi == pytest.approx(pitch, rel=1e-3)  # turns are one pitch apart
    steps = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    assert np.median(steps) == pytest.approx(0.1e-3, rel=0.05)
    assert r.max() == pytest.approx(10e-3, rel=1e-3)
    with pytest.raises(ValueError, match="2-D"):
        S.plan_spiral(SearchDistribution([1], [[0, 0, 0]], [np.eye(3)]), np.zeros(3))


def test_random_walk_stays_in_region(learner):
    wp = S.plan_random_walk(learner.distribution_, np.zeros(2), np.random.default_rng(9), duration=20.0)
    assert S.path_length(wp) >= 20.0 * S.DEFAULT_SPEED - 1e-9
    assert learner.distribution_.inside(wp, 3.0).mean() > 0.99


def test_planners_share_one_interface(learner):
    rng = np.random.default_rng(10)
    for method in S.METHODS:
        wp = S.plan(method, learner.distribution_, np.array(NOMINAL_HOLE_XY), rng,
                    **({"n_samples": 50} if method == "tshix" else {}))
        t = S.time_parametrize(wp, SPEED)
        assert wp.ndim == 2 and wp.shape[1] == 2 and np.all(np.diff(t) >= 0)
    with pytest.raises(ValueError, match="unknown search method"):
        S.plan("lawnmower", learner.distribution_, np.zeros(2), rng)


# ---------------------------------------------------------------- the kinematic comparison

@pytest.mark.slow  # 30 kinematic trials for each of two planners
def test_tshix_beats_ergodic_on_kinematic_trials(learner):
    holes = draw_holes(30, np.random.default_rng(12))
    start = np.array(NOMINAL_HOLE_XY)
    methods = {"tshix": ("tshix", {"n_samples": 300, "duration": TIME_BUDGET, "speed": SPEED}),
               "ergodic": ("ergodic", {"duration": TIME_BUDGET, "speed": SPEED})}
    rep = compare_methods_kinematic(learner, holes, start, methods, CAPTURE_RADIUS, SPEED, TIME_BUDGET,
                                    rng=np.random.default_rng(13))
    tshix, ergodic = rep["tshix"]["success_rate"], rep["ergodic"]["success_rate"]
    print(f"kinematic, 30 holes, r_c 0.5 mm, 30 s at 10 mm/s: tshix {tshix:.3f}, ergodic {ergodic:.3f}")
    assert tshix >= 0.9
    assert tshix > ergodic


def test_kinematic_trial_timing():
    path = np.array([[0.5, 0.0], [0.6, 0.0]])
    r = kinematic_trial(path, [0.55, 0.0003], capture_radius=0.5e-3, speed=0.01, time_budget=30.0)
    # reaches x = 0.55 - sqrt(0.5² - 0.3²) mm = 0.5496 m after 4.96 s
    assert r["success"] and r["time"] == pytest.approx(4.96, abs=0.01)
    r = kinematic_trial(path, [0.55, 0.0003], capture_radius=0.5e-3, speed=0.01, time_budget=4.0)
    assert not r["success"] and r["time"] == pytest.approx(4.0) and r["path_length"] == pytest.approx(0.04)


# ---------------------------------------------------------------- 3-D, persistence, bad input

def test_three_d_search():
    demos = make_search_demos(6, np.random.default_rng(14), dim=3)
    lrn = SearchLearner(dim=3).fit(demos)
    assert lrn.mean_.shape == (3,) and lrn.dynamics_.dim == 3
    assert 0.02 < np.sqrt(lrn.cov_[2, 2]) < 0.2
    start = np.array([*NOMINAL_HOLE_XY, 0.0])
    for method in ("tshix", "ergodic", "random"):
        wp = lrn.plan(method, n_samples=100, rng=np.random.default_rng(15), start_xy=start,
                      **({"n_coeffs": 10} if method == "ergodic" else {}))
        assert wp.shape[1] == 3
        assert np.all(np.abs(np.diff(wp[:, 2])) < 0.05)


def test_to_dict_round_trip(learner):
    block = yaml.safe_load(yaml.safe_dump(learner.to_dict()))
    again = SearchLearner.from_dict(block)
    np.testing.assert_allclose(again.cov_, learner.cov_)
    np.testing.assert_allclose(again.dynamics_.cov, learner.dynamics_.cov)
    a = learner.plan("tshix", 80, np.random.default_rng(16))
    b = again.plan("tshix", 80, np.random.default_rng(16))
    np.testing.assert_allclose(a, b)
    bad = dict(block, distribution=dict(block["distribution"], covariances=[[1, 2]]))
    with pytest.raises(ValueError, match=r"search\.distribution\.covariances"):
        SearchLearner.from_dict(bad)


def test_fewer_than_two_search_demos(demos):
    with pytest.raises(ValueError, match="at least 2 search demonstrations"):
        SearchLearner().fit(demos[:1])
    free = demos[1]
    no_contact = Demo(t=free.t, position_world=free.position_world, quat_xyzw=free.quat_xyzw,
                      force_world=np.zeros_like(free.force_world), torque_world=free.torque_world)
    with pytest.raises(ValueError, match="got 1 of 2"):
        SearchLearner().fit([demos[0], no_contact])


def test_degenerate_distribution():
    with pytest.raises(ValueError, match="degenerate"):
        fit_exploration_distribution(np.tile([1e-3, 2e-3], (50, 1)), np.random.default_rng(0))
    # demos pressing on one spot without moving
    n = 200
    still = [Demo(t=np.arange(n) * 0.01, position_world=np.tile([0.5 + 0.01 * i, 0.0, 0.1], (n, 1)),
                  quat_xyzw=np.tile([1.0, 0, 0, 0], (n, 1)), force_world=np.tile([0, 0, 10.0], (n, 1)),
                  torque_world=np.zeros((n, 3))) for i in range(3)]
    with pytest.raises(ValueError, match="degenerate"):
        SearchLearner().fit(still)


def test_hole_outside_workspace(learner):
    wp = learner.plan("spiral", start_xy=np.array(NOMINAL_HOLE_XY))
    with pytest.raises(ValueError, match="hole .* outside the workspace"):
        kinematic_trial(wp, [2.0, 0.0])
    with pytest.raises(ValueError, match="outside the workspace"):
        make_search_demos(2, nominal=(5.0, 0.0))
    with pytest.raises(ValueError, match="start .* outside the workspace"):
        S.plan_spiral(learner.distribution_, [5.0, 0.0], workspace=((0, 0), (1, 1)))


def test_search_plot(tmp_path, learner):
    start = np.array(NOMINAL_HOLE_XY)
    paths = {m: learner.plan(m, 100, np.random.default_rng(17), start_xy=start) for m in S.METHODS}
    out = plot_search_paths(paths, learner.distribution_, start, start + [2e-3, 1e-3], tmp_path / "p.png",
                            capture_radius=CAPTURE_RADIUS, time_budget=TIME_BUDGET, speed=SPEED)
    assert out.exists() and out.stat().st_size > 10_000
