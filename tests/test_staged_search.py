"""Staged 3-D search (plug_socket): translation first over the x-y marginal, then a yaw sweep once the bore
is found (``plan.staged``), and its pieces: SearchDistribution.marginal, rotation_prior, yaw_sweep."""
import numpy as np
import pytest

from lmc_control.search_controller import SearchController
from lmc_learning.search import SearchDistribution, SearchLearner, rotation_prior, tool_yaw, yaw_sweep
from lmc_learning.search.synthetic import make_search_demos, tool_down_quat


def test_marginal_keeps_weights_and_the_chosen_axes():
    d = SearchDistribution([0.25, 0.75], [[0.0, 1.0, 0.1], [2.0, 3.0, -0.2]],
                           [np.diag([1.0, 2.0, 0.01]), np.diag([3.0, 4.0, 0.04])])
    m = d.marginal([0, 1])
    assert m.dim == 2
    np.testing.assert_allclose(m.weights, [0.25, 0.75])
    np.testing.assert_allclose(m.means, [[0.0, 1.0], [2.0, 3.0]])
    np.testing.assert_allclose(m.covariances[1], np.diag([3.0, 4.0]))


def test_rotation_prior_uses_the_components_that_turn():
    # a translation component (yaw std 3 mrad) and two rotation components (0.1 rad) at yaw +-0.1
    d = SearchDistribution([0.8, 0.1, 0.1], [[0, 0, 0.5], [0, 0, 0.1], [0, 0, -0.1]],
                           [np.diag([1e-5, 1e-5, 0.003 ** 2]), np.diag([1e-6, 1e-6, 0.01]),
                            np.diag([1e-6, 1e-6, 0.01])])
    mean, std = rotation_prior(d)
    assert mean == pytest.approx(0.0, abs=1e-12)  # the translation component's 0.5 rad is left out
    assert std == pytest.approx(np.sqrt(0.01 + 0.01), rel=1e-9)  # within + between the two components
    with pytest.raises(ValueError, match="yaw"):
        rotation_prior(d.marginal([0, 1]))


def test_yaw_sweep_grows_and_starts_on_the_near_side():
    w = yaw_sweep(0.05, 0.0, 0.1, n_std=3)
    np.testing.assert_allclose(w, [0.05, 0.0, 0.1, -0.1, 0.2, -0.2, 0.3, -0.3])
    assert yaw_sweep(-0.05, 0.0, 0.1, n_std=1).tolist() == pytest.approx([-0.05, 0.0, -0.1, 0.1])
    with pytest.raises(ValueError, match="std"):
        yaw_sweep(0.0, 0.0, 0.0)


@pytest.fixture(scope="module")
def phase3d():
    demos = make_search_demos(6, np.random.default_rng(14), dim=3)
    lrn = SearchLearner(dim=3).fit(demos)
    return {"name": "search", "kind": "search", "search": lrn.to_dict(),
            "plan": {"method": "tshix", "n_samples": 60, "seed": 0, "n_shells": 2, "staged": True},
            "execution": {"timeout": 30.0}}


def test_staged_controller_translates_at_the_start_yaw_then_sweeps_the_yaw(phase3d):
    yaw0 = 3.1  # near +-pi: the sweep must not wrap around the circle
    q0 = tool_down_quat(yaw0)[0]
    c = SearchController(phase3d)
    assert c.staged
    p = np.array([0.6, 0.0, 0.11])
    c.reset(p, q0, 0.0)
    assert np.allclose(c.path_world[:, 2], yaw0)  # translation first: the yaw is held
    assert np.ptp(c.path_world[:, 0]) > 1e-3
    z0 = np.zeros(3)
    dt = 0.002
    # touch down, then sink 2 mm (the bore found, a key on the top face): x, y held, the yaw sweep starts
    t = 0.0
    for k in range(50):
        t += dt
        c.update(t, p, q0, z0, z0, np.array([0.0, 0.0, 5.0]), z0)
    sunk = p - [0.0, 0.0, 0.002]
    yaws = []
    for k in range(5000):  # 10 s: the whole sweep (21 std at yaw_speed) and then back and forth
        t += dt
        w = c.update(t, sunk, q0, z0, z0, np.array([0.0, 0.0, 5.0]), z0)
        yaws.append(float(tool_yaw(c.quat_d_xyzw[None])[0]))
        assert np.allclose(c.position_d[:2], sunk[:2])
    assert c.sweep is not None and not c.done
    rel = (np.array(yaws) - yaw0 + np.pi) % (2 * np.pi) - np.pi
    mean, std = rotation_prior(c.learner.distribution_)
    assert np.max(np.abs(rel)) < abs(mean) + 3 * std + 1e-6  # never a full turn
    assert np.max(rel) > mean + 2.9 * std and np.min(rel) < mean - 2.9 * std  # both sides, out to 3 std
    assert np.all(np.isfinite(w))


def test_unstaged_3d_controller_keeps_the_planned_yaw(phase3d):
    ph = {**phase3d, "plan": {**phase3d["plan"], "staged": False}}
    c = SearchController(ph)
    assert not c.staged
    c.reset(np.array([0.6, 0.0, 0.11]), tool_down_quat(0.0)[0], 0.0)
    assert np.ptp(c.path_world[:, 2]) > 0.0  # the 3-D tour moves the yaw too
