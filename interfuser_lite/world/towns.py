"""What a town is (its config and the built `Town`; world/town_builder.py builds it): a grid of
junctions joined by straight roads.

A town is a `nx` x `ny` grid of junction nodes `block_m` apart. East-west roads carry
`lanes_ew` lanes per direction, north-south roads `lanes_ns` (right-hand traffic).
Each road has a 2.2 m shoulder on both sides for parked cars, then a 3 m sidewalk.
Border nodes are T junctions, corners are bends, the rest are 4-way junctions; each
junction with three or more arms is controlled by traffic lights, an all-way stop or
nothing, drawn from the config's `control_mix`. Between the roads, each block holds a
ring of sidewalk around buildings on lots. Everything is deterministic from the config.

Junction geometry along one arm, from the junction centre outwards:
    core (the other road's half width) | 0.5 m | crosswalk 3 m | 0.5 m | stop line = lane end
"""
from __future__ import annotations

import zlib
from dataclasses import dataclass, field

import numpy as np

from interfuser_lite.world.road import RoadNetwork
from interfuser_lite.world.scene import ActorState, StaticMap

SHOULDER_M = 2.2          # [m] parking strip beyond the outer lane
SIDEWALK_M = 3.0          # [m]
CROSSWALK_M = 3.0         # [m] along the road
JUNCTION_MARGIN_M = 4.0   # [m] from the core edge to the stop line (crosswalk + gaps)
STOP_LINE_M = 0.4         # [m] painted width
DIRS = {"E": 0.0, "N": np.pi / 2, "W": np.pi, "S": -np.pi / 2}
OPPOSITE = {"E": "W", "W": "E", "N": "S", "S": "N"}
LIGHTS, STOP, NONE = "lights", "stop", "none"


@dataclass(frozen=True)
class TownConfig:
    """The parameters of one town. Densities are per 100 m of road side."""

    name: str
    nx: int                        # junction columns
    ny: int                        # junction rows
    block_m: float                 # [m] junction spacing
    lanes_ew: int                  # lanes per direction on east-west roads (1 or 2)
    lanes_ns: int                  # lanes per direction on north-south roads (1 or 2)
    control_mix: tuple[float, float, float]  # weights of (lights, stop, none) junctions
    building_density: float        # probability a lot holds a building
    parked_per_100m: float         # parked cars per 100 m of road side
    npc_vehicles: int              # moving NPC vehicles (cars, trucks, bicycles)
    npc_pedestrians: int           # pedestrians (a quarter of them use crosswalks)
    seed: int


TOWN_CONFIGS: dict[str, TownConfig] = {
    c.name: c
    for c in (
        TownConfig("town01", 4, 4, 90.0, 1, 1, (0.5, 0.3, 0.2), 0.8, 1.2, 14, 16, 101),
        TownConfig("town02", 5, 3, 80.0, 1, 1, (0.3, 0.4, 0.3), 0.9, 1.8, 12, 18, 102),
        TownConfig("town03", 4, 4, 110.0, 2, 1, (0.6, 0.2, 0.2), 0.7, 0.8, 18, 14, 103),
        TownConfig("town04", 5, 4, 100.0, 2, 2, (0.5, 0.2, 0.3), 0.6, 1.0, 20, 14, 104),
        TownConfig("town05", 5, 5, 110.0, 2, 1, (0.45, 0.25, 0.3), 0.8, 1.2, 18, 16, 105),
    )
}
TOWNS: tuple[str, ...] = tuple(TOWN_CONFIGS)
TRAIN_TOWNS: tuple[str, ...] = ("town01", "town02", "town03", "town04")
TEST_TOWNS: tuple[str, ...] = ("town05",)


@dataclass
class Approach:
    """One incoming arm of a junction: its lanes end at the stop line."""

    arm: str                       # "E", "N", "W", "S": the side of the junction it comes from
    lanes: list[int]               # incoming road lanes (their end is the stop line)
    stop_line: np.ndarray          # (2, 2) [m] world, across the incoming lanes
    heading_rad: float             # travel direction of the approaching traffic
    head_xy: np.ndarray            # light / stop sign pole position (2,) [m]


@dataclass
class Junction:
    junction_id: int
    center: np.ndarray             # (2,) [m]
    half_x: float                  # [m] stop-line distance from the centre along x (E/W arms)
    half_y: float                  # [m] along y (N/S arms)
    core_half: tuple[float, float] # [m] half extents of the core (inside the crosswalks)
    arms: list[str]
    control: str                   # LIGHTS | STOP | NONE
    approaches: list[Approach] = field(default_factory=list)
    connectors: list[int] = field(default_factory=list)
    conflicts: dict[int, set[int]] = field(default_factory=dict)  # connector -> conflicting ones
    light_offset_s: float = 0.0    # phase offset of its light cycle [s]

    def contains(self, xy: np.ndarray, margin: float = 0.0) -> bool:
        """True when xy (2,) lies in the core box (grown by margin [m])."""
        d = np.abs(np.asarray(xy) - self.center)
        return bool(d[0] <= self.core_half[0] + margin and d[1] <= self.core_half[1] + margin)


@dataclass
class Crosswalk:
    """A zebra crossing across one arm. `a`, `b`: (2,) [m] its two kerb ends (walk a -> b)."""

    junction_id: int
    a: np.ndarray
    b: np.ndarray
    polygon: np.ndarray            # (4, 2) [m]
    lane_hits: list[tuple[int, float, float]] = field(default_factory=list)  # (lane, s, u along a->b)


@dataclass
class Town:
    """A built town: lanes and graph, junctions, static map, parked cars, walkways."""

    config: TownConfig
    network: RoadNetwork
    junctions: list[Junction]
    static: StaticMap
    parked: list[ActorState]
    crosswalks: list[Crosswalk]
    walk_rings: list[np.ndarray]   # closed sidewalk centre lines, each (N, 2) [m]
    lane_approach: dict[int, tuple[int, int]]  # road lane -> (junction id, approach index) at its end
    road_lanes: list[int]
    half_widths: dict[str, float]  # road half width incl. shoulder [m] for "ew" and "ns"

    @property
    def name(self) -> str:
        return self.config.name


def _rng(*keys: object) -> np.random.Generator:
    """A Generator seeded by a stable hash of keys (Python's hash() is salted per process)."""
    return np.random.default_rng(zlib.crc32(repr(keys).encode()))
