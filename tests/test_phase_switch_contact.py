"""Phase switching decided by the filter: the contact-formation evidence, the left-to-right order, the mean
transitions; online == batch step for step; one switch per demonstration on two independent sources (the
quasi-static point tool written from the physics, and the simulator's shipped bags); the runner conditions
the filter on the fallback's hand-over."""
import warnings
from pathlib import Path

import numpy as np
import pytest

from _lmc_pointmass import hmm_policy
from lmc_control.phase_switch import PhaseSwitcher
from lmc_control.runner import PolicyRunner
from lmc_learning import hmm
from lmc_learning.hmm.contact import check_contact_model, contact_log_likelihoods, fit_contact_model, force_dyads
from lmc_learning.hmm.online import (OnlinePhaseFilter, execution_terms, left_to_right, mask_transitions,
                                     mean_transition_matrix)
from lmc_learning.multiphase import execution_blocks, learn_multiphase
from lmc_learning.quasistatic_demos import quasistatic_valley_pair
from lmc_learning.synthetic_phases import valley_slide_demos
from lmc_msgs_py.bags import expand_bag_paths, read_demos
from lmc_msgs_py.policy import validate_policy

BAGS = Path(__file__).resolve().parents[1] / "bags"
Q0 = np.array([0.0, 0.0, 0.0, 1.0])
Z3 = np.zeros(3)


def _fit(demos, seed=0):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", hmm.HMMConvergenceWarning)
        model = hmm.InputDrivenARHMM(n_phases=2, n_restarts=1, random_state=seed, input_gain="shared",
                                     ridge=0.1).fit(demos)
    feats = [model.features(d) for d in demos]
    tau = hmm.effective_samples(model, hmm.SequenceData([f[0] for f in feats], [f[1] for f in feats]))["tau"]
    return model, tau


def _policy(model, demos, tau):
    contact, online = execution_blocks(model, demos, tau, list(range(model.n_phases_)))
    block = model.to_dict()
    block["contact"] = contact
    block["online"] = {"rate_hz": block["rate_hz"], **online}
    return validate_policy(hmm_policy(model.n_phases_, block))


@pytest.fixture(scope="module")
def synthetic():
    demos = valley_slide_demos(2, seed=3)
    model, tau = _fit(demos)
    return model, demos, tau


def test_dyads_are_sign_invariant_and_tell_one_plate_from_two():
    rng = np.random.default_rng(0)
    f = rng.normal(size=(50, 3))
    np.testing.assert_allclose(force_dyads(f), force_dyads(-3.0 * f), atol=1e-12)
    # an isometry of u u^T: unit norm for a unit direction
    np.testing.assert_allclose(np.linalg.norm(force_dyads(f), axis=1), 1.0, atol=1e-12)
    th = np.deg2rad(45.0)
    left, right, both = force_dyads([[np.sin(th), 0, np.cos(th)], [-np.sin(th), 0, np.cos(th)], [0, 0, 1]])
    same = [0, 1, 2, 3, 5]
    np.testing.assert_allclose(left[same], right[same], atol=1e-12)
    assert left[4] == pytest.approx(-right[4])
    assert both[2] == pytest.approx(1.0) and left[2] == pytest.approx(0.5)


def test_contact_model_is_scale_free(synthetic):
    model, demos, tau = synthetic
    feats = [model.features(d) for d in demos]
    forces = np.concatenate([f[1][:-1, :3] for f in feats])
    base = fit_contact_model(forces, model.train_gamma_, tau)
    for s in (0.5, 2.0):
        other = fit_contact_model(s * forces, model.train_gamma_, tau)
        assert other["threshold"] == pytest.approx(s * base["threshold"], rel=1e-9)
        for key in ("p_free", "mean", "var"):
            np.testing.assert_allclose(other[key], base[key], atol=1e-12)
        ll = contact_log_likelihoods(forces, *check_contact_model(base, 2))
        ll_s = contact_log_likelihoods(s * forces, *check_contact_model(other, 2))
        np.testing.assert_allclose(ll_s, ll, atol=1e-9)
    assert 0 < base["p_free"][0] < 1 and base["tau"] == pytest.approx(max(1.0, tau))
    with pytest.raises(ValueError, match="hmm.contact.mean"):
        check_contact_model({**base, "mean": base["mean"][:1]}, 2)


