"""Lanes and the lane graph.

A lane is a centre-line polyline resampled at a uniform step, with a local frame
(longitudinal s along the lane from its start [m], lateral offset to the left [m]),
after HighwayEnv's `AbstractLane.position / local_coordinates`. Road lanes run between
junctions; connector lanes run through a junction (straight, left or right) as smooth
cubic Bezier curves. The lane graph is a networkx DiGraph over lane ids whose edges are
"drives into"; routes are A* searches over it (`shortest_lane_path`).

All coordinates are in the world frame of `world/geometry.py`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import networkx as nx
import numpy as np

LANE_WIDTH_M = 3.5        # [m] every lane
SAMPLE_M = 0.5            # [m] nominal spacing of a lane's resampled centre line
ROAD, CONNECTOR = "road", "connector"
STRAIGHT, LEFT, RIGHT = "straight", "left", "right"


def resample_polyline(points: np.ndarray, step_m: float = SAMPLE_M) -> np.ndarray:
    """points: (N, 2) [m]. Returns (M, 2) [m] with equal spacing close to step_m, ends kept."""
    points = np.asarray(points, dtype=np.float64)
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(1, int(round(s[-1] / step_m)))
    s_new = np.linspace(0.0, s[-1], n + 1)
    return np.stack([np.interp(s_new, s, points[:, 0]), np.interp(s_new, s, points[:, 1])], axis=1)


def bezier(p0: np.ndarray, h0: float, p3: np.ndarray, h3: float, n: int = 60) -> np.ndarray:
    """A cubic Bezier from p0 leaving with heading h0 to p3 arriving with heading h3; (n, 2) [m].

    The control arms are 0.4 of the chord, close to a circular arc for a quarter turn
    (the ideal arc factor is 0.552 of the radius = 0.39 of the chord).
    """
    p0, p3 = np.asarray(p0, float), np.asarray(p3, float)
    d = 0.4 * np.linalg.norm(p3 - p0)
    p1 = p0 + d * np.array([np.cos(h0), np.sin(h0)])
    p2 = p3 - d * np.array([np.cos(h3), np.sin(h3)])
    t = np.linspace(0.0, 1.0, n)[:, None]
    return (1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * p1 + 3 * (1 - t) * t**2 * p2 + t**3 * p3


@dataclass
class Lane:
    """One lane: centre line (N, 2) [m] world sampled every `ds` metres.

    kind: ROAD (between junctions) or CONNECTOR (inside junction `junction_id`).
    turn: for connectors, STRAIGHT / LEFT / RIGHT. road_id/direction/index: for road
    lanes, the road segment, its travel direction ("E", "N", "W", "S") and the lane
    index from the centre line (0 = innermost).
    """

    lane_id: int
    points: np.ndarray
    kind: str
    junction_id: int | None = None
    turn: str | None = None
    road_id: int | None = None
    direction: str | None = None
    index: int = 0
    width: float = LANE_WIDTH_M
    s: np.ndarray = field(init=False, repr=False)
    headings: np.ndarray = field(init=False, repr=False)
    ds: float = field(init=False)
    length: float = field(init=False)

    def __post_init__(self) -> None:
        self.points = resample_polyline(self.points)
        seg = np.diff(self.points, axis=0)
        self.ds = float(np.linalg.norm(seg, axis=1).mean())
        self.length = self.ds * (len(self.points) - 1)
        self.s = np.arange(len(self.points)) * self.ds
        h = np.arctan2(seg[:, 1], seg[:, 0])
        self.headings = np.concatenate([h, h[-1:]])

    def position(self, s: float, lateral: float = 0.0) -> np.ndarray:
        """World (2,) [m] of the point at longitudinal s [m] and lateral offset (left +) [m]."""
        x = np.interp(s, self.s, self.points[:, 0])
        y = np.interp(s, self.s, self.points[:, 1])
        h = self.heading_at(s)
        return np.array([x - lateral * np.sin(h), y + lateral * np.cos(h)])

    def heading_at(self, s: float) -> float:
        """Heading [rad] world of the centre line at s [m] (piecewise constant per segment)."""
        i = int(np.clip(s / self.ds, 0, len(self.points) - 2))
        return float(self.headings[i])

    def local_coordinates(self, xy: np.ndarray) -> tuple[float, float]:
        """(s, lateral) [m] of a world point (2,): projection on the nearest segment."""
        xy = np.asarray(xy, float)
        a, b = self.points[:-1], self.points[1:]
        ab = b - a
        t = np.clip(((xy - a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-12), 0.0, 1.0)
        proj = a + t[:, None] * ab
        i = int(np.argmin(((proj - xy) ** 2).sum(1)))
        d = xy - proj[i]
        h = self.headings[i]
        return float(self.s[i] + t[i] * self.ds), float(-d[0] * np.sin(h) + d[1] * np.cos(h))


class RoadNetwork:
    """Lanes plus the lane graph (networkx DiGraph: lane -> lanes it drives into).

    Also packs every lane's samples into one array so that many actors can be placed
    on their lanes in one vectorised lookup (`positions`).
    """

    def __init__(self, lanes: list[Lane]):
        self.lanes: dict[int, Lane] = {lane.lane_id: lane for lane in lanes}
        self.graph = nx.DiGraph()
        for lane in lanes:
            self.graph.add_node(lane.lane_id, length=lane.length)
        n_max = max(self.lanes) + 1
        self._offset = np.zeros(n_max, dtype=np.int64)
        self._n = np.zeros(n_max, dtype=np.int64)
        self._ds = np.ones(n_max)
        self._length = np.zeros(n_max)
        chunks, off = [], 0
        for lid in sorted(self.lanes):
            lane = self.lanes[lid]
            self._offset[lid], self._n[lid], self._ds[lid] = off, len(lane.points), lane.ds
            self._length[lid] = lane.length
            chunks.append(lane.points)
            off += len(lane.points)
        self._points = np.concatenate(chunks)
        self._headings = np.concatenate([self.lanes[lid].headings for lid in sorted(self.lanes)])

    def connect(self, a: int, b: int) -> None:
        """Lane a drives into lane b (a's end meets b's start)."""
        self.graph.add_edge(a, b, weight=self.lanes[b].length)

    def successors(self, lane_id: int) -> list[int]:
        return sorted(self.graph.successors(lane_id))

    def predecessors(self, lane_id: int) -> list[int]:
        return sorted(self.graph.predecessors(lane_id))

    def lane_length(self, lane_ids: np.ndarray) -> np.ndarray:
        return self._length[lane_ids]

    def positions(self, lane_ids: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Vectorised placement. lane_ids, s: (K,). Returns xy (K, 2) [m] world and yaw (K,) [rad]."""
        f = np.clip(s / self._ds[lane_ids], 0.0, self._n[lane_ids] - 1 - 1e-9)
        i0 = np.floor(f).astype(np.int64)
        frac = (f - i0)[:, None]
        g = self._offset[lane_ids] + i0
        g1 = np.minimum(g + 1, self._offset[lane_ids] + self._n[lane_ids] - 1)
        xy = self._points[g] * (1 - frac) + self._points[g1] * frac
        return xy, self._headings[g]

    def shortest_lane_path(self, start: int, goal: int) -> list[int]:
        """A* over the lane graph; heuristic = straight-line distance between lane ends [m].

        Raises ValueError when the goal lane cannot be reached from the start lane.
        """
        goal_xy = self.lanes[goal].points[-1]

        def h(u: int, _v: int) -> float:
            return float(np.linalg.norm(self.lanes[u].points[-1] - goal_xy))

        try:
            return nx.astar_path(self.graph, start, goal, heuristic=h, weight="weight")
        except nx.NetworkXNoPath:
            raise ValueError(f"lane {goal} is not reachable from lane {start}") from None
