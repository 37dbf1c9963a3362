"""Named routes: A* over the lane graph, dense path plus sparse goal points, events.

Route names are `short-00`, `short-01`, ... (100-500 m, 2-4 junctions) and `long-00`, ...
(1-2 km, 7-14 junctions). The geometry and the placement of the adversarial events of
a route depend only on (town, name); the seed changes the event details (pedestrian or
cyclist, speeds) and, in the world, the traffic. Everything is deterministic from
(town, name, seed).

The dense path is the lane centre line every ~0.5 m (what the expert and the labels
follow). The sparse goal points (what a sensor agent is given) are downsampled from it
the way the CARLA leaderboard downsamples its GPS route: a point is kept where the road
option changes - where the route enters a junction (its stop line) and where it leaves
it - and otherwise when it lies ~50 m past the last kept point; the route's end is always
kept. Goals every 50 m alone would hide which way a junction turns.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from interfuser_lite.world.road import CONNECTOR, ROAD
from interfuser_lite.world.town_builder import load_town
from interfuser_lite.world.towns import LIGHTS, NONE, STOP, TEST_TOWNS, _rng

GOAL_SPACING_M = 50.0          # [m] the longest gap between two goal points
ROUTE_KINDS = ("short", "long")
N_ROUTES = {"short": 10, "long": 10}           # per kind, held-out town
N_ROUTES_TRAIN = {"short": 20, "long": 10}     # per kind, training towns
LENGTH_RANGE_M = {"short": (100.0, 500.0), "long": (1000.0, 2000.0)}
JUNCTION_RANGE = {"short": (2, 4), "long": (7, 14)}
START_S_M = 8.0                 # [m] the ego starts this far into the first lane

# Adversarial event kinds (after the CARLA leaderboard scenarios)
PEDESTRIAN_FROM_PARKED = "pedestrian_from_parked"   # pedestrian or cyclist behind a parked car
LEAD_BRAKING = "lead_braking"                       # the vehicle ahead brakes hard
RED_LIGHT_RUNNER = "red_light_runner"               # crosses the junction against its red
CROSSING_TRAFFIC = "crossing_traffic"               # does not yield at an uncontrolled junction
EVENT_KINDS = (PEDESTRIAN_FROM_PARKED, LEAD_BRAKING, RED_LIGHT_RUNNER, CROSSING_TRAFFIC)
EVENT_SPACING_M = 45.0          # [m] minimum route distance between two events
MAX_EVENTS = {"short": 3, "long": 8}


@dataclass
class EventSpec:
    """One adversarial event: `s_m` is the route distance of its conflict point [m]."""

    kind: str
    s_m: float
    params: dict = field(default_factory=dict)


@dataclass
class JunctionCrossing:
    """Where the route passes a junction: from its stop line (s_in) to its exit (s_out) [m]."""

    junction_id: int
    approach: int            # index into town.junctions[jid].approaches
    control: str             # LIGHTS | STOP | NONE
    connector: int           # lane id of the connector the route takes
    turn: str
    s_in: float
    s_out: float


@dataclass
class Route:
    """A route of one town. path (N, 2) [m] world; path_s (N,) [m] arc length; goal_points (M, 2)."""

    town: str
    name: str
    seed: int
    lanes: list[int]
    path: np.ndarray
    path_s: np.ndarray
    path_lane: np.ndarray          # (N,) lane id of each path point
    path_lane_s: np.ndarray        # (N,) s of each path point on its lane [m]
    goal_points: np.ndarray
    goal_s: np.ndarray             # (M,) route distance of each goal [m]
    junctions: list[JunctionCrossing]
    events: list[EventSpec]

    @property
    def length_m(self) -> float:
        return float(self.path_s[-1])

    @property
    def kind(self) -> str:
        return self.name.split("-")[0]


def route_names(town: str, kind: str) -> list[str]:
    """The route names of a town for kind "short" or "long"."""
    load_town(town)   # validates the name
    if kind not in ROUTE_KINDS:
        raise ValueError(f"unknown route kind {kind!r}; choose one of {', '.join(ROUTE_KINDS)}")
    n = (N_ROUTES if town in TEST_TOWNS else N_ROUTES_TRAIN)[kind]
    return [f"{kind}-{i:02d}" for i in range(n)]


def _dense_path(town, lanes: list[int], start_s: float, end_s: float):
    net = town.network
    pts, lane_ids, lane_s = [], [], []
    for k, lid in enumerate(lanes):
        lane = net.lanes[lid]
        keep = np.ones(len(lane.points), dtype=bool)
        if k == 0:
            keep &= lane.s >= start_s
        if k == len(lanes) - 1:
            keep &= lane.s <= end_s
        if k > 0:
            keep[0] = False   # the joint is the previous lane's last point
        pts.append(lane.points[keep])
        lane_ids.append(np.full(keep.sum(), lid))
        lane_s.append(lane.s[keep])
    path = np.concatenate(pts)
    path_s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    return path, path_s, np.concatenate(lane_ids), np.concatenate(lane_s)


def _lane_path(town, rng: np.random.Generator, kind: str) -> list[int] | None:
    net = town.network
    candidates = [lid for lid in town.road_lanes if net.lanes[lid].length > 30.0]
    start = int(rng.choice(candidates))
    n_legs = 1 if kind == "short" else int(rng.integers(2, 4))
    lanes = [start]
    for _ in range(n_legs):
        goal = int(rng.choice(candidates))
        if goal in lanes:
            return None
        try:
            leg = net.shortest_lane_path(lanes[-1], goal)
        except ValueError:
            return None
        lanes += leg[1:]
    if len(set(lanes)) != len(lanes):
        return None
    return lanes


def _place_events(town, route_lanes, path_s, path_lane, junctions, rng_geo, rng_seed) -> list[EventSpec]:
    """Candidate points: each light junction (runner), each uncontrolled junction with a
    crossing arm (crossing traffic), each long enough mid-block stretch (pedestrian /
    cyclist from behind a parked car, or lead braking); kept when EVENT_SPACING_M apart."""
    net = town.network
    cands: list[EventSpec] = []
    for jc in junctions:
        jn = town.junctions[jc.junction_id]
        if jc.control == LIGHTS:
            cands.append(EventSpec(RED_LIGHT_RUNNER, jc.s_in + 6.0))
        elif jc.control == NONE and len(jn.arms) >= 3:
            cands.append(EventSpec(CROSSING_TRAFFIC, jc.s_in + 6.0))
    mid_toggle = int(rng_geo.integers(2))
    for lid in route_lanes:
        lane = net.lanes[lid]
        if lane.kind != ROAD:
            continue
        idx = np.nonzero(path_lane == lid)[0]
        s0, s1 = path_s[idx[0]], path_s[idx[-1]]
        if s1 - s0 < 55.0 or s0 < 0.0:
            continue
        if mid_toggle % 2 == 0 and s1 - max(s0, 25.0) > 30.0:
            cands.append(EventSpec(PEDESTRIAN_FROM_PARKED, float(max(s0 + 30.0, 45.0))))
        elif s1 - s0 > 70.0:
            cands.append(EventSpec(LEAD_BRAKING, float(s0 + 50.0)))
        mid_toggle += 1
    cands.sort(key=lambda e: e.s_m)
    events: list[EventSpec] = []
    for e in cands:
        if e.s_m < 25.0 or e.s_m > path_s[-1] - 10.0:
            continue
        if events and e.s_m - events[-1].s_m < EVENT_SPACING_M:
            continue
        events.append(e)
    n_max = MAX_EVENTS["short" if path_s[-1] < 800.0 else "long"]
    if len(events) > n_max:   # spread the kept events evenly along the route
        keep = np.unique(np.round(np.linspace(0, len(events) - 1, n_max)).astype(int))
        events = [events[k] for k in keep]
    for e in events:   # per-seed details
        if e.kind == PEDESTRIAN_FROM_PARKED:
            bike = bool(rng_seed.random() < 0.4)
            e.params = {"actor": "bicycle" if bike else "pedestrian",
                        "speed_mps": float(rng_seed.uniform(3.0, 4.0) if bike else rng_seed.uniform(1.4, 2.0))}
        elif e.kind == LEAD_BRAKING:
            e.params = {"cruise_mps": float(rng_seed.uniform(4.5, 5.5)),
                        "decel_mps2": float(rng_seed.uniform(6.0, 8.0))}
        else:
            e.params = {"speed_mps": float(rng_seed.uniform(7.0, 9.0)), "from_left": bool(rng_seed.random() < 0.5)}
    return events


def goal_distances(length_m: float, junctions: list[JunctionCrossing]) -> np.ndarray:
    """(M,) route distances of the sparse goal points [m], increasing, the last = length_m.

    The leaderboard's rule (its route downsampling): keep each point where the road option
    changes - here the entry (s_in, the stop line) and the exit (s_out) of every junction
    the route crosses - and the end of the route; between two kept points further apart
    than GOAL_SPACING_M, add evenly spaced ones so that no gap exceeds it (so the gaps of a
    long straight are 25-50 m, never a sliver).
    """
    anchors = sorted({float(s) for jc in junctions for s in (jc.s_in, jc.s_out) if 0.0 < s < length_m - 1.0})
    anchors.append(float(length_m))
    goals, last = [], 0.0
    for anchor in anchors:
        n_gaps = int(np.ceil((anchor - last) / GOAL_SPACING_M - 1e-9))
        goals.extend(last + (anchor - last) * np.arange(1, n_gaps) / n_gaps)
        goals.append(anchor)
        last = anchor
    return np.asarray(goals, dtype=np.float64)


def _goal_indices(path_s: np.ndarray, junctions: list[JunctionCrossing]) -> np.ndarray:
    """Indices into the dense path of the goal points (see goal_distances)."""
    idx = np.searchsorted(path_s, goal_distances(float(path_s[-1]), junctions)).clip(0, len(path_s) - 1)
    return np.unique(idx)   # sorted; a point is never a goal twice


def make_route(town: str, name: str, seed: int = 0) -> Route:
    """The route `name` of `town` ("short-03", "long-00", ...). Deterministic in (town, name, seed)."""
    t = load_town(town)
    m = re.fullmatch(r"(short|long)-(\d+)", name)
    valid = route_names(town, "short") + route_names(town, "long")
    if not m or name not in valid:
        raise ValueError(f"unknown route {name!r} for {town}; choose one of {', '.join(valid)}")
    kind = m.group(1)
    rng = _rng("route", town, name)
    lo, hi = LENGTH_RANGE_M[kind]
    jlo, jhi = JUNCTION_RANGE[kind]
    net = t.network
    for _attempt in range(2000):
        lanes = _lane_path(t, rng, kind)
        if lanes is None:
            continue
        end_s = 0.6 * net.lanes[lanes[-1]].length
        length = sum(net.lanes[lid].length for lid in lanes[:-1]) - START_S_M + end_s
        n_j = sum(net.lanes[lid].kind == CONNECTOR for lid in lanes)
        if lo <= length <= hi and jlo <= n_j <= jhi:
            break
    else:  # pragma: no cover - the configs always admit routes
        raise RuntimeError(f"could not build route {name} in {town}")
    path, path_s, path_lane, path_lane_s = _dense_path(t, lanes, START_S_M, end_s)
    junctions = []
    for k, lid in enumerate(lanes):
        lane = net.lanes[lid]
        if lane.kind != CONNECTOR:
            continue
        idx = np.nonzero(path_lane == lid)[0]
        s_in = float(path_s[max(idx[0] - 1, 0)])
        jid, appr = t.lane_approach[lanes[k - 1]]
        junctions.append(JunctionCrossing(jid, appr, t.junctions[jid].control, lid, lane.turn, s_in,
                                          float(path_s[idx[-1]])))
    goal_idx = _goal_indices(path_s, junctions)
    rng_seed = _rng("route-seed", town, name, int(seed))
    events = _place_events(t, lanes, path_s, path_lane, junctions, rng, rng_seed)
    return Route(town, name, int(seed), lanes, path, path_s, path_lane, path_lane_s, path[goal_idx],
                 path_s[goal_idx], junctions, events)


__all__ = ["Route", "EventSpec", "JunctionCrossing", "route_names", "make_route", "goal_distances", "EVENT_KINDS",
           "PEDESTRIAN_FROM_PARKED", "LEAD_BRAKING", "RED_LIGHT_RUNNER", "CROSSING_TRAFFIC", "STOP"]
