"""The wide grid of ``lmc bench convergence --grid wide``: rings, the edge rule, one trial end to end."""
import json

import numpy as np
import pytest

from lmc.bench import region
from lmc_sim_bridge.worlds import get_world


def _rings(*counts):
    return [{"value": v, "successes": k, "trials": n} for v, (k, n) in zip((10, 20, 30, 40), counts)]


def test_region_edge_is_the_last_ring_before_the_first_failure():
    assert region.region_edge(_rings((6, 6), (6, 6), (3, 6), (6, 6))) == {"edge": 20, "edge_lower": None}
    # 40/40 passes the Wilson lower bound at 90 % (0.912), 30/30 does not (0.886), nor 6/6 (0.61)
    assert region.region_edge(_rings((40, 40), (40, 40), (30, 30)))["edge_lower"] == 20
    assert region.region_edge(_rings((4, 6)))["edge"] is None
    assert region.region_edge(_rings((9, 10), (10, 10)), threshold=0.9)["edge"] == 20


def test_valley_rings_start_above_the_plates_on_both_sides():
    spec = get_world("valley")
    g = spec.geometry
    bottom = np.asarray(g["bottom_point"], float)
    for v in region.START_RINGS["valley"][2]:
        starts = region.ring_starts("valley", v, 6)
        across = [float((p - bottom) @ np.asarray(g["across_dir"])) for p, _ in starts]
        assert sorted(set(np.sign(across))) == [-1.0, 1.0]
        assert np.allclose(np.abs(across), v * 1e-3)
        for p, _ in starts:  # 45 deg plates: the surface is |across| above the bottom line
            assert p[2] - (bottom[2] + abs(float((p - bottom) @ np.asarray(g["across_dir"])))) >= 0.04 - 1e-12


@pytest.mark.parametrize("world", ["peg_hole", "coupler"])
def test_angle_rings_turn_the_start_by_the_ring(world):
    q0 = np.asarray(get_world(world).start.quat_xyzw, float)
    for v in (0, 15, 30):
        for _, q in region.ring_starts(world, v, 4):
            ang = 2 * np.degrees(np.arccos(min(1.0, abs(float(np.dot(q, q0))))))
            assert ang == pytest.approx(v, abs=1e-6)


def test_unknown_world_is_one_line():
    with pytest.raises(ValueError, match="no wide grid for world 'free'; worlds: valley"):
        region.bench_region("free", ["lmc"])


def test_one_ring_end_to_end(tmp_path):
    res = region.bench_region("valley", ["lmc"], per_ring=1, rings=[15], scales=(1.0,), workers=1, progress=False)
    m = res["methods"]["lmc"]
    assert [r["sweep"] for r in m["results"]] == ["start", "object"]
    assert m["start_rings"][0]["trials"] == 1 and len(m["ci95"]) == 2
    assert m["start_rings"][0]["successes"] == int(m["results"][0]["success"])
    text = region.format_region(res)
    assert "across offset (mm)" in text and "edge (lower)" in text
    out = region.plot_region(res, tmp_path / "r.png")
    assert out.stat().st_size > 10_000
    json.dumps({k: v for k, v in res.items()})  # JSON-ready
