"""A hand-built scene for sensor tests, benchmarks and the camera lesson (no simulator needed).

A straight two-lane road along the world x axis (the ego drives along +x in the right
lane), sidewalks, crosswalk stripes and dashed lane markings, a row of buildings on each
side, a car ahead, a truck, a cyclist, pedestrians, a traffic light facing the ego and a
stop sign. Positions are world frame [m]; with the defaults the ego sits at (0, -1.75)
with yaw 0, so world and ego axes are parallel.
"""
from __future__ import annotations

import numpy as np

from interfuser_lite.world.road import LANE_WIDTH_M
from interfuser_lite.world.scene import (
    BICYCLE,
    CAR,
    PEDESTRIAN,
    RED,
    TRUCK,
    ActorState,
    Building,
    EgoTraffic,
    Scene,
    StaticMap,
    StopSign,
    TrafficLightHead,
)
from interfuser_lite.world.towns import SIDEWALK_M  # the towns' sidewalk width: the demo road looks like theirs


def _rect(x0: float, x1: float, y0: float, y1: float) -> np.ndarray:
    """Axis-aligned rectangle, counter-clockwise, (4, 2)."""
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


def straight_road_map(length_m: float = 300.0, start_m: float = -100.0, buildings: bool = True) -> StaticMap:
    """Two lanes (one per direction) along +x, sidewalks, crosswalk at x = 60 m, buildings."""
    x0, x1 = start_m, start_m + length_m
    road = [_rect(x0 + i * 50.0, min(x0 + (i + 1) * 50.0, x1), -LANE_WIDTH_M, LANE_WIDTH_M)
            for i in range(int(np.ceil(length_m / 50.0)))]
    sidewalks = [_rect(x0, x1, LANE_WIDTH_M, LANE_WIDTH_M + SIDEWALK_M),
                 _rect(x0, x1, -LANE_WIDTH_M - SIDEWALK_M, -LANE_WIDTH_M)]
    crosswalks = [_rect(60.0, 63.0, y, y + 0.5) for y in np.arange(-LANE_WIDTH_M + 0.25, LANE_WIDTH_M - 0.25, 1.0)]
    markings = [_rect(x, x + 3.0, -0.075, 0.075) for x in np.arange(x0, x1, 9.0)]          # centre dashes
    markings += [_rect(x0, x1, y - 0.075, y + 0.075) for y in (-LANE_WIDTH_M + 0.2, LANE_WIDTH_M - 0.2)]  # edge lines
    blocks = []
    if buildings:
        edge = LANE_WIDTH_M + SIDEWALK_M
        colours = [(170, 150, 130), (140, 150, 165), (185, 175, 150), (150, 120, 110)]
        for i, bx in enumerate(np.arange(x0 + 5.0, x1 - 20.0, 30.0)):
            h = 8.0 + 6.0 * ((i * 7) % 3)
            blocks.append(Building(_rect(bx, bx + 24.0, edge + 1.0, edge + 16.0), h, colours[i % 4]))
            blocks.append(Building(_rect(bx + 10.0, bx + 30.0, -edge - 18.0, -edge - 1.0), h + 3.0,
                                   colours[(i + 1) % 4]))
    return StaticMap(road=road, sidewalks=sidewalks, crosswalks=crosswalks, lane_markings=markings,
                     buildings=blocks, bounds=(x0, -40.0, x1, 40.0))


def ego_state(x: float = 0.0, y: float = -LANE_WIDTH_M / 2, yaw: float = 0.0, speed: float = 5.0) -> ActorState:
    return ActorState(0, CAR, x, y, yaw, speed, 4.6, 2.0, 1.5, (230, 230, 230))


def demo_scene(weather: str = "clear_noon", light_state: str = RED, light_x: float = 40.0,
               actors: list[ActorState] | None = None, static: StaticMap | None = None, t_s: float = 0.0) -> Scene:
    """The straight-road scene. `actors` replaces the default traffic when given."""
    ego = ego_state()
    if actors is None:
        actors = [
            ActorState(1, CAR, 15.0, -1.75, 0.0, 4.0, 4.5, 1.9, 1.5, (200, 30, 30)),       # red car ahead
            ActorState(2, TRUCK, 35.0, 1.75, np.pi, 6.0, 8.0, 2.5, 3.2, (40, 80, 160)),    # oncoming truck
            ActorState(3, BICYCLE, 8.0, 3.0, np.pi / 2, 3.0, 1.8, 0.6, 1.7, (30, 160, 60)),
            ActorState(4, PEDESTRIAN, 12.0, 5.0, 0.0, 1.2, 0.5, 0.5, 1.75, (220, 180, 40)),
            ActorState(5, PEDESTRIAN, 20.0, -5.5, np.pi, 1.2, 0.5, 0.5, 1.7, (120, 40, 150)),
            ActorState(6, CAR, -12.0, -1.75, 0.0, 5.0, 4.5, 1.9, 1.5, (60, 60, 60)),        # behind the ego
            ActorState(7, CAR, 25.0, -5.0, 0.0, 0.0, 4.5, 1.9, 1.5, (240, 240, 240), parked=True),
        ]
    lights = [TrafficLightHead(1, light_x, -LANE_WIDTH_M - 0.8, np.pi, light_state, 3.0,
                               np.array([[light_x - 2.0, -LANE_WIDTH_M], [light_x - 2.0, 0.0]]))]
    signs = [StopSign(1, 70.0, LANE_WIDTH_M + 0.8, 0.0, 2.2, np.array([[72.0, 0.0], [72.0, LANE_WIDTH_M]]))]
    traffic = EgoTraffic(light_state, light_x - 2.0 - ego.x, False, float("inf"), False)
    route = np.stack([np.arange(0.0, 100.0, 1.0), np.full(100, -LANE_WIDTH_M / 2)], 1)
    return Scene(t_s=t_s, ego=ego, actors=actors, lights=lights, stop_signs=signs,
                 static=static if static is not None else straight_road_map(), weather=weather,
                 ego_traffic=traffic, route_path=route, goal_points=route[::50].copy())
