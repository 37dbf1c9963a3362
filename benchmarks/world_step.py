"""Benchmark: world physics steps per second with 50 actors (target >= 400 on one core).

Prints one JSON object: medians over repeats of steps/s for `World.step` alone and for
step + `scene()` (what a privileged agent or the data generator also pays).
Usage: python benchmarks/world_step.py [--steps 600] [--repeats 5]
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from interfuser_lite.world import Control, World
from interfuser_lite.world.expert import pure_pursuit_steer


def run(steps: int, with_scene: bool) -> float:
    world = World("town05", "long-00", seed=0, n_vehicles=30, n_pedestrians=20)
    n_actors = int(world.fleet.active.sum()) + len(world.peds.w_ids) + len(world.peds.crossers)
    assert n_actors >= 50, n_actors
    t0 = time.perf_counter()
    for _ in range(steps):
        if world.done:
            break
        ahead = world.route.path[world.ego_idx:world.ego_idx + 80]
        steer = pure_pursuit_steer(ahead, np.array([world.ego.x, world.ego.y]), world.ego.yaw_rad, world.ego.speed_mps)
        if with_scene:
            world.scene()
        world.step(Control(steer, 0.4 if world.ego.speed_mps < 6 else 0.0, 0.0))
    return world.steps / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    step_only = [run(args.steps, False) for _ in range(args.repeats)]
    with_scene = [run(args.steps, True) for _ in range(args.repeats)]
    print(json.dumps({"benchmark": "world_step", "actors": 50, "steps": args.steps,
                      "steps_per_s": round(float(np.median(step_only)), 1),
                      "steps_per_s_with_scene": round(float(np.median(with_scene)), 1),
                      "ms_per_step": round(1000.0 / float(np.median(step_only)), 3), "target_steps_per_s": 400}))


if __name__ == "__main__":
    main()
