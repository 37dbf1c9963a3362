"""The four adversarial events (docs/DESIGN.md section 1, after the CARLA leaderboard scenarios).

Each event is placed by its route (`routes.EventSpec`: kind, route distance s_m of the
conflict point, per-seed params) and triggered by the ego's progress along the route:

- pedestrian_from_parked: a parked car stands at the kerb just before s_m with a
  pedestrian (or cyclist) hidden in front of it; it steps out across the road when the
  ego's time to reach s_m equals the walker's time to reach the ego's lane centre.
- lead_braking: a car appears 30 m ahead of the ego on the route, cruises at ~5 m/s and
  brakes hard (6-8 m/s2) to a stop at s_m, waits 8 s, then drives on.
- red_light_runner: at a light junction, the ego's approach is held green; a car on a
  crossing approach runs its red light, timed to meet the ego at the conflict point.
- crossing_traffic: the same at an uncontrolled junction: a car does not yield.
Timing uses the ego's current speed (at least MIN_TIMING_SPEED_MPS), so a driver who
ignores the event meets it; a driver who watches has 2-4 s to react.
"""
from __future__ import annotations

import numpy as np

from interfuser_lite.world.pedestrians import Crosser
from interfuser_lite.world.road import LANE_WIDTH_M, STRAIGHT
from interfuser_lite.world.routes import (
    CROSSING_TRAFFIC,
    LEAD_BRAKING,
    PEDESTRIAN_FROM_PARKED,
    RED_LIGHT_RUNNER,
    EventSpec,
)
from interfuser_lite.world.scene import BICYCLE, CAR, PEDESTRIAN, ActorState
from interfuser_lite.world.towns import OPPOSITE, SHOULDER_M
from interfuser_lite.world.vehicle import EGO_LENGTH_M

MIN_TIMING_SPEED_MPS = 3.0    # [m/s] floor of the ego speed used to time an event
LEAD_AHEAD_M = 30.0           # [m] where the braking lead appears, ahead of the ego centre (beyond
                              #     the 20 m of the density-map labels, so labels never see it pop in)
LEAD_SPAWN_BEFORE_M = 50.0    # [m] the lead appears when the ego is this far before s_m
LEAD_HOLD_S = 8.0             # [s] the lead stays stopped this long
CROSS_TRIGGER_M = 45.0        # [m] junction events are timed when the ego is this far from the conflict
LIGHT_HOLD_S = 14.0           # [s] how long the ego's approach is held green


class Event:
    """Base: one event instance in one world. `state`: pending -> active -> done."""

    def __init__(self, spec: EventSpec, world) -> None:
        self.spec = spec
        self.state = "pending"
        self.t_trigger: float | None = None

    def update(self, world) -> None:  # pragma: no cover - overridden
        raise NotImplementedError

    def describe(self) -> dict:
        return {"kind": self.spec.kind, "s_m": round(self.spec.s_m, 1), "state": self.state,
                "t_trigger_s": self.t_trigger}


def _route_pose(route, s: float) -> tuple[int, float, np.ndarray, float]:
    """(lane id, lane s, xy (2,), heading) of the route point at route distance s [m]."""
    i = int(np.clip(np.searchsorted(route.path_s, s), 0, len(route.path) - 2))
    d = route.path[i + 1] - route.path[i]
    return int(route.path_lane[i]), float(route.path_lane_s[i]), route.path[i], float(np.arctan2(d[1], d[0]))


