"""The minitown world: one route in one town, stepped at 20 Hz.

    world = World("town05", "short-00", seed=0)
    while not world.done:
        world.step(agent.run_step(observation_from(world.scene())))

Each `step(control)` moves the ego (kinematic bicycle, `vehicle.py`), then the NPC
vehicles (IDM, `traffic.py`), the pedestrians (`pedestrians.py`), the adversarial
events (`scenarios.py`), and checks the infractions (`infractions.py`). `scene()`
returns the `Scene` snapshot that sensors, labels and privileged agents read.
Everything is deterministic given (town, route, seed): one numpy Generator seeded by
a stable hash of the three drives every random choice.
"""
from __future__ import annotations

import numpy as np

from interfuser_lite.world.geometry import box_corners
from interfuser_lite.world.infractions import COMPLETION_TOLERANCE_M, TIMEOUT_BASE_S, TIMEOUT_PER_M_S, InfractionTracker
from interfuser_lite.world.lights import LightSystem
from interfuser_lite.world.metrics import route_scores
from interfuser_lite.world.pedestrians import Crosser, Pedestrians
from interfuser_lite.world.road import CONNECTOR
from interfuser_lite.world.routes import Route, make_route
from interfuser_lite.world.scenarios import make_events
from interfuser_lite.world.scene import CAR, PEDESTRIAN, ActorState, EgoTraffic, Scene, StopSign, TrafficLightHead
from interfuser_lite.world.town_builder import load_town
from interfuser_lite.world.towns import LIGHTS, STOP, Town, _rng
from interfuser_lite.world.traffic import CLAIM_TIME_S, Obstacle, spawn_fleet
from interfuser_lite.world.vehicle import (
    DT_S,
    EGO_HEIGHT_M,
    EGO_LENGTH_M,
    EGO_WIDTH_M,
    BicycleState,
    Control,
    bicycle_step,
)
from interfuser_lite.world.weather import get_weather

LIGHT_AHEAD_M = 50.0       # [m] EgoTraffic reports the next light within this route distance
STOP_AHEAD_M = 30.0        # [m] ... and the next stop sign
EGO_ID = 0
EGO_COLOR = (250, 205, 30)
PROGRESS_WINDOW = 80       # path points searched ahead of the last progress index (~40 m)


