"""PI force control (eq. 2.2): sign convention, anti-windup, regulation on a sampled contact; the policy
schema's ``controller:`` / ``force_gains:`` fields."""
from __future__ import annotations

import copy

import numpy as np
import pytest

from lmc_control.force_control import PIForce, force_error, selection_matrix
from lmc_control.low_gravity import DEFAULT_FORCE_GAINS, ContactForceController, force_gains
from lmc_control.runner import PolicyRunner
from lmc_msgs_py.policy import FORCE_GAIN_BOUNDS, PolicyError, new_policy, validate_policy


def _phase(direction=(0.0, 0.0, -1.0), **extra):
    eye = np.eye(3)
    ph = {"name": "p", "kind": "lmc",
          "translation": {"desired_direction": None if direction is None else list(direction), "speed": 0.02,
                          "compliant_axes": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
                          "stiffness": np.diag([0.0, 0.0, 300.0]).tolist(), "damping": (20 * eye).tolist()},
          "rotation": {"desired_direction": None, "speed": 0.0, "compliant_axes": [],
                       "stiffness": (20 * eye).tolist(), "damping": (2 * eye).tolist()},
          "pitch": None}
    ph.update(extra)
    return ph


def test_error_is_zero_when_the_tool_presses_with_the_desired_force():
    f_d = np.array([0.0, 0.0, -3.0])  # press down with 3 N
    # the environment then pushes the tool up with 3 N: that is what the sensor reads
    assert np.allclose(force_error(f_d, -f_d), 0.0)
    # pressing too little (1 N): the error asks for more push along F_d
    e = force_error(f_d, np.array([0.0, 0.0, 1.0]))
    assert e @ f_d > 0


def test_selection_matrix_is_a_projector_and_needs_a_direction():
    W = selection_matrix([[0.0, 0.3, -1.0]])
    assert np.allclose(W @ W, W) and np.allclose(W, W.T) and np.isclose(np.trace(W), 1.0)
    with pytest.raises(ValueError, match="no force-controlled direction"):
        selection_matrix(np.zeros((1, 3)))


def test_integral_is_clamped_and_does_not_wind_up_while_saturated():
    W = selection_matrix([0.0, 0.0, 1.0])
    pi = PIForce(kp=0.5, ki=20.0, selection=W, integral_limit=4.0)
    for _ in range(2000):  # 4 s of a 5 N error: unclamped, K_i * integral would be 400 N
        out = pi.update(np.array([0.0, 0.0, 5.0]), 0.002)
    assert np.isclose(np.linalg.norm(pi.ki * pi.integral), 4.0)
    assert np.isclose(out[2], 0.5 * 5.0 + 4.0)
    held = pi.integral.copy()
    pi.update(np.array([0.0, 0.0, 5.0]), 0.002, saturated=True)
    assert np.allclose(pi.integral, held)
    pi.update(np.array([0.0, 0.0, -5.0]), 0.002, saturated=True)  # unwinding is allowed while saturated
    assert pi.integral[2] < held[2]
    # an error across W is not integrated
    pi.reset()
    pi.update(np.array([3.0, 0.0, 0.0]), 0.1)
    assert np.allclose(pi.integral, 0.0)


@pytest.mark.parametrize("kp,ki", [(0.5, 10.0), (0.2, 40.0)])
def test_pi_regulates_the_contact_force_on_a_sampled_spring_contact(kp, ki):
    # 1-D: a 4 kg tool on a 2e4 N/m contact (damping ratio 0.3), the law sampled at 500 Hz and held, exact
    # integration of each period; the steady contact force must be the desired one
    lam, k, T = 4.0, 2e4, 0.002
    c = 2 * 0.3 * np.sqrt(k * lam)
    pi = PIForce(kp, ki, selection_matrix([0.0, 0.0, 1.0]), integral_limit=20.0)
    f_d = np.array([0.0, 0.0, -5.0])  # press down with 5 N
    z, v = 0.0, 0.0  # contact when z < 0
    for _ in range(3000):
        f_m = max(0.0, -k * z - c * v) if z < 0 else 0.0
        u = pi.update(force_error(f_d, [0.0, 0.0, f_m]), T)[2] - 30.0 * v
        for _ in range(20):  # sub-steps of the held command
            fm = max(0.0, -k * z - c * v) if z < 0 else 0.0
            v += (u + fm) / lam * (T / 20)
            z += v * (T / 20)
    assert abs(f_m - 5.0) < 0.05 * 5.0


def test_policy_without_a_controller_loads_unchanged_and_gains_are_checked_field_by_field():
    old = new_policy([_phase()])
    before = copy.deepcopy(old)
    assert validate_policy(old) == before
    ok = new_policy([_phase(controller="low_gravity", force_gains={"force": 2.0, "k_ri": 0.5, "direction": None,
                                                                   "object_mass": None})])
    validate_policy(ok)
    cases = [({"controller": "admittance"}, "phases[0].controller: expected one of"),
             ({"controller": "low_gravity", "force_gains": {"kp": -1}}, "phases[0].force_gains.kp: expected a number >= 0"),
             ({"controller": "force", "force_gains": {"gain": 1}}, "phases[0].force_gains.gain: unknown gain"),
             ({"controller": "force", "force_gains": {"direction": [0, 0]}}, "phases[0].force_gains.direction"),
             ({"force_gains": {"kp": 1.0}}, "phases[0].force_gains: only for controller force or low_gravity"),
             ({"controller": "low_gravity", "force_gains": {"k_ri": "high"}}, "phases[0].force_gains.k_ri: expected a finite number")]
    for extra, message in cases:
        with pytest.raises(PolicyError, match=message.replace("[", r"\[").replace("]", r"\]")):
            validate_policy(new_policy([_phase(**extra)]))


