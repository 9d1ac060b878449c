"""The LMC learner's confidence: a probability per compliant-axis count, 95 % cones, the decision rule
(``when_unsure``), the next demonstration to ask for, the policy's ``confidence`` block, ``lmc learn --json``
and the executor's refusal of an undetermined count. Rate and force-scale invariance on two sources: the
quasi-static point tool written from the physics (lmc_learning.quasistatic_demos) and the PyBullet teacher."""
import json

import numpy as np
import pytest

from lmc_control.execution import execution_params
from lmc_learning import quasistatic_demos, synthetic
from lmc_learning.lmc import (LMCLearner, axis_count_posterior, choose_count, credible_counts,
                              mean_direction_covariance)
from lmc_learning.preprocess import LearningError
from lmc_msgs_py.demo import Demo
from lmc_msgs_py.policy import PolicyError, policy_undetermined, validate_policy

VALLEY_PLANES = [(np.array([np.sin(np.pi / 4), 0.0, np.cos(np.pi / 4)]), 0.0),
                 (np.array([-np.sin(np.pi / 4), 0.0, np.cos(np.pi / 4)]), 0.0)]


def _decimate(d, k):
    """Every k-th sample of a Demo (the same motion recorded at a k times lower rate)."""
    sl = slice(0, None, k)
    return Demo(t=d.t[sl], position_world=d.position_world[sl], quat_xyzw=d.quat_xyzw[sl],
                force_world=d.force_world[sl], torque_world=d.torque_world[sl], intent_world=d.intent_world[sl],
                phase=d.phase[sl], name=d.name, meta=d.meta)


def _qs_valley(seed, rate, n_demos=2, force_n=10.0):
    """Quasi-static valley demos cut where the teacher turns to slide along the bottom (one LMC phase)."""
    out = []
    for j in range(n_demos):
        d = quasistatic_demos.quasistatic_valley_demo("left" if j % 2 == 0 else "right", seed=10 * seed + j,
                                                      rate_hz=rate, force_n=force_n)
        n = int(np.searchsorted(d.phase, 2))
        out.append(Demo(t=d.t[:n], position_world=d.position_world[:n], quat_xyzw=d.quat_xyzw[:n],
                        force_world=d.force_world[:n], torque_world=d.torque_world[:n],
                        intent_world=d.intent_world[:n], phase=d.phase[:n], name=d.name))
    return out


def _scaled(demos, s):
    return [Demo(t=d.t, position_world=d.position_world, quat_xyzw=d.quat_xyzw, force_world=s * d.force_world,
                 torque_world=s * d.torque_world, name=d.name) for d in demos]


# --------------------------------------------------------------------------------- pure functions
def test_posterior_known_answers():
    e = np.eye(3)
    cov = np.tile(1e-5 * np.eye(3), (4, 1, 1))
    down = np.array([0.0, 0.0, -1.0])
    # valley: slides down +-x plates; y only noise -> one axis, along x
    psi = np.array([[0.5, 0.01, -0.8], [-0.5, -0.02, -0.8], [0.45, 0.0, -0.8]])
    post = axis_count_posterior(psi, cov[:3], down)
    assert post.best == 1 and post.p[1] > 0.9
    assert abs(post.axes[1][0] @ e[0]) > np.cos(np.deg2rad(5.0))
    # funnel: one slide per side -> two axes; free space: no axis
    funnel = np.array([[0.45, 0, -0.8], [0, 0.45, -0.8], [-0.45, 0, -0.8], [0, -0.45, -0.8]])
    assert axis_count_posterior(funnel, cov, down).p[2] > 0.95
    free = np.array([[0.01, 0.0, -1.0], [-0.01, 0.01, -1.0], [0.0, -0.01, -1.0]])
    assert axis_count_posterior(free, cov[:3], down).p[0] > 0.95
    # probabilities: one per count, summing to 1; more demonstrations -> more sure of the same answer
    assert sum(post.p.values()) == pytest.approx(1.0)
    two = axis_count_posterior(psi[:2], cov[:2], down).p[1]
    assert two < post.p[1]
    # 3-D (no desired direction): a plane of motions -> two axes
    plane = np.array([[0.7, 0.0, 0.0], [0.0, 0.7, 0.0], [-0.5, 0.5, 0.0], [0.5, 0.5, 0.01]])
    assert axis_count_posterior(plane, cov, None).best == 2