class World:
    """One route of one town. town, route: names (or built `Town` / `Route` objects).

    events: stage the route's adversarial events (default True).
    n_vehicles / n_pedestrians: override the town's NPC counts (None: the town config's).
    """

    def __init__(self, town: str | Town, route: str | Route, seed: int = 0, weather: str = "clear_noon",
                 events: bool = True, n_vehicles: int | None = None, n_pedestrians: int | None = None):
        self.town = load_town(town) if isinstance(town, str) else town
        self.route = make_route(self.town.name, route, seed) if isinstance(route, str) else route
        self.seed = int(seed)
        get_weather(weather)   # validates
        self.weather = weather
        self.rng = _rng("world", self.town.name, self.route.name, self.seed)
        self.t_s = 0.0
        self.steps = 0
        p0, p1 = self.route.path[0], self.route.path[1]
        self.ego = BicycleState(float(p0[0]), float(p0[1]), float(np.arctan2(*(p1 - p0)[::-1])), 0.0)
        self.ego_idx = 0
        self.ego_s = 0.0
        self.ego_lateral_m = 0.0
        self.lights = LightSystem(self.town.junctions)
        self.parked: list[ActorState] = list(self.town.parked)
        cfg = self.town.config
        nv = cfg.npc_vehicles if n_vehicles is None else int(n_vehicles)
        npd = cfg.npc_pedestrians if n_pedestrians is None else int(n_pedestrians)
        keep_clear = [self.route.path[i] for i in range(0, min(len(self.route.path), 100), 20)]
        self.fleet = spawn_fleet(self.town, self.rng, nv, keep_clear)
        self.peds = Pedestrians(self.town.walk_rings, self.rng)
        self._next_id = 200_000
        n_cross = npd // 4 if self.town.crosswalks else 0
        for k in range(npd - n_cross):
            self.peds.add_walker(1000 + k)
        for k in range(n_cross):
            cw = self.town.crosswalks[int(self.rng.integers(len(self.town.crosswalks)))]
            self.peds.crossers.append(Crosser(1000 + npd - n_cross + k, cw.a.copy(), cw.b.copy(),
                                              float(self.rng.uniform(1.0, 1.5)), list(cw.lane_hits),
                                              wait_s=float(self.rng.uniform(0.0, 10.0)),
                                              color=tuple(int(c) for c in self.rng.integers(30, 230, size=3))))
        self.events = make_events(self) if events else []
        self.tracker = InfractionTracker(self.route.length_m,
                                         TIMEOUT_BASE_S + TIMEOUT_PER_M_S * self.route.length_m)
        self._build_static()

    # ---- helpers used by scenarios ----------------------------------------------
    def new_id(self) -> int:
        self._next_id += 1
        return self._next_id

    def remove_parked_near(self, xy: np.ndarray, radius_m: float) -> None:
        self.parked = [p for p in self.parked if np.hypot(p.x - xy[0], p.y - xy[1]) > radius_m]
        self._parked_arrays()

    def clear_vehicles_near(self, xy: np.ndarray, radius_m: float) -> None:
        for i in np.nonzero(self.fleet.active)[0]:
            if np.linalg.norm(self.fleet.xy[i] - xy) < radius_m:
                self.fleet.remove(int(i))

    def clear_vehicles_on(self, lanes: list[int], s_from: float = 0.0) -> None:
        """Remove NPCs on lanes[0] beyond s_from and anywhere on the other lanes."""
        for i in np.nonzero(self.fleet.active)[0]:
            lane = int(self.fleet.lane[i])
            if (lane == lanes[0] and self.fleet.s[i] >= s_from) or lane in lanes[1:]:
                self.fleet.remove(int(i))

    def route_distance_of(self, xy: np.ndarray, hint: float | None = None, window_m: float = 80.0) -> float:
        """Route distance [m] of the path point nearest to xy (searched within window of hint)."""
        path, s = self.route.path, self.route.path_s
        lo, hi = 0, len(path)
        if hint is not None:
            lo, hi = np.searchsorted(s, [hint - window_m, hint + window_m])
        i = lo + int(np.argmin(((path[lo:hi] - xy) ** 2).sum(1)))
        return float(s[i])

    def _parked_arrays(self) -> None:
        self._parked_xy = np.array([[p.x, p.y] for p in self.parked]).reshape(-1, 2)

    def _build_static(self) -> None:
        self._parked_arrays()
        self._building_aabbs = np.array([[*b.footprint.min(0), *b.footprint.max(0)]
                                         for b in self.town.static.buildings]).reshape(-1, 4)
        self._jn_centre = np.array([j.center for j in self.town.junctions])
        self._jn_half = np.array([j.core_half for j in self.town.junctions])
        self._heads = []   # (junction, approach, head)
        self._signs = []
        for jn in self.town.junctions:
            for a, ap in enumerate(jn.approaches):
                if jn.control == LIGHTS:
                    head = TrafficLightHead(jn.junction_id * 10 + a, float(ap.head_xy[0]), float(ap.head_xy[1]),
                                            ap.heading_rad + np.pi, "red", stop_line=ap.stop_line)
                    self._heads.append((jn.junction_id, a, head))
                elif jn.control == STOP:
                    self._signs.append(StopSign(jn.junction_id * 10 + a, float(ap.head_xy[0]), float(ap.head_xy[1]),
                                                ap.heading_rad + np.pi, stop_line=ap.stop_line))

    # ---- stepping -----------------------------------------------------------------
    @property
    def done(self) -> bool:
        return self.tracker.end_reason is not None

    def _update_progress(self) -> None:
        path = self.route.path
        lo = max(self.ego_idx - 4, 0)
        hi = min(self.ego_idx + PROGRESS_WINDOW, len(path))
        d2 = ((path[lo:hi] - np.array([self.ego.x, self.ego.y])) ** 2).sum(1)
        k = int(np.argmin(d2))
        self.ego_idx = max(self.ego_idx, lo + k)
        self.ego_s = float(self.route.path_s[self.ego_idx])
        self.ego_lateral_m = float(np.sqrt(d2[k]))

    def ego_claim(self) -> tuple[int, int] | None:
        """(junction, connector) the ego occupies or is about to enter, for NPC right of way."""
        front = self.ego_s + 0.5 * EGO_LENGTH_M
        v = self.ego.speed_mps
        for jc in self.route.junctions:
            if jc.s_in - max(3.0, v * CLAIM_TIME_S) <= front and self.ego_s - 0.5 * EGO_LENGTH_M <= jc.s_out:
                if v > 0.5 or front > jc.s_in:
                    return jc.junction_id, jc.connector
        return None

    def _occupancy(self) -> dict[int, list[Obstacle]]:
        occ: dict[int, list[Obstacle]] = {}
        self.fleet.register(occ)
        self.peds.register(occ)
        if self.ego_lateral_m < 2.5:
            lane = int(self.route.path_lane[self.ego_idx])
            ob = Obstacle(float(self.route.path_lane_s[self.ego_idx]), self.ego.speed_mps, 0.5 * EGO_LENGTH_M, -1)
            occ.setdefault(lane, []).append(ob)
            if ob.s < 6.0 and self.town.network.lanes[lane].kind == CONNECTOR:
                for sib in self.fleet.town_siblings(lane):
                    occ.setdefault(sib, []).append(ob)
        return occ

    def step(self, control: Control) -> None:
        """Advance the world by DT_S = 1/20 s under the ego's control."""
        if self.done:
            raise RuntimeError("the route has ended; create a new World to drive again")
        hl = 0.5 * EGO_LENGTH_M
        front_prev = self.ego_s + hl
        old_xy = np.array([self.ego.x, self.ego.y])
        self.ego = bicycle_step(self.ego, control, DT_S)
        ego_xy = np.array([self.ego.x, self.ego.y])
        self._update_progress()
        self.t_s = round(self.t_s + DT_S, 6)
        self.steps += 1
        self.fleet.step(DT_S, self.t_s, self.lights, self._occupancy(), self.ego_claim())
        act = self.fleet.active
        movers_xy = np.vstack([self.fleet.xy[act], ego_xy[None]])
        movers_v = np.append(self.fleet.v[act], self.ego.speed_mps)
        self.peds.step(DT_S, movers_xy, movers_v)
        for ev in self.events:
            ev.update(self)
        # infractions
        ego_box = box_corners(self.ego.x, self.ego.y, self.ego.yaw_rad, EGO_LENGTH_M, EGO_WIDTH_M)
        self.tracker.check_collisions(self.t_s, ego_box, ego_xy, self._near_actors(ego_xy, 8.0),
                                      self.town.static.buildings, self._building_aabbs)
        self.tracker.check_traffic_rules(self.t_s, ego_xy, front_prev, self.ego_s + hl, self.ego.speed_mps,
                                         self.route.junctions, self._crossing_light)
        remaining = self.route.length_m - self.ego_s
        self.tracker.check_progress(self.t_s, ego_xy, float(np.linalg.norm(ego_xy - old_xy)), self.ego_lateral_m,
                                    self.ego.speed_mps, DT_S, remaining)

    def _crossing_light(self, jc) -> str:
        return self.lights.state(jc.junction_id, jc.approach, self.t_s)

    def _near_actors(self, xy: np.ndarray, radius_m: float) -> list[ActorState]:
        """ActorStates of every other actor within radius_m (box centres, Chebyshev) of xy."""
        out = []
        f = self.fleet
        for i in np.nonzero(f.active & (np.abs(f.xy - xy).max(axis=1) < radius_m))[0] if len(f) else []:
            L, W, H = f.dims[i]
            out.append(ActorState(f.ids[i], "car" if f.types[i] != "bicycle" else "bicycle", float(f.xy[i, 0]),
                                  float(f.xy[i, 1]), float(f.yaw[i]), float(f.v[i]), float(L), float(W), float(H)))
        if len(self._parked_xy):
            for i in np.nonzero(np.abs(self._parked_xy - xy).max(axis=1) < radius_m)[0]:
                out.append(self.parked[i])
        wxy, wyaw = self.peds.walker_poses()
        for k in np.nonzero(np.abs(wxy - xy).max(axis=1) < radius_m)[0] if len(wxy) else []:
            out.append(ActorState(self.peds.w_ids[k], PEDESTRIAN, float(wxy[k, 0]), float(wxy[k, 1]), float(wyaw[k]),
                                  0.0, 0.6, 0.6, 1.75))
        for c in self.peds.crossers:
            p, h = c.xy_yaw()
            if np.abs(p - xy).max() < radius_m:
                L, W, H = (1.8, 0.7, 1.6) if c.kind == "bicycle" else (0.6, 0.6, 1.75)
                out.append(ActorState(c.actor_id, c.kind, float(p[0]), float(p[1]), h, 0.0, L, W, H))
        return out

    # ---- reading ------------------------------------------------------------------
    def ego_traffic(self) -> EgoTraffic:
        front = self.ego_s + 0.5 * EGO_LENGTH_M
        light_state, light_d = None, float("inf")
        stop_ahead, stop_d = False, float("inf")
        for k, jc in enumerate(self.route.junctions):
            if jc.s_in < front:
                continue
            d = jc.s_in - self.ego_s
            if jc.control == LIGHTS and light_state is None and d <= LIGHT_AHEAD_M:
                light_state, light_d = self._crossing_light(jc), d
            if jc.control == STOP and not stop_ahead and d <= STOP_AHEAD_M and not self.tracker.stop_served(k):
                stop_ahead, stop_d = True, d
            if d > LIGHT_AHEAD_M:
                break
        xy = np.array([self.ego.x, self.ego.y])
        in_j = bool(np.any(np.all(np.abs(self._jn_centre - xy) <= self._jn_half, axis=1)))
        return EgoTraffic(light_state, light_d, stop_ahead, stop_d, in_j)

    def ego_state(self) -> ActorState:
        e = self.ego
        return ActorState(EGO_ID, CAR, e.x, e.y, e.yaw_rad, e.speed_mps, EGO_LENGTH_M, EGO_WIDTH_M, EGO_HEIGHT_M,
                          color=EGO_COLOR)

    def actors(self) -> list[ActorState]:
        """Every actor but the ego: NPC vehicles, pedestrians, scripted actors, parked cars."""
        return self.fleet.actor_states() + self.peds.actor_states() + list(self.parked)

    def scene(self) -> Scene:
        """The snapshot of the world now (see `world/scene.py`)."""
        lights = []
        for jid, a, head in self._heads:
            head.state = self.lights.state(jid, a, self.t_s)
            lights.append(TrafficLightHead(head.light_id, head.x, head.y, head.facing_yaw_rad, head.state,
                                           head.pole_height, head.stop_line))
        goals = self.route.goal_points[self.route.goal_s > self.ego_s]
        if len(goals) == 0:
            goals = self.route.goal_points[-1:]
        return Scene(self.t_s, self.ego_state(), self.actors(), lights, list(self._signs), self.town.static,
                     self.weather, self.ego_traffic(), self.route.path[self.ego_idx:], goals)

    def metrics(self) -> dict:
        """RC, IS, DS and the event list of the route so far (final once `done`)."""
        completed = min(self.ego_s + (COMPLETION_TOLERANCE_M if self.tracker.end_reason == "route_completed" else 0.0),
                        self.route.length_m)
        events = [e.to_dict() for e in self.tracker.events]
        scores = route_scores([e["kind"] for e in events], completed, self.route.length_m, self.tracker.outside_m)
        return {"town": self.town.name, "route": self.route.name, "seed": self.seed, "weather": self.weather,
                **scores, "completed_m": completed, "route_length_m": self.route.length_m,
                "driven_m": self.tracker.driven_m, "duration_s": self.t_s, "end_reason": self.tracker.end_reason,
                "events": events, "adversarial_events": [ev.describe() for ev in self.events]}
