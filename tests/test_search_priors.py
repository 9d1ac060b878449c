"""Search scenarios (hole-position priors), the anytime curve and Wilson intervals of the search bench."""
import math

import numpy as np
import pytest

from lmc.bench.search import _summary, budget_curve, draw_holes
from lmc.bench.stats import intervals_overlap, rate_with_ci, wilson_interval
from lmc_sim_bridge.worlds import (SEARCH_OFFSET_MAX_SIGMA, SEARCH_PRIORS, draw_search_offset, get_world,
                                   search_offset_cov, search_offset_mean)


@pytest.mark.parametrize("prior", sorted(SEARCH_PRIORS))
def test_drawn_offsets_follow_the_prior(prior):
    """Sample moments against the mixture's own (cut off at 2.5 sigma: the variance shrinks by a known
    factor, the mean stays)."""
    rng = np.random.default_rng(7)
    d = np.array([draw_search_offset(rng, prior=prior) for _ in range(6000)])
    cov = np.asarray(search_offset_cov(prior))
    comps = SEARCH_PRIORS[prior]
    # variance of a 2-D Gaussian truncated to Mahalanobis radius c: E[r^2 | r <= c] / 2 of the untruncated
    c2 = SEARCH_OFFSET_MAX_SIGMA ** 2
    shrink = 1.0 - (c2 / 2) * math.exp(-c2 / 2) / (1.0 - math.exp(-c2 / 2))
    within = sum(w * np.asarray(ck) for w, _, ck in comps) * shrink
    between = cov - sum(w * np.asarray(ck) for w, _, ck in comps)
    expect = within + between
    se = np.sqrt(np.diag(expect) / len(d))
    assert np.all(np.abs(d.mean(axis=0) - np.asarray(search_offset_mean(prior))) < 5 * se)
    got = np.cov(d.T)
    assert np.allclose(np.diag(got), np.diag(expect), rtol=0.08), (np.diag(got), np.diag(expect))
    if prior == "bimodal":  # two modes: few samples between them
        assert np.mean(np.abs(d[:, 0]) < 0.004) < 0.02


def test_default_prior_keeps_the_seeded_holes():
    rng_a, rng_b = np.random.default_rng(3), np.random.default_rng(3)
    cov = np.asarray(search_offset_cov())
    inv = np.linalg.inv(cov)
    for _ in range(20):
        while True:  # the draw as it was before priors existed
            x = rng_b.multivariate_normal(np.zeros(2), cov)
            if x @ inv @ x <= SEARCH_OFFSET_MAX_SIGMA ** 2:
                break
        assert draw_search_offset(rng_a) == (float(x[0]), float(x[1]))


def test_prior_is_a_world_option_and_refused_by_name():
    assert get_world("peg_hole_search", prior="wide").geometry["prior"] == "wide"
    assert get_world("plug_socket", prior="bimodal").geometry["prior"] == "bimodal"
    with pytest.raises(ValueError, match="unknown search prior 'narrow'; priors: default, anisotropic"):
        get_world("peg_hole_search", prior="narrow")
    holes = draw_holes("peg_hole_search", 50, 1, "wide")
    assert np.std(np.asarray(holes)[:, 0]) > 1.5 * np.std(np.asarray(draw_holes("peg_hole_search", 50, 1))[:, 0])


def test_wilson_interval_known_values():
    # Wilson (1927); the values as in Newcombe (1998), Table I: 0/10 and 10/10 at 95 %
    assert wilson_interval(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert wilson_interval(10, 10) == pytest.approx((0.7225, 1.0), abs=1e-4)
    assert wilson_interval(29, 30) == pytest.approx((0.8333, 0.9941), abs=1e-4)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    with pytest.raises(ValueError, match="0 <= successes <= trials"):
        wilson_interval(5, 3)
    assert rate_with_ci(3, 4) == {"success_rate": 0.75, "ci95": [0.3006, 0.9544]}
    # 29/30 against 13/30 separates, 29/30 against 28/30 does not
    assert not intervals_overlap(wilson_interval(29, 30), wilson_interval(13, 30))
    assert intervals_overlap(wilson_interval(29, 30), wilson_interval(28, 30))


def test_budget_curve_counts_successes_within_each_budget():
    rs = [{"success": True, "time": 4.0, "path_length": 0.03}, {"success": True, "time": 12.0, "path_length": 0.2},
          {"success": False, "time": 30.0, "path_length": 0.3}, {"success": True, "time": 10.0, "path_length": 0.09}]
    c = budget_curve(rs, [5, 10, 30])
    assert [c[k]["successes"] for k in ("5", "10", "30")] == [1, 2, 3]
    assert c["10"]["ci95"] == rate_with_ci(2, 4)["ci95"]
    s = _summary(rs, budgets=[5.0, 10.0, 30.0])
    assert s["by_budget"]["30"]["success_rate"] == s["success_rate"] == 0.75
    assert [s["by_path_m"][k]["successes"] for k in ("0.05", "0.1", "0.3")] == [1, 2, 3]  # 10 mm/s
    assert list(s)[-1] == "results"


@pytest.mark.parametrize("args, text", [(["--prior", "narrow"], "unknown search prior 'narrow'"),
                                        (["--budgets", "5,0"], "--budgets: expected positive seconds"),
                                        (["--budgets", "5,x"], "--budgets: expected comma-separated numbers")])
def test_bench_search_bad_options_are_one_line(args, text, capsys):
    from lmc.cli import main

    assert main(["bench", "search", "--trials", "1", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and text in err[0], err
