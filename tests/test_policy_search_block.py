"""The policy validator checks the ``search:`` block of ``kind: search`` phases (lmc_msgs_py.policy) field by
field: a policy made by the real SearchLearner passes and round-trips through save/load; corruptions raise
PolicyError naming the field. Synthetic search demos, seeded; pure numpy, no ROS."""
import copy
import inspect
import re
import subprocess
import sys

import numpy as np
import pytest
import yaml

from lmc_learning import search as S
from lmc_learning.search import SearchLearner
from lmc_learning.search.synthetic import make_search_demos
from lmc_msgs_py import policy as P
from lmc_msgs_py.policy import PolicyError, load_policy, new_policy, save_policy, validate_policy


def _lmc_phase():
    """A hand-made valid ``kind: lmc`` phase, so the search phase is phases[1]."""
    return {"name": "approach", "kind": "lmc",
            "translation": {"desired_direction": [0.0, 0.0, -1.0], "speed": 0.01, "compliant_axes": [],
                            "stiffness": (500.0 * np.eye(3)).tolist(), "damping": (50.0 * np.eye(3)).tolist()},
            "rotation": {"desired_direction": None, "speed": 0.0, "compliant_axes": [],
                         "stiffness": (10.0 * np.eye(3)).tolist(), "damping": np.eye(3).tolist()},
            "pitch": None}


def _policy(learner):
    search = {"name": "search", "kind": "search", "search": learner.to_dict(),
              "plan": {"method": "tshix", "n_samples": 50, "seed": 0}, "execution": {"timeout": 10.0}}
    return new_policy([_lmc_phase(), search], bags=["synthetic"])


@pytest.fixture(scope="module")
def learner2():
    return SearchLearner(dim=2).fit(make_search_demos(3, np.random.default_rng(3)))


@pytest.fixture(scope="module")
def learner3():
    return SearchLearner(dim=3).fit(make_search_demos(3, np.random.default_rng(14), dim=3))


@pytest.fixture(scope="module")
def policy2(learner2):
    return _policy(learner2)


@pytest.fixture(scope="module")
def policy3(learner3):
    return _policy(learner3)


# ---------------------------------------------------------------- valid policies

@pytest.mark.parametrize("which", ["policy2", "policy3"])
def test_learner_policy_passes_and_round_trips(which, request, tmp_path):
    pol = request.getfixturevalue(which)
    assert validate_policy(pol) is pol
    path = save_policy(pol, tmp_path / "search_policy.yaml")
    back = load_policy(path)
    assert back == yaml.safe_load(yaml.safe_dump(pol, sort_keys=False))
    block, block0 = back["phases"][1]["search"], pol["phases"][1]["search"]
    assert block["dim"] == block0["dim"] and block["frame"] == "start"
    np.testing.assert_array_equal(block["distribution"]["covariances"], block0["distribution"]["covariances"])
    np.testing.assert_array_equal(block["dynamics"]["cov"], block0["dynamics"]["cov"])
    # what the validator passes, the learner and the search controller accept, with the same plan
    again = SearchLearner.from_dict(block)
    orig = SearchLearner.from_dict(block0)
    np.testing.assert_allclose(again.plan("tshix", 40, np.random.default_rng(1)),
                               orig.plan("tshix", 40, np.random.default_rng(1)))
    from lmc_control.search_controller import SearchController

    assert SearchController(back["phases"][1]).dim == block0["dim"]


def test_minimal_search_block_passes(policy2):
    pol = copy.deepcopy(policy2)
    block = pol["phases"][1]["search"]
    pol["phases"][1]["search"] = {k: block[k] for k in ("dim", "distribution", "dynamics")}
    validate_policy(pol)


def test_mirrored_names_match_the_learner():
    # policy.py cannot import lmc_learning, so it keeps its own copies: they must not drift
    assert P.SEARCH_STATE_NAMES == S.STATE_NAMES
    assert P.SEARCH_WRENCH_NAMES == S.WRENCH_NAMES
    args = set(inspect.signature(SearchLearner.__init__).parameters) - {"self", "dim"}
    assert set(P.SEARCH_PARAMS) == args


def test_policy_module_does_not_import_lmc_learning():
    code = ("import sys, lmc_msgs_py.policy; "
            "bad = [m for m in sys.modules if m.split('.')[0] in ('lmc_learning', 'lmc_control')]; "
            "assert not bad, bad")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr


# ---------------------------------------------------------------- corruptions