class PedestrianFromParked(Event):
    def __init__(self, spec: EventSpec, world) -> None:
        super().__init__(spec, world)
        net = world.town.network
        lane_id, lane_s, xy, h = _route_pose(world.route, spec.s_m)
        lane = net.lanes[lane_id]
        n_lanes = sum(1 for ln in net.lanes.values()
                      if ln.road_id == lane.road_id and ln.direction == lane.direction)
        right = np.array([np.sin(h), -np.cos(h)])
        fwd = np.array([np.cos(h), np.sin(h)])
        to_edge = (n_lanes - lane.index - 0.5) * LANE_WIDTH_M     # ego lane centre -> outer lane edge
        car_xy = xy - fwd * 3.6 + right * (to_edge + SHOULDER_M / 2)
        world.remove_parked_near(car_xy, 12.0)
        self.parked = ActorState(world.new_id(), CAR, float(car_xy[0]), float(car_xy[1]), h, 0.0, 4.5, 1.9, 1.5,
                                 color=(90, 90, 100), parked=True)
        world.parked.append(self.parked)
        kind = BICYCLE if spec.params.get("actor") == "bicycle" else PEDESTRIAN
        start = xy + right * (to_edge + 1.2)
        # walks across the whole road to the far kerb
        hw = world.town.half_widths["ew" if lane.direction in ("E", "W") else "ns"]
        lateral_centre = (lane.index + 0.5) * LANE_WIDTH_M      # ego lane centre -> road centre line
        end = xy - right * (lateral_centre + hw + 1.0)
        hits = []
        for other in net.lanes.values():
            if other.road_id != lane.road_id:
                continue
            s_o, _lat = other.local_coordinates(xy)
            p = other.position(s_o)
            hits.append((other.lane_id, s_o, float((p - start) @ (end - start) / np.linalg.norm(end - start))))
        self.crosser = Crosser(world.new_id(), start, end, float(spec.params.get("speed_mps", 1.6)), hits,
                               kind=kind, back_and_forth=False, scripted=True,
                               color=(200, 60, 60) if kind == PEDESTRIAN else (60, 160, 60))
        self.time_to_centre_s = (to_edge + 1.2 - 0.0) / self.crosser.speed_mps
        world.peds.crossers.append(self.crosser)

    def update(self, world) -> None:
        if self.state != "pending":
            if self.crosser.state == "done":
                self.state = "done"
            return
        d = self.spec.s_m - world.ego_s - 0.5 * EGO_LENGTH_M
        t_ego = d / max(world.ego.speed_mps, MIN_TIMING_SPEED_MPS)
        if (d < 40.0 and t_ego <= self.time_to_centre_s) or d < 6.0:
            self.crosser.state = "crossing"
            self.state = "active"
            self.t_trigger = world.t_s


class LeadBraking(Event):
    def __init__(self, spec: EventSpec, world) -> None:
        super().__init__(spec, world)
        self.vehicle: int | None = None
        self.stop_t: float | None = None

    def update(self, world) -> None:
        fleet = world.fleet
        if self.state == "pending":
            if world.ego_s < self.spec.s_m - LEAD_SPAWN_BEFORE_M:
                return
            s_lead = min(world.ego_s + LEAD_AHEAD_M, self.spec.s_m - 5.0)
            if s_lead - world.ego_s < 12.0:
                self.state = "done"     # the ego is already too close: skip rather than spawn on it
                return
            lane, lane_s, xy, _h = _route_pose(world.route, s_lead)
            world.clear_vehicles_near(xy, 14.0)
            k = world.route.lanes.index(lane)
            cruise = float(self.spec.params.get("cruise_mps", 5.0))
            self.vehicle = fleet.add(world.new_id(), "car", lane, lane_s, v=cruise, v0=cruise,
                                     plan=world.route.lanes[k + 1:], color=(220, 200, 40))
            self.state = "active"
            return
        if self.state != "active" or self.vehicle is None:
            return
        i = self.vehicle
        lead_s = world.route_distance_of(fleet.xy[i], hint=self.spec.s_m)
        if self.t_trigger is None and lead_s >= self.spec.s_m:
            fleet.forced_decel[i] = float(self.spec.params.get("decel_mps2", 7.0))
            self.t_trigger = world.t_s
        if self.t_trigger is not None and self.stop_t is None and fleet.v[i] <= 0.01:
            self.stop_t = world.t_s
        if self.stop_t is not None and world.t_s - self.stop_t > LEAD_HOLD_S:
            fleet.forced_decel[i] = 0.0
            self.state = "done"


