"""Several routes driven in lockstep in one process, the learned agents' perception in one batch.

`run_routes_lockstep` steps N worlds together, 20 Hz each, exactly as `world.runner.run_route`
steps one; at a step where some of the agents perceive (InterFuserAgent: 10 Hz, all in phase),
their model inputs go through the model as one batch and each agent gets its own row back
(`InterFuserAgent.run_step(obs, model_output=...)`). On one CPU thread a batch of 8 costs about
1.6x less a frame than 8 single frames (benchmarks/inference_paths.py), so `evaluate --lockstep 8`
drives the same routes for less CPU.

The same results? A batch sums in another order than a single frame: outputs agree within about
1e-5 (tests/test_lockstep.py), and a closed loop can turn such a difference into another route.
A route's metrics depend on the batch it was driven in (its group of routes, which
`evaluate --lockstep N` forms the same way every time: deterministic); `--lockstep 1`, the
default, is the batch-1 path, the metrics of `run_route` bit for bit.
"""
from __future__ import annotations

from typing import Any, Callable

import numpy as np

from interfuser_lite.world.runner import STOPPED_AT_MAX_STEPS, RouteResult, observe
from interfuser_lite.world.simulation import World


def batched_outputs(model: Any, inputs: list[dict]) -> list[dict]:
    """One forward pass of `model` over several batch-1 inputs; each one's outputs (batch 1) back."""
    import torch

    batch = {k: torch.cat([x[k] for x in inputs]) for k in inputs[0]}
    with torch.inference_mode():
        out = model(batch)
    keys = ("waypoints", "density", "traffic")
    return [{k: out[k][i : i + 1] for k in keys} for i in range(len(inputs))]


def run_routes_lockstep(town: str, routes: list[tuple[str, int]], agents: list, rigs: list, weather: str | None = None,
                        events: bool = True, max_steps: int | None = None,
                        on_steps: list[Callable | None] | None = None) -> list[RouteResult]:
    """Drive agents[i] on routes[i] = (route name, seed) with sensor rig rigs[i], all in lockstep.

    The agents are InterFuserAgents with a model and one checkpoint (their models are equal:
    agents[0]'s runs the batch). on_steps[i]: route i's `run_route` on_step callback. Returns
    one RouteResult per route, in order, as `run_route` gives them."""
    if not (len(routes) == len(agents) == len(rigs)) or not routes:
        raise ValueError(f"give one agent and one rig per route: {len(routes)} routes, {len(agents)} agents, "
                         f"{len(rigs)} rigs")
    if any(getattr(a, "model", None) is None for a in agents):
        raise ValueError("lockstep batches the model's perception: every agent needs a model (not the oracle)")
    on_steps = on_steps or [None] * len(routes)
    worlds = [World(town, name, seed, weather or "clear_noon", events=events) for name, seed in routes]
    for agent, world in zip(agents, worlds):
        agent.reset(world.route)
    trajectories: list[list] = [[] for _ in routes]
    while True:
        live = [i for i, w in enumerate(worlds) if not w.done and (max_steps is None or w.steps < max_steps)]
        if not live:
            break
        obs = {i: observe(worlds[i], agents[i], rigs[i]) for i in live}
        perceiving = [i for i in live if agents[i].wants_sensors(float(obs[i].t_s))]
        outputs = {}
        if perceiving:
            prepared = [agents[i].model_inputs(obs[i]) for i in perceiving]   # (batch, views) each
            rows = batched_outputs(agents[0].model, [batch for batch, _ in prepared])
            outputs = {i: (row, views) for i, row, (_, views) in zip(perceiving, rows, prepared)}
        for i in live:
            world = worlds[i]
            control = agents[i].run_step(obs[i], model_output=outputs.get(i))
            if on_steps[i] is not None:
                on_steps[i](world, obs[i], control)
            trajectories[i].append((world.t_s, world.ego.x, world.ego.y, world.ego.yaw_rad))
            world.step(control)
    results = []
    for world, traj in zip(worlds, trajectories):
        metrics = world.metrics()
        if metrics.get("end_reason") is None:
            metrics["end_reason"] = STOPPED_AT_MAX_STEPS
        results.append(RouteResult(world.town.name, world.route.name, world.seed, metrics,
                                   np.array(traj).reshape(-1, 4)))
    return results
