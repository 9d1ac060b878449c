"""Online phase switching: PhaseSwitcher == batch forward pass on demo_features; PolicyRunner switches
on a synthetic 2-phase case; policies without ``hmm:`` run their phases one after the other; executor
status."""
import json
import warnings

import numpy as np
import pytest

from _lmc_pointmass import (descend_then_sideways_policy, free_force, hmm_policy, simulate, valley_phase,
                            valley_policy)
from lmc_control import lmc_controller as lc
from lmc_control.executor_core import ExecutorCore
from lmc_control.phase_switch import PhaseSwitcher
from lmc_control.runner import PolicyRunner
from lmc_learning import hmm
from lmc_learning.synthetic_phases import valley_slide_demos
from lmc_msgs_py.demo import Demo
from lmc_msgs_py.names import FT_WRENCH, TCP_POSE, TCP_TWIST
from lmc_msgs_py.policy import validate_policy

Q0 = np.array([0.0, 0.0, 0.0, 1.0])
Z3 = np.zeros(3)


def _policy_with(model, n_policy=None, phase_to_policy=None):
    """A valid policy: one (dummy) LMC phase per policy phase + the model's hmm block."""
    k = model.n_phases_
    block = model.to_dict()
    block["online"] = {"rate_hz": block["rate_hz"],
                       "phase_to_policy": list(phase_to_policy if phase_to_policy is not None else range(k))}
    return validate_policy(hmm_policy(n_policy or k, block))


def _online_posteriors(sw, demo):
    post = []
    for i in range(len(demo.t)):
        n = sw.filter.n_steps
        sw.update(demo.t[i], demo.position_world[i], demo.quat_xyzw[i], demo.force_world[i], demo.torque_world[i])
        if sw.filter.n_steps > n:
            post.append(sw.filter.log_alpha.copy())
    return np.array(post)


def _batch_log_alpha(model, demo):
    s, a, _ = model.features(demo)
    log_alpha, _ = hmm.forward_filter(*model._seq_terms(s[:-1], a[:-1], s[1:]))
    return log_alpha


