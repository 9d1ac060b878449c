"""Input-driven AR-HMM: filter vs brute force, EM recovery, valley_slide segmentation, bad input."""
import itertools
import warnings

import numpy as np
import pytest
import yaml

from lmc_learning import hmm
from lmc_learning.hmm import InputDrivenARHMM, OnlinePhaseFilter
from lmc_learning.hmm.em import grouped_responsibilities
from lmc_learning.synthetic_phases import valley_slide_demo, valley_slide_demos
from lmc_msgs_py.demo import Demo


def _random_model(k, transitions="input", seed=0):
    rng = np.random.default_rng(seed)
    ds = da = 3
    p = {"input": da + 1, "state": ds + 1, "fixed": 1}[transitions]
    W = rng.normal(0, 1.0, (k, k, p))
    W[np.arange(k), np.arange(k)] = 0.0
    dyn = []
    for _ in range(k):
        L = rng.normal(0, 0.3, (ds, ds)) + np.eye(ds)
        dyn.append({"A": (np.eye(ds) + 0.1 * rng.normal(size=(ds, ds))).tolist(),
                    "B": rng.normal(0, 0.5, (ds, da + 1)).tolist(), "covar": (L @ L.T).tolist()})
    pi = rng.dirichlet(np.ones(k))
    return InputDrivenARHMM.from_dict({
        "n_phases": k, "transitions": transitions, "autoregression": "full", "state": ["position"],
        "inputs": ["force"], "rate_hz": None, "covariance_type": "full", "startprob": pi.tolist(),
        "transition_weights": W.tolist(), "dynamics": dyn})


def _brute_force(log_pi, log_trans, log_lik):
    """Filtered and smoothed marginals, log-likelihood and MAP path by enumerating every phase path."""
    n_t, k = log_lik.shape
    filtered = np.zeros((n_t, k))
    for t in range(n_t):
        for path in itertools.product(range(k), repeat=t + 1):
            lp = log_pi[path[0]] + log_lik[0, path[0]]
            for u in range(1, t + 1):
                lp += log_trans[u, path[u - 1], path[u]] + log_lik[u, path[u]]
            filtered[t, path[-1]] += np.exp(lp)
    filtered /= filtered.sum(axis=1, keepdims=True)
    smoothed = np.zeros((n_t, k))
    total, best, best_lp = 0.0, None, -np.inf
    for path in itertools.product(range(k), repeat=n_t):
        lp = log_pi[path[0]] + log_lik[0, path[0]]
        for u in range(1, n_t):
            lp += log_trans[u, path[u - 1], path[u]] + log_lik[u, path[u]]
        total += np.exp(lp)
        smoothed[np.arange(n_t), path] += np.exp(lp)
        if lp > best_lp:
            best, best_lp = path, lp
    return filtered, smoothed / total, np.log(total), np.array(best), best_lp


@pytest.mark.parametrize("k,n_t,transitions", [(2, 3, "input"), (3, 5, "input"), (3, 4, "state"),
                                               (2, 5, "fixed")])
def test_filters_match_brute_force(k, n_t, transitions):
    model = _random_model(k, transitions, seed=k * 10 + n_t)
    rng = np.random.default_rng(1)
    s = rng.normal(size=(n_t + 1, 3))
    a = rng.normal(size=(n_t + 1, 3))
    log_pi, log_trans, log_lik = model._seq_terms(s[:-1], a[:-1], s[1:])
    log_alpha, log_norm = hmm.forward_filter(log_pi, log_trans, log_lik)
    log_beta = hmm.backward_pass(log_trans, log_lik, log_norm)
    filtered, smoothed, ll, best, best_lp = _brute_force(log_pi, log_trans, log_lik)
    np.testing.assert_allclose(np.exp(log_alpha), filtered, atol=1e-9)
    gamma = np.exp(log_alpha + log_beta)
    np.testing.assert_allclose(gamma, smoothed, atol=1e-9)
    assert abs(log_norm.sum() - ll) < 1e-9
    path, lp = hmm.viterbi(log_pi, log_trans, log_lik)
    np.testing.assert_array_equal(path, best)
    assert abs(lp - best_lp) < 1e-9
    # the online filter: one step at a time, the same step functions
    filt = OnlinePhaseFilter(model)
    for t in range(n_t):
        post = filt.update(s[t], s[t + 1], a[t])
        np.testing.assert_allclose(post, np.exp(log_alpha[t]), atol=1e-9)
        np.testing.assert_allclose(post, filtered[t], atol=1e-9)
    filt.reset()
    assert filt.phase is None
    np.testing.assert_allclose(filt.update(s[0], s[1], a[0]), filtered[0], atol=1e-9)