def test_mean_covariance_counts_effective_samples():
    """The variance of a mean of AR(1) residuals is tau times the white-noise one: the same wander recorded at
    two rates gives the same covariance of the mean (within sampling error)."""
    rng = np.random.default_rng(0)
    out = []
    for rate in (100.0, 1000.0):
        dt, tau_s, T = 1.0 / rate, 0.25, 20.0
        a = np.exp(-dt / tau_s)
        n = int(T * rate)
        x = np.zeros((n, 2))
        for k in range(1, n):
            x[k] = a * x[k - 1] + np.sqrt(1 - a * a) * 0.05 * rng.standard_normal(2)
        u = np.column_stack([x, -np.ones(n)])
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        out.append(np.trace(mean_direction_covariance(u)[1]))
    # OU: var(mean) = 2 sigma^2 * 2 tau / T per axis
    expected = 2 * 0.05 ** 2 * 2 * 0.25 / 20.0
    for v in out:
        assert v == pytest.approx(expected, rel=0.5)
    assert out[0] == pytest.approx(out[1], rel=0.5)


def test_decision_rule():
    assert choose_count({0: 0.02, 1: 0.95, 2: 0.03, 3: 0.0}, 0.9) == (1, True, [1])
    p = {0: 0.01, 1: 0.6, 2: 0.39, 3: 0.0}
    assert choose_count(p, 0.9, "stiff") == (1, False, [1, 2])
    assert choose_count(p, 0.9, "compliant") == (2, False, [1, 2])
    assert choose_count({0: 0.0, 1: 0.05, 2: 0.1, 3: 0.85}, 0.9, "compliant", max_count=2)[0] == 2
    assert credible_counts({0: 0.5, 1: 0.3, 2: 0.2, 3: 0.0}, 0.9) == [0, 1, 2]
    flat = {0: 0.35, 1: 0.33, 2: 0.32, 3: 0.0}
    assert choose_count(flat, 0.9, "bic", max_count=2, bic_count=2) == (2, False, [0, 1, 2])
    assert choose_count(flat, 0.9, "likely", max_count=2, bic_count=2)[0] == 0
    # BIC only breaks an undetermined count, and only among the plausible ones
    assert choose_count({0: 0.95, 1: 0.05, 2: 0.0, 3: 0.0}, 0.9, "bic", bic_count=1) == (0, True, [0])
    assert choose_count({0: 0.6, 1: 0.39, 2: 0.01, 3: 0.0}, 0.9, "bic", bic_count=2) == (0, False, [0, 1])


# ------------------------------------------------------------------------ the learner, end to end
def test_issue_case_100hz_valley_then_the_suggested_demo():
    """Two valley demos at 100 Hz: one axis with p >= 0.9, or undetermined with a suggestion; after the
    suggested demonstration (generated from the physics at that start) the right count with p >= 0.9."""
    seen_undetermined = False
    for seed in (0, 1, 3):
        demos = [_decimate(d, 5) for d in synthetic.valley(seed=seed)]
        L = LMCLearner().fit(demos)
        tr = L.translation_
        conf = L.to_phase_dict()["translation"]["confidence"]
        assert len(tr.compliant_axes_) == 1  # the stiff choice when unsure is the right one here
        assert abs(tr.compliant_axes_[0][0]) > np.cos(np.deg2rad(10.0))
        if tr.p_n_axes_[1] >= 0.9:
            assert conf["determined"] and "suggest" not in conf
            continue
        seen_undetermined = True
        assert not conf["determined"] and conf["suggest"]["why"]
        start = np.array(conf["suggest"]["start_position"])
        assert np.all(np.isfinite(start)) and start[2] > abs(start[0])  # above the groove
        extra = synthetic.simulate_sliding(VALLEY_PLANES, start, (0.0, 0.0, -1.0), np.random.default_rng(seed),
                                           teacher_noise_deg=3.0, name="suggested")
        tr2 = LMCLearner().fit(demos + [_decimate(extra, 5)]).translation_
        assert tr2.count_determined_ and len(tr2.compliant_axes_) == 1 and tr2.p_n_axes_[1] >= 0.9
    assert seen_undetermined  # seeds 0 and 3 are near the threshold: the suggestion path ran


