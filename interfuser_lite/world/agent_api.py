"""The agent seam: the one place where the world and a driving agent meet.

Each step the runner builds an `Observation` for the agent and applies the `Control` it
returns. A privileged agent (the expert, the naive floor) gets the `Scene`; a sensor
agent gets `sensors` from the sensor rig the caller injects. Both get the route only as
sparse goal points plus GPS and compass, as on the CARLA leaderboard. A diagnostic agent
(observation_kind "privileged+sensors") gets both, to mix learned and true perception.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from interfuser_lite.world.scene import Scene
from interfuser_lite.world.vehicle import Control

PRIVILEGED, SENSORS = "privileged", "sensors"
BOTH = "privileged+sensors"   # diagnosis only: sensors and the scene (never for a scored agent's claims)
OBSERVATION_KINDS = (PRIVILEGED, SENSORS, BOTH)

__all__ = ["Agent", "Observation", "Control", "PRIVILEGED", "SENSORS", "BOTH", "OBSERVATION_KINDS"]


@dataclass
class Observation:
    """What an agent sees at one step.

    gps_xy: (2,) [m] world position of the ego; compass_rad: ego yaw [rad] world;
    goal_points_world: (M, 2) [m] world, sparse route goals not yet reached.
    scene: the privileged `Scene` (observation_kind "privileged" or BOTH) else None;
    sensors: the sensor rig's dict (observation_kind "sensors" or BOTH) else None.
    """

    t_s: float
    speed_mps: float
    compass_rad: float
    gps_xy: np.ndarray
    goal_points_world: np.ndarray
    scene: Scene | None = None
    sensors: dict[str, Any] | None = None


class Agent(Protocol):
    observation_kind: str   # PRIVILEGED, SENSORS or BOTH

    def reset(self, route: Any) -> None:
        """Called once before a route; `route` is a `world.routes.Route`."""

    def run_step(self, obs: Observation) -> Control:
        """One control decision per 1/20 s step."""
