"""minitown: the embedded driving simulator (docs/DESIGN.md section 1) and its leaderboard metrics.

Public names (see docs/ARCHITECTURE.md): towns, routes, the World, the agent seam,
the runner, the expert and naive agents.
"""
from __future__ import annotations

from interfuser_lite.world.agent_api import Agent, Observation
from interfuser_lite.world.expert import ExpertAgent, NaiveAgent
from interfuser_lite.world.routes import EVENT_KINDS, Route, make_route, route_names
from interfuser_lite.world.runner import RouteResult, observe, run_route
from interfuser_lite.world.scene import (
                                         ACTOR_KINDS,
                                         BICYCLE,
                                         CAR,
                                         GREEN,
                                         PEDESTRIAN,
                                         RED,
                                         TRUCK,
                                         YELLOW,
                                         ActorState,
                                         Building,
                                         EgoTraffic,
                                         Scene,
                                         StaticMap,
                                         StopSign,
                                         TrafficLightHead,
)
from interfuser_lite.world.simulation import World
from interfuser_lite.world.town_builder import load_town
from interfuser_lite.world.towns import TEST_TOWNS, TOWNS, TRAIN_TOWNS
from interfuser_lite.world.vehicle import DT_S, Control
from interfuser_lite.world.weather import TEST_WEATHERS, TRAIN_WEATHERS, WEATHERS, Weather, get_weather

__all__ = [
    "Agent", "Observation", "Control", "ExpertAgent", "NaiveAgent", "Route", "make_route", "route_names",
    "EVENT_KINDS", "RouteResult", "run_route", "observe", "World", "TOWNS", "TRAIN_TOWNS", "TEST_TOWNS",
    "load_town", "DT_S", "WEATHERS", "TRAIN_WEATHERS", "TEST_WEATHERS", "Weather", "get_weather", "Scene",
    "ActorState", "Building", "EgoTraffic", "StaticMap", "StopSign", "TrafficLightHead", "ACTOR_KINDS", "CAR",
    "TRUCK", "BICYCLE", "PEDESTRIAN", "GREEN", "YELLOW", "RED",
]
