"""IDM car following and NPC traffic rules (world/behaviour.py, world/traffic.py)."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from interfuser_lite.world.behaviour import IDM_S0_M, IDM_T_S, idm_acceleration
from interfuser_lite.world.geometry import box_corners, convex_overlap
from interfuser_lite.world.lights import LightSystem
from interfuser_lite.world.road import ROAD
from interfuser_lite.world.scene import RED
from interfuser_lite.world.town_builder import load_town
from interfuser_lite.world.towns import LIGHTS, STOP, _rng
from interfuser_lite.world.traffic import Fleet
from interfuser_lite.world.vehicle import DT_S

CAR_LENGTH_M = 4.5


def test_free_road_reaches_desired_speed():
    v = 0.0
    for _ in range(int(40 / DT_S)):
        v += float(idm_acceleration(v, 8.0, np.inf, 0.0)) * DT_S
    assert 7.8 < v <= 8.0 + 1e-6


def test_steady_following_gap_is_the_desired_gap():
    v = 8.0
    gap = IDM_S0_M + v * IDM_T_S
    # with v0 far above v, the free-road pull and the gap push cancel exactly at s* = s0 + v T
    assert abs(float(idm_acceleration(v, 1e6, gap, 0.0))) < 1e-9
    assert float(idm_acceleration(v, 1e6, 0.8 * gap, 0.0)) < -0.5       # too close: brake
    assert float(idm_acceleration(v, 1e6, 1.5 * gap, 0.0)) > 0.5        # too far: close up


def platoon(n, gaps, speeds, leader_profile, seconds=60.0):
    """1-D platoon on a straight road, car 0 leads; gaps[k] is car k+1's bumper gap to car k,
    speeds[k] car k's speed. Returns the smallest bumper gap seen [m]."""
    x = np.zeros(n)
    for k in range(1, n):
        x[k] = x[k - 1] - CAR_LENGTH_M - gaps[k - 1]
    v = np.asarray(speeds, float)[:n].copy()
    min_gap = np.inf
    for step in range(int(seconds / DT_S)):
        t = step * DT_S
        gap = x[:-1] - x[1:] - CAR_LENGTH_M            # gap of car k+1
        min_gap = min(min_gap, gap.min())
        a = np.empty(n)
        a[0] = leader_profile(t, v[0])
        a[1:] = idm_acceleration(v[1:], 9.0, gap, v[1:] - v[:-1])
        v = np.maximum(0.0, v + a * DT_S)
        x = x + v * DT_S
    return min_gap


def hard_stop(t_brake, decel):
    def profile(t, v):
        if t < t_brake:
            return float(idm_acceleration(v, 8.0, np.inf, 0.0))
        if t < t_brake + 8.0:
            return -decel
        return float(idm_acceleration(v, 8.0, np.inf, 0.0))
    return profile


def test_platoon_survives_leader_emergency_stop():
    n = 10
    assert platoon(n, [IDM_S0_M + 8 * IDM_T_S] * (n - 1), [8.0] * n, hard_stop(10.0, 9.0)) > 0.5


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(0.0, 30.0), min_size=5, max_size=5), st.lists(st.floats(0.0, 9.0), min_size=6, max_size=6),
       st.floats(2.0, 9.0), st.floats(0.0, 20.0))
def test_idm_following_never_collides_on_a_straight_road(extra_gaps, speeds, decel, t_brake):
    """From any start with at least the desired gap, followers never hit each other or the leader."""
    gaps = [IDM_S0_M + v * IDM_T_S + e for v, e in zip(speeds[1:], extra_gaps)]
    assert platoon(6, gaps, speeds, hard_stop(t_brake, decel), seconds=40.0) > 0.0


def straight_lane(town):
    return max((lane for lane in town.network.lanes.values() if lane.kind == ROAD), key=lambda lane: lane.length)


def test_npc_halts_behind_a_stopped_car():
    town = load_town("town05")
    lane = straight_lane(town)
    fleet = Fleet(town, _rng("test"))
    lead = fleet.add(1, "car", lane.lane_id, 70.0, v=0.0, v0=8.0)
    fleet.forced_decel[lead] = 9.0     # stays stopped
    follower = fleet.add(2, "car", lane.lane_id, 5.0, v=8.0, v0=8.0)
    lights = LightSystem(town.junctions)
    for k in range(int(30 / DT_S)):
        occ = {}
        fleet.register(occ)
        fleet.step(DT_S, k * DT_S, lights, occ, None)
    gap = fleet.s[lead] - fleet.s[follower] - CAR_LENGTH_M
    assert fleet.v[follower] < 0.05 and 0.5 < gap < IDM_S0_M + 1.0


@pytest.mark.parametrize("control", [LIGHTS, STOP])
def test_npc_obeys_red_light_and_stop_sign(control):
    town = load_town("town05")
    jn = next(j for j in town.junctions if j.control == control)
    appr = jn.approaches[0]
    lane = town.network.lanes[appr.lanes[0]]
    fleet = Fleet(town, _rng("test", control))
    i = fleet.add(1, "car", lane.lane_id, max(lane.length - 50.0, 0.0), v=8.0, v0=8.0)
    lights = LightSystem(town.junctions)
    if control == LIGHTS:
        lights.force_green(jn.junction_id, 1, 0.0, 1e9)     # approach 0 stays red
    min_speed_near_line, crossed = np.inf, False
    for k in range(int(40 / DT_S)):
        occ = {}
        fleet.register(occ)
        fleet.step(DT_S, k * DT_S, lights, occ, None)
        on_approach = int(fleet.lane[i]) == lane.lane_id
        if on_approach and lane.length - fleet.s[i] < 6.0:
            min_speed_near_line = min(min_speed_near_line, fleet.v[i])
        crossed |= not on_approach
    if control == LIGHTS:
        assert lights.state(jn.junction_id, 0, 0.0) == RED
        assert not crossed and fleet.v[i] < 0.05
        assert lane.length - fleet.s[i] - 0.5 * CAR_LENGTH_M > 0.0     # stopped before the line
    else:
        assert crossed and min_speed_near_line < 0.2                    # stopped, then went


def test_town_traffic_never_overlaps_within_a_lane():
    """A minute of a busy town: no two NPC vehicles on the same lane ever overlap."""
    from interfuser_lite.world.simulation import World
    from interfuser_lite.world.vehicle import Control

    w = World("town04", "short-00", seed=3, n_vehicles=30, n_pedestrians=8, events=False)
    f = w.fleet
    for _ in range(int(60 / DT_S)):
        w.step(Control(0.0, 0.0, 1.0))
        act = np.nonzero(f.active)[0]
        for lane in set(f.lane[act].tolist()):
            idx = [i for i in act if f.lane[i] == lane]
            for a_i in idx:
                for b_i in idx:
                    if a_i < b_i:
                        A = box_corners(*f.xy[a_i], f.yaw[a_i], *f.dims[a_i, :2])
                        B = box_corners(*f.xy[b_i], f.yaw[b_i], *f.dims[b_i, :2])
                        assert not convex_overlap(A, B), (lane, a_i, b_i, w.t_s)
    assert f.v[f.active].max() > 3.0      # traffic actually moved
