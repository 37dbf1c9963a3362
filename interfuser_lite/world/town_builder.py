"""The town builder: a `TownConfig` (world/towns.py, what a town is) built into a `Town` in stages -
the junction grid and its roads, the junctions with their lanes, conflicts and crosswalks, the lane
graph, then the blocks (sidewalks, buildings), zebra stripes and parked cars - and `load_town`, the
one entry point, cached per process."""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from interfuser_lite.world.geometry import wrap_angle
from interfuser_lite.world.road import CONNECTOR, LANE_WIDTH_M, LEFT, RIGHT, ROAD, STRAIGHT, Lane, RoadNetwork, bezier
from interfuser_lite.world.scene import CAR, TRUCK, ActorState, Building, StaticMap
from interfuser_lite.world.towns import (
    CROSSWALK_M,
    DIRS,
    JUNCTION_MARGIN_M,
    LIGHTS,
    NONE,
    OPPOSITE,
    SHOULDER_M,
    SIDEWALK_M,
    STOP,
    STOP_LINE_M,
    TOWN_CONFIGS,
    TOWNS,
    Approach,
    Crosswalk,
    Junction,
    Town,
    TownConfig,
    _rng,
)


def _rect(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    """Axis-aligned rectangle (4, 2) counter-clockwise."""
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


def _quad_along(p: np.ndarray, q: np.ndarray, width: float) -> np.ndarray:
    """A thin quad (4, 2) of `width` [m] centred on the segment p -> q."""
    d = q - p
    n = np.array([-d[1], d[0]]) / max(np.linalg.norm(d), 1e-9) * width / 2
    return np.array([p - n, q - n, q + n, p + n])


@dataclass
class _Grid:
    """A town's grid of junction nodes and its road widths: the first stage of `_build`."""

    block_m: float
    hw_ew: float                     # [m] half width of the east-west roads (lanes + shoulder)
    hw_ns: float                     # [m] ... of the north-south roads
    jx: float                        # [m] stop-line distance from a junction centre along x
    jy: float                        # [m] ... along y
    node_xy: dict[tuple[int, int], np.ndarray]   # grid index -> (2,) [m]
    node_id: dict[tuple[int, int], int]          # grid index -> junction id (row-major from the south)


@dataclass
class _Roads:
    """The straight roads between junctions: their lanes (the connectors follow), surfaces, paint."""

    lanes: list[Lane]
    incoming: dict[tuple, list[int]]   # (node, arm) -> ids of the lanes ending there, by index
    outgoing: dict[tuple, list[int]]   # (node, arm) -> ids of the lanes starting there
    road_polys: list[np.ndarray]
    markings: list[np.ndarray]
    segments: list[tuple]              # (p0, p1, u, right, n_lanes) per road: the kerbs of parked cars


def _build(cfg: TownConfig) -> Town:
    """The town of `cfg`, in stages; one seeded generator, drawn from in this order (junction
    control and light offsets, building lots, parked cars), so a town is the same everywhere."""
    rng = _rng("town", cfg.name, cfg.seed)
    grid = _grid(cfg)
    roads = _roads(cfg, grid)
    junctions, lane_approach, crosswalks = _junctions(cfg, grid, roads, rng)
    network = _lane_graph(roads.lanes)
    _mark_conflicts(junctions, network)
    _mark_crosswalk_hits(crosswalks, junctions, network)
    sidewalks, buildings, walk_rings, bounds = _blocks(cfg, grid, rng)
    stripes = _zebra_stripes(crosswalks)
    parked = _parked_cars(cfg, roads.segments, rng)
    static = StaticMap(roads.road_polys, sidewalks, stripes, roads.markings, buildings, bounds)
    road_lanes = [lane.lane_id for lane in roads.lanes if lane.kind == ROAD]
    return Town(cfg, network, junctions, static, parked, crosswalks, walk_rings, lane_approach, road_lanes,
                {"ew": grid.hw_ew, "ns": grid.hw_ns})


def _grid(cfg: TownConfig) -> _Grid:
    L = cfg.block_m
    hw_ew = cfg.lanes_ew * LANE_WIDTH_M + SHOULDER_M   # half width of east-west roads
    hw_ns = cfg.lanes_ns * LANE_WIDTH_M + SHOULDER_M
    node_xy = {(i, j): np.array([i * L, j * L]) for i in range(cfg.nx) for j in range(cfg.ny)}
    node_id = {k: n for n, k in enumerate(sorted(node_xy, key=lambda k: (k[1], k[0])))}
    return _Grid(L, hw_ew, hw_ns, hw_ns + JUNCTION_MARGIN_M, hw_ew + JUNCTION_MARGIN_M, node_xy, node_id)


def _roads(cfg: TownConfig, grid: _Grid) -> _Roads:
    """Lanes of every road between two neighbouring nodes (both directions), road surfaces,
    centre / divider / edge markings."""
    roads = _Roads([], {}, {}, [], [], [])
    lanes, road_id = roads.lanes, 0
    for (i, j), a in grid.node_xy.items():
        for axis, nb in (("ew", (i + 1, j)), ("ns", (i, j + 1))):
            if nb not in grid.node_xy:
                continue
            b = grid.node_xy[nb]
            n_lanes = cfg.lanes_ew if axis == "ew" else cfg.lanes_ns
            hw = grid.hw_ew if axis == "ew" else grid.hw_ns
            along = grid.jx if axis == "ew" else grid.jy
            fwd_dir, back_dir = ("E", "W") if axis == "ew" else ("N", "S")
            u = (b - a) / np.linalg.norm(b - a)
            right = np.array([u[1], -u[0]])
            p0, p1 = a + u * along, b - u * along
            for direction, (start, end), side in ((fwd_dir, (p0, p1), 1.0), (back_dir, (p1, p0), -1.0)):
                ids = []
                for k in range(n_lanes):
                    off = right * side * (k + 0.5) * LANE_WIDTH_M
                    lane = Lane(len(lanes), np.array([start + off, end + off]), ROAD, road_id=road_id,
                                direction=direction, index=k)
                    lanes.append(lane)
                    ids.append(lane.lane_id)
                start_node, end_node = ((i, j), nb) if side > 0 else (nb, (i, j))
                # arm names: traffic leaving node (i,j) eastwards uses arm "E" of it.
                roads.outgoing[(start_node, direction)] = ids
                roads.incoming[(end_node, OPPOSITE[direction])] = ids
            roads.road_polys.append(np.array([p0 - right * hw, p1 - right * hw, p1 + right * hw, p0 + right * hw]))
            roads.markings += _road_markings(p0, p1, u, right, n_lanes)
            roads.segments.append((p0, p1, u, right, n_lanes))
            road_id += 1
    return roads


def _road_markings(p0: np.ndarray, p1: np.ndarray, u: np.ndarray, right: np.ndarray, n_lanes: int) -> list:
    """Centre line, dashed lane dividers and edge lines of one road p0 -> p1, as quads."""
    out = [_quad_along(p0, p1, 0.15)]
    for side in (1.0, -1.0):
        edge = right * side * n_lanes * LANE_WIDTH_M
        out.append(_quad_along(p0 + edge, p1 + edge, 0.12))
        for k in range(1, n_lanes):
            off = right * side * k * LANE_WIDTH_M
            length = np.linalg.norm(p1 - p0)
            for t0 in np.arange(1.0, length - 3.0, 6.0):
                out.append(_quad_along(p0 + off + u * t0, p0 + off + u * (t0 + 3.0), 0.12))
    return out


def _junctions(cfg: TownConfig, grid: _Grid, roads: _Roads, rng: np.random.Generator):
    """(junctions, lane -> (junction, approach), crosswalks): per node, its arms, control,
    connectors and approaches; adds the connectors to roads.lanes, stop lines to roads.markings
    and the junction surfaces to roads.road_polys."""
    junctions: list[Junction] = []
    mix = np.asarray(cfg.control_mix, float) / np.sum(cfg.control_mix)
    lane_approach: dict[int, tuple[int, int]] = {}
    crosswalks: list[Crosswalk] = []
    for key, c in sorted(grid.node_xy.items(), key=lambda kv: grid.node_id[kv[0]]):
        arms = [arm for arm in ("E", "N", "W", "S") if (key, arm) in roads.incoming]
        control = NONE if len(arms) < 3 else (LIGHTS, STOP, NONE)[int(rng.choice(3, p=mix))]
        jn = Junction(grid.node_id[key], c.astype(float), grid.jx, grid.jy, (grid.hw_ns, grid.hw_ew), arms, control,
                      light_offset_s=float(rng.uniform(0.0, 60.0)))
        for arm in arms:
            _connect_arm(jn, key, arm, arms, roads)
            _add_approach(jn, key, arm, roads, lane_approach, stop_line=len(arms) >= 3)
        junctions.append(jn)
        roads.road_polys += _junction_surface(c, arms, grid)
        if len(arms) >= 3:
            crosswalks += _junction_crosswalks(jn, c, arms, grid)
    return junctions, lane_approach, crosswalks


def _connect_arm(jn: Junction, key: tuple, arm: str, arms: list[str], roads: _Roads) -> None:
    """Connector lanes from the lanes entering by `arm` to those leaving by every other arm."""
    lanes = roads.lanes
    h_in = DIRS[OPPOSITE[arm]]
    for arm_out in arms:
        if arm_out == arm:
            continue
        h_out = DIRS[arm_out]
        delta = float(wrap_angle(h_out - h_in))
        turn = STRAIGHT if abs(delta) < 0.1 else (LEFT if delta > 0 else RIGHT)
        ins, outs = roads.incoming[(key, arm)], roads.outgoing[(key, arm_out)]
        for k, lin in enumerate(ins):
            # lane k keeps its index; onto a wider road it may also take the extra outer lanes
            targets = {min(k, len(outs) - 1)}
            if len(outs) > len(ins):
                targets.add(k + len(outs) - len(ins))
            # turns may also end in the neighbouring lane, so every lane stays reachable
            if turn == LEFT:
                targets.add(min(k + 1, len(outs) - 1))
            elif turn == RIGHT:
                targets.add(max(min(k, len(outs) - 1) - 1, 0))
            for t_idx in sorted(targets):
                lout = outs[t_idx]
                p0, p3 = lanes[lin].points[-1], lanes[lout].points[0]
                pts = np.array([p0, p3]) if turn == STRAIGHT else bezier(p0, h_in, p3, h_out)
                con = Lane(len(lanes), pts, CONNECTOR, junction_id=jn.junction_id, turn=turn)
                lanes.append(con)
                jn.connectors.append(con.lane_id)


def _add_approach(jn: Junction, key: tuple, arm: str, roads: _Roads, lane_approach: dict,
                  stop_line: bool) -> None:
    """The approach of `arm`: the stop line across its incoming lanes' ends, the light head beside it."""
    h_in = DIRS[OPPOSITE[arm]]
    ins = roads.incoming[(key, arm)]
    right = np.array([np.cos(h_in - np.pi / 2), np.sin(h_in - np.pi / 2)])
    end = roads.lanes[ins[0]].points[-1]
    inner = end - right * 0.5 * LANE_WIDTH_M
    outer = end + right * (len(ins) - 0.5) * LANE_WIDTH_M
    head = outer + right * (0.5 * LANE_WIDTH_M + SHOULDER_M + 0.8)
    jn.approaches.append(Approach(arm, list(ins), np.array([inner, outer]), h_in, head))
    for lin in ins:
        lane_approach[lin] = (jn.junction_id, len(jn.approaches) - 1)
    if stop_line:
        roads.markings.append(_quad_along(inner, outer, STOP_LINE_M))


def _junction_surface(c: np.ndarray, arms: list[str], grid: _Grid) -> list[np.ndarray]:
    """Road surface of a junction: its core plus one rectangle per arm up to the stop lines."""
    hx, hy, jx, jy = grid.hw_ns, grid.hw_ew, grid.jx, grid.jy
    arm_box = {"E": (hx, -hy, jx, hy), "W": (-jx, -hy, -hx, hy), "N": (-hx, hy, hx, jy), "S": (-hx, -jy, hx, -hy)}
    return [_rect(c[0] - hx, c[1] - hy, c[0] + hx, c[1] + hy)] + [
        _rect(c[0] + x0, c[1] + y0, c[0] + x1, c[1] + y1) for x0, y0, x1, y1 in (arm_box[arm] for arm in arms)]


def _junction_crosswalks(jn: Junction, c: np.ndarray, arms: list[str], grid: _Grid) -> list[Crosswalk]:
    """One crosswalk across every arm of a junction, just outside its core."""
    hx, hy = grid.hw_ns, grid.hw_ew
    out = []
    for arm in arms:
        d = np.array([np.cos(DIRS[arm]), np.sin(DIRS[arm])])
        side = np.array([-d[1], d[0]])
        core = hx if arm in ("E", "W") else hy
        half_road = hy if arm in ("E", "W") else hx
        mid = c + d * (core + 0.5 + CROSSWALK_M / 2)
        a_pt, b_pt = mid - side * (half_road + 1.0), mid + side * (half_road + 1.0)
        across, along = side * half_road, d * CROSSWALK_M / 2
        poly = np.array([mid - across - along, mid - across + along,
                         mid + across + along, mid + across - along])
        out.append(Crosswalk(jn.junction_id, a_pt, b_pt, poly))
    return out


def _lane_graph(lanes: list[Lane]) -> RoadNetwork:
    """The lane graph: a connector starts at an incoming lane's end, ends at an outgoing lane's start."""
    network = RoadNetwork(lanes)
    start_of: dict[tuple, list[int]] = {}
    end_of: dict[tuple, list[int]] = {}
    for lane in lanes:
        if lane.kind == ROAD:
            start_of.setdefault(tuple(np.round(lane.points[0], 3)), []).append(lane.lane_id)
            end_of.setdefault(tuple(np.round(lane.points[-1], 3)), []).append(lane.lane_id)
    for lane in lanes:
        if lane.kind != CONNECTOR:
            continue
        for lin in end_of.get(tuple(np.round(lane.points[0], 3)), []):
            network.connect(lin, lane.lane_id)
        for lout in start_of.get(tuple(np.round(lane.points[-1], 3)), []):
            network.connect(lane.lane_id, lout)
    return network


def _mark_conflicts(junctions: list[Junction], network: RoadNetwork) -> None:
    """Connector conflicts: paths that cross or merge, from different incoming lanes."""
    for jn in junctions:
        cons = jn.connectors
        jn.conflicts = {c: set() for c in cons}
        for ia, ca in enumerate(cons):
            for cb in cons[ia + 1:]:
                la, lb = network.lanes[ca], network.lanes[cb]
                if network.predecessors(ca) == network.predecessors(cb):
                    continue   # same queue: handled by car following
                d = np.linalg.norm(la.points[::2, None, :] - lb.points[None, ::2, :], axis=-1)
                if d.min() < 2.6:
                    jn.conflicts[ca].add(cb)
                    jn.conflicts[cb].add(ca)


def _mark_crosswalk_hits(crosswalks: list[Crosswalk], junctions: list[Junction], network: RoadNetwork) -> None:
    """Crosswalk hits: where each connector crosses the crosswalks of its junction."""
    for cw in crosswalks:
        jn = junctions[cw.junction_id]
        axis = (cw.b - cw.a) / np.linalg.norm(cw.b - cw.a)
        normal = np.array([-axis[1], axis[0]])
        for cid in jn.connectors:
            lane = network.lanes[cid]
            rel = lane.points - cw.a
            u, w = rel @ axis, rel @ normal
            inside = (np.abs(w) <= CROSSWALK_M / 2 + 0.3) & (u >= 0) & (u <= np.linalg.norm(cw.b - cw.a))
            if inside.any():
                cw.lane_hits.append((cid, float(lane.s[inside].mean()), float(u[inside].mean())))


OUTER_LOT_DEPTH_M = 14.0   # [m] the row of buildings beyond the border roads


def _blocks(cfg: TownConfig, grid: _Grid, rng: np.random.Generator):
    """(sidewalks, buildings, walk rings, map bounds): the blocks between roads (a sidewalk ring,
    buildings on lots, the ring pedestrians walk) and the town's outer sidewalk and buildings."""
    sidewalks: list[np.ndarray] = []
    buildings: list[Building] = []
    walk_rings: list[np.ndarray] = []
    L, hw_ns, hw_ew = grid.block_m, grid.hw_ns, grid.hw_ew
    xs, ys = [i * L for i in range(cfg.nx)], [j * L for j in range(cfg.ny)]
    blocks = [(xs[i] + hw_ns, ys[j] + hw_ew, xs[i + 1] - hw_ns, ys[j + 1] - hw_ew)
              for j in range(cfg.ny - 1) for i in range(cfg.nx - 1)]
    sw = SIDEWALK_M
    for (x0, y0, x1, y1) in blocks:
        sidewalks += [_rect(x0, y0, x1, y0 + sw), _rect(x0, y1 - sw, x1, y1),
                      _rect(x0, y0 + sw, x0 + sw, y1 - sw), _rect(x1 - sw, y0 + sw, x1, y1 - sw)]
        m = sw / 2
        walk_rings.append(np.array([[x0 + m, y0 + m], [x1 - m, y0 + m], [x1 - m, y1 - m],
                                    [x0 + m, y1 - m], [x0 + m, y0 + m]]))
        buildings += _lots(rng, x0 + sw + 1.0, y0 + sw + 1.0, x1 - sw - 1.0, y1 - sw - 1.0, cfg.building_density)
    # the outer ring of the town: sidewalk and one row of buildings beyond the border roads
    X0, Y0, X1, Y1 = xs[0] - hw_ns, ys[0] - hw_ew, xs[-1] + hw_ns, ys[-1] + hw_ew
    sidewalks += [_rect(X0 - sw, Y0 - sw, X1 + sw, Y0), _rect(X0 - sw, Y1, X1 + sw, Y1 + sw),
                  _rect(X0 - sw, Y0, X0, Y1), _rect(X1, Y0, X1 + sw, Y1)]
    depth = OUTER_LOT_DEPTH_M
    for (bx0, by0, bx1, by1) in ((X0 - sw, Y0 - sw - 1 - depth, X1 + sw, Y0 - sw - 1),
                                 (X0 - sw, Y1 + sw + 1, X1 + sw, Y1 + sw + 1 + depth),
                                 (X0 - sw - 1 - depth, Y0 - sw, X0 - sw - 1, Y1 + sw),
                                 (X1 + sw + 1, Y0 - sw, X1 + sw + 1 + depth, Y1 + sw)):
        buildings += _lots(rng, bx0, by0, bx1, by1, cfg.building_density, ring_only=False)
    margin = sw + depth + 3.0
    return sidewalks, buildings, walk_rings, (X0 - margin, Y0 - margin, X1 + margin, Y1 + margin)


def _zebra_stripes(crosswalks: list[Crosswalk]) -> list[np.ndarray]:
    """Zebra stripes: 0.5 m bars every 1 m across the road, for every crosswalk."""
    stripes: list[np.ndarray] = []
    for cw in crosswalks:
        axis = (cw.b - cw.a) / np.linalg.norm(cw.b - cw.a)
        normal = np.array([-axis[1], axis[0]])
        length = np.linalg.norm(cw.b - cw.a)
        for t in np.arange(1.25, length - 1.0, 1.0):
            p = cw.a + axis * t
            stripes.append(np.array([p - normal * CROSSWALK_M / 2, p + axis * 0.5 - normal * CROSSWALK_M / 2,
                                     p + axis * 0.5 + normal * CROSSWALK_M / 2, p + normal * CROSSWALK_M / 2]))
    return stripes


def _parked_cars(cfg: TownConfig, segments: list[tuple], rng: np.random.Generator) -> list[ActorState]:
    """Parked cars and trucks on the shoulders, away from junctions (Poisson per 100 m, 7.5 m apart)."""
    parked: list[ActorState] = []
    pid = 100_000
    for (p0, p1, u, right, n_lanes) in segments:
        length = float(np.linalg.norm(p1 - p0))
        for side in (1.0, -1.0):
            n = rng.poisson(cfg.parked_per_100m * length / 100.0)
            spots = np.sort(rng.uniform(10.0, length - 10.0, size=n)) if length > 25 else np.zeros(0)
            last = -1e9
            heading = np.arctan2(u[1], u[0]) if side > 0 else np.arctan2(-u[1], -u[0])
            for t in spots:
                if t - last < 7.5:
                    continue
                last = t
                xy = p0 + u * t + right * side * (n_lanes * LANE_WIDTH_M + SHOULDER_M / 2)
                truck = rng.random() < 0.15
                dims = (6.5, 2.3, 2.8) if truck else (4.5, 1.9, 1.5)
                col = tuple(int(v) for v in rng.integers(40, 230, size=3))
                parked.append(ActorState(pid, TRUCK if truck else CAR, float(xy[0]), float(xy[1]), float(heading),
                                         0.0, *dims, color=col, parked=True))
                pid += 1
    return parked


def _lots(rng: np.random.Generator, x0: float, y0: float, x1: float, y1: float, density: float,
          ring_only: bool = True) -> list[Building]:
    """Buildings on a grid of lots ~18-28 m inside the rectangle; lots touching its edge only
    (when ring_only), since inner lots are hidden anyway."""
    out = []
    if x1 - x0 < 6 or y1 - y0 < 6:
        return out
    nx = max(1, int((x1 - x0) // 22))
    ny = max(1, int((y1 - y0) // 22))
    wx, wy = (x1 - x0) / nx, (y1 - y0) / ny
    gap = 1.5
    for i in range(nx):
        for j in range(ny):
            edge = i in (0, nx - 1) or j in (0, ny - 1)
            if (ring_only and not edge) or rng.random() > density:
                continue
            fp = _rect(x0 + i * wx + gap, y0 + j * wy + gap, x0 + (i + 1) * wx - gap, y0 + (j + 1) * wy - gap)
            grey = int(rng.integers(110, 200))
            col = (grey, int(grey * rng.uniform(0.85, 1.0)), int(grey * rng.uniform(0.75, 0.95)))
            out.append(Building(fp, float(rng.uniform(6.0, 24.0)), col))
    return out


@lru_cache(maxsize=None)
def load_town(name: str) -> Town:
    """The town called `name` (built once per process and cached; treat it as read-only)."""
    if name not in TOWN_CONFIGS:
        raise ValueError(f"unknown town {name!r}; choose one of {', '.join(TOWNS)}")
    return _build(TOWN_CONFIGS[name])
