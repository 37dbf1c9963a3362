"""A chunk of a data set: one route run of the expert, one shard (docs/DESIGN.md section 3). Which
town, route, weather and seed chunk k drives (`chunk_plan`: a function of the config and k only,
not of the worker count), and the drive itself (`drive_chunk`: the expert, the sensors, every 10th
step's labels). `generation.py` runs chunks in worker processes and writes their shards.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from interfuser_lite import labels
from interfuser_lite.data.config import (
    GenerateConfig,
)
from interfuser_lite.data.format import (
    ACTOR_DTYPE,
    COUNT_SATURATION,
    RAW_IMAGE_KEYS,
    actor_records,
    frame_fields,
    raw_fields,
)


@dataclass(frozen=True)
class Chunk:
    """One route run of the expert = one shard."""

    index: int
    town: str
    route: str
    weather: str
    seed: int


def chunk_seed(seed: int, index: int) -> int:
    """Seed of chunk `index`: a function of (seed, index) only (not of the worker count)."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1, dtype=np.uint32)[0])


def chunk_plan(cfg: GenerateConfig, index: int, routes: list[tuple[str, str]]) -> Chunk:
    """Chunk `index`: routes cycle fastest, the weather shifts by one every pass over them,
    so consecutive passes drive each route in another weather."""
    P, W = len(routes), len(cfg.weathers)
    town, route = routes[index % P]
    weather = cfg.weathers[(index + index // P) % W]
    return Chunk(index, town, route, weather, chunk_seed(cfg.seed, index))


def route_list(cfg: GenerateConfig) -> list[tuple[str, str]]:
    """(town, route name) pairs, interleaved across towns and route kinds so early chunks see all."""
    from interfuser_lite.world import routes

    per_town = [_round_robin([[(t, r) for r in routes.route_names(t, kind)] for kind in cfg.route_kinds])
                for t in cfg.towns]
    for t, names in zip(cfg.towns, per_town):
        if not names:
            raise ValueError(f"town {t} has no {cfg.route_kinds} routes")
    return _round_robin(per_town)


def _round_robin(lists: list[list]) -> list:
    """[a0, b0, c0, a1, b1, ...] of lists of any lengths."""
    out = []
    for i in range(max(len(x) for x in lists)):
        out += [x[i] for x in lists if i < len(x)]
    return out


def drive_chunk(cfg: GenerateConfig, chunk: Chunk) -> dict[str, np.ndarray]:
    """Run the expert over one route and collect a shard's arrays (see the module docstring)."""
    from interfuser_lite.bev import bev_counts
    from interfuser_lite.preprocess import crop_views, get_preset
    from interfuser_lite.sensors import SensorRig
    from interfuser_lite.world import runner
    from interfuser_lite.world.expert import ExpertAgent, NoisyExpert

    preset = get_preset(cfg.preset)
    grid = preset.bev_grid
    rig = SensorRig(seed=chunk.seed, width=preset.camera_hw[1], height=preset.camera_hw[0])
    frames: dict[str, list] = {k: [] for k in frame_fields(cfg.preset)}
    images: dict[str, list] = {k: [] for k in RAW_IMAGE_KEYS}
    actors, points, raw_frame = [], [], []

    def on_step(world, obs, control) -> None:
        if world.steps % cfg.save_every_steps:
            return
        scene = obs.scene
        i = len(frames["t_s"])
        raw = rig(scene)
        for k, v in crop_views(raw, cfg.preset).items():
            frames[k].append(v)
        counts = bev_counts(raw["lidar"], grid, cfg.split_height_m)
        frames["lidar_counts"].append(np.minimum(counts, COUNT_SATURATION).astype(np.uint8))
        lab = labels.make_labels(scene, cfg.goal_lookahead_m)
        for k in ("waypoints", "goal", "goal_next", "speed", "density_map", "traffic"):
            frames[k].append(lab[k])
        frames["ego_pose"].append(np.array([scene.ego.x, scene.ego.y, scene.ego.yaw_rad]))
        frames["t_s"].append(scene.t_s)
        actors.append(actor_records(scene, i))
        if cfg.raw and i % cfg.raw_every == 0:
            for key in RAW_IMAGE_KEYS:
                images[key].append(raw[key])
            points.append(raw["lidar"].astype(cfg.raw_points_dtype))
            raw_frame.append(i)

    # max_steps ends the run right after the last frame this chunk may hold (a data set of
    # fewer frames than a chunk never needs more: the world is deterministic, so a shorter
    # run is the start of the longer one).
    limit = min(cfg.max_chunk_frames, cfg.frames)
    # Recovery data: the perturbed expert drifts off the lane centre and steers back, while the
    # labels stay the route seen from where the car is (world/expert.py, NoisyExpert).
    expert = (NoisyExpert(cfg.recovery_noise_hz, chunk.seed, cfg.recovery_noise_mode)
              if cfg.recovery_noise_hz > 0 else ExpertAgent())
    runner.run_route(chunk.town, chunk.route, expert, seed=chunk.seed, weather=chunk.weather,
                     on_step=on_step, max_steps=(limit - 1) * cfg.save_every_steps + 1)
    specs = frame_fields(cfg.preset)
    out = {k: np.asarray(v, dtype=specs[k][1]).reshape(len(v), *specs[k][0]) for k, v in frames.items()}
    out["actors"] = np.concatenate(actors) if actors else np.zeros(0, ACTOR_DTYPE)
    if cfg.raw:
        for k, (shape, dtype) in raw_fields(cfg.preset).items():
            out[k] = np.asarray(images[k], dtype=dtype).reshape(len(images[k]), *shape)
        out["raw_frame"] = np.asarray(raw_frame, dtype=np.int32)
        out["lidar_points"] = (np.concatenate(points) if points else np.zeros((0, 4))).astype(cfg.raw_points_dtype)
        out["lidar_offsets"] = np.concatenate([[0], np.cumsum([len(p) for p in points])]).astype(np.int64)
    out.update(town=np.array(chunk.town), route=np.array(chunk.route), weather=np.array(chunk.weather),
               chunk=np.array(chunk.index, dtype=np.int64), seed=np.array(chunk.seed, dtype=np.int64))
    return out
