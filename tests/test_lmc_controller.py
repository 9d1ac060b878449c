"""LMC execution (eq. 4.3): advance, compliance, leash, saturation, termination, phase sequencing."""
import numpy as np
import pytest

from _lmc_pointmass import descend_then_sideways_policy, floor_force, free_force, simulate, valley_phase, valley_policy
from lmc_control import lmc_controller as lc
from lmc_control.impedance import orientation_error, quat_from_rotvec
from lmc_control.runner import PolicyRunner
from lmc_msgs_py.policy import validate_policy

Q0 = np.array([0.0, 0.0, 0.0, 1.0])
Z3 = np.zeros(3)
DT = 0.002


def _step(c, k, position, quat=Q0, velocity=Z3, angular=Z3, force=Z3, torque=Z3):
    return c.update(k * DT, position, quat, velocity, angular, force, torque)


def test_test_policy_is_valid():
    validate_policy(valley_policy())


def test_equilibrium_moves_along_direction_at_speed():
    """TCP glued to the equilibrium (no lag): x_d advances exactly nu dt per step along -z (eq. 4.3)."""
    ph = valley_phase()
    ph["rotation"].update(desired_direction=[0.0, 1.0, 0.0], speed=0.1)
    c = lc.LMCController(ph)
    c.reset([0.1, 0.2, 0.3], Q0, 0.0)
    x, q = np.array([0.1, 0.2, 0.3]), Q0
    for k in range(1, 101):
        _step(c, k, x, q)
        x, q = c.position_d.copy(), c.quat_d_xyzw.copy()
    np.testing.assert_allclose(x, [0.1, 0.2, 0.3 - 0.02 * 100 * DT], atol=1e-12)
    np.testing.assert_allclose(orientation_error(q, Q0), [0.0, 0.1 * 100 * DT, 0.0], atol=1e-9)


def test_wrench_is_zero_along_compliant_axes():
    """Whatever the pose error and however long it runs, no stiffness force along x (the compliant axis)."""
    rng = np.random.default_rng(1)
    ph = valley_phase()
    # a non-diagonal stiffness that is still zero along x, and damping zero along x too
    ph["translation"]["stiffness"] = [[0.0, 0.0, 0.0], [0.0, 400.0, 150.0], [0.0, 150.0, 300.0]]
    ph["translation"]["damping"] = [[0.0, 0.0, 0.0], [0.0, 30.0, 5.0], [0.0, 5.0, 30.0]]
    c = lc.LMCController(ph)
    c.reset(Z3, Q0, 0.0)
    for k in range(1, 500):
        x = rng.normal(scale=0.05, size=3)
        v = rng.normal(scale=0.1, size=3)
        w = _step(c, k, x, velocity=v, force=rng.normal(size=3))
        assert abs(w[0]) < 1e-9
    # with the (diagonal) test damping: zero along x whenever the TCP does not move along x
    c = lc.LMCController(valley_phase())
    c.reset(Z3, Q0, 0.0)
    for k in range(1, 200):
        w = _step(c, k, rng.normal(scale=0.05, size=3), velocity=[0.0, *rng.normal(size=2)])
        assert abs(w[0]) < 1e-9
    assert abs(w[2]) > 1.0  # and it does push along the stiff direction


def test_compliant_axis_lets_environment_steer_but_stiff_axis_holds():
    r, _ = simulate(lc.LMCController(valley_phase()), [0.04, 0.0, 0.08])
    assert r["reason"] == "stalled"
    assert abs(r["position"][0]) < 0.002 and abs(r["position"][2]) < 0.002  # slid to the valley bottom
    ph = valley_phase()
    ph["translation"]["compliant_axes"] = []
    ph["translation"]["stiffness"] = np.diag([500.0, 500.0, 500.0]).tolist()
    r, _ = simulate(lc.LMCController(ph), [0.04, 0.0, 0.08])
    assert r["position"][0] > 0.02  # held on the plate by the stiff x axis


def test_leash_bounds_the_lead_and_the_push():
    c = lc.LMCController(valley_phase(), leash=0.01)
    x = np.array([0.0, 0.0, 0.05])
    c.reset(x, Q0, 0.0)
    for k in range(1, 2000):  # 4 s blocked: unleashed it would be 8 cm ahead
        w = _step(c, k, x)
        assert -(c.position_d - x)[2] <= 0.01 + 1e-12
    assert c.ahead_f == pytest.approx(0.01)
    np.testing.assert_allclose(w[:3], [0.0, 0.0, -500.0 * 0.01], atol=1e-9)
    # the TCP pushed back 3 cm: the equilibrium comes back with it (still at most a leash ahead)
    x2 = x + [0.0, 0.0, 0.03]
    _step(c, 2000, x2)
    assert -(c.position_d - x2)[2] == pytest.approx(0.01)