def test_a_force_controller_with_no_direction_is_one_clear_line():
    ph = _phase(direction=None, controller="force")
    with pytest.raises(PolicyError) as exc:
        validate_policy(new_policy([ph]))
    msg = str(exc.value)
    assert "\n" not in msg and "force-controlled direction" in msg and "desired_direction" in msg
    with pytest.raises(ValueError, match="no force-controlled direction"):
        ContactForceController(ph)


def test_the_gain_table_of_the_schema_and_of_the_controller_agree():
    assert set(DEFAULT_FORCE_GAINS) == set(FORCE_GAIN_BOUNDS) | {"direction"}
    for key, (lo, hi) in FORCE_GAIN_BOUNDS.items():
        default = DEFAULT_FORCE_GAINS[key]
        assert default is None or lo <= default <= hi, key


def test_the_runner_picks_the_controller_by_phase_and_the_force_law_holds_the_push():
    policy = validate_policy(new_policy([_phase(controller="force", force_gains={"engage_force": 0.0,
                                                                                 "force": 4.0})]))
    runner = PolicyRunner(policy)
    assert isinstance(runner.current, ContactForceController)
    x = np.array([0.6, 0.0, 0.1])
    q = np.array([1.0, 0.0, 0.0, 0.0])
    runner.reset(x, q, 0.0)
    zero = np.zeros(3)
    # in contact, pressing with exactly 4 N down: the sensor reads +4 N up; no error, no motion -> no z force
    # beyond the integral (zero at the start), and across W the phase's zero stiffness gives nothing
    w = runner.update(0.002, x, q, zero, zero, np.array([0.0, 0.0, 4.0]), zero)
    assert np.allclose(w[:3], 0.0, atol=1e-9)
    # no contact: the law pushes along W (down)
    w = runner.update(0.004, x, q, zero, zero, zero, zero)
    assert w[2] < 0 and abs(w[0]) < 1e-9 and abs(w[1]) < 1e-9
    assert force_gains(policy["phases"][0])["force_desired"][2] == pytest.approx(-4.0)


def test_a_one_sample_impact_does_not_drive_the_law_with_a_median_of_three():
    # pressing with the desired 3 N down (the sensor reads +3 N up) and one sample of a 25 N impact
    def commands(force_median):
        ph = _phase(controller="low_gravity",
                    force_gains={"engage_force": 0.0, "force": 3.0, "kp": 0.9, "ki": 0.0, "damping": 0.0,
                                 "damping_orthogonal": 0.0, "k_ri": 0.5, "force_median": force_median})
        ctrl = ContactForceController(ph)
        x, q, zero = np.array([0.6, 0.0, 0.1]), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3)
        ctrl.reset(x, q, 0.0)
        pressing, impact = np.array([0.0, 0.0, 3.0]), np.array([0.0, 14.0, 21.0])
        return [ctrl.update(0.002 * (i + 1), x, q, zero, zero, f, zero)[:3]
                for i, f in enumerate([pressing, pressing, impact, pressing, pressing])]
    raw, filtered = commands(1), commands(3)
    # raw: the impact sample pulls the tool back along W with kp x 18 N and throws it sideways with k_ri x 14 N
    assert raw[2][2] == pytest.approx(0.9 * 18.0) and raw[2][1] == pytest.approx(0.5 * 14.0)
    # median of three: the impact sample is passed not at all, the law holds the push it had
    for w in filtered:
        assert np.allclose(w, 0.0, atol=1e-9)
    # a force that lasts is followed one sample late
    ph = _phase(controller="force", force_gains={"engage_force": 0.0, "force": 3.0, "ki": 0.0, "damping": 0.0,
                                                 "force_median": 3})
    ctrl = ContactForceController(ph)
    x, q, zero = np.array([0.6, 0.0, 0.1]), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3)
    ctrl.reset(x, q, 0.0)
    out = [ctrl.update(0.002 * (i + 1), x, q, zero, zero, np.array([0.0, 0.0, 8.0]) * (i >= 1), zero)[2]
           for i in range(4)]
    assert out[1] == pytest.approx(out[0]) and out[2] == pytest.approx(out[3]) and out[2] > out[0]


def test_force_median_must_be_an_odd_number_of_samples():
    for bad in (2, 0, 2.5):
        with pytest.raises(ValueError, match=r"^force_gains\.force_median: expected an odd whole number"):
            force_gains(_phase(controller="force", force_gains={"force_median": bad}))
    assert force_gains(_phase(controller="force", force_gains={"force_median": 5.0}))["force_median"] == 5