class JunctionIntruder(Event):
    """A vehicle crossing the ego's junction path without right of way (runner / crossing)."""

    def __init__(self, spec: EventSpec, world) -> None:
        super().__init__(spec, world)
        route = world.route
        self.crossing = min(route.junctions, key=lambda jc: abs(jc.s_in + 6.0 - spec.s_m))
        self.vehicle: int | None = None
        self.held = False
        self.plan = self._plan(world)

    def _plan(self, world):
        """Pick the crossing approach and its straight connector; the conflict point on both paths."""
        town = world.town
        jc = self.crossing
        jn = town.junctions[jc.junction_id]
        ego_arm = jn.approaches[jc.approach].arm
        ego_con = town.network.lanes[jc.connector]
        order = ["E", "N", "W", "S"]
        k = order.index(ego_arm)
        # the ego drives towards order[k + 2]; the arm on its left lies 90 deg counter-clockwise
        left_arm, right_arm = order[(k + 3) % 4], order[(k + 1) % 4]
        prefer = [left_arm, right_arm] if self.spec.params.get("from_left", True) else [right_arm, left_arm]
        for arm in prefer:
            appr = next((a for a in jn.approaches if a.arm == arm), None)
            if appr is None:
                continue
            lane_in = appr.lanes[0]
            for con in town.network.successors(lane_in):
                c = town.network.lanes[con]
                if c.turn != STRAIGHT and OPPOSITE[arm] in jn.arms:
                    continue
                d = np.linalg.norm(c.points[:, None, :] - ego_con.points[None, :, :], axis=-1)
                if d.min() > 2.0:
                    continue
                ia, ib = np.unravel_index(np.argmin(d), d.shape)
                conflict_route_s = jc.s_in + float(ego_con.s[ib])
                return {"lane_in": lane_in, "connector": con, "conflict_s_on_con": float(c.s[ia]),
                        "conflict_route_s": conflict_route_s, "approach": jn.approaches.index(appr)}
        return None

    def update(self, world) -> None:
        if self.plan is None:
            self.state = "done"
            return
        p, jc = self.plan, self.crossing
        fleet = world.fleet
        if self.state == "pending":
            d_e = p["conflict_route_s"] - world.ego_s
            if self.spec.kind == RED_LIGHT_RUNNER and d_e < CROSS_TRIGGER_M + 40.0 and not self.held:
                # hold the ego's approach green so that it meets the runner on its green
                world.lights.force_green(jc.junction_id, jc.approach, world.t_s, world.t_s + LIGHT_HOLD_S)
                self.held = True
            if d_e > CROSS_TRIGGER_M:
                return
            if d_e < 8.0:
                self.state = "done"     # the ego is nearly there: too late to stage the event
                return
            v_i = float(self.spec.params.get("speed_mps", 8.0))
            t_e = d_e / max(world.ego.speed_mps, MIN_TIMING_SPEED_MPS)
            lane_in = world.town.network.lanes[p["lane_in"]]
            dist = v_i * t_e - p["conflict_s_on_con"]          # distance before the stop line
            s0 = float(np.clip(lane_in.length - dist, 2.0, lane_in.length - 1.0))
            # the intruder needs a free run to the junction: NPCs queued ahead of it leave the scene
            world.clear_vehicles_on([p["lane_in"], p["connector"]], s_from=s0 - 8.0)
            succ = world.town.network.successors(p["connector"])
            self.vehicle = fleet.add(world.new_id(), "car", p["lane_in"], s0, v=v_i, v0=v_i,
                                     plan=[p["connector"]] + succ[:1], ignore_rules=True, color=(200, 40, 200))
            self.state = "active"
            self.t_trigger = world.t_s
            return
        if self.state == "active" and self.vehicle is not None:
            i = self.vehicle
            if fleet.lane[i] not in (p["lane_in"], p["connector"]):
                fleet.ignore_rules[i] = False
                self.state = "done"


EVENT_TYPES = {PEDESTRIAN_FROM_PARKED: PedestrianFromParked, LEAD_BRAKING: LeadBraking,
               RED_LIGHT_RUNNER: JunctionIntruder, CROSSING_TRAFFIC: JunctionIntruder}


def make_events(world) -> list[Event]:
    return [EVENT_TYPES[spec.kind](spec, world) for spec in world.route.events]