def test_online_filter_matches_batch_on_a_fitted_model(valley_fits):
    model, demos = valley_fits[0]
    s, a, _ = model.features(demos[1])
    log_alpha, _ = hmm.forward_filter(*model._seq_terms(s[:-1], a[:-1], s[1:]))
    filt = OnlinePhaseFilter(model)
    online = np.array([filt.update(s[t], s[t + 1], a[t]) for t in range(len(s) - 1)])
    np.testing.assert_allclose(online, np.exp(log_alpha), atol=1e-9)


def _sampling_model():
    """2 phases: drift +x, drift +y; 0 -> 1 once a_x exceeds 2, 1 -> 0 once a_x falls below 1."""
    W = np.zeros((2, 2, 4))
    W[0, 1] = [8.0, 0.0, 0.0, -16.0]
    W[1, 0] = [-8.0, 0.0, 0.0, 8.0]
    dyn = [{"A": np.eye(3).tolist(), "B": [[0.2, 0, 0, 1.0], [0, 0.2, 0, 0.0], [0, 0, 0.2, 0.0]],
            "covar": (0.01 * np.eye(3)).tolist()},
           {"A": np.eye(3).tolist(), "B": [[0.2, 0, 0, 0.0], [0, 0.2, 0, 1.0], [0, 0, 0.2, -0.3]],
            "covar": (0.02 * np.eye(3)).tolist()}]
    return InputDrivenARHMM.from_dict({
        "n_phases": 2, "transitions": "input", "autoregression": "identity", "state": ["position"],
        "inputs": ["force"], "rate_hz": None, "covariance_type": "diag", "startprob": [1.0 - 1e-9, 1e-9],
        "transition_weights": W.tolist(), "dynamics": dyn})


def test_em_recovers_known_parameters():
    truth = _sampling_model()
    rng = np.random.default_rng(3)
    states, inputs, phases = [], [], []
    for _ in range(4):
        n = 300
        a = np.column_stack([rng.uniform(0, 3, n), rng.normal(0, 1, n), rng.normal(0, 1, n)])
        s, ph = truth.sample(a, np.zeros(3), rng)
        states.append(s)
        inputs.append(a)
        phases.append(ph)
    fit = InputDrivenARHMM(n_phases=2, rate_hz=None, random_state=0).fit_features(states, inputs)
    assert fit.converged_
    np.testing.assert_allclose(fit.B_, truth.B_, atol=0.05)
    np.testing.assert_allclose(np.diagonal(fit.covars_, axis1=1, axis2=2),
                               np.diagonal(truth.covars_, axis1=1, axis2=2), rtol=0.25)
    # the learned transitions fire where the true ones do (a_x = 2 and a_x = 1)
    w01, w10 = fit.transition_weights_[0, 1], fit.transition_weights_[1, 0]
    assert abs(-w01[3] / w01[0] - 2.0) < 0.15 and w01[0] > 3
    assert abs(-w10[3] / w10[0] - 1.0) < 0.15 and w10[0] < -3
    acc = np.mean(np.concatenate([fit._viterbi_flat(s[:-1], a[:-1], s[1:]) == ph
                                  for s, a, ph in zip(states, inputs, phases)]))
    assert acc > 0.97


# ------------------------------------------------------------------------------ valley_slide
SEEDS = range(5)


@pytest.fixture(scope="module")
def valley_fits():
    out = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", hmm.HMMConvergenceWarning)
        for seed in SEEDS:
            demos = valley_slide_demos(2, seed=seed)
            model = hmm.select_n_phases(demos, k_max=4, random_state=seed)
            out.append((model, demos))
    return out


def test_valley_demos_are_as_designed():
    for side in ("left", "right"):
        d = valley_slide_demo(side, seed=7)
        assert list(np.unique(d.phase)) == [0, 1, 2]
        assert len(d.meta["t_switch"]) == 2
        assert np.allclose(np.diff(d.t), 0.002)
        x_plate = d.position_world[d.phase == 1, 0]
        assert np.all(np.sign(x_plate[:-50]) == (-1 if side == "left" else 1))


