"""Run one agent on one route: the closed loop of world and agent.

    result = run_route("town05", "short-00", ExpertAgent(), seed=0)

Per step: `scene = world.scene()`; the agent's `Observation` (privileged agents get the
scene, sensor agents get `sensor_rig(scene)`); `control = agent.run_step(obs)`;
`on_step(world, obs, control)` if given (data generation, animation); `world.step(control)`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from interfuser_lite.world.agent_api import BOTH, OBSERVATION_KINDS, PRIVILEGED, SENSORS, Agent, Observation
from interfuser_lite.world.simulation import World


@dataclass
class RouteResult:
    """The outcome of one route. metrics: see `World.metrics()` (RC, IS, DS, events, ...)."""

    town: str
    route: str
    seed: int
    metrics: dict
    trajectory: np.ndarray = field(repr=False)   # (T, 4): t_s, x, y, yaw_rad of the ego

    @property
    def DS(self) -> float:
        return self.metrics["DS"]

    @property
    def RC(self) -> float:
        return self.metrics["RC"]

    @property
    def IS(self) -> float:
        return self.metrics["IS"]


STOPPED_AT_MAX_STEPS = "max_steps"   # end reason of a run cut short by run_route(max_steps=...)


def observe(world: World, agent: Agent, sensor_rig: Callable | None = None) -> Observation:
    """Build the agent's Observation of the world now."""
    scene = world.scene()
    kind = getattr(agent, "observation_kind", PRIVILEGED)
    sensors = None
    if kind not in OBSERVATION_KINDS:
        raise ValueError(f"unknown observation_kind {kind!r}; use one of {', '.join(map(repr, OBSERVATION_KINDS))}")
    if kind in (SENSORS, BOTH):
        if sensor_rig is None:
            raise ValueError("a sensor agent needs sensor_rig=SensorRig() (from interfuser_lite.sensors)")
        sensors = sensor_rig(scene)
    return Observation(scene.t_s, scene.ego.speed_mps, scene.ego.yaw_rad, scene.ego.xy.copy(), scene.goal_points,
                       scene if kind in (PRIVILEGED, BOTH) else None, sensors)


def run_route(town: str, route_name: str, agent: Agent, seed: int = 0, weather: str | None = None,
              sensor_rig: Callable | None = None, on_step: Callable[[World, Observation, Any], None] | None = None,
              events: bool = True, max_steps: int | None = None) -> RouteResult:
    """Drive `agent` along (town, route_name) until the route ends; returns the RouteResult."""
    world = World(town, route_name, seed, weather or "clear_noon", events=events)
    agent.reset(world.route)
    traj = []
    while not world.done and (max_steps is None or world.steps < max_steps):
        obs = observe(world, agent, sensor_rig)
        control = agent.run_step(obs)
        if on_step is not None:
            on_step(world, obs, control)
        traj.append((world.t_s, world.ego.x, world.ego.y, world.ego.yaw_rad))
        world.step(control)
    metrics = world.metrics()
    if metrics.get("end_reason") is None:   # cut by max_steps: the route did not end by itself
        metrics["end_reason"] = STOPPED_AT_MAX_STEPS
    return RouteResult(world.town.name, world.route.name, world.seed, metrics, np.array(traj).reshape(-1, 4))
