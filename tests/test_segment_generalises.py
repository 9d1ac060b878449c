"""The segmentation on demonstrations it was not developed on: the quasi-static point tool with Coulomb friction.

``lmc_learning.quasistatic_demos`` is written from the physics and shares no code with the simulator or
``lmc_learning.synthetic_phases``. Checked here: the generator's contact mechanics, ``--phases auto`` on a
few grid cells (the intention change within 0.1 s, the same labels from both plates), the answer unchanged
when every force is rescaled or the stream resampled, the 3-segment option, and 500 Hz bags of a 10 N
teacher end to end (``lmc segment --phases auto --json``).
"""
import json
import warnings

import numpy as np
import pytest

import lmc.cli as cli
from lmc_learning.multiphase import segment_demos
from lmc_learning.quasistatic_demos import (contact_step, groove_normals, quasistatic_valley_demo,
                                            quasistatic_valley_pair, valley_grid)
from lmc_msgs_py.bags import write_demo_bag
from lmc_msgs_py.demo import Demo

TOL_S = 0.1

# a few corners of the grid: weak and strong push, slow and fast, low and high friction, every rate, both
# noise levels
CELLS = [
    {"force_n": 5.0, "speed_mps": 0.03, "mu": 0.4, "rate_hz": 100.0, "noise": 3.0},
    {"force_n": 20.0, "speed_mps": 0.08, "mu": 0.1, "rate_hz": 1000.0, "noise": 1.0},
    {"force_n": 10.0, "speed_mps": 0.05, "mu": 0.25, "rate_hz": 500.0, "noise": 3.0},
]


def _changes(demo):
    """True phase-change times (s): first contact, ..., the intention change (last)."""
    ch = np.flatnonzero(np.diff(demo.phase) != 0) + 1
    return [float(demo.t[i]) for i in ch]


def _error(segs, t_true):
    starts = np.array([s["t_start"] for s in segs[1:]])
    return float(np.min(np.abs(starts - t_true))) if len(starts) else np.inf


def _segment(demos, **params):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return segment_demos(demos, "auto", seed=0, **params)


def _scaled(demo, force_scale=1.0, every=1):
    sl = slice(None, None, every)
    return Demo(t=demo.t[sl], position_world=demo.position_world[sl], quat_xyzw=demo.quat_xyzw[sl],
                force_world=force_scale * demo.force_world[sl], torque_world=force_scale * demo.torque_world[sl],
                intent_world=demo.intent_world[sl], phase=demo.phase[sl], name=demo.name, meta=demo.meta)


# ------------------------------------------------------------------------------------- the generator
def test_contact_step_obeys_coulomb_and_one_linear_law():
    n = groove_normals(45.0)
    g, mu = 0.004, 0.3
    # free space: v = g f
    v, fc, act = contact_step([1.0, -2.0, -3.0], [], n, mu, g)
    np.testing.assert_allclose(v, g * np.array([1.0, -2.0, -3.0]))
    assert act == () and not fc.any()
    # pushing straight down on the left plate (tan 45 deg > mu): slides down it, towards x = 0
    v, fc, act = contact_step([0.0, 0.0, -10.0], [0], n, mu, g)
    assert act == (0,) and abs(v @ n[0]) < 1e-12 and v[0] > 0 and v[2] < 0
    lam = fc @ n[0]
    assert lam == pytest.approx(10.0 * np.cos(np.pi / 4))
    assert np.linalg.norm(fc - lam * n[0]) == pytest.approx(mu * lam)        # kinetic friction mu * lambda
    np.testing.assert_allclose(v, g * (np.array([0.0, 0.0, -10.0]) + fc))  # v = g (f + f_c) in contact too
    # too much friction: it sticks, the contact force cancels the push
    v, fc, _ = contact_step([0.0, 0.0, -10.0], [0], n, 1.5, g)
    assert not v.any()
    np.testing.assert_allclose(fc, [0.0, 0.0, 10.0])
    # in the groove's bottom, a push along it slides only once it beats mu times both normal forces
    press = np.array([0.0, 0.0, -4.0])
    lam_sum = 4.0 / np.cos(np.pi / 4)
    for along, slides in ((0.9 * mu * lam_sum, False), (1.1 * mu * lam_sum, True)):
        v, fc, act = contact_step(press + [0.0, along, 0.0], [0, 1], n, mu, g)
        assert act == (0, 1) and (v[1] > 0) == slides and abs(v[0]) < 1e-12 and abs(v[2]) < 1e-12
    # pulling away from a plate: no load on it
    v, fc, act = contact_step([0.0, 0.0, 5.0], [0], n, mu, g)
    assert act == () and not fc.any() and v[2] > 0


