"""Lanes, lane graph, A*, towns and routes (world/road.py, towns.py, routes.py)."""
from __future__ import annotations

import networkx as nx
import numpy as np
import pytest

from interfuser_lite.world.road import CONNECTOR, LEFT, RIGHT, ROAD, STRAIGHT, Lane
from interfuser_lite.world.routes import EVENT_KINDS, GOAL_SPACING_M, LENGTH_RANGE_M, make_route, route_names
from interfuser_lite.world.town_builder import load_town
from interfuser_lite.world.towns import LIGHTS, NONE, STOP, TOWNS


def test_lane_local_frame_round_trip():
    lane = Lane(0, np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]]), ROAD)
    assert np.isclose(lane.length, 20.0, atol=0.01)
    p = lane.position(15.0, lateral=1.0)            # on the northbound leg, 1 m to its left (west)
    assert np.allclose(p, [9.0, 5.0], atol=0.05)
    s, lat = lane.local_coordinates(p)
    assert np.isclose(s, 15.0, atol=0.05) and np.isclose(lat, 1.0, atol=0.05)
    assert np.isclose(lane.heading_at(15.0), np.pi / 2)


@pytest.mark.parametrize("name", TOWNS)
def test_town_lane_graph_has_no_dead_ends_and_is_strongly_connected(name):
    town = load_town(name)
    g = town.network.graph
    assert all(g.out_degree(n) > 0 for n in g.nodes)
    assert nx.is_strongly_connected(g)
    for lid in g.nodes:           # successors start where the lane ends
        lane = town.network.lanes[lid]
        for nxt in g.successors(lid):
            assert np.linalg.norm(town.network.lanes[nxt].points[0] - lane.points[-1]) < 1e-6


def test_town_has_four_way_and_t_junctions_and_every_control():
    town = load_town("town05")
    arms = [len(j.arms) for j in town.junctions]
    assert 4 in arms and 3 in arms
    controls = {j.control for j in town.junctions if len(j.arms) >= 3}
    assert controls == {LIGHTS, STOP, NONE}
    lanes = [lane for lane in town.network.lanes.values() if lane.kind == ROAD]
    assert {lane.index for lane in lanes} == {0, 1}          # two lanes per direction on its avenues
    assert town.static.buildings and town.parked and town.crosswalks and town.static.sidewalks


def test_connectors_are_smooth_turns_with_the_right_sign():
    town = load_town("town01")
    seen = set()
    for lane in town.network.lanes.values():
        if lane.kind != CONNECTOR:
            continue
        dh = np.diff(np.unwrap(lane.headings[:-1]))
        total = np.unwrap(lane.headings)[-2] - lane.headings[0]
        expected = {STRAIGHT: 0.0, LEFT: np.pi / 2, RIGHT: -np.pi / 2}[lane.turn]
        assert abs(total - expected) < 0.15, lane.turn
        assert np.abs(dh).max() < 0.12          # no kinks: < 7 deg between 0.5 m segments
        seen.add(lane.turn)
    assert seen == {STRAIGHT, LEFT, RIGHT}


def test_astar_is_optimal_and_connected():
    town = load_town("town03")
    net = town.network
    rng = np.random.default_rng(0)
    for _ in range(5):
        a, b = (int(x) for x in rng.choice(town.road_lanes, 2, replace=False))
        path = net.shortest_lane_path(a, b)
        assert path[0] == a and path[-1] == b
        assert all(net.graph.has_edge(u, v) for u, v in zip(path, path[1:]))
        cost = sum(net.graph[u][v]["weight"] for u, v in zip(path, path[1:]))
        assert np.isclose(cost, nx.dijkstra_path_length(net.graph, a, b))


@pytest.mark.parametrize("kind", ["short", "long"])
def test_town05_routes_lengths_goals_and_determinism(kind):
    names = route_names("town05", kind)
    assert len(names) >= 10
    lo, hi = LENGTH_RANGE_M[kind]
    for name in names:
        r = make_route("town05", name, 0)
        assert lo <= r.length_m <= hi
        gaps = np.diff(np.concatenate([[0.0], r.goal_s]))
        assert gaps.max() <= GOAL_SPACING_M + 1.0 and np.allclose(r.goal_points[-1], r.path[-1])
        # the leaderboard's downsampling keeps where the road option changes: each junction's entry and exit
        for jc in r.junctions:
            for s in (jc.s_in, jc.s_out):
                assert np.abs(r.goal_s - s).min() < 0.6, f"{name}: no goal point at junction s = {s:.1f} m"
        assert np.all(np.diff(r.goal_s) > 0)
        spacing = np.linalg.norm(np.diff(r.path, axis=0), axis=1)
        assert spacing.max() < 0.6 and spacing.min() > 0.3
        assert all(e.kind in EVENT_KINDS for e in r.events) and r.events
    r1, r2 = make_route("town05", names[3], 1), make_route("town05", names[3], 1)
    assert np.array_equal(r1.path, r2.path) and [e.params for e in r1.events] == [e.params for e in r2.events]


def test_short_routes_cross_about_three_junctions_and_long_about_ten():
    short = [len(make_route("town05", n).junctions) for n in route_names("town05", "short")]
    long_ = [len(make_route("town05", n).junctions) for n in route_names("town05", "long")]
    assert 2 <= np.mean(short) <= 4 and 8 <= np.mean(long_) <= 14


def test_all_four_event_kinds_appear_on_town05_short_routes():
    kinds = {e.kind for n in route_names("town05", "short") for e in make_route("town05", n).events}
    assert kinds == set(EVENT_KINDS)


def test_bad_names_list_the_valid_ones():
    with pytest.raises(ValueError, match="town05"):
        load_town("town99")
    with pytest.raises(ValueError, match="short-00"):
        make_route("town05", "medium-00")
    with pytest.raises(ValueError, match="short, long"):
        route_names("town05", "medium")


def test_goal_distances_keep_junction_points_and_fill_gaps_evenly():
    from interfuser_lite.world.routes import JunctionCrossing, goal_distances

    jc = JunctionCrossing(0, 0, "lights", 7, "left", s_in=130.0, s_out=150.0)
    g = goal_distances(260.0, [jc])
    # 0 -> 130: three gaps of 43.3 m; 130, 150 kept; 150 -> 260: three gaps of 36.7 m
    assert np.allclose(g, [130 / 3, 260 / 3, 130, 150, 150 + 110 / 3, 150 + 220 / 3, 260])
    assert np.allclose(goal_distances(100.0, []), [50.0, 100.0])
    assert np.allclose(goal_distances(30.0, []), [30.0])
