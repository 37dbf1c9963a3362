"""Infractions as the CARLA leaderboard 1.0 defines them, checked once per world step.

Penalised (multiplied into the infraction score):
- collision_pedestrian x0.50, collision_vehicle x0.60 (cars, trucks, bicycles),
  collision_static x0.65 (buildings and parked cars), red_light x0.70, stop_sign x0.80;
- outside_route_lanes x(1 - pct/100), pct = % of the route length driven with the
  ego centre more than half a lane plus OUTSIDE_MARGIN_M from the route's centre line.
Route-ending (no penalty): route_deviation (farther than ROUTE_DEVIATION_M from the
route), agent_blocked (slower than BLOCKED_SPEED_MPS for BLOCKED_S), route_timeout.

A collision with the same object counts once per contact: a new event needs
COLLISION_REPEAT_S without contact with it (the leaderboard's 5 s repeat window).
A red light is run when the ego's front bumper crosses the stop line of a red
approach on its route; a stop sign is run when the front crosses the line without
a full stop (speed < STOPPED_MPS) with the front within STOP_ZONE_M before it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from interfuser_lite.world.geometry import box_corners, convex_overlap
from interfuser_lite.world.road import LANE_WIDTH_M
from interfuser_lite.world.scene import PEDESTRIAN, RED

COLLISION_PEDESTRIAN, COLLISION_VEHICLE, COLLISION_STATIC = ("collision_pedestrian", "collision_vehicle",
                                                              "collision_static")
RED_LIGHT, STOP_SIGN, OUTSIDE_LANES = "red_light", "stop_sign", "outside_route_lanes"
ROUTE_DEVIATION, AGENT_BLOCKED, ROUTE_TIMEOUT, ROUTE_COMPLETED = ("route_deviation", "agent_blocked",
                                                                  "route_timeout", "route_completed")
PENALTY = {COLLISION_PEDESTRIAN: 0.50, COLLISION_VEHICLE: 0.60, COLLISION_STATIC: 0.65,
           RED_LIGHT: 0.70, STOP_SIGN: 0.80}
ENDING = (ROUTE_DEVIATION, AGENT_BLOCKED, ROUTE_TIMEOUT)

COLLISION_REPEAT_S = 5.0      # [s]
ROUTE_DEVIATION_M = 15.0      # [m] (the leaderboard uses 30 m in CARLA's larger towns)
OUTSIDE_MARGIN_M = 0.5        # [m] beyond half a lane
BLOCKED_SPEED_MPS = 0.1       # [m/s]
BLOCKED_S = 90.0              # [s] as ActorSpeedAboveThresholdTest
TIMEOUT_BASE_S = 60.0         # [s] route timeout = base + per metre x length
TIMEOUT_PER_M_S = 0.6         # [s/m] (the leaderboard: 8 s + 0.4 s/m; our lights cycle per approach)
STOPPED_MPS = 0.1             # [m/s] a full stop
STOP_ZONE_M = 6.0             # [m]
COMPLETION_TOLERANCE_M = 3.0  # [m] the route is done within this of its end


@dataclass
class InfractionEvent:
    kind: str
    t_s: float
    x: float
    y: float
    detail: str = ""

    def to_dict(self) -> dict:
        return {"kind": self.kind, "t_s": round(self.t_s, 2), "x": round(self.x, 2), "y": round(self.y, 2),
                "detail": self.detail}


@dataclass
class InfractionTracker:
    """Accumulates the events of one route; `end_reason` is set when the route ends."""

    route_length_m: float
    timeout_s: float
    events: list[InfractionEvent] = field(default_factory=list)
    outside_m: float = 0.0
    driven_m: float = 0.0
    slow_s: float = 0.0
    end_reason: str | None = None
    _last_contact: dict = field(default_factory=dict)
    _stopped_at: set = field(default_factory=set)

    def _add(self, kind: str, t_s: float, xy: np.ndarray, detail: str = "") -> None:
        self.events.append(InfractionEvent(kind, t_s, float(xy[0]), float(xy[1]), detail))

    def check_collisions(self, t_s: float, ego_box: np.ndarray, ego_xy: np.ndarray, actors, buildings,
                         building_aabbs: np.ndarray) -> None:
        """ego_box (4, 2) [m]; actors: ActorStates; buildings with (B, 4) AABBs [xmin, ymin, xmax, ymax]."""
        hits = []
        for a in actors:
            if abs(a.x - ego_xy[0]) > 8.0 or abs(a.y - ego_xy[1]) > 8.0:
                continue
            if convex_overlap(ego_box, box_corners(a.x, a.y, a.yaw_rad, a.length, a.width)):
                kind = (COLLISION_STATIC if a.parked else COLLISION_PEDESTRIAN if a.kind == PEDESTRIAN
                        else COLLISION_VEHICLE)
                hits.append((("actor", a.actor_id), kind, f"{a.kind} {a.actor_id}"))
        if len(building_aabbs):
            lo, hi = ego_box.min(0), ego_box.max(0)
            near = np.nonzero((building_aabbs[:, 0] <= hi[0]) & (building_aabbs[:, 2] >= lo[0]) &
                              (building_aabbs[:, 1] <= hi[1]) & (building_aabbs[:, 3] >= lo[1]))[0]
            for b in near:
                if convex_overlap(ego_box, buildings[b].footprint):
                    hits.append((("building", int(b)), COLLISION_STATIC, f"building {int(b)}"))
        for key, kind, detail in hits:
            last = self._last_contact.get(key)
            if last is None or t_s - last > COLLISION_REPEAT_S:
                self._add(kind, t_s, ego_xy, detail)
            self._last_contact[key] = t_s

    def check_traffic_rules(self, t_s: float, ego_xy: np.ndarray, front_prev: float, front_now: float,
                            speed_mps: float, crossings, light_state_of) -> None:
        """front_prev/front_now: route distance of the front bumper before and after the step [m]."""
        for k, jc in enumerate(crossings):
            if jc.control == "stop" and 0.0 <= jc.s_in - front_now <= STOP_ZONE_M and speed_mps < STOPPED_MPS:
                self._stopped_at.add(k)
            if front_prev < jc.s_in <= front_now:
                if jc.control == "lights" and light_state_of(jc) == RED:
                    self._add(RED_LIGHT, t_s, ego_xy, f"junction {jc.junction_id}")
                elif jc.control == "stop" and k not in self._stopped_at:
                    self._add(STOP_SIGN, t_s, ego_xy, f"junction {jc.junction_id}")

    def stop_served(self, k: int) -> bool:
        return k in self._stopped_at

    def check_progress(self, t_s: float, ego_xy: np.ndarray, step_m: float, lateral_m: float, speed_mps: float,
                       dt_s: float, remaining_m: float) -> None:
        """Outside-lanes distance, and the route-ending conditions."""
        self.driven_m += step_m
        if lateral_m > 0.5 * LANE_WIDTH_M + OUTSIDE_MARGIN_M:
            self.outside_m += step_m
        self.slow_s = self.slow_s + dt_s if speed_mps < BLOCKED_SPEED_MPS else 0.0
        if self.end_reason is not None:
            return
        if remaining_m <= COMPLETION_TOLERANCE_M:
            self.end_reason = ROUTE_COMPLETED
        elif lateral_m > ROUTE_DEVIATION_M:
            self.end_reason = ROUTE_DEVIATION
        elif self.slow_s >= BLOCKED_S:
            self.end_reason = AGENT_BLOCKED
        elif t_s >= self.timeout_s:
            self.end_reason = ROUTE_TIMEOUT
        if self.end_reason in ENDING:
            self._add(self.end_reason, t_s, ego_xy)