@pytest.mark.parametrize("evidence", ["motion", "contact", "motion+contact"])
def test_execution_filter_online_equals_batch(synthetic, evidence):
    """Any evidence, left-to-right order, mean transitions, weight 1/τ: the online filter is the batch forward
    pass over execution_terms step for step (1e-9)."""
    model, demos, tau = synthetic
    contact, online = execution_blocks(model, demos, tau, [0, 1])
    kw = dict(evidence=evidence, contact=contact, allowed=left_to_right([0, 1]), weight=1.0 / contact["tau"],
              transition_matrix=online["transition_matrix"])
    mixed = {**contact, "novel": [0.1, 0.3]}  # the pooled component in the mixture too
    for kw_t in (kw, {**kw, "transition_matrix": None}, {**kw, "contact": mixed}):
        f = OnlinePhaseFilter(model, **kw_t)
        for d in demos:
            s, a, _ = model.features(d)
            log_alpha, _ = hmm.forward_filter(*execution_terms(model, s[:-1], a[:-1], s[1:], **kw_t))
            f.reset()
            online_alpha = np.array([f.update(s[i], s[i + 1], a[i]) for i in range(len(s) - 1)])
            np.testing.assert_allclose(online_alpha, np.exp(log_alpha), atol=1e-9, rtol=0)
            # going forward only: the earlier phase never regains mass once it has none
            assert np.all(np.diff(np.exp(log_alpha[:, 1])[np.exp(log_alpha[:, 0]) == 0]) >= -1e-12)


def test_mask_and_mean_transitions(synthetic):
    model, demos, _ = synthetic
    allowed = left_to_right([0, 1, 1])
    assert allowed.tolist() == [[True, True, True], [False, True, True], [False, True, True]]
    lt = np.log(np.full((3, 3), 1.0 / 3.0))
    p = np.exp(mask_transitions(lt, allowed))
    np.testing.assert_allclose(p.sum(1), 1.0)
    assert p[1, 0] == 0.0 and p[1, 1] == pytest.approx(0.5)
    feats = [model.features(d) for d in demos]
    P = mean_transition_matrix(model, [f[0] for f in feats], [f[1] for f in feats], model.train_gamma_)
    np.testing.assert_allclose(P.sum(1), 1.0)
    # each demo switches once: the expected stay probability is near 1 - 1 / (steps in the phase)
    rate = len(demos) / model.train_gamma_[:, 0].sum()
    assert rate / 3.0 < 1.0 - P[0, 0] < 3.0 * rate
    with pytest.raises(ValueError, match="gamma has"):
        mean_transition_matrix(model, [f[0] for f in feats], [f[1] for f in feats], model.train_gamma_[:-1])


def _replay_switches(sw, demo):
    """The switcher over a recorded demo, committing to each switch as the runner does (``force``)."""
    sw.reset()
    for i in range(len(demo.t)):
        n = len(sw.switches)
        sw.update(demo.t[i], demo.position_world[i], demo.quat_xyzw[i], demo.force_world[i], demo.torque_world[i])
        if len(sw.switches) > n:
            sw.force(sw.phase)
    return [(s["t"] - demo.t[0], s["from"], s["to"]) for s in sw.switches]


def _intention_change(demo):
    """Start of the teacher's last phase (the bottom slide), s from the demo's start."""
    ph = np.asarray(demo.phase)
    return float(demo.t[np.flatnonzero(ph == ph.max())[0]] - demo.t[0])