def _two_components(b, means_cols=None):
    """Make the distribution a 2-component mixture (both copies of the fitted one)."""
    d = b["distribution"]
    d["weights"] = [0.5, 0.5]
    mean = d["means"][0] if means_cols is None else d["means"][0][:means_cols]
    d["means"] = [list(mean), list(mean)]
    d["covariances"] = [d["covariances"][0], d["covariances"][0]]


def _set(path, value):
    def mutate(b):
        *head, last = path
        for key in head:
            b = b[key]
        b[last] = value
    return mutate


def _delete(path):
    def mutate(b):
        *head, last = path
        for key in head:
            b = b[key]
        del b[last]
    return mutate


def _nan_in_dynamics_mean(b):
    b["dynamics"]["mean"][3] = float("nan")


def _inf_in_covariance(b):
    b["distribution"]["covariances"][0][1][1] = float("inf")


def _indefinite_covariance(b):
    # symmetric, but eigenvalues +3e-6 and -1e-6
    b["distribution"]["covariances"][0] = [[1e-6, 2e-6], [2e-6, 1e-6]]


def _asymmetric_covariance(b):
    c = b["distribution"]["covariances"][0]
    c[0][1] = c[1][0] + 1e-6


def _singular_ds_block(b):
    # Δy := Δx: the joint covariance stays PSD, but its Δs block is singular and cannot be conditioned on
    cov = np.array(b["dynamics"]["cov"])
    a = np.eye(len(cov))
    a[1] = a[0]
    b["dynamics"]["cov"] = (a @ cov @ a.T).tolist()


def _indefinite_dynamics_cov(b):
    cov = np.array(b["dynamics"]["cov"])
    s = np.sqrt(cov[2, 2] * cov[3, 3])
    cov[2, 3] = cov[3, 2] = 2.0 * s  # correlation 2: impossible
    b["dynamics"]["cov"] = cov.tolist()


def _negative_weight(b):
    _two_components(b)
    b["distribution"]["weights"] = [1.25, -0.25]


