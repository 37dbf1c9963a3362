"""The scene: everything a sensor or a label can see of the world at one instant.

This is the contract between `world/` (which produces a `Scene` each step) and the
downstream modules (`sensors/`, `labels.py`, the expert and the oracle agent), which
read it and never reach into the simulator's internals. All positions are in the
world frame of `world/geometry.py` (x east, y north, z up, metres; yaw in radians
counter-clockwise from +x).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# Actor kinds. Sizes decide what the density map and decoding call a pedestrian/bicycle.
CAR, TRUCK, BICYCLE, PEDESTRIAN = "car", "truck", "bicycle", "pedestrian"
ACTOR_KINDS = (CAR, TRUCK, BICYCLE, PEDESTRIAN)

# Traffic light states.
GREEN, YELLOW, RED = "green", "yellow", "red"


@dataclass
class ActorState:
    """One dynamic or parked actor (the ego too). Box centre on the ground.

    length, width, height: full extents [m]; speed_mps along the heading.
    """

    actor_id: int
    kind: str                      # one of ACTOR_KINDS
    x: float                       # [m] world
    y: float                       # [m] world
    yaw_rad: float                 # [rad] world, CCW from +x
    speed_mps: float               # [m/s]
    length: float                  # [m]
    width: float                   # [m]
    height: float                  # [m]
    color: tuple[int, int, int] = (200, 200, 200)  # RGB 0-255, for the renderer
    parked: bool = False           # parked cars are static occluders (and obstacles)

    @property
    def xy(self) -> np.ndarray:
        return np.array([self.x, self.y])


@dataclass
class Building:
    """A building block: convex footprint (N, 2) [m] world, counter-clockwise, and height [m]."""

    footprint: np.ndarray
    height: float
    color: tuple[int, int, int] = (150, 140, 130)


@dataclass
class TrafficLightHead:
    """The light a single approach sees: a pole beside the road before the stop line.

    facing_yaw_rad points from the lamp towards the traffic it controls (opposite to
    that traffic's direction of travel), so a camera of that approach sees its face.
    """

    light_id: int
    x: float                 # pole position [m] world
    y: float
    facing_yaw_rad: float
    state: str               # GREEN | YELLOW | RED
    pole_height: float = 3.0 # [m]: the lamp box is at the top of the pole
    stop_line: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))  # (2, 2) [m] world


@dataclass
class StopSign:
    """A stop sign (red octagon) on a pole, facing the approach it serves."""

    sign_id: int
    x: float
    y: float
    facing_yaw_rad: float
    pole_height: float = 2.2  # [m]
    stop_line: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))


@dataclass
class StaticMap:
    """Town geometry for rendering and ray casting. Every polygon is (N, 2) [m] world, convex.

    Ground polygons are flat at z = 0 and drawn in this order: road, sidewalks,
    crosswalk stripes, lane markings (thin quads; dashes are separate quads).
    """

    road: list[np.ndarray]
    sidewalks: list[np.ndarray]
    crosswalks: list[np.ndarray]
    lane_markings: list[np.ndarray]
    buildings: list[Building]
    bounds: tuple[float, float, float, float]  # (xmin, ymin, xmax, ymax) [m]


@dataclass
class EgoTraffic:
    """Privileged traffic-rule state of the ego's lane (the source of the traffic labels)."""

    light_state: str | None        # state of the light controlling the ego's approach, None if none ahead
    light_distance_m: float        # distance along the route to its stop line (inf if none)
    stop_sign_ahead: bool          # a stop sign ahead on the route, not yet served
    stop_sign_distance_m: float    # distance along the route to its stop line (inf if none)
    in_junction: bool              # the ego's centre is inside a junction area


@dataclass
class Scene:
    """A snapshot of the world at time t_s; produced by `World.scene()`."""

    t_s: float
    ego: ActorState
    actors: list[ActorState]              # every other actor, parked ones included
    lights: list[TrafficLightHead]
    stop_signs: list[StopSign]
    static: StaticMap
    weather: str                          # a key of world.weather.WEATHERS
    ego_traffic: EgoTraffic
    route_path: np.ndarray                # (N, 2) [m] world: the dense route ahead (lane centre)
    goal_points: np.ndarray               # (M, 2) [m] world: sparse goals not yet reached
