"""Leaderboard metric arithmetic on hand-made event lists (world/metrics.py)."""
from __future__ import annotations

import numpy as np
import pytest

from interfuser_lite.world.metrics import aggregate, route_scores


def test_penalties_multiply():
    s = route_scores(["red_light", "collision_vehicle", "route_completed"], 500.0, 500.0, 0.0)
    assert s["RC"] == 100.0 and s["IS"] == pytest.approx(0.70 * 0.60) and s["DS"] == pytest.approx(42.0)
    s = route_scores(["collision_pedestrian", "collision_static", "stop_sign"], 250.0, 500.0, 0.0)
    assert s["RC"] == 50.0 and s["IS"] == pytest.approx(0.5 * 0.65 * 0.8)
    assert s["DS"] == pytest.approx(50.0 * 0.26)


def test_route_ending_events_carry_no_penalty():
    s = route_scores(["agent_blocked"], 100.0, 400.0, 0.0)
    assert s["IS"] == 1.0 and s["RC"] == 25.0 and s["DS"] == 25.0
    assert route_scores(["route_deviation"], 0.0, 400.0, 0.0)["DS"] == 0.0


def test_outside_lanes_factor():
    s = route_scores(["red_light"], 400.0, 400.0, 40.0)     # 10 % of the route outside the lanes
    assert s["outside_pct"] == pytest.approx(10.0) and s["IS"] == pytest.approx(0.7 * 0.9)


def test_aggregate_averages_ds_per_route_not_rc_times_is():
    r = [  # seed 0: one clean route, one route half done with a pedestrian hit
        {"seed": 0, "DS": 100.0, "RC": 100.0, "IS": 1.0, "completed_m": 400.0, "events": []},
        {"seed": 0, "DS": 25.0, "RC": 50.0, "IS": 0.5, "completed_m": 200.0,
         "events": [{"kind": "collision_pedestrian"}, {"kind": "agent_blocked"}]},
        {"seed": 1, "DS": 70.0, "RC": 100.0, "IS": 0.7, "completed_m": 400.0, "events": [{"kind": "red_light"}]},
        {"seed": 1, "DS": 100.0, "RC": 100.0, "IS": 1.0, "completed_m": 400.0, "events": []},
    ]
    agg = aggregate(r)
    s0, s1 = agg["per_seed"][0], agg["per_seed"][1]
    assert s0["DS"] == 62.5 and s0["RC"] == 75.0 and s0["IS"] == 0.75
    assert s0["DS"] != s0["RC"] * s0["IS"]
    assert s0["collision_pedestrian_per_km"] == pytest.approx(1 / 0.6)
    assert s0["agent_blocked_per_km"] == pytest.approx(1 / 0.6)
    assert s1["red_light_per_km"] == pytest.approx(1 / 0.8) and s1["collision_vehicle_per_km"] == 0.0
    assert agg["mean"]["DS"] == pytest.approx((62.5 + 85.0) / 2)
    assert agg["std"]["DS"] == pytest.approx(np.std([62.5, 85.0]))


def test_outside_lanes_share_is_averaged_over_routes_and_in_the_table():
    from interfuser_lite.evaluate import results_table

    r = [{"seed": 0, "DS": 60.0, "RC": 100.0, "IS": 0.6, "completed_m": 400.0, "events": [], "outside_pct": 40.0},
         {"seed": 0, "DS": 90.0, "RC": 100.0, "IS": 0.9, "completed_m": 100.0, "events": [], "outside_pct": 10.0},
         {"seed": 1, "DS": 100.0, "RC": 100.0, "IS": 1.0, "completed_m": 400.0, "events": [], "outside_pct": 0.0}]
    agg = aggregate(r)
    assert agg["per_seed"][0]["outside_pct"] == 25.0            # per route, not per km
    assert agg["mean"]["outside_pct"] == 12.5 and agg["std"]["outside_pct"] == 12.5
    rep = {"agent": "x", "town": "town05", "routes": ["a"], "seeds": [0, 1], "weather": "dusk", "events": True,
           "aggregate": agg}
    head, _sep, row = results_table([rep]).splitlines()[:3]
    cols = [c.strip() for c in head.split("|")]
    assert row.split("|")[cols.index("Outside lanes (%)")].strip() == "12.5 ± 12.5"


def test_bad_input():
    with pytest.raises(ValueError, match="route_length_m"):
        route_scores([], 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="no route results"):
        aggregate([])
