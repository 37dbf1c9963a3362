"""Frames for the lessons: raw sensors plus the true actors, from the committed sample or the world.

`sample_frame(i)` reads frame i of `datasets/sample/` (the committed sample made with
`python -m interfuser_lite sample --out datasets/sample`, with raw images and point
clouds); where the sample is missing it drives the expert in minitown and records the
same fields, so a lesson always has data. `draw_actor_boxes` draws ego-frame boxes on a
BEV plot in the layout of `interfuser_lite.bev` (horizontal axis metres to the right,
vertical axis metres ahead).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from interfuser_lite.course.paths import REPO_ROOT
from interfuser_lite.data.config import SAVE_EVERY_STEPS  # frames at 2 Hz, as the data set saves them

SAMPLE_DIR = REPO_ROOT / "datasets" / "sample"
MANIFEST = "manifest.json"
RAW_KEYS = ("rgb_front", "rgb_left", "rgb_right")
# The drive used when no sample is there (and by lesson 00): a short training route.
DRIVE_TOWN, DRIVE_ROUTE, DRIVE_SEED, DRIVE_WEATHER = "town02", "short-01", 0, "clear_noon"
CLEAR_WEATHERS = ("clear_noon", "cloudy")
BUSY_SEARCH_FRAMES = 16   # frames searched for the busiest one when no index is given
KIND_COLOURS = {"car": "#4fc3f7", "truck": "#ba68c8", "bicycle": "#ffb74d", "pedestrian": "#f06292"}


def _read(path: Path, keys: tuple[str, ...] | None = None) -> dict[str, np.ndarray]:
    """Arrays of one shard (a plain .npz; `interfuser_lite.data` documents the format). Reading
    it with numpy alone keeps the lessons free of the torch import that `data` brings."""
    with np.load(path, allow_pickle=False) as npz:
        return {k: npz[k] for k in (keys if keys is not None else npz.files)}


def _raw_index(root: Path) -> list[tuple[dict, int, int]] | None:
    """(shard entry, raw slot, frame in shard) for every frame of the sample that kept raw sensors.

    The committed sample keeps raw images and point clouds of every `raw_every`-th frame
    only (the shard's `raw_frame` array says which); None when there is no such sample.
    """
    if not (root / MANIFEST).is_file():
        return None
    manifest = json.loads((root / MANIFEST).read_text())
    if not manifest.get("config", {}).get("raw"):
        return None
    out = []
    for entry in manifest["shards"]:
        raw_frame = _read(root / entry["file"], ("raw_frame",))["raw_frame"]
        out += [(entry, slot, int(j)) for slot, j in enumerate(raw_frame)]
    return out


def _sample_frame(root: Path, index: int) -> dict | None:
    """Raw frame `index` of the sample data set (see `_raw_index`), or None when there is no sample."""
    frames = _raw_index(root)
    if frames is None:
        return None
    if not 0 <= index < len(frames):
        raise ValueError(f"frame index {index} out of range: {root} holds {len(frames)} frames with raw sensors")
    entry, slot, j = frames[index]
    arrays = _read(root / entry["file"])
    off = arrays["lidar_offsets"]
    return {
        **{k: arrays[k][slot] for k in RAW_KEYS},
        "lidar": arrays["lidar_points"][off[slot]:off[slot + 1]].astype(np.float32),
        "actors": arrays["actors"][arrays["actors"]["frame"] == j],
        "ego_pose": arrays["ego_pose"][j],
        "town": str(arrays["town"]), "weather": str(arrays["weather"]), "t_s": float(arrays["t_s"][j]),
        "source": f"{root.name}/{entry['file']} frame {j}",
    }


def expert_drive(town: str = DRIVE_TOWN, route: str = DRIVE_ROUTE, seed: int = DRIVE_SEED,
                 weather: str = DRIVE_WEATHER, frames: int = 20, every_steps: int = SAVE_EVERY_STEPS,
                 sensors: bool = True, skip_frames: int = 0) -> list[dict]:
    """Drive the expert and record `frames` frames, one every `every_steps` world steps.

    Each frame: {"scene": Scene, "actors": ego-frame actor records (data.ACTOR_DTYPE),
    "t_s"} plus, with sensors=True, the SensorRig's raw "rgb_front", "rgb_left",
    "rgb_right" (300, 400, 3) uint8 and "lidar" (N, 4) float32. Deterministic.
    """
    from interfuser_lite.data import actor_records
    from interfuser_lite.world.expert import ExpertAgent
    from interfuser_lite.world.runner import observe
    from interfuser_lite.world.simulation import World

    world = World(town, route, seed, weather)
    agent = ExpertAgent()
    agent.reset(world.route)
    rig = None
    if sensors:
        from interfuser_lite.sensors import SensorRig

        rig = SensorRig(seed=seed)
    out: list[dict] = []
    step = 0
    while len(out) < frames and not world.done:
        if step % every_steps == 0 and step // every_steps >= skip_frames:
            scene = world.scene()
            frame = {"scene": scene, "actors": actor_records(scene, len(out)), "t_s": scene.t_s,
                     "town": world.town.name, "weather": weather,
                     "ego_pose": np.array([scene.ego.x, scene.ego.y, scene.ego.yaw_rad])}
            if rig is not None:
                frame.update(rig(scene))
            out.append(frame)
        world.step(agent.run_step(observe(world, agent)))
        step += 1
    return out


def _in_bev(actors: np.ndarray, ahead_m: float = 28.0, half_width_m: float = 14.0) -> int:
    inside = (actors["x_ego"] >= 0) & (actors["x_ego"] <= ahead_m) & (np.abs(actors["y_ego"]) <= half_width_m)
    return int(inside.sum())


def busiest_index(root: str | Path | None = None, clear_weather: bool = False) -> int:
    """The frame (of the sample, or of the simulated drive) with the most actors in the BEV grid;
    with clear_weather, the busiest of those in CLEAR_WEATHERS (camera figures read best there)."""
    root = Path(root) if root is not None else SAMPLE_DIR
    frames = _raw_index(root)
    if frames is not None:
        counts, actors_of = [], {}
        for entry, _slot, j in frames:
            if entry["file"] not in actors_of:
                actors_of[entry["file"]] = _read(root / entry["file"], ("actors",))["actors"]
            actors = actors_of[entry["file"]]
            bonus = 1000 if clear_weather and entry.get("weather") in CLEAR_WEATHERS else 0
            counts.append(_in_bev(actors[actors["frame"] == j]) + bonus)
        return int(np.argmax(counts))
    frames = expert_drive(frames=BUSY_SEARCH_FRAMES, sensors=False)
    return int(np.argmax([_in_bev(f["actors"]) for f in frames]))


def sample_frame(index: int | None = None, root: str | Path | None = None, clear_weather: bool = False) -> dict:
    """Frame `index` (default: the busiest, see `busiest_index`) with raw sensors and true actors.

    Returns {"rgb_front", "rgb_left", "rgb_right": (300, 400, 3) uint8, "lidar": (N, 4)
    float32 ego frame [m], "actors": ego-frame actor records, "ego_pose", "town",
    "weather", "t_s", "source"}.
    """
    if index is None:
        index = busiest_index(root, clear_weather)
    frame = _sample_frame(Path(root) if root is not None else SAMPLE_DIR, index)
    if frame is not None:
        return frame
    # No sample: simulate the same fields (frame `index` of the default drive, 2 Hz).
    frame = expert_drive(frames=1, skip_frames=index)[0]
    frame["source"] = f"simulated: {DRIVE_TOWN} {DRIVE_ROUTE} seed {DRIVE_SEED}, frame {index}"
    return frame


def draw_actor_boxes(ax, actors: np.ndarray, ahead_m: float = 28.0, half_width_m: float = 14.0,
                     behind_m: float = 0.0, label: bool = True) -> int:
    """Draw the ego-frame footprints of `actors` (data.ACTOR_DTYPE records) on a BEV axes.

    The axes use the BEV plot layout (x_plot = -y_ego metres to the right, y_plot = x_ego
    metres ahead, as `BevGrid.extent`). Only actors whose centre lies in the grid are drawn.
    Returns how many were drawn.
    """
    from matplotlib.patches import Polygon

    from interfuser_lite.viz import ego_to_plot
    from interfuser_lite.world.geometry import box_corners
    from interfuser_lite.world.scene import ACTOR_KINDS

    drawn, seen = 0, set()
    for a in actors:
        x, y = float(a["x_ego"]), float(a["y_ego"])
        if not (-behind_m <= x <= ahead_m and -half_width_m <= y <= half_width_m):
            continue
        kind = ACTOR_KINDS[int(a["kind"])]
        corners = box_corners(x, y, float(a["yaw_ego"]), float(a["length"]), float(a["width"]))
        colour = KIND_COLOURS.get(kind, "w")
        ax.add_patch(Polygon(ego_to_plot(corners), closed=True, fill=False,
                             edgecolor=colour, lw=1.5, label=kind if label and kind not in seen else None))
        seen.add(kind)
        drawn += 1
    ax.set_xlim(-half_width_m, half_width_m)
    ax.set_ylim(-behind_m, ahead_m)
    if label and seen:
        ax.legend(loc="lower left", fontsize=8, framealpha=0.6)
    return drawn
