"""Benchmark: milliseconds per frame for 3 cameras + LiDAR + BEV (target <= 15 ms, one core).

Frames are real minitown scenes: the expert drives the first short route of town01 and
town03 and a scene is taken every 2 s of simulation; the frames cycle through the
training weathers (rain streaks, fog and night post-processing included). Prints one
JSON object: the median per frame of process CPU time (what one core spends, robust to
other processes sharing the machine) and of wall-clock time, plus a per-stage split.
    python benchmarks/sensors.py            (INTERFUSER_FAST=1: fewer frames)
"""
from __future__ import annotations

import json
import time

import numpy as np

from interfuser_lite import fast_mode
from interfuser_lite.bev import bev_histogram
from interfuser_lite.sensors import CAMERA_KEYS, SensorRig, build_mesh, render
from interfuser_lite.sensors.camera import face_colours
from interfuser_lite.sensors.lidar import sweep
from interfuser_lite.world.weather import TRAIN_WEATHERS, get_weather

TARGET_MS = 15.0


def collect_scenes(n_per_town: int) -> list:
    from interfuser_lite.world.expert import ExpertAgent
    from interfuser_lite.world.runner import observe
    from interfuser_lite.world.simulation import World

    scenes = []
    for town in ("town01", "town03"):
        world = World(town, "short-00", seed=0)
        agent = ExpertAgent()
        agent.reset(world.route)
        step = 0
        while not world.done and len([s for s in scenes if s.static is world.scene().static]) < n_per_town:
            control = agent.run_step(observe(world, agent, None))
            if step % 40 == 20:
                scenes.append(world.scene())
            world.step(control)
            step += 1
    for i, sc in enumerate(scenes):
        sc.weather = TRAIN_WEATHERS[i % len(TRAIN_WEATHERS)]
    return scenes


def main() -> dict:
    scenes = collect_scenes(4 if fast_mode() else 15)
    rig = SensorRig(seed=0)
    for sc in scenes[:2]:
        bev_histogram(rig(sc)["lidar"])  # warm caches (static map geometry, per-weather images)
    cpu, wall = [], []
    for _ in range(2):
        for sc in scenes:
            c0, w0 = time.process_time(), time.perf_counter()
            bev_histogram(rig(sc)["lidar"])
            cpu.append(time.process_time() - c0)
            wall.append(time.perf_counter() - w0)
    # Per-stage split (CPU time).
    stages = {"mesh": [], "cameras": [], "lidar": [], "bev": []}
    rng = np.random.default_rng(0)
    for sc in scenes:
        w = get_weather(sc.weather)
        t0 = time.process_time()
        mesh = build_mesh(sc, w)
        t1 = time.process_time()
        colours = face_colours(mesh, w, np.array([1.3, 0.0, 2.3]))
        for name in CAMERA_KEYS:
            render(sc, rig.cameras[name], mesh=mesh, rng=rng, colours=colours)
        t2 = time.process_time()
        pts = sweep(sc, rng, mesh=mesh)
        t3 = time.process_time()
        bev_histogram(pts)
        t4 = time.process_time()
        for k, v in zip(stages, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
            stages[k].append(v)
    result = {
        "benchmark": "sensors", "frames": len(cpu), "scenes": len(scenes),
        "ms_per_frame_cpu_median": round(1e3 * float(np.median(cpu)), 2),
        "ms_per_frame_wall_median": round(1e3 * float(np.median(wall)), 2),
        "stage_ms_cpu_median": {k: round(1e3 * float(np.median(v)), 2) for k, v in stages.items()},
        "target_ms": TARGET_MS,
        "lidar_points_median": int(np.median([len(rig(sc)["lidar"]) for sc in scenes[:4]])),
    }
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