@pytest.mark.parametrize("side", ["left", "right"])
def test_demo_phases_and_seeding(side):
    d = quasistatic_valley_demo(side, seed=4, rate_hz=200.0, mu=0.2)
    assert list(np.unique(d.phase)) == [0, 1, 2] and np.all(np.diff(d.phase) >= 0)
    assert np.allclose(np.diff(d.t), 1 / 200.0)
    t_contact, t_change = d.meta["t_switch"]
    assert d.meta["t_push"] < t_contact < d.meta["t_bottom"] < t_change < d.meta["t_release"] < d.t[-1]
    on_plate = d.position_world[(d.t > t_contact + 0.05) & (d.t < d.meta["t_bottom"] - 0.2), 0]
    assert np.all(np.sign(on_plate) == (-1 if side == "left" else 1))
    # the intention: down, then along the groove pressing into it
    np.testing.assert_allclose(d.intent_world[0], [0.0, 0.0, -1.0])
    assert d.intent_world[-1][1] > 0.8 and d.intent_world[-1][2] < 0
    # free space: the sensor sees noise only; in contact a load
    force = np.linalg.norm(d.force_world, axis=1)
    assert np.median(force[d.phase == 0]) < 1.0 < np.median(force[d.phase == 1])
    again = quasistatic_valley_demo(side, seed=4, rate_hz=200.0, mu=0.2)
    np.testing.assert_array_equal(again.position_world, d.position_world)
    np.testing.assert_array_equal(again.force_world, d.force_world)


def test_grid_and_bad_arguments():
    cells = valley_grid()
    assert len(cells) == 72 and {c["rate_hz"] for c in cells} == {100.0, 500.0, 1000.0}
    assert valley_grid({"mu": (0.1,), "rate_hz": (100.0, 500.0)}) == [{"mu": 0.1, "rate_hz": 100.0},
                                                                      {"mu": 0.1, "rate_hz": 500.0}]
    with pytest.raises(ValueError, match="side"):
        quasistatic_valley_demo("middle")
    with pytest.raises(ValueError, match="rate_hz"):
        quasistatic_valley_demo(rate_hz=0.0)


# ---------------------------------------------------------------------------------- segmentation
@pytest.fixture(scope="module")
def pairs():
    return [quasistatic_valley_pair(seed=10 + i, **cell) for i, cell in enumerate(CELLS)]


@pytest.fixture(scope="module")
def auto(pairs):
    return [_segment(demos) for demos in pairs]


@pytest.mark.parametrize("i", range(len(CELLS)))
def test_auto_finds_the_intention_change_from_both_plates(pairs, auto, i):
    res = auto[i]
    labels = [[s["phase"] for s in sg] for sg in res["segments"]]
    assert res["n_phases"] == 2 and labels[0] == labels[1] == [0, 1], labels
    for d, sg in zip(pairs[i], res["segments"]):
        assert _error(sg, _changes(d)[-1]) < TOL_S, (sg, _changes(d))
    crit = res["criterion"]
    # every merge was one the criterion asked for, and the last split is one it keeps
    assert crit["merged"] and all(m["statistic"] <= m["threshold"] and m["bic_pooled"] <= m["bic_separate"]
                                  for m in crit["merged"])
    assert crit["stop"]["statistic"] > crit["stop"]["threshold"]
    assert crit["tau"] > 1.0 and crit["n_eff"] < crit["n_samples"]


def test_rescaled_forces_and_resampling_keep_the_segment_count(pairs, auto):
    """Forces x0.5 and x2 (other units, another teacher's strength) and 500 -> 100 Hz: the same segments."""
    demos, base = pairs[2], auto[2]
    assert demos[0].meta["rate_hz"] == 500.0
    count = [len(sg) for sg in base["segments"]]
    for scale, every in ((0.5, 1), (2.0, 1), (1.0, 5)):
        res = _segment([_scaled(d, scale, every) for d in demos])
        assert [len(sg) for sg in res["segments"]] == count, (scale, every)
        assert res["n_phases"] == base["n_phases"]
        for d, sg in zip(demos, res["segments"]):
            assert _error(sg, _changes(d)[-1]) < TOL_S
        if every == 1:  # the same fit in other force units: the decisions are the same numbers
            assert res["criterion"]["stop"]["statistic"] == pytest.approx(base["criterion"]["stop"]["statistic"],
                                                                          rel=1e-6)


def test_contact_option_gives_three_segments(pairs):
    demos = pairs[1]
    res = _segment(demos, contact=True)
    labels = [[s["phase"] for s in sg] for sg in res["segments"]]
    assert labels[0] == labels[1] and len(set(labels[0])) == len(labels[0]) == 3, labels
    for d, sg in zip(demos, res["segments"]):
        for s, t_true in zip(sg[1:], _changes(d)):  # first contact, then the intention change
            assert abs(s["t_start"] - t_true) < TOL_S


def test_bags_at_500_hz_through_the_cli(tmp_path, capsys):
    """A noisy 10 N teacher, two demos from opposite plates, 500 Hz bags: not one phase for everything."""
    demos = quasistatic_valley_pair(seed=3, force_n=10.0, speed_mps=0.05, mu=0.3, rate_hz=500.0)
    bags = [str(write_demo_bag(d, tmp_path / f"qs_{i}")) for i, d in enumerate(demos)]
    rc = cli.main(["segment", *bags, "--phases", "auto", "--json"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    result = json.loads(out)
    assert result["n_phases"] == 2
    for b, d in zip(bags, demos):
        segs = result["bags"][b]
        assert [s["phase"] for s in segs] == [0, 1]
        assert _error(segs, _changes(d)[-1]) < TOL_S
    assert "dof * ln(n_eff)" in result["criterion"]["rule"]
