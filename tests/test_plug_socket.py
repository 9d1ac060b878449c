"""The 3-D search world ``plug_socket``: a keyed plug that needs x, y and yaw to enter its socket.
The blindfolded teacher translates first and turns after the key touches; the SearchController follows an
(x, y, yaw) path onto the socket and inserts. In-process PyBullet, no ROS."""
import math

import numpy as np
import pytest

from lmc_learning.search import SearchLearner, tool_yaw
from lmc_learning.search.synthetic import make_search_demos
from lmc.bench import search as bs
from lmc_sim_bridge.physics import tool_urdf_xml
from lmc_sim_bridge.search_teacher import SearchTeacher, is_search_world
from lmc_sim_bridge.teacher import make_teacher, run_demo_inprocess
from lmc_sim_bridge.worlds import draw_plug_offset, get_world

WORLD = "plug_socket"


def test_world_tool_and_offsets():
    spec = get_world(WORLD)
    g = spec.geometry
    assert is_search_world(spec) and spec.tool.kind == "keyed_peg"
    assert "<box" in tool_urdf_xml(spec.tool, spec.tool.tcp_offset, 0.6)
    assert 0.05 < g["slot_half_yaw"] < 0.2  # the key's yaw tolerance in the keyway, rad
    assert g["key_low"] < g["goal_depth"] < g["keyway_depth"]
    moved = get_world(WORLD, object_offset=(0.004, -0.002, 0.3))
    assert moved.object_offset == (0.004, -0.002, 0.3)
    assert np.allclose(moved.geometry["hole_center"][:2], np.asarray(g["hole_center"][:2]) + [0.004, -0.002])
    rng = np.random.default_rng(0)
    offs = np.array([draw_plug_offset(rng) for _ in range(200)])
    assert offs.shape == (200, 3) and 0.1 < offs[:, 2].std() < 0.3
    assert isinstance(make_teacher(spec, 0, np.random.default_rng(0)), SearchTeacher)
    assert bs.WORLD_DIM[WORLD] == 3 and WORLD in bs.SEARCH_WORLDS
    assert len(bs.draw_holes(WORLD, 3, 0)[0]) == 3


def test_teacher_translates_then_turns_and_enters():
    # seed 0: the believed keyway yaw is off by ~0.25 rad (> the tolerance): the teacher has to turn
    demo = run_demo_inprocess(WORLD, 0, 0, max_time=60.0)
    g = get_world(WORLD).geometry
    assert demo.meta["done"], "the teacher did not get the plug into the socket"
    z = demo.position_world[:, 2]
    assert z[-1] < g["top_z"] - g["goal_depth"]
    yaw = tool_yaw(demo.quat_xyzw)
    contact = np.flatnonzero(demo.force_world[:, 2] > 2.0)[0]
    tip_in = np.flatnonzero(z < z[contact] - 0.002)[0]  # the bore is found, the key stands on the top
    # translation first: the yaw stays while the plug wanders on the plate ...
    assert np.ptp(yaw[contact:tip_in]) < 0.03
    # ... rotation after the key touches
    assert np.ptp(yaw[tip_in:]) > 0.1
    assert set(np.unique(demo.phase)) >= {0, 1, 2}


@pytest.fixture(scope="module")
def learner3():
    return SearchLearner(dim=3).fit(make_search_demos(6, np.random.default_rng(14), dim=3))


def test_controller_finds_the_socket_and_turns_the_key(learner3):
    hole = (0.010, 0.004, 0.3)  # x, y off the start, and the keyway 0.3 rad off (> the tolerance)
    xy = np.linspace([0.0, 0.0], [0.016, 0.0064], 20)  # straight over the bore and beyond, yaw held
    path = np.vstack([np.column_stack([xy, np.zeros(len(xy))]), [[0.016, 0.0064, 0.6]]])  # then turn
    pol = bs.search_policy(learner3, "tshix", 50, seed=0, budget=10.0)
    pol["phases"][0]["path"] = [list(map(float, p)) for p in path]
    r = bs.run_search_trial(WORLD, pol, hole)
    assert r["success"], r
    assert r["reason"] == "goal"
    g = get_world(WORLD).geometry
    assert r["final_position"][2] < g["top_z"] - g["goal_depth"]
    rel = (r["final_yaw"] - g["slot_yaw"] + math.pi) % (2 * math.pi) - math.pi
    assert abs(rel - 0.3) < g["slot_half_yaw"] + 0.02  # the key went down the keyway


def test_spiral_is_na_in_3d():
    with pytest.raises(ValueError, match="unknown search world"):
        bs.bench_search("plug_sockets", trials=1, progress=False)
    res = {"world": WORLD, "samples": 200, "budget_s": 30.0, "wall_time_s": 1.0,
           "methods": {"spiral": bs._summary([], note="n/a")}}
    assert "n/a" in bs.format_table(res)
