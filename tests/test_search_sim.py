"""Learned search in the physics: the blindfolded teacher finds the hole, the SearchController
follows a path onto a hole and reports success, a search that misses times out as a reported failure, bad
inputs give clear errors. In-process PyBullet, no ROS."""
import numpy as np
import pytest

from lmc_control.search_controller import SearchController, search_controller_factory
from lmc_learning.search import SearchLearner, plan_tshix
from lmc_learning.search.synthetic import make_search_demos
from lmc.bench import search as bs
from lmc_sim_bridge.search_teacher import SearchTeacher, run_search_demo
from lmc_sim_bridge.teacher import make_teacher
from lmc_sim_bridge.worlds import get_world

WORLD = "peg_hole_search"


@pytest.fixture(scope="module")
def learner():
    # the distribution and dynamics block (synthetic demos: fast); the paths below are given explicitly
    return SearchLearner().fit(make_search_demos(6, np.random.default_rng(3)))


def _policy_with_path(learner, path, budget):
    pol = bs.search_policy(learner, "tshix", 50, seed=0, budget=budget)
    pol["phases"][0]["path"] = [list(map(float, p)) for p in path]
    return pol


def test_teacher_factory_gives_the_search_teacher():
    t = make_teacher(get_world(WORLD), 0, np.random.default_rng(0))
    assert isinstance(t, SearchTeacher)
    assert t.start_pose[0][2] > get_world(WORLD).geometry["top_z"]
    assert not isinstance(make_teacher(get_world("valley"), 0, np.random.default_rng(0)), SearchTeacher)


@pytest.mark.slow  # a whole blindfolded search demo in PyBullet (up to 60 s of sim time)
def test_search_demo_finds_the_hole():
    demo = run_search_demo(WORLD, 1, 1, max_time=60.0)
    g = get_world(WORLD).geometry
    assert demo.meta["done"], "the blindfolded teacher did not find the hole"
    assert demo.position_world[-1, 2] < g["top_z"] - g["goal_depth"]
    start_xy = demo.position_world[0, :2]
    assert np.linalg.norm(start_xy - np.asarray(g["hole_center"])[:2]) > 1e-4  # it did not start on the hole
    assert set(np.unique(demo.phase)) >= {0, 1, 2}  # descend, search, insert
    searching = demo.phase == 1
    assert 6.0 < np.median(demo.force_world[searching, 2]) < 15.0  # pressing ~10 N while searching


def test_controller_finds_a_hole_on_its_path(learner):
    hole = (0.010, 0.004)  # far outside the capture region of the start
    path = np.linspace([0.0, 0.0], [0.016, 0.0064], 30)  # straight through the hole and beyond
    r = bs.run_search_trial(WORLD, _policy_with_path(learner, path, 6.0), hole)
    assert r["success"], r
    assert r["reason"] == "goal"
    assert 0.5 < r["time"] < 6.0
    assert r["final_position"][2] < get_world(WORLD).geometry["top_z"] - 0.005


def test_timeout_is_a_reported_failure(learner):
    hole = (0.012, 0.0)
    path = np.linspace([0.0, 0.0], [-0.01, 0.0], 20)  # away from the hole
    r = bs.run_search_trial(WORLD, _policy_with_path(learner, path, 3.0), hole)
    assert not r["success"]
    assert r["reason"] == "timeout"
    assert r["time"] <= 3.5


def test_policy_runner_dispatches_search_phases(learner):
    from lmc_control.executor_core import ExecutorCore

    pol = bs.search_policy(learner, "spiral", seed=0, budget=5.0)
    core = ExecutorCore(pol, lockstep=True, controller_factory=search_controller_factory)
    assert isinstance(core.runner.current, SearchController)
    c = core.runner.current
    c.reset([0.6, 0.0, 0.103], [1.0, 0, 0, 0], 0.0)
    w = c.update(0.002, [0.6, 0.0, 0.103], [1.0, 0, 0, 0], np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))
    assert w.shape == (6,) and w[2] <= -8.0  # pressing down before contact
    assert not c.done
    # without a factory (as the executor node builds it) the search phase gets the search controller too
    assert isinstance(ExecutorCore(pol, lockstep=True).runner.current, SearchController)


def test_bad_inputs(learner):
    demo = run_search_demo(WORLD, 0, 2, max_time=30.0)
    with pytest.raises(ValueError, match="at least 2 search demonstrations"):
        bs.learn_search([demo])
    n = 200
    from lmc_msgs_py.demo import Demo

    still = [Demo(t=np.arange(n) * 0.01, position_world=np.tile([0.6 + 0.01 * i, 0.0, 0.1], (n, 1)),
                  quat_xyzw=np.tile([1.0, 0, 0, 0], (n, 1)), force_world=np.tile([0, 0, 10.0], (n, 1)),
                  torque_world=np.zeros((n, 3))) for i in range(3)]
    with pytest.raises(ValueError, match="degenerate"):
        bs.learn_search(still)
    with pytest.raises(ValueError, match="hole .* outside the workspace"):
        bs.bench_search(WORLD, trials=1, holes=[(0.2, 0.0)], progress=False)
    with pytest.raises(ValueError, match="hole .* outside the workspace"):
        bs.run_search_trial(WORLD, bs.search_policy(learner, "spiral"), (0.0, -0.3))
    with pytest.raises(ValueError, match="unknown search world"):
        bs.bench_search("valley", trials=1, progress=False)
    with pytest.raises(ValueError, match="unknown method"):
        bs.bench_search(WORLD, trials=1, methods=["dfs"], progress=False)
    with pytest.raises(ValueError, match="not executable by SearchController"):
        SearchController({"kind": "lmc"})
    with pytest.raises(ValueError, match="unknown search execution setting"):
        SearchController(bs.search_policy(learner)["phases"][0], wobble=1.0)


def test_density_ordered_tshix_tours_the_dense_blocks_first(learner):
    dist = learner.distribution_
    info = {}
    wp = plan_tshix(dist, np.zeros(2), np.random.default_rng(0), n_samples=200, n_shells=4, info=info)
    tour = info["tour_world"][1:]  # without the start
    assert info["n_tours"] == 1 and tour.shape == (200, 2) and len(wp) > 200
    dens = dist.pdf(tour)
    quarters = [dens[i * 50:(i + 1) * 50] for i in range(4)]
    assert all(quarters[i].min() >= quarters[i + 1].max() - 1e-12 for i in range(3))  # equal-mass blocks, densest first
    assert sorted(map(tuple, tour)) == sorted(map(tuple, info["samples_world"]))  # every sample once
    pol = bs.search_policy(learner, "tshix")
    assert pol["phases"][0]["plan"]["n_shells"] == bs.TSHIX_SHELLS
    assert pol["phases"][0]["plan"]["n_samples"] == bs.TSHIX_SAMPLES
    with pytest.raises(ValueError, match="n_shells"):
        plan_tshix(dist, np.zeros(2), np.random.default_rng(0), n_samples=20, n_shells=0)


def test_a_search_policy_runs_on_the_panda_too(learner):
    """The search policy taught on the iiwa, on another arm model (task space: the same path finds the hole)."""
    hole = (0.002, 0.001)
    r = bs.run_search_trial(WORLD, bs.search_policy(learner, "spiral"), hole, robot_model="panda")
    assert r["success"], r
    with pytest.raises(ValueError, match="--robot: expected one of"):
        bs.bench_search(WORLD, trials=1, robot="ur5", progress=False)