def test_valley_segmentation(valley_fits):
    ks = set()
    for model, demos in valley_fits:
        ks.add(model.n_phases_)
        sequences = []
        for d in demos:
            segs = hmm.segments(model.predict(d), d.t)
            assert 2 <= len(segs) <= 3, segs
            sequences.append([s["phase"] for s in segs])
            t_change = d.meta["t_switch"][1]  # plate -> bottom: the intention changes
            starts = np.array([s["t_start"] for s in segs[1:]])
            assert np.min(np.abs(starts - t_change)) < 0.1, (segs, t_change)
        assert sequences[0] == sequences[1], sequences
        assert sequences[0][0] == 0  # canonical ids: first phase of the first demo is 0
    assert len(ks) == 1, f"K differs between seeds: {ks}"


def test_selection_record_and_round_trip(valley_fits, tmp_path):
    model, demos = valley_fits[0]
    sel = model.selection_
    assert sel["criterion"] == "bic" and sel["start"] == "k_max" and sel["k_start"] == 4
    # the scores of the start model and of every model the merges reached
    assert set(sel["scores"]) == set(range(model.n_phases_, 5))
    assert len(sel["merged"]) == 4 - model.n_phases_
    for rec in sel["merged"]:  # each merge: the pooled law's BIC not worse, i.e. statistic <= dof ln n_eff
        assert rec["bic_pooled"] <= rec["bic_separate"]
        assert rec["statistic"] <= rec["threshold"] == pytest.approx(rec["dof"] * np.log(rec["n_eff"]))
        # the pair's law: a symmetric 3x3 gain (6) and an offset (3); plus where its boundaries are
        assert rec["law_parameters"] == 9 and rec["dof"] == 9 + rec["boundaries"] and rec["boundaries"] >= 0
    assert sel["stop"]["statistic"] > sel["stop"]["threshold"]
    assert sel["stop"]["boundaries"] == 2  # plate -> bottom, once per demo
    assert sel["tau"] > 1.0 and sel["n_eff"] == pytest.approx(sel["n_samples"] / sel["tau"])
    d = model.to_dict()
    path = tmp_path / "hmm.yaml"
    path.write_text(yaml.safe_dump(d))
    back = InputDrivenARHMM.from_dict(yaml.safe_load(path.read_text()))
    np.testing.assert_array_equal(back.predict(demos[0]), model.predict(demos[0]))
    assert abs(back.score(demos) - model.score(demos)) < 1e-6
    assert model.bic(demos) > model.bic(demos, convention="thesis")
    assert np.isfinite(model.aic(demos))
    n, tau = model._n_obs(demos), sel["tau"]
    assert model.bic(demos, tau=tau) == pytest.approx(-2 * model.score(demos) / tau
                                                      + model.n_parameters() * np.log(n / tau))
    proba = model.predict_proba(demos[0])
    assert proba.shape == (len(demos[0]), model.n_phases_)
    np.testing.assert_allclose(proba.sum(1), 1.0)


def test_parameter_counts():
    assert hmm.n_parameters(3, 3, 3, convention="thesis") == 3 * 3 + 2 * 3 - 1
    # (K-1) + K(K-1)(da+1) + K (ds(da+1) + ds)
    assert hmm.n_parameters(3, 3, 3) == 2 + 3 * 2 * 4 + 3 * (12 + 3)
    assert hmm.n_parameters(2, 3, 3, "fixed", "full", "full") == 1 + 2 + 2 * (9 + 12 + 6)
    # shared force gain: ds*da once, the constant column and the diagonal noise per phase
    assert hmm.n_parameters(3, 3, 3, input_gain="shared") == 2 + 3 * 2 * 4 + 9 + 3 * (3 + 3)


def test_autocorrelation_time():
    """τ = 1 + 2 Σ ρ(l): (1 + φ)/(1 - φ) for AR(1); 1 for white and for differenced (anti-correlated) noise."""
    rng = np.random.default_rng(2)
    for phi in (0.5, 0.9):
        seqs = []
        for _ in range(4):
            e = rng.standard_normal((5000, 3))
            z = np.empty_like(e)
            z[0] = e[0]
            for t in range(1, len(e)):
                z[t] = phi * z[t - 1] + np.sqrt(1 - phi ** 2) * e[t]
            seqs.append(z)
        assert hmm.autocorrelation_time(seqs) == pytest.approx((1 + phi) / (1 - phi), rel=0.15)
    white = rng.standard_normal((4000, 3))
    assert hmm.autocorrelation_time([white]) == pytest.approx(1.0, abs=0.15)
    assert hmm.autocorrelation_time([np.diff(white, axis=0)]) == 1.0