# (id, dim of the learner, mutation of the search block, regex the message must match)
CORRUPTIONS = [
    ("missing_search_block", 2, None, r"^phases\[1\]\.search: missing"),
    ("missing_dynamics", 2, _delete(["dynamics"]), r"^phases\[1\]\.search\.dynamics: missing$"),
    ("missing_weights", 2, _delete(["distribution", "weights"]),
     r"^phases\[1\]\.search\.distribution\.weights: missing$"),
    ("missing_dt", 2, _delete(["dynamics", "dt"]), r"^phases\[1\]\.search\.dynamics\.dt: missing$"),
    ("means_wrong_shape", 3, lambda b: _two_components(b, means_cols=2),
     r"^phases\[1\]\.search\.distribution\.means: expected shape \(2, 3\), got \(2, 2\)$"),
    ("covariances_wrong_shape", 2, _set(["distribution", "covariances"], [[1e-6, 0.0], [0.0, 1e-6]]),
     r"^phases\[1\]\.search\.distribution\.covariances: expected shape \(1, 2, 2\), got \(2, 2\)$"),
    ("dynamics_mean_wrong_length", 3, lambda b: b["dynamics"]["mean"].pop(),
     r"^phases\[1\]\.search\.dynamics\.mean: expected shape \(9,\), got \(8,\)$"),
    ("dim_disagrees_with_state", 2, _set(["dim"], 3),
     r"^phases\[1\]\.search\.state: expected \['x', 'y', 'yaw'\], got list \['x', 'y'\]$"),
    ("dim_disagrees_with_block", 2, lambda b: (b.pop("state"), b.update(dim=3)),
     r"^phases\[1\]\.search\.distribution\.means: expected shape \(1, 3\), got \(1, 2\)$"),
    ("ragged_means", 2, _set(["distribution", "means"], [[0.0, 0.0, 0.0], [0.0]]),
     r"^phases\[1\]\.search\.distribution\.means: .*ragged"),
    ("nan_dynamics_mean", 2, _nan_in_dynamics_mean,
     r"^phases\[1\]\.search\.dynamics\.mean: expected finite numbers, got nan at index \[3\]$"),
    ("inf_covariance", 2, _inf_in_covariance,
     r"^phases\[1\]\.search\.distribution\.covariances: expected finite numbers, got inf at index \[0, 1, 1\]$"),
    ("indefinite_covariance", 2, _indefinite_covariance,
     r"^phases\[1\]\.search\.distribution\.covariances\[0\]: expected a positive definite covariance"),
    ("asymmetric_covariance", 2, _asymmetric_covariance,
     r"^phases\[1\]\.search\.distribution\.covariances\[0\]: expected a symmetric matrix"),
    ("singular_ds_block", 2, _singular_ds_block,
     r"^phases\[1\]\.search\.dynamics\.cov\[:2, :2\]: expected a positive definite Δs block"),
    ("indefinite_dynamics_cov", 2, _indefinite_dynamics_cov,
     r"^phases\[1\]\.search\.dynamics\.cov: expected a positive semi-definite matrix"),
    ("weights_sum_not_1", 2, _set(["distribution", "weights"], [0.7]),
     r"^phases\[1\]\.search\.distribution\.weights: expected weights summing to 1, got sum 0\.7$"),
    ("negative_weight", 2, _negative_weight,
     r"^phases\[1\]\.search\.distribution\.weights: expected non-negative weights, got -0\.25 at index \[1\]$"),
    ("dim_is_a_string", 2, _set(["dim"], "2"), r"^phases\[1\]\.search\.dim: expected 2 \(x, y\) or 3"),
    ("dim_is_a_bool", 2, _set(["dim"], True), r"^phases\[1\]\.search\.dim: expected 2 \(x, y\) or 3"),
    ("weights_are_strings", 2, _set(["distribution", "weights"], ["1.0"]),
     r"^phases\[1\]\.search\.distribution\.weights: expected a list of numbers"),
    ("dt_is_a_string", 2, _set(["dynamics", "dt"], "0.1"),
     r"^phases\[1\]\.search\.dynamics\.dt: expected a finite number"),
    ("dt_not_positive", 2, _set(["dynamics", "dt"], 0.0),
     r"^phases\[1\]\.search\.dynamics\.dt: expected a positive number of seconds"),
    ("distribution_not_a_mapping", 2, _set(["distribution"], [1, 2]),
     r"^phases\[1\]\.search\.distribution: expected a mapping"),
    ("wrong_frame", 2, _set(["frame"], "world"), r"^phases\[1\]\.search\.frame: expected 'start'"),
    ("wrong_state_names", 2, _set(["state"], ["x", "yaw"]), r"^phases\[1\]\.search\.state: expected \['x', 'y'\]"),
    ("wrong_dynamics_order", 2, lambda b: b["dynamics"]["order"].reverse(),
     r"^phases\[1\]\.search\.dynamics\.order: expected \['dx', 'dy', '-F_x'"),
    ("unknown_param", 2, _set(["params", "wobble"], 1.0),
     r"^phases\[1\]\.search\.params\.wobble: unknown search learner parameter"),
    ("float_max_components", 2, _set(["params", "max_components"], 3.0),
     r"^phases\[1\]\.search\.params\.max_components: expected an integer"),
    ("short_min_std", 3, _set(["params", "min_std"], [1e-5, 1e-5]),
     r"^phases\[1\]\.search\.params\.min_std: expected 3 numbers >= 0"),
    ("bad_bic_key", 2, _set(["diagnostics", "bic"], {"one": 1.0}),
     r"^phases\[1\]\.search\.diagnostics\.bic: expected mixture sizes"),
]


@pytest.mark.parametrize("name,dim,mutate,match", CORRUPTIONS, ids=[c[0] for c in CORRUPTIONS])
def test_corruption_names_the_field(name, dim, mutate, match, policy2, policy3, tmp_path):
    pol = copy.deepcopy(policy2 if dim == 2 else policy3)
    if mutate is None:
        del pol["phases"][1]["search"]
    else:
        mutate(pol["phases"][1]["search"])
    with pytest.raises(PolicyError, match=match):
        validate_policy(pol)
    # the same from a file: load_policy prefixes the path, the field path follows
    path = tmp_path / f"{name}.yaml"
    path.write_text(P.dump_policy(pol))
    with pytest.raises(PolicyError) as err:
        load_policy(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: ")
    assert re.search(match, msg[len(str(path)) + 2:]), msg


def test_save_policy_refuses_a_corrupt_search_block(policy2, tmp_path):
    pol = copy.deepcopy(policy2)
    pol["phases"][1]["search"]["distribution"]["weights"] = [-1.0]
    with pytest.raises(PolicyError, match=r"phases\[1\]\.search\.distribution\.weights"):
        save_policy(pol, tmp_path / "bad.yaml")
    assert not (tmp_path / "bad.yaml").exists()