def test_pitch_couples_rotation_to_blocked_translation():
    ph = valley_phase()
    ph["rotation"].update(desired_direction=[0.0, 0.0, 1.0], speed=0.5)
    ph["pitch"] = 0.04
    c = lc.LMCController(ph, leash=0.01, leash_angle=1.0)
    c.reset(Z3, Q0, 0.0)
    for k in range(1, 500):
        _step(c, k, Z3)  # translation blocked, rotation blocked too (TCP does not turn)
    # translation reached its leash after 0.5 s; the rotation stopped with it
    assert c.ahead_f == pytest.approx(0.01)
    assert c.ahead_o == pytest.approx(0.5 * 0.5, abs=0.002)
    ph["pitch"] = None
    c = lc.LMCController(ph, leash=0.01, leash_angle=1.0)
    c.reset(Z3, Q0, 0.0)
    for k in range(1, 500):
        _step(c, k, Z3)
    assert c.ahead_o == pytest.approx(0.5 * 499 * DT, abs=0.002)  # uncoupled: on until its own leash


def test_force_and_torque_saturation():
    ph = valley_phase()
    ph["translation"]["stiffness"] = np.diag([0.0, 1e5, 1e5]).tolist()
    c = lc.LMCController(ph, force_limit=12.0, torque_limit=0.5)
    c.reset(Z3, Q0, 0.0)
    w = _step(c, 1, [0.0, 0.05, 0.0], quat=quat_from_rotvec([0.0, 0.0, 1.0]))
    assert np.linalg.norm(w[:3]) == pytest.approx(12.0) and w[1] < 0  # direction kept (back towards y=0)
    assert np.linalg.norm(w[3:]) == pytest.approx(0.5) and w[5] < 0
    assert c.saturated
    w = _step(c, 2, Z3)
    assert np.linalg.norm(w[:3]) < 12.0 and not c.saturated


def test_termination_stalled_only_in_contact_and_after_stall_time():
    # blocked by a floor right below: stalled after stall_time of stillness in contact
    r, _ = simulate(lc.LMCController(valley_phase(stall_time=0.3)), [0.0, 0.0, 0.001], env=floor_force)
    assert r["reason"] == "stalled" and 0.3 <= r["t"] < 1.5
    # a still TCP without contact never stalls: it times out
    c = lc.LMCController(valley_phase(), timeout=1.0)
    c.reset(Z3, Q0, 0.0)
    for k in range(1, 600):
        _step(c, k, Z3)
        if c.done:
            break
    assert c.reason == "timeout" and c.phase_time == pytest.approx(1.0, abs=DT)


def test_termination_goal_distance_and_goal_position():
    r, _ = simulate(lc.LMCController(valley_phase(goal_distance=0.03)), [0.0, 0.0, 0.2], env=free_force)
    assert r["reason"] == "goal" and 0.2 - r["position"][2] == pytest.approx(0.03, abs=0.001)
    r, _ = simulate(lc.LMCController(valley_phase(), goal_position=[0.0, 0.0, 0.15]), [0.0, 0.0, 0.2],
                    env=free_force)
    assert r["reason"] == "goal" and np.linalg.norm(r["position"] - [0.0, 0.0, 0.15]) <= 0.003


def test_termination_goal_along_is_a_world_plane():
    # direction -z: d . p = -z, so goal_along = -0.17 ends the phase when the TCP is 3 cm lower, wherever it started
    r, _ = simulate(lc.LMCController(valley_phase(goal_along=-0.17)), [0.0, 0.0, 0.2], env=free_force)
    assert r["reason"] == "goal" and r["position"][2] == pytest.approx(0.17, abs=0.001)
    r, _ = simulate(lc.LMCController(valley_phase(goal_along=-0.17)), [0.01, 0.0, 0.18], env=free_force)
    assert r["reason"] == "goal" and r["position"][2] == pytest.approx(0.17, abs=0.001)
    with pytest.raises(ValueError, match="goal_along"):
        lc.LMCController(valley_phase(goal_along="far"))