@pytest.fixture(scope="module")
def fitted():
    demos = valley_slide_demos(2, seed=3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", hmm.HMMConvergenceWarning)
        model = hmm.InputDrivenARHMM(n_phases=2, n_restarts=1, random_state=0).fit(demos)
    return model, demos


def test_online_equals_batch_forward_pass(fitted):
    """Sample by sample at 500 Hz through the block accumulation == forward_filter on demo_features (1e-9)."""
    model, demos = fitted
    sw = PhaseSwitcher(_policy_with(model))
    for demo in demos:
        sw.reset()
        online = _online_posteriors(sw, demo)
        batch = _batch_log_alpha(model, demo)
        factor = sw.factor
        assert factor == 10  # 500 Hz -> 50 Hz
        partial = len(demo.t) % factor != 0  # the demo's last, partial block has no online counterpart yet
        assert len(online) == len(batch) - int(partial)
        np.testing.assert_allclose(np.exp(online), np.exp(batch[:len(online)]), atol=1e-9, rtol=0)
        np.testing.assert_allclose(online, batch[:len(online)], atol=1e-9, rtol=0)
        assert sw.phase == sw.phase_to_policy[int(np.argmax(online[-1]))]
        # the switch log follows argmax alpha
        path = np.argmax(online, axis=1)
        assert len(sw.switches) == int(np.sum(path[1:] != path[:-1])) + int(path[0] != np.argmax(model.startprob_))
    # a given source rate gives the same factor and the same numbers
    sw2 = PhaseSwitcher(_policy_with(model), source_rate_hz=500.0)
    np.testing.assert_allclose(_online_posteriors(sw2, demos[0]), _online_posteriors(sw.__class__(
        _policy_with(model)), demos[0]), atol=0, rtol=0)


def _random_model(k=3, state=("position", "rotation"), inputs=("force", "torque"), transitions="input", seed=0):
    rng = np.random.default_rng(seed)
    ds, da = 3 * len(state), 3 * len(inputs)
    p = {"input": da + 1, "state": ds + 1, "fixed": 1}[transitions]
    w = rng.normal(scale=0.5, size=(k, k, p))
    for i in range(k):
        w[i, i] = 0.0
    dyn = []
    for _ in range(k):
        c = rng.normal(scale=1e-3, size=(ds, ds))
        dyn.append({"A": np.eye(ds).tolist(), "B": rng.normal(scale=1e-3, size=(ds, da + 1)).tolist(),
                    "covar": (c @ c.T + 1e-6 * np.eye(ds)).tolist()})
    sp = rng.dirichlet(np.ones(k))
    return hmm.InputDrivenARHMM.from_dict({
        "n_phases": k, "transitions": transitions, "autoregression": "identity", "state": list(state),
        "inputs": list(inputs), "rate_hz": 50.0, "covariance_type": "full", "startprob": sp.tolist(),
        "transition_weights": w.tolist(), "dynamics": dyn})


@pytest.mark.parametrize("transitions", ["input", "state"])
def test_online_equals_batch_with_rotation_and_torque(transitions):
    """Rotation state (rotvec relative to the first sample) and torque inputs, an odd sample count (partial
    last block) and an irregular-but-500 Hz stamp stream."""
    rng = np.random.default_rng(4)
    n = 1237
    t = np.arange(n) * 0.002 + rng.uniform(-2e-4, 2e-4, n)
    rotvec = np.cumsum(rng.normal(scale=2e-3, size=(n, 3)), axis=0) + [0.3, -0.2, 0.1]
    from scipy.spatial.transform import Rotation

    demo = Demo(t=t, position_world=np.cumsum(rng.normal(scale=1e-4, size=(n, 3)), axis=0),
                quat_xyzw=Rotation.from_rotvec(rotvec).as_quat(), force_world=rng.normal(size=(n, 3)),
                torque_world=rng.normal(scale=0.1, size=(n, 3)), name="random")
    model = _random_model(transitions=transitions)
    sw = PhaseSwitcher(_policy_with(model))
    online = _online_posteriors(sw, demo)
    batch = _batch_log_alpha(model, demo)
    assert len(online) == len(batch) - 1
    np.testing.assert_allclose(np.exp(online), np.exp(batch[:-1]), atol=1e-9, rtol=0)


def test_switcher_checks_its_block_and_ignores_repeated_stamps(fitted):
    model, demos = fitted
    pol = _policy_with(model)
    with pytest.raises(ValueError, match="no hmm"):
        PhaseSwitcher(valley_policy())
    bad = json.loads(json.dumps(pol))
    bad["hmm"]["online"]["phase_to_policy"] = [0, 5]
    with pytest.raises(ValueError, match="outside the policy"):
        PhaseSwitcher(bad)
    bad["hmm"]["online"]["phase_to_policy"] = [0]
    with pytest.raises(ValueError, match="1 entries for 2"):
        PhaseSwitcher(bad)
    sw = PhaseSwitcher(pol, source_rate_hz=500.0)
    d = demos[0]
    for i in range(40):
        sw.update(d.t[i], d.position_world[i], d.quat_xyzw[i], d.force_world[i], d.torque_world[i])
        sw.update(d.t[i], d.position_world[i] + 1.0, d.quat_xyzw[i], d.force_world[i], d.torque_world[i])
    assert sw.n_samples == 40 and sw.n_blocks == 4 and sw.filter.n_steps == 3


# ------------------------------------------------------------------------------------- runner
SPEED = 0.02  # m/s of the synthetic trajectory and of both LMCs


def _two_phase_policy():
    """Policy phase 0 moves down (-z), phase 1 along +y; the HMM knows them by their constant velocity."""
    down = valley_phase()
    down["name"] = "down"
    along = valley_phase()
    along["name"] = "along"
    along["translation"]["desired_direction"] = [0.0, 1.0, 0.0]
    step = SPEED / 50.0  # per 50 Hz block
    cov = (0.1 * step) ** 2 * np.eye(3)
    dyn = []
    for v in ([0.0, 0.0, -step], [0.0, step, 0.0]):
        b = np.zeros((3, 4))
        b[:, 3] = v
        dyn.append({"A": np.eye(3).tolist(), "B": b.tolist(), "covar": cov.tolist()})
    w = np.zeros((2, 2, 1))
    w[0, 1, 0] = w[1, 0, 0] = -4.0  # stay with probability ~0.98 per block
    model = hmm.InputDrivenARHMM.from_dict({
        "n_phases": 2, "transitions": "fixed", "autoregression": "identity", "state": ["position"],
        "inputs": ["force"], "rate_hz": 50.0, "covariance_type": "full", "startprob": [0.9, 0.1],
        "transition_weights": w.tolist(), "dynamics": dyn})
    pol = valley_policy()
    pol["phases"] = [down, along]
    block = model.to_dict()
    block["online"] = {"rate_hz": 50.0, "phase_to_policy": [0, 1]}
    pol["hmm"] = block
    return validate_policy(pol)


def _feed_trajectory(target, t_turn=1.0, duration=2.0, dt=0.002):
    """A kinematic TCP: down for t_turn s, then along +y; ``target`` is a PolicyRunner or an ExecutorCore."""
    rng = np.random.default_rng(0)
    phases, positions = [], []
    p = np.array([0.0, 0.0, 0.2])
    for k in range(int(round(duration / dt))):
        t = k * dt
        v = np.array([0.0, 0.0, -SPEED]) if t < t_turn else np.array([0.0, SPEED, 0.0])
        x = p + rng.normal(scale=1e-5, size=3)
        if isinstance(target, ExecutorCore):
            if k == 0:
                target.start(0.0)
            target.feed(TCP_POSE, t, "world", t, x, Q0)
            target.feed(TCP_TWIST, t, "world", t, v, Z3)
            target.feed(FT_WRENCH, t, "world", t, Z3, Z3)
            target.step(t)
            runner = target.runner
        else:
            if k == 0:
                target.reset(x, Q0, t)
            target.update(t, x, Q0, v, Z3, Z3, Z3)
            runner = target
        phases.append(runner.phase)
        positions.append(x)
        p = p + dt * v
    return np.array(phases), np.array(positions)


def test_runner_switches_with_the_filter():
    pol = _two_phase_policy()
    runner = PolicyRunner(pol)
    assert runner.switcher is not None
    phases, positions = _feed_trajectory(runner)
    assert phases[0] == 0 and phases[-1] == 1
    assert len(runner.switches) == 1
    sw = runner.switches[0]
    assert sw["from"] == 0 and sw["to"] == 1 and sw["source"] == "filter"
    assert 1.0 < sw["t"] < 1.1  # two 20 ms blocks after the turn, at most
    # the new phase's LMC started at the TCP pose of the switch
    k = int(np.flatnonzero(phases == 1)[0])
    c = runner.controllers[1]
    assert c.t0 == pytest.approx(sw["t"])
    assert c._start == pytest.approx(positions[k])
    assert not runner.done
    # without switching the same policy runs phase 0 only (nothing ends it here)
    seq = PolicyRunner(pol, switching=False)
    phases, _ = _feed_trajectory(seq)
    assert seq.switcher is None and set(phases) == {0}


def test_executor_status_reports_switches():
    core = ExecutorCore(_two_phase_policy(), lockstep=True)
    assert core.status()["switches"] == 0 and core.status()["last_switch"] is None
    _feed_trajectory(core)
    st = core.status()
    assert st["state"] == "running" and st["phase"] == 1 and st["phase_name"] == "along"
    assert st["switches"] == 1
    assert st["last_switch"]["from"] == 0 and st["last_switch"]["to"] == 1
    assert st["last_switch"]["source"] == "filter" and 1.0 < st["last_switch"]["t"] < 1.1
    json.dumps(st)  # what the node publishes on executor/status


def test_stalled_phase_hands_over_in_sequence_and_last_phase_ends_the_run():
    """The filter never leaves HMM phase 0 (K = 1 model mapped to policy phase 0): phase 0 stalls against a
    floor and hands over ("sequence"); the last phase, with a goal, ends the run once the TCP is at rest."""
    pol = _two_phase_policy()
    block = dict(pol["hmm"])
    block.update({"n_phases": 1, "startprob": [1.0], "transition_weights": [[[0.0]]],
                  "dynamics": block["dynamics"][:1], "online": {"rate_hz": 50.0, "phase_to_policy": [0]}})
    pol["hmm"] = block
    pol["phases"][1].setdefault("execution", {})["goal_distance"] = 0.01
    validate_policy(pol)
    runner = PolicyRunner(pol)

    def floor(p, v):
        depth = 0.19 - p[2]
        return np.array([0.0, 0.0, max(2e4 * depth - 50.0 * v[2], 0.0)]) if depth > 0 else np.zeros(3)

    r, _ = simulate(runner, [0.0, 0.0, 0.2], env=floor, duration=8.0)
    assert [s["source"] for s in runner.switches] == ["sequence"]
    assert runner.switches[0]["from"] == 0 and runner.switches[0]["to"] == 1
    assert r["done"] and r["reason"] == "goal"
    assert r["position"][1] >= 0.01  # slid its goal distance along +y


# --------------------------------------------------------------------------- no hmm: phases in sequence
def _reference_sequential(pol, position, env, duration=5.0, dt=0.002, **overrides):
    """Sequential execution without a phase switcher, inlined as the reference: each phase runs until its
    controller is done; the next one starts from there unless that phase timed out or was the last."""
    ctrls = [lc.LMCController(ph, **overrides) for ph in pol["phases"]]
    p, v = np.array(position, float), np.zeros(3)
    i = 0
    ctrls[0].reset(p, Q0, 0.0)
    wrenches, done = [], False
    for k in range(int(round(duration / dt))):
        t = k * dt
        f = env(p, v)
        w = ctrls[i].update(t, p, Q0, v, Z3, f, Z3)
        if ctrls[i].done and not done:
            if ctrls[i].reason != "timeout" and i + 1 < len(ctrls):
                i += 1
                ctrls[i].reset(p, Q0, t)
            else:
                done = True
        wrenches.append((i, w))
        v = v + dt * (w[:3] + f)
        p = p + dt * v
    return wrenches


def test_policy_without_hmm_runs_phases_one_after_the_other():
    pol = descend_then_sideways_policy()
    validate_policy(pol)
    ref = _reference_sequential(pol, [0.0, 0.0, 0.2], free_force, timeout=2.0)
    runner = PolicyRunner(pol, timeout=2.0)
    assert runner.switcher is None
    p, v = np.array([0.0, 0.0, 0.2]), np.zeros(3)
    runner.reset(p, Q0, 0.0)
    for k, (i_ref, w_ref) in enumerate(ref):
        t = k * 0.002
        w = runner.update(t, p, Q0, v, Z3, Z3, Z3)
        assert runner.phase == i_ref
        np.testing.assert_array_equal(w, w_ref)
        v = v + 0.002 * w[:3]
        p = p + 0.002 * v
    assert runner.done and runner.reason == "timeout" and runner.phase == 1
    assert [(s["from"], s["to"], s["source"]) for s in runner.switches] == [(0, 1, "sequence")]
