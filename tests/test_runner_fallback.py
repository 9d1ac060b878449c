"""Search as a fallback phase inside a sequence (thesis §6.4): a phase that stalls short of its goal enters the
``kind: search, fallback: true`` phase after it; when the search finds the hole the sequence resumes; a phase
without a goal, or one that reaches it, skips the fallback. Point mass on a floor with a hole, the real
SearchLearner (synthetic search demos, seeded) and the real controllers."""
import copy

import numpy as np
import pytest

from _lmc_pointmass import simulate, valley_phase
from lmc_control.runner import PolicyRunner
from lmc_learning.search import SearchLearner
from lmc_learning.search.synthetic import make_search_demos
from lmc_msgs_py.policy import PolicyError, new_policy, validate_policy

HOLE = np.array([0.004, 0.0])  # m, hole centre (x, y) relative to the start; the start is on the floor
RADIUS = 0.003  # m


def floor_with_hole(p, v, hole=True, k_env=2e4, d_env=50.0):
    """Floor at z = 0, and at z = -0.02 inside the hole (the peg drops in)."""
    inside = hole and np.hypot(*(p[:2] - HOLE)) < RADIUS
    depth = (-0.02 if inside else 0.0) - p[2]
    return np.array([0.0, 0.0, max(k_env * depth - d_env * v[2], 0.0)]) if depth > 0 else np.zeros(3)


@pytest.fixture(scope="module")
def policy():
    learner = SearchLearner(dim=2).fit(make_search_demos(3, np.random.default_rng(3)))
    down = valley_phase(goal_distance=0.05)  # the floor stops it after 1 cm: stalled short of its goal
    down["name"] = "approach"
    search = {"name": "search", "kind": "search", "fallback": True, "search": learner.to_dict(),
              "plan": {"method": "tshix", "n_samples": 50, "seed": 0}, "execution": {"timeout": 20.0}}
    after = valley_phase(goal_distance=0.002)
    after["name"] = "after"
    after["translation"]["desired_direction"] = [0.0, 1.0, 0.0]
    return validate_policy(new_policy([down, search, after], bags=["synthetic"]))


def _run(pol, hole=True, duration=40.0):
    runner = PolicyRunner(pol)
    r, _ = simulate(runner, [0.0, 0.0, 0.01], env=lambda p, v: floor_with_hole(p, v, hole), duration=duration)
    return runner, r


def test_stalled_phase_enters_the_search_and_the_sequence_resumes(policy):
    runner, r = _run(policy)
    assert [(s["from"], s["to"], s["source"]) for s in runner.switches] == [(0, 1, "fallback"), (1, 2, "resume")]
    assert r["done"] and r["reason"] == "goal"
    start = runner.controllers[2]._start  # where the sequence resumed: in the hole, below the floor
    assert np.hypot(*(start[:2] - HOLE)) < RADIUS and start[2] < -0.004


def test_a_failed_search_ends_the_run(policy):
    pol = copy.deepcopy(policy)
    pol["phases"][1]["execution"]["timeout"] = 3.0
    runner, r = _run(pol, hole=False, duration=10.0)
    assert [(s["from"], s["to"], s["source"]) for s in runner.switches] == [(0, 1, "fallback")]
    assert r["done"] and r["reason"] == "timeout"


def test_a_phase_without_goal_skips_the_fallback(policy):
    pol = copy.deepcopy(policy)
    del pol["phases"][0]["execution"]["goal_distance"]
    runner, r = _run(pol, duration=10.0)
    assert [(s["from"], s["to"], s["source"]) for s in runner.switches] == [(0, 2, "sequence")]
    assert r["done"] and r["reason"] == "goal"


def test_fallback_field_is_checked(policy):
    pol = copy.deepcopy(policy)
    pol["phases"][1]["fallback"] = "yes"
    with pytest.raises(PolicyError, match=r"phases\[1\].fallback: expected true or false"):
        validate_policy(pol)
    pol = copy.deepcopy(policy)
    pol["phases"][2]["fallback"] = True
    with pytest.raises(PolicyError, match=r"phases\[2\].fallback: only a kind: search phase"):
        validate_policy(pol)
