"""Pedestrians: walkers looping around block sidewalks, and crossers using crosswalks.

Sidewalk walkers move along the closed sidewalk centre line of a block at their own
pace (vectorised). Crossers wait at a kerb, then walk across a crosswalk when no
vehicle is close, wait, and walk back. A crosser on the road registers itself on
every lane its crosswalk crosses (`register`), so vehicles stop for it.
Scripted pedestrians (adversarial events) are `Crosser`s with their own crossing.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from interfuser_lite.world.road import LANE_WIDTH_M, resample_polyline
from interfuser_lite.world.scene import BICYCLE, PEDESTRIAN, ActorState
from interfuser_lite.world.traffic import Obstacle

PED_DIMS = (0.6, 0.6, 1.75)       # [m] length, width, height
BIKE_DIMS = (1.8, 0.7, 1.6)
CLEAR_RADIUS_M = 16.0             # [m] a crosser waits while a moving vehicle is this close
WAIT_S = (3.0, 12.0)              # [s] kerb wait range


@dataclass
class Crosser:
    """Walks a -> b across lanes; `lane_hits` (lane, s, u) say where each lane is crossed."""

    actor_id: int
    a: np.ndarray
    b: np.ndarray
    speed_mps: float
    lane_hits: list[tuple[int, float, float]]
    kind: str = PEDESTRIAN
    u: float = 0.0                    # [m] progress from a towards b
    state: str = "waiting"            # waiting | crossing | done
    wait_s: float = 0.0
    back_and_forth: bool = True
    color: tuple[int, int, int] = (60, 90, 160)
    scripted: bool = False            # adversarial: starts when told, never yields
    blocked: bool = False             # waiting for a vehicle in front to move on

    length: float = field(init=False)
    direction: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.a, self.b = np.asarray(self.a, float), np.asarray(self.b, float)
        self._set_direction()

    def _set_direction(self) -> None:
        self.length = float(np.linalg.norm(self.b - self.a))
        self.direction = (self.b - self.a) / max(self.length, 1e-9)

    def turn_around(self) -> None:
        """Swap the kerbs: walk back b -> a."""
        self.a, self.b = self.b.copy(), self.a.copy()
        self.u = 0.0
        self.lane_hits = [(lane, s, self.length - u) for lane, s, u in self.lane_hits]
        self._set_direction()

    def xy_yaw(self) -> tuple[np.ndarray, float]:
        d = self.direction
        return self.a + d * self.u, float(np.arctan2(d[1], d[0]))


class Pedestrians:
    def __init__(self, rings: list[np.ndarray], rng: np.random.Generator):
        self.rng = rng
        self.ring_pts = [resample_polyline(r, 0.5) for r in rings]
        self.ring_len = np.array([np.linalg.norm(np.diff(p, axis=0), axis=1).sum() for p in self.ring_pts])
        self.w_ids: list[int] = []
        self.w_ring = np.zeros(0, dtype=np.int64)
        self.w_u = np.zeros(0)
        self.w_v = np.zeros(0)          # signed speed along the ring [m/s]
        self.w_colors: list[tuple[int, int, int]] = []
        self.crossers: list[Crosser] = []
        self._ring_n = np.array([len(p) for p in self.ring_pts], dtype=np.int64)
        self._ring_off = np.concatenate([[0], np.cumsum(self._ring_n)[:-1]]).astype(np.int64)
        self._ring_ds = self.ring_len / (self._ring_n - 1)
        self._ring_packed = np.concatenate(self.ring_pts)
        self._poses: tuple[np.ndarray, np.ndarray] | None = None

    def add_walker(self, actor_id: int) -> None:
        ring = int(self.rng.integers(len(self.ring_pts)))
        self.w_ids.append(actor_id)
        self.w_ring = np.append(self.w_ring, ring)
        self.w_u = np.append(self.w_u, self.rng.uniform(0, self.ring_len[ring]))
        self.w_v = np.append(self.w_v, self.rng.uniform(0.9, 1.6) * self.rng.choice([-1.0, 1.0]))
        self.w_colors.append(tuple(int(c) for c in self.rng.integers(30, 230, size=3)))
        self._poses = None

    def walker_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """(K, 2) [m] positions and (K,) [rad] headings of the sidewalk walkers (cached per step)."""
        if self._poses is None:
            r = self.w_ring
            n, off = self._ring_n[r], self._ring_off[r]
            f = np.clip((self.w_u % self.ring_len[r]) / self._ring_ds[r], 0.0, n - 1 - 1e-9)
            i0 = np.floor(f).astype(np.int64)
            t = (f - i0)[:, None]
            a, b = self._ring_packed[off + i0], self._ring_packed[off + i0 + 1]
            d = (b - a) * np.sign(self.w_v)[:, None]
            self._poses = (a * (1 - t) + b * t, np.arctan2(d[:, 1], d[:, 0]))
        return self._poses

    def step(self, dt_s: float, movers_xy: np.ndarray, movers_v: np.ndarray) -> None:
        """Advance everyone by dt_s [s]. movers_xy (K, 2) [m], movers_v (K,) [m/s]: vehicles and ego."""
        self.w_u = (self.w_u + self.w_v * dt_s) % self.ring_len[self.w_ring] if len(self.w_ids) else self.w_u
        self._poses = None
        for c in self.crossers:
            if c.state == "done":
                continue
            if c.state == "waiting":
                if c.scripted:
                    continue
                c.wait_s -= dt_s
                if c.wait_s <= 0.0 and self._clear_to_cross(c, movers_xy, movers_v):
                    c.state = "crossing"
            elif c.state == "crossing":
                c.blocked = self._blocked_ahead(c, movers_xy)
                if not c.blocked:
                    c.u += c.speed_mps * dt_s
                if c.u >= c.length:
                    c.u = c.length
                    if c.back_and_forth:
                        c.turn_around()
                        c.state = "waiting"
                        c.wait_s = float(self.rng.uniform(*WAIT_S))
                    else:
                        c.state = "done"

    @staticmethod
    def _clear_to_cross(c: Crosser, movers_xy: np.ndarray, movers_v: np.ndarray) -> bool:
        """No moving vehicle within CLEAR_RADIUS_M of the crossing and none standing on it."""
        if len(movers_xy) == 0:
            return True
        mid = 0.5 * (c.a + c.b)
        if np.any((np.linalg.norm(movers_xy - mid, axis=1) < CLEAR_RADIUS_M) & (movers_v > 0.5)):
            return False
        d = c.direction
        rel = movers_xy - c.a
        along = rel @ d
        across = np.abs(rel @ np.array([-d[1], d[0]]))
        return not np.any((along > -1.0) & (along < c.length + 1.0) & (across < 3.5))

    @staticmethod
    def _blocked_ahead(c: Crosser, movers_xy: np.ndarray) -> bool:
        """A vehicle right in front: wait for it to pass (scripted walkers do not). A blocked
        walker reports speed 0, so drivers do not wait for it in turn."""
        if c.scripted or len(movers_xy) == 0:
            return False
        p, _h = c.xy_yaw()
        d = c.direction
        rel = movers_xy - p
        along = rel @ d
        across = np.abs(rel @ np.array([-d[1], d[0]]))
        return bool(np.any((along > 0.0) & (along < 2.2) & (across < 2.6)))

    def register(self, occ: dict[int, list[Obstacle]]) -> None:
        """Crossers on the road block each lane they are in or about to step into."""
        for c in self.crossers:
            if c.state != "crossing" or c.blocked:
                continue   # a blocked walker lets the vehicle in front go first
            half = 0.5 * (BIKE_DIMS[0] if c.kind == BICYCLE else PED_DIMS[0])
            for lane, s, u in c.lane_hits:
                # ahead of the pedestrian: the lane it is about to enter counts, behind it not
                if -0.5 * LANE_WIDTH_M - 0.5 < u - c.u < 0.5 * LANE_WIDTH_M + 1.5:
                    occ.setdefault(lane, []).append(Obstacle(s, 0.0, half, -2))

    def actor_states(self) -> list[ActorState]:
        out = []
        xy, yaw = self.walker_poses()
        L, W, H = PED_DIMS
        for k, aid in enumerate(self.w_ids):
            out.append(ActorState(aid, PEDESTRIAN, float(xy[k, 0]), float(xy[k, 1]), float(yaw[k]),
                                  float(abs(self.w_v[k])), L, W, H, color=self.w_colors[k]))
        for c in self.crossers:
            p, h = c.xy_yaw()
            L, W, H = BIKE_DIMS if c.kind == BICYCLE else PED_DIMS
            v = c.speed_mps if c.state == "crossing" and not c.blocked else 0.0
            out.append(ActorState(c.actor_id, c.kind, float(p[0]), float(p[1]), h, v, L, W, H, color=c.color))
        return out