@pytest.mark.parametrize("source", ["quasistatic", "bags"])
def test_contact_filter_switches_once_near_the_phase_change(source):
    """On each demonstration the contact-evidence filter (what the executor runs) switches exactly once,
    forward, within 0.2 s of the teacher's intention change (the demos' own labels; the contact change, the
    arrival in the V, comes up to the teacher's reaction time before it); two sources that share no code."""
    if source == "quasistatic":
        demos = quasistatic_valley_pair(0)
    else:
        demos = read_demos(expand_bag_paths([BAGS / "valley_slide_0", BAGS / "valley_slide_1"]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", hmm.HMMConvergenceWarning)
        pol, _, _ = learn_multiphase(demos, "auto", seed=0)
    sw = PhaseSwitcher(pol)
    assert (sw.evidence, sw.order, sw.transitions) == ("contact", "left_to_right", "mean")
    for d in demos:
        switches = _replay_switches(sw, d)
        assert [(a, b) for _, a, b in switches] == [(0, 1)], d.name
        lag = switches[0][0] - _intention_change(d)
        assert abs(lag) <= 0.2, (d.name, lag)


def test_thesis_filter_stays_available(synthetic):
    model, demos, tau = synthetic
    pol = _policy(model, demos, tau)
    sw = PhaseSwitcher(pol, evidence="motion", order="free", transitions="input")
    assert sw.filter.allowed is None and sw.filter.weight == 1.0
    s, a, _ = model.features(demos[0])
    log_alpha, _ = hmm.forward_filter(*model._seq_terms(s[:-1], a[:-1], s[1:]))
    f = sw.filter
    f.reset()
    online = np.array([f.update(s[i], s[i + 1], a[i]) for i in range(len(s) - 1)])
    np.testing.assert_allclose(online, np.exp(log_alpha), atol=1e-9, rtol=0)
    bad = dict(pol["hmm"]["online"])
    for key, value, msg in (("evidence", "force", "hmm.online.evidence"), ("order", "any", "hmm.online.order"),
                            ("transitions", "learned", "hmm.online.transitions")):
        p2 = {**pol, "hmm": {**pol["hmm"], "online": {**bad, key: value}}}
        with pytest.raises(ValueError, match=msg):
            PhaseSwitcher(p2)
    p3 = {**pol, "hmm": {k: v for k, v in pol["hmm"].items() if k != "contact"}}
    with pytest.raises(ValueError, match="needs an hmm.contact"):
        PhaseSwitcher(p3)


def test_runner_conditions_the_filter_on_the_fallback_hand_over(synthetic):
    """A sequence hand-over is given to the filter (force): its posterior is the new phase's, and with the
    left-to-right order the filter cannot switch back however the evidence reads."""
    model, demos, tau = synthetic
    runner = PolicyRunner(_policy(model, demos, tau))
    d = demos[0]
    runner.reset(d.position_world[0], Q0, d.t[0])
    for i in range(200):  # free descent: phase 0
        runner.update(d.t[i], d.position_world[i], Q0, Z3, Z3, d.force_world[i], Z3)
    assert runner.phase == 0
    runner._switch(1, d.t[200], d.position_world[200], Q0, "sequence")
    sw = runner.switcher
    assert sw.phase == 1 and sw.posterior[0] == 0.0
    for i in range(200, 600):  # the descent's samples again: evidence for phase 0
        runner.update(d.t[i] + 10.0, d.position_world[i % 200], Q0, Z3, Z3, d.force_world[i % 200], Z3)
    assert runner.phase == 1 and [s["source"] for s in runner.switches] == ["sequence"]


def test_switching_summary_counts_sources_back_and_forth_and_latency():
    from lmc.bench.convergence import switching_summary

    results = [
        {"switches": [{"t": 2.2, "from": 0, "to": 1, "source": "filter"}], "contact_change": 2.0},
        {"switches": [{"t": 3.0, "from": 0, "to": 1, "source": "sequence"}], "contact_change": 2.5},
        {"switches": [{"t": 1.0, "from": 0, "to": 1, "source": "filter"},
                      {"t": 1.5, "from": 1, "to": 0, "source": "filter"},
                      {"t": 2.5, "from": 0, "to": 1, "source": "filter"}], "contact_change": 2.0},
        {"switches": [], "contact_change": None},
    ]
    s = switching_summary(results, 1)
    assert s["by_source"] == {"filter": 4, "sequence": 1} and s["filter_fraction"] == pytest.approx(0.8)
    assert s["per_trial_max"] == 3 and s["allowed_per_trial"] == 2 and s["back_and_forth"] == 1
    lat = s["latency_s"]
    assert lat["n"] == 2 and lat["early"] == 1 and lat["no_contact"] == 1
    assert lat["median"] == pytest.approx(0.35) and lat["max"] == pytest.approx(0.5)