def test_rate_invariance_same_motion():
    """The same demonstrations kept at 500, 250 and 100 Hz (every sample, every 2nd, every 5th)."""
    for seed in (2, 4):
        base = synthetic.valley(seed=seed, n_demos=3)
        res = [LMCLearner().fit([_decimate(d, k) for d in base]).translation_ for k in (1, 2, 5)]
        for r in res[1:]:
            assert abs(r.p_n_axes_[1] - res[0].p_n_axes_[1]) < 0.05
            assert r.direction_cone_deg_ == pytest.approx(res[0].direction_cone_deg_, rel=0.2)


def test_rate_and_force_scale_invariance_quasistatic():
    """The quasi-static point tool (no code shared with the simulator): recorded at 100 or 1000 Hz (other
    noise draws: compared over seeds) and with the teacher's push halved or doubled (same draws)."""
    p, cone = {}, {}
    for rate in (100.0, 1000.0):
        rs = [LMCLearner().fit(_qs_valley(seed, rate)).translation_ for seed in range(4)]
        assert all(len(r.compliant_axes_) == 1 for r in rs)
        p[rate] = np.mean([r.p_n_axes_[1] for r in rs])
        cone[rate] = np.median([r.direction_cone_deg_ for r in rs])
    assert abs(p[100.0] - p[1000.0]) < 0.05, p
    assert 0.6 < cone[100.0] / cone[1000.0] < 1.6, cone
    ref = LMCLearner().fit(_qs_valley(3, 500.0)).translation_
    for force in (5.0, 20.0):
        r = LMCLearner().fit(_qs_valley(3, 500.0, force_n=force)).translation_
        assert len(r.compliant_axes_) == 1 and abs(r.p_n_axes_[1] - ref.p_n_axes_[1]) < 0.05
        assert r.direction_cone_deg_ == pytest.approx(ref.direction_cone_deg_, rel=0.35), force
    # a sensor in other force units: nothing changes but the contact labels' thresholds
    base = synthetic.valley(seed=2)
    ps = [LMCLearner().fit(_scaled(base, s)).translation_.p_n_axes_[1] for s in (0.5, 1.0, 2.0)]
    assert max(ps) - min(ps) < 0.02


def test_rate_invariance_pybullet():
    """The PyBullet teacher at 100 and 1000 Hz."""
    pytest.importorskip("pybullet")
    from lmc_sim_bridge.teacher import run_demo_inprocess

    res = {}
    for rate in (100.0, 1000.0):
        demos = [run_demo_inprocess("valley", i, seed=1, sample_rate=rate) for i in range(2)]
        res[rate] = LMCLearner().fit(demos).translation_
    a, b = res[100.0], res[1000.0]
    assert len(a.compliant_axes_) == len(b.compliant_axes_) == 1
    assert abs(a.p_n_axes_[1] - b.p_n_axes_[1]) < 0.1, (a.p_n_axes_, b.p_n_axes_)
    # the teacher acts on every sample, so the two rates are two noise draws: the cone agrees within 2x
    # (the grid over seeds and forces: benchmarks/calibration_confidence.py --invariance)
    assert 0.5 < a.direction_cone_deg_ / b.direction_cone_deg_ < 2.0


def test_when_unsure_fail_and_compliant():
    demos = [_decimate(d, 5) for d in synthetic.valley(seed=3)]
    tr = LMCLearner().fit(demos).translation_
    assert not tr.count_determined_  # seed 3 sits below the threshold (checked above)
    with pytest.raises(LearningError, match=r"undetermined .*start here|undetermined .*--when-unsure"):
        LMCLearner(when_unsure="fail").fit(demos)
    comp = LMCLearner(when_unsure="compliant").fit(demos)
    assert len(comp.translation_.compliant_axes_) == max(comp.translation_.plausible_counts_) == 2
    validate_policy(comp.to_policy())
    with pytest.raises(LearningError, match="when_unsure"):
        LMCLearner(when_unsure="maybe").fit(demos)


