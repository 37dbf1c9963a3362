"""NPC vehicles: lane-locked cars, vans/trucks and bicycles driven by IDM.

Each vehicle lives on a lane at longitudinal position s and follows a plan of next lanes
(random turns at junctions). Per step, for every vehicle (deciding, in Python, cheap
per vehicle): the nearest obstacle along its lane chain (other vehicles, the ego,
pedestrians on crosswalks: all registered in a per-lane occupancy table) and the stop
line of the junction ahead when it may not enter. Then, vectorised over vehicles
(integrating): IDM acceleration, speed and s, placement on the lanes.

Junction rules (an NPC enters a junction only when all hold):
- lights: green, or yellow when it cannot stop comfortably any more;
- all-way stop: it has come to a full stop at the line;
- every junction: no vehicle occupies or has claimed a conflicting connector
  (crossing or merging paths, `Junction.conflicts`). A vehicle about to enter claims
  its connector, so two cars never enter crossing paths at once.
Adversarial vehicles (`ignore_rules`) skip the junction rules but still follow leaders.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from interfuser_lite.world.behaviour import idm_acceleration, stopping_distance
from interfuser_lite.world.road import CONNECTOR
from interfuser_lite.world.scene import BICYCLE, CAR, RED, TRUCK, YELLOW, ActorState
from interfuser_lite.world.towns import LIGHTS, STOP, Town

LOOKAHEAD_M = 60.0        # [m] leader search distance
RULE_DISTANCE_M = 35.0    # [m] junction rules apply within this distance of the stop line
STOPPED_MPS = 0.2         # [m/s] counts as stopped at a stop sign
STOP_ZONE_M = 4.0         # [m] front bumper within this of the stop line counts as "at the line"
CLAIM_TIME_S = 1.2        # [s] a vehicle this close (in time) to the line claims its connector
YELLOW_DECEL_MPS2 = 3.5   # [m/s2] beyond this braking need a yellow light is passed

# kind -> (length, width, height) [m], desired speed range [m/s]
VEHICLE_TYPES = {
    "car": ((4.5, 1.9, 1.5), (7.0, 9.5)),
    "van": ((5.2, 2.1, 2.2), (6.5, 8.5)),
    "truck": ((7.5, 2.5, 3.2), (5.5, 7.5)),
    "bicycle": ((1.8, 0.7, 1.6), (3.5, 5.0)),
}
SCENE_KIND = {"car": CAR, "van": CAR, "truck": TRUCK, "bicycle": BICYCLE}


@dataclass
class Obstacle:
    """An entry of the lane occupancy table: something at s on a lane."""

    s: float            # [m] along the lane
    v_along: float      # [m/s] its speed along the lane (0 for crossers)
    half_len: float     # [m] its half extent along the lane
    key: int            # vehicle index, or -1 ego, or -2 pedestrian


class Fleet:
    """Struct of arrays for the NPC vehicles (capacity grows as scenarios add vehicles)."""

    def __init__(self, town: Town, rng: np.random.Generator):
        self.town = town
        self.net = town.network
        self.rng = rng
        self.ids: list[int] = []
        self.types: list[str] = []
        self.colors: list[tuple[int, int, int]] = []
        self.plans: list[list[int]] = []
        self.lane = np.zeros(0, dtype=np.int64)
        self.s = np.zeros(0)
        self.v = np.zeros(0)
        self.v0 = np.zeros(0)
        self.dims = np.zeros((0, 3))
        self.ignore_rules = np.zeros(0, dtype=bool)
        self.forced_decel = np.zeros(0)      # > 0: brake at this rate [m/s2] (scenario)
        self.stopped_at_line = np.zeros(0, dtype=bool)
        self.active = np.zeros(0, dtype=bool)
        self.claims: dict[int, tuple[int, int]] = {}   # vehicle -> (junction, connector)
        self.xy = np.zeros((0, 2))
        self.yaw = np.zeros(0)

    def __len__(self) -> int:
        return len(self.ids)

    def add(self, actor_id: int, vtype: str, lane: int, s: float, v: float, v0: float | None = None,
            plan: list[int] | None = None, ignore_rules: bool = False,
            color: tuple[int, int, int] | None = None) -> int:
        """Add a vehicle; returns its index."""
        dims, (vlo, vhi) = VEHICLE_TYPES[vtype]
        self.ids.append(actor_id)
        self.types.append(vtype)
        self.colors.append(color or tuple(int(c) for c in self.rng.integers(30, 240, size=3)))
        self.plans.append(list(plan or []))
        self.lane = np.append(self.lane, lane)
        self.s = np.append(self.s, s)
        self.v = np.append(self.v, v)
        self.v0 = np.append(self.v0, v0 if v0 is not None else self.rng.uniform(vlo, vhi))
        self.dims = np.vstack([self.dims, dims])
        self.ignore_rules = np.append(self.ignore_rules, ignore_rules)
        self.forced_decel = np.append(self.forced_decel, 0.0)
        self.stopped_at_line = np.append(self.stopped_at_line, False)
        self.active = np.append(self.active, True)
        i = len(self.ids) - 1
        self._extend_plan(i)
        self.xy = np.vstack([self.xy, np.zeros(2)])
        self.yaw = np.append(self.yaw, 0.0)
        self.place()
        return i

    def remove(self, i: int) -> None:
        """Deactivate vehicle i (kept in the arrays, never drawn or simulated again)."""
        self.active[i] = False
        self.claims.pop(i, None)

    def _extend_plan(self, i: int) -> None:
        plan = self.plans[i]
        last = plan[-1] if plan else int(self.lane[i])
        while len(plan) < 3:
            succ = self.net.successors(last)
            last = int(succ[self.rng.integers(len(succ))])
            plan.append(last)

    def place(self) -> None:
        """Update xy, yaw of every vehicle from (lane, s)."""
        if len(self.ids):
            self.xy, self.yaw = self.net.positions(self.lane, self.s)

    # ---- deciding -------------------------------------------------------------
    def register(self, occ: dict[int, list[Obstacle]]) -> None:
        """Add every active vehicle to the occupancy table (own lane; the sibling connectors
        too during the first metres of a connector, where siblings still overlap)."""
        for i in np.nonzero(self.active)[0]:
            lane = int(self.lane[i])
            ob = Obstacle(float(self.s[i]), float(self.v[i]), 0.5 * float(self.dims[i, 0]), int(i))
            occ.setdefault(lane, []).append(ob)
            if self.s[i] < 6.0 and self.net.lanes[lane].kind == CONNECTOR:
                for sib in self.town_siblings(lane):
                    occ.setdefault(sib, []).append(ob)

    def town_siblings(self, connector: int) -> list[int]:
        preds = self.net.predecessors(connector)
        if not preds:
            return []
        return [c for c in self.net.successors(preds[0]) if c != connector]

    def junction_occupancy(self, ego_claim: tuple[int, int] | None) -> dict[int, set[int]]:
        """junction -> connectors occupied or claimed (vehicles and the ego)."""
        occ: dict[int, set[int]] = {}
        for i in np.nonzero(self.active)[0]:
            lane = self.net.lanes[int(self.lane[i])]
            if lane.kind == CONNECTOR:
                occ.setdefault(lane.junction_id, set()).add(lane.lane_id)
        for jid, con in self.claims.values():
            occ.setdefault(jid, set()).add(con)
        if ego_claim is not None:
            occ.setdefault(ego_claim[0], set()).add(ego_claim[1])
        return occ

    def step(self, dt_s: float, t_s: float, lights, occ: dict[int, list[Obstacle]],
             ego_claim: tuple[int, int] | None) -> None:
        """Advance every active vehicle by dt_s [s]."""
        idx = np.nonzero(self.active)[0]
        if len(idx) == 0:
            return
        jocc = self.junction_occupancy(ego_claim)
        gap = np.full(len(idx), np.inf)
        dv = np.zeros(len(idx))
        for k, i in enumerate(idx):
            g, d = self._leader(i, occ)
            gl = self._junction_gap(i, t_s, lights, jocc)
            if gl < g:
                g, d = gl, float(self.v[i])
            gap[k], dv[k] = g, d
        v = self.v[idx]
        acc = idm_acceleration(v, self.v0[idx], gap, dv)
        forced = self.forced_decel[idx] > 0
        acc = np.where(forced, -self.forced_decel[idx], acc)
        v_new = np.maximum(0.0, v + acc * dt_s)
        self.v[idx] = v_new
        self.s[idx] += v_new * dt_s
        # lane transitions (rare: Python)
        length = self.net.lane_length(self.lane[idx])
        for k in np.nonzero(self.s[idx] > length)[0]:
            i = idx[k]
            while self.s[i] > self.net.lanes[int(self.lane[i])].length:
                self.s[i] -= self.net.lanes[int(self.lane[i])].length
                old = int(self.lane[i])
                self.lane[i] = self.plans[i].pop(0)
                self._extend_plan(i)
                self.stopped_at_line[i] = False
                if self.net.lanes[old].kind == CONNECTOR:
                    self.claims.pop(i, None)
        self.place()

    def _leader(self, i: int, occ: dict[int, list[Obstacle]]) -> tuple[float, float]:
        """(gap [m], closing speed [m/s]) to the nearest obstacle along the lane chain."""
        s_i, hl = float(self.s[i]), 0.5 * float(self.dims[i, 0])
        v_i = float(self.v[i])
        offset = 0.0
        chain = [int(self.lane[i])] + self.plans[i][:2]
        best, best_dv = np.inf, 0.0
        for k, lane in enumerate(chain):
            for ob in occ.get(lane, ()):
                if ob.key == i:
                    continue
                d = offset + ob.s - s_i
                if d <= 0.0 and k == 0:
                    continue
                g = d - hl - ob.half_len
                if g < best:
                    best, best_dv = g, v_i - ob.v_along
            if best < np.inf:
                break
            offset += self.net.lanes[lane].length
            if offset - s_i > LOOKAHEAD_M:
                break
        return best, best_dv

    def _junction_gap(self, i: int, t_s: float, lights, jocc: dict[int, set[int]]) -> float:
        """Gap [m] from the front bumper to the stop line if the vehicle may not enter, else inf."""
        lane = int(self.lane[i])
        appr = self.town.lane_approach.get(lane)
        if appr is None or self.ignore_rules[i] or i in self.claims:
            return np.inf
        jid, a = appr
        jn = self.town.junctions[jid]
        if len(jn.arms) < 3:
            return np.inf
        hl = 0.5 * float(self.dims[i, 0])
        gap = self.net.lanes[lane].length - float(self.s[i]) - hl
        if gap > RULE_DISTANCE_M:
            return np.inf
        v = float(self.v[i])
        may = True
        if jn.control == LIGHTS:
            state = lights.state(jid, a, t_s)
            if state == RED:
                may = False
            elif state == YELLOW and gap > stopping_distance(v, YELLOW_DECEL_MPS2) + 0.5:
                may = False
        elif jn.control == STOP:
            if v < STOPPED_MPS and gap < STOP_ZONE_M:
                self.stopped_at_line[i] = True
            may = bool(self.stopped_at_line[i])
        if may:
            con = self.plans[i][0]
            busy = jocc.get(jid, set())
            if busy & jn.conflicts.get(con, set()):
                may = False
            elif gap < max(2.0, v * CLAIM_TIME_S):
                self.claims[i] = (jid, con)
                busy.add(con)
                jocc[jid] = busy
        return np.inf if may else max(gap, 0.05)

    # ---- reading --------------------------------------------------------------
    def actor_states(self) -> list[ActorState]:
        out = []
        for i in np.nonzero(self.active)[0]:
            L, W, H = self.dims[i]
            out.append(ActorState(self.ids[i], SCENE_KIND[self.types[i]], float(self.xy[i, 0]), float(self.xy[i, 1]),
                                  float(self.yaw[i]), float(self.v[i]), float(L), float(W), float(H),
                                  color=self.colors[i]))
        return out


def spawn_fleet(town: Town, rng: np.random.Generator, n: int, keep_clear: list[np.ndarray],
                first_id: int = 1) -> Fleet:
    """n NPC vehicles on random road lanes, at least 12 m apart and 25 m from each keep_clear point."""
    fleet = Fleet(town, rng)
    taken: dict[int, list[float]] = {}
    tries = 0
    while len(fleet) < n and tries < 50 * max(n, 1):
        tries += 1
        lane = int(rng.choice(town.road_lanes))
        length = town.network.lanes[lane].length
        if length < 20:
            continue
        s = float(rng.uniform(5.0, length - 8.0))
        if any(abs(s - o) < 12.0 for o in taken.get(lane, [])):
            continue
        xy = town.network.lanes[lane].position(s)
        if any(np.linalg.norm(xy - p) < 25.0 for p in keep_clear):
            continue
        r = rng.random()
        vtype = "car" if r < 0.7 else "van" if r < 0.8 else "truck" if r < 0.87 else "bicycle"
        fleet.add(first_id + len(fleet), vtype, lane, s, v=0.0)
        fleet.v[-1] = 0.5 * fleet.v0[-1]
        taken.setdefault(lane, []).append(s)
    return fleet