def test_hold_after_done_keeps_equilibrium():
    c = lc.LMCController(valley_phase(), timeout=0.1)
    c.reset(Z3, Q0, 0.0)
    for k in range(1, 100):
        _step(c, k, Z3)
    assert c.done
    x_d = c.position_d.copy()
    _step(c, 100, Z3)
    np.testing.assert_allclose(c.position_d, x_d)


def test_execution_settings_precedence_and_errors():
    ph = valley_phase(leash=0.005, timeout=3.0)
    c = lc.LMCController(ph, timeout=7.0, stall_time=None)
    assert c.params["leash"] == 0.005 and c.params["timeout"] == 7.0
    assert c.params["stall_time"] == lc.DEFAULT_EXECUTION["stall_time"]
    with pytest.raises(ValueError, match="execution.lesh: unknown"):
        lc.LMCController(valley_phase(lesh=0.01))
    with pytest.raises(ValueError, match="override.timeout"):
        lc.LMCController(valley_phase(), timeout=-1.0)
    with pytest.raises(RuntimeError, match="before reset"):
        lc.LMCController(valley_phase()).update(0.0, Z3, Q0, Z3, Z3, Z3, Z3)


def test_late_tick_is_clipped():
    c = lc.LMCController(valley_phase(), leash=0.5)  # the longest leash allowed: the clip is what binds
    c.reset(Z3, Q0, 0.0)
    c.update(5.0, Z3, Q0, Z3, Z3, Z3, Z3)  # a 5 s stall between ticks
    assert -c.position_d[2] == pytest.approx(0.02 * lc.DEFAULT_EXECUTION["max_dt"])


def test_policy_runner_sequences_phases():
    pol = descend_then_sideways_policy()
    validate_policy(pol)
    runner = PolicyRunner(pol, goal_distance=None)  # an override applies to every phase ...
    assert runner.controllers[0].params["goal_distance"] == 0.01  # ... but None means "not set"
    runner = PolicyRunner(pol, timeout=2.0)
    r, _ = simulate(runner, [0.0, 0.0, 0.2], env=free_force, duration=5.0)
    assert runner.phase == 1 and runner.phase_name == "sideways"
    assert r["reason"] == "timeout" and r["position"][0] > 0.02  # moved along +x in phase 2
    assert r["position"][2] == pytest.approx(0.19, abs=0.002)


@pytest.mark.parametrize("key, value", [("force_limit", 1e300), ("torque_limit", 1e6), ("leash", 3.0),
                                        ("max_dt", -0.1), ("goal_along", 50.0), ("goal_position", [0, 0, 99.0]),
                                        ("stall_time", float("inf")), ("timeout", "long")])
def test_execution_settings_have_the_policy_files_bounds_and_messages(key, value):
    """A phase's execution block, a keyword override and the node's ``execution`` parameter are held to the
    bounds the policy validator holds a file to (lmc_msgs_py.policy.EXECUTION_BOUNDS), in the same words."""
    from lmc_control.execution import parse_overrides
    from lmc_msgs_py.policy import PolicyError

    pol = valley_policy(**{key: value})
    with pytest.raises(PolicyError) as file_error:
        validate_policy(pol)
    expected = str(file_error.value).split(f"phases[0].execution.{key}: ", 1)[1]
    with pytest.raises(ValueError) as phase_error:
        lc.LMCController(pol["phases"][0])
    assert str(phase_error.value) == f"execution.{key}: {expected}"
    with pytest.raises(ValueError) as override_error:
        lc.LMCController(valley_phase(), **{key: value})
    assert str(override_error.value) == f"override.{key}: {expected}"
    text = "{" + f"{key}: {value!r}".replace("'", "") + "}" if not isinstance(value, float) or np.isfinite(value) \
        else "{" + f"{key}: .inf" + "}"
    with pytest.raises(ValueError) as node_error:
        parse_overrides(text)
    assert str(node_error.value).startswith(f"execution.{key}: expected"), str(node_error.value)


def test_force_limit_override_at_its_bound_still_saturates():
    """The highest force_limit allowed (200 N) is a saturation: a huge pose error gives 200 N, not more."""
    from lmc_msgs_py.policy import EXECUTION_BOUNDS

    top = EXECUTION_BOUNDS["force_limit"][1]
    c = lc.LMCController(valley_phase(), force_limit=top, leash=EXECUTION_BOUNDS["leash"][1])
    c.reset(Z3, Q0, 0.0)
    w = _step(c, 1, np.array([0.0, 0.0, 5.0]))
    assert np.linalg.norm(w[:3]) == pytest.approx(top)