def test_passive_ridge_keeps_the_gain_symmetric_positive():
    """A passive admittance: G = Gᵀ ⪰ 0, recovered when the data have one, projected when they do not."""
    from lmc_learning.hmm.em import passive_ridge

    rng = np.random.default_rng(4)
    G = np.array([[2.0, 0.5, 0.0], [0.5, 1.0, 0.0], [0.0, 0.0, 0.1]])
    F = rng.normal(size=(600, 3))
    X = np.hstack([F, np.ones((600, 1))])
    Y = F @ G.T + np.array([0.3, -0.1, 0.2]) + 0.01 * rng.normal(size=(600, 3))
    theta = passive_ridge(X, Y, np.ones(600), np.zeros(4))
    np.testing.assert_allclose(theta[:3], G, atol=5e-3)
    np.testing.assert_allclose(theta[3], [0.3, -0.1, 0.2], atol=5e-3)
    # friction-like data (motion against the force along x): no passive gain maps it, that part is 0
    Y2 = F @ np.diag([-1.0, 0.5, 0.5]) + 0.01 * rng.normal(size=(600, 3))
    th2 = passive_ridge(X, Y2, np.ones(600), np.zeros(4))
    np.testing.assert_allclose(th2[:3], th2[:3].T, atol=1e-12)
    assert np.linalg.eigvalsh(th2[:3]).min() > -1e-9
    np.testing.assert_allclose(th2[:3], np.diag([0.0, 0.5, 0.5]), atol=3e-2)  # sample covariance couples axes
    assert abs(th2[0, 0]) < 5e-3


def test_boundary_counts():
    """Switches of the most probable phase between each pair, inside sequences only."""
    gamma = np.eye(3)[[0, 0, 1, 1, 0, 2, 2, 1, 1, 2]]
    model = InputDrivenARHMM(n_phases=3)
    model.train_gamma_, model.n_phases_ = gamma, 3
    data = hmm.SequenceData([np.zeros((6, 3))] * 2, [np.zeros((6, 3))] * 2)
    counts = hmm.boundary_counts(model, data)  # sequences: 0 0 1 1 0 | 2 2 1 1 2 (no switch across them)
    np.testing.assert_array_equal(counts, [[0, 2, 0], [2, 0, 2], [0, 2, 0]])


def test_contact_threshold_is_scale_free():
    """Otsu's split of log |F|: between sensor noise and the load, and it scales with the forces."""
    rng = np.random.default_rng(5)
    free = 0.05 * rng.standard_normal((300, 3))
    load = np.array([0.0, 0.0, 6.0]) + 0.3 * rng.standard_normal((500, 3))
    thr = hmm.contact_threshold([free, load])
    assert np.linalg.norm(free, axis=1).max() < thr < np.linalg.norm(load, axis=1).min()
    assert hmm.contact_threshold([0.5 * free, 0.5 * load]) == pytest.approx(0.5 * thr)
    assert hmm.contact_threshold([np.zeros((5, 3))]) == np.inf