# ---------------------------------------------------------------------- policy, CLI and executor
def test_policy_confidence_block_is_checked():
    L = LMCLearner().fit(synthetic.funnel(seed=0))
    pol = L.to_policy()
    validate_policy(pol)
    conf = pol["phases"][0]["translation"]["confidence"]
    assert conf["n_axes"] == 2 and set(conf["p_n_axes"]) == {"0", "1", "2", "3"}
    assert sum(conf["p_n_axes"].values()) == pytest.approx(1.0) and conf["direction_cone_deg"] > 0
    bad = [("n_axes", 1, "n_axes: expected 2"), ("p_n_axes", {"0": 0.5, "1": 0.2, "2": 0.2, "3": 0.0}, "summing to 1"),
           ("p_n_axes", {"0": 1.0}, "as keys"), ("determined", "yes", "true or false"),
           ("direction_cone_deg", -1.0, "direction_cone_deg"), ("suggest", {"why": "x"}, "start_position: missing")]
    for key, value, msg in bad:
        p2 = L.to_policy()
        p2["phases"][0]["translation"]["confidence"][key] = value
        with pytest.raises(PolicyError, match=msg):
            validate_policy(p2)


def test_executor_refuses_undetermined_unless_allowed():
    from lmc_control.runner import PolicyRunner

    demos = [_decimate(d, 5) for d in synthetic.valley(seed=3)]
    pol = LMCLearner().fit(demos).to_policy()
    validate_policy(pol)
    assert policy_undetermined(pol) == ["phases[0].translation"]
    with pytest.raises(ValueError, match="undetermined.*allow_undetermined: 1"):
        PolicyRunner(pol)
    PolicyRunner(pol, allow_undetermined=1)  # told otherwise
    pol["phases"][0]["execution"] = {"allow_undetermined": 1}
    validate_policy(pol)
    assert execution_params(pol["phases"][0])["allow_undetermined"] == 1.0
    determined = LMCLearner().fit(synthetic.funnel(seed=0)).to_policy()
    assert policy_undetermined(determined) == []
    PolicyRunner(determined)


def test_cli_learn_json(tmp_path, capsys):
    from lmc.cli import main
    from lmc_msgs_py.bags import write_demo_bag

    bags = [str(write_demo_bag(_decimate(d, 5), tmp_path / f"v{i}")) for i, d in enumerate(synthetic.valley(seed=3))]
    assert main(["learn", *bags, "-o", str(tmp_path / "p.yaml"), "--json"]) == 0
    cap = capsys.readouterr()
    doc = json.loads(cap.out)
    tr = doc["phases"][0]["translation"]
    assert tr["n_axes"] == 1 and set(tr["p_n_axes"]) == {"0", "1", "2", "3"}
    assert tr["direction_cone_deg"] > 0 and "start_position" in tr["suggest"]
    assert doc["phases"][0]["rotation"]["n_axes"] == 0
    assert "p(compliant axes" in cap.err and "next demonstration" in cap.err
    assert main(["learn", *bags, "-o", str(tmp_path / "q.yaml"), "--when-unsure", "fail"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "undetermined" in err[0] and not (tmp_path / "q.yaml").exists()


def test_every_rule_the_learner_writes_is_one_the_policy_schema_takes():
    """A policy learned under any ``when_unsure`` rule validates (the schema's list is the learner's)."""
    from lmc_learning.lmc.learner import WHEN_UNSURE
    from lmc_msgs_py.policy import CONFIDENCE_WHEN_UNSURE, validate_policy

    assert set(CONFIDENCE_WHEN_UNSURE) == set(WHEN_UNSURE)
    demos = synthetic.valley(seed=0)
    for rule in ("likely", "bic"):
        validate_policy(LMCLearner(when_unsure=rule).fit(demos).to_policy(name="valley"))