def test_shared_input_gain_recovers_one_gain_and_per_phase_offsets():
    """Two phases with the same force -> motion gain and different constant velocities (the intention)."""
    rng = np.random.default_rng(7)
    G = np.array([[0.02, 0.0, 0.0], [0.0, 0.03, 0.005], [0.0, 0.0, 0.025]])
    c = np.array([[0.0, 0.0, -0.02], [0.0, 0.03, 0.0]])
    states, inputs, truth = [], [], []
    for _ in range(3):
        n = 400
        a = rng.normal(0.0, 1.0, (n, 3))
        ph = (np.arange(n - 1) >= n // 2).astype(int)
        s = np.zeros((n, 3))
        for t in range(n - 1):
            s[t + 1] = s[t] + G @ a[t] + c[ph[t]] + 0.002 * rng.standard_normal(3)
        states.append(s)
        inputs.append(a)
        truth.append(ph)
    fit = InputDrivenARHMM(n_phases=2, rate_hz=None, input_gain="shared", random_state=0).fit_features(states,
                                                                                                      inputs)
    np.testing.assert_allclose(fit.B_[0][:, :3], fit.B_[1][:, :3])  # one gain
    np.testing.assert_allclose(fit.B_[0][:, :3], G, atol=2e-3)
    order = np.argsort(fit.B_[:, 2, 3])  # the descending phase first
    np.testing.assert_allclose(fit.B_[order, :, 3], c, atol=1e-3)
    back = InputDrivenARHMM.from_dict(fit.to_dict())
    assert back.input_gain == "shared" and back.n_parameters() == fit.n_parameters()
    with pytest.raises(ValueError, match="input_gain"):
        InputDrivenARHMM(n_phases=2, input_gain="tied").fit_features(states, inputs)


def test_segments():
    segs = hmm.segments(np.array([0, 0, 1, 1, 1, 0]), np.arange(6) * 0.5)
    assert segs == [{"phase": 0, "t_start": 0.0, "t_end": 1.0}, {"phase": 1, "t_start": 1.0, "t_end": 2.5},
                    {"phase": 0, "t_start": 2.5, "t_end": 2.5}]
    assert hmm.segments(np.array([], int), np.array([])) == []


# --------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("k", [0, 11, -1, 2.5, True])
def test_bad_n_phases(k):
    with pytest.raises(ValueError, match="n_phases"):
        InputDrivenARHMM(n_phases=k).fit(valley_slide_demo("left", seed=0))


def test_more_phases_than_data_supports():
    d = valley_slide_demo("left", seed=0)
    short = Demo(t=d.t[:300], position_world=d.position_world[:300], quat_xyzw=d.quat_xyzw[:300],
                 force_world=d.force_world[:300], torque_world=d.torque_world[:300], name="short")
    msg = r"n_phases=10 needs at least \d+ transitions.*short: 29"
    with pytest.raises(hmm.InsufficientDataError, match=msg):
        InputDrivenARHMM(n_phases=10).fit([short])


def test_bad_features_and_nan():
    d = valley_slide_demo("left", seed=0)
    with pytest.raises(ValueError, match="velocity"):
        InputDrivenARHMM(state=("velocity",)).fit(d)
    with pytest.raises(ValueError, match="transitions"):
        InputDrivenARHMM(transitions="pose").fit(d)
    bad = valley_slide_demo("left", seed=0)
    bad.force_world[5, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        InputDrivenARHMM(n_phases=2).fit(bad)
    with pytest.raises(ValueError, match="Demo"):
        InputDrivenARHMM(n_phases=2).fit([np.zeros((3, 3))])
    with pytest.raises(RuntimeError, match="not fitted"):
        InputDrivenARHMM().predict(d)
    with pytest.raises(ValueError, match=r"hmm.dynamics\[0\].B"):
        m = _sampling_model().to_dict()
        m["dynamics"][0]["B"] = [[0.0]]
        InputDrivenARHMM.from_dict(m)


def test_non_convergence_is_reported():
    demos = valley_slide_demos(2, seed=0)
    with pytest.warns(hmm.HMMConvergenceWarning, match="did not converge"):
        m = InputDrivenARHMM(n_phases=3, max_iter=2, n_restarts=1, random_state=0).fit(demos)
    assert m.converged_ is False
    assert m.to_dict()["converged"] is False


def test_merged_refits_from_the_summed_responsibilities():
    """model.merged(groups, demos): EM from each group's γ columns summed; merge_phases refits through it."""
    demos = valley_slide_demos(2, seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", hmm.HMMConvergenceWarning)
        model = InputDrivenARHMM(n_phases=3, n_restarts=1, random_state=0).fit(demos)
        g = model.train_gamma_
        g0 = grouped_responsibilities(g, [[0, 2], [1]])
        np.testing.assert_array_equal(g0, np.column_stack([g[:, 0] + g[:, 2], g[:, 1]]))
        new = model.merged([[0, 2], [1]], demos, max_iter=5)
    assert new.n_phases_ == 2 and new.max_iter == 5 and new.train_gamma_.shape == (len(g), 2)
    assert model.n_phases_ == 3  # the original is left as it was
    with pytest.raises(ValueError, match="partition"):
        model.merged([[0], [2]], demos)
    with pytest.raises(ValueError, match="training demos"):
        model.merged([[0, 1, 2]], demos[:1])
    with pytest.raises(RuntimeError, match="responsibilities"):
        InputDrivenARHMM.from_dict(model.to_dict()).merged([[0, 1, 2]], demos)
