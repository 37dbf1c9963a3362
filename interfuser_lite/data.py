"""The minitown data set: shards, manifest, generation, the torch Dataset, contact sheets.

docs/DESIGN.md section 3; the data card is `datasets/README.md`.

Generation. The expert drives training routes (random traffic and adversarial events
come with each route); every 10th step of the 20 Hz simulation (2 Hz) is saved. Work is
cut into *chunks*: chunk k is one route run = one shard `shard-{k:05d}.npz`, with its
town/route/weather chosen by cycling and its seed derived from (seed, k) only, so the
bytes of a data set do not depend on the number of worker processes. Chunks are taken in
order until `frames` are saved (the last shard is cut to make the total exact).

Shard format (a `.npz`: a zip of `.npy` members, written with a fixed zip date so the
same seed gives the same bytes). N frames, per-frame arrays with a leading N:

    front (N, 3, 112, 112) uint8      left, right, focus (N, 3, 64, 64) uint8
    lidar_counts (N, 2, 112, 112) uint8  LiDAR points per BEV cell [below, above the
                                      split height], saturated at 255; the model's
                                      3-channel histogram is `bev.counts_to_histogram`
    waypoints (N, 10, 2) float32 [m]  goal (N, 2) float32 [m]  speed (N,) float32 [m/s]
    density_map (N, 20, 20, 7) float32 SI units     traffic (N, 3) float32 {0, 1}
    ego_pose (N, 3) float64 [x m, y m, yaw rad] world   t_s (N,) float64 [s]
    actors (A,) structured ACTOR_DTYPE: every actor of every frame (`frame` says which)
    town, route, weather: () str     chunk, seed: () int64
  with --raw also, for the R frames listed in raw_frame (R,) int32 (every frame, or every
  `raw_every`-th: the committed sample keeps one in four to stay under 10 MB):
    rgb_front, rgb_left, rgb_right (R, 300, 400, 3) uint8
    lidar_points (P, 4) float32 (float16 in the sample) ego frame [m]; raw frame r is rows
    lidar_offsets[r]:lidar_offsets[r+1] of lidar_offsets (R + 1,) int64

`manifest.json` records the generation config, the per-frame fields' shapes and dtypes,
and each shard's file name, sha256 and frame count.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import multiprocessing
import os
import time
import zipfile
from collections import OrderedDict
from dataclasses import asdict, dataclass, field, replace
from itertools import count
from pathlib import Path

import numpy as np

from interfuser_lite import atomic, fast_mode, labels
from interfuser_lite.atomic import atomic_path
from interfuser_lite.labels import density_objects
from interfuser_lite.world.geometry import world_to_ego, wrap_angle
from interfuser_lite.world.scene import ACTOR_KINDS, Scene
from interfuser_lite.world.weather import WEATHER_SPLITS, WEATHERS

FORMAT = "interfuser_lite.minitown"
FORMAT_VERSION = 1
SAVE_EVERY_STEPS = 10           # 20 Hz simulation -> frames at 2 Hz (docs/DESIGN.md section 3)
MAX_CHUNK_FRAMES = 200          # [frames] per route run (100 s of driving): many short
                                # drives give more towns/weathers/events per 1000 frames
COUNT_SATURATION = 255          # LiDAR counts per cell stored as uint8
ZIP_DATE = (1980, 1, 1, 0, 0, 0)  # fixed member timestamp: same arrays -> same shard bytes
COMPRESS_LEVEL = 0              # 0: members stored uncompressed, so the Dataset memory-maps
                                # frames (random access costs no decompression; ~115 KB a
                                # frame on disk); 1-9: deflate at that zlib level (the sample)
MANIFEST = "manifest.json"
SHARD_PATTERN = "shard-{:05d}.npz"

ACTOR_DTYPE = np.dtype([
    ("frame", "<i4"), ("actor_id", "<i4"),
    ("kind", "u1"),               # index into world.scene.ACTOR_KINDS
    ("parked", "?"),
    ("x", "<f4"), ("y", "<f4"), ("yaw", "<f4"),              # world frame [m, rad]
    ("x_ego", "<f4"), ("y_ego", "<f4"), ("yaw_ego", "<f4"),  # ego frame [m, rad]
    ("speed", "<f4"), ("length", "<f4"), ("width", "<f4"), ("height", "<f4"),  # [m/s, m]
])
SHARD_SCALARS = ("town", "route", "weather", "chunk", "seed")
RAW_IMAGE_KEYS = ("rgb_front", "rgb_left", "rgb_right")


def frame_fields(preset: str = "lite") -> dict[str, tuple[tuple[int, ...], str]]:
    """Per-frame arrays of a shard: {name: (shape without the leading N, dtype)}."""
    from interfuser_lite.preprocess import get_preset

    p = get_preset(preset)
    sf, ss, sc = p.front_crop, p.side_crop, p.focus_crop
    H, W = p.bev_grid.shape
    R, C = labels.GRID_SIZE, labels.DENSITY_CHANNELS
    fields = {
        "front": ((3, sf, sf), "uint8"), "left": ((3, ss, ss), "uint8"),
        "right": ((3, ss, ss), "uint8"), "focus": ((3, sc, sc), "uint8"),
        "lidar_counts": ((2, H, W), "uint8"),
        "waypoints": ((labels.NUM_WAYPOINTS, 2), "float32"), "goal": ((2,), "float32"),
        "speed": ((), "float32"), "density_map": ((R, R, C), "float32"),
        "traffic": ((len(labels.TRAFFIC_NAMES),), "float32"),
        "ego_pose": ((3,), "float64"), "t_s": ((), "float64"),
    }
    return fields


def raw_fields(preset: str = "lite") -> dict[str, tuple[tuple[int, ...], str]]:
    """Raw camera images of a --raw shard: {name: (shape without the leading R, dtype)}."""
    from interfuser_lite.preprocess import get_preset

    ch, cw = get_preset(preset).camera_hw
    return {key: ((ch, cw, 3), "uint8") for key in RAW_IMAGE_KEYS}


# ----------------------------------------------------------------------------- shard files
def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def write_shard(path: str | Path, arrays: dict[str, np.ndarray], compress_level: int = COMPRESS_LEVEL) -> str:
    """Write `arrays` as an .npz at `path` atomically and deterministically; returns its sha256.

    np.savez stamps each member with the current time, so two identical data sets would
    differ in bytes; here every member gets ZIP_DATE and members go in sorted order.
    """
    path = Path(path)
    method = zipfile.ZIP_DEFLATED if compress_level > 0 else zipfile.ZIP_STORED
    with atomic_path(path) as tmp, zipfile.ZipFile(tmp, "w", compression=method, allowZip64=True) as zf:
        for name in sorted(arrays):
            info = zipfile.ZipInfo(name + ".npy", date_time=ZIP_DATE)
            info.compress_type = method
            if compress_level > 0:
                # The member's zlib level: `_compresslevel` up to Python 3.12, `compress_level` after.
                setattr(info, "compress_level" if hasattr(info, "compress_level") else "_compresslevel", compress_level)
            info.external_attr = 0o644 << 16
            with zf.open(info, "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asarray(arrays[name]), allow_pickle=False)
    return sha256_file(path)


def read_shard(path: str | Path, keys: tuple[str, ...] | None = None) -> dict[str, np.ndarray]:
    """Arrays of a shard (all, or only `keys`), decompressed into memory."""
    with np.load(path, allow_pickle=False) as npz:
        return {k: npz[k] for k in (keys if keys is not None else npz.files)}


def open_shard(path: str | Path, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Arrays `keys` of a shard without reading them: stored (uncompressed) members become
    read-only views on one memory map of the file; deflated members are decompressed.

    A stored .npy member is its local zip header, then the .npy header, then the raw array,
    so the array starts at a fixed byte offset of the shard file.
    """
    import mmap
    import struct

    out: dict[str, np.ndarray] = {}
    with open(path, "rb") as f, zipfile.ZipFile(f) as zf:
        infos = {i.filename[:-4]: i for i in zf.infolist() if i.filename.endswith(".npy")}
        missing = [k for k in keys if k not in infos]
        if missing:
            raise KeyError(f"no array(s) {missing} in {path}")
        mm = None
        for k in keys:
            info = infos[k]
            if info.compress_type != zipfile.ZIP_STORED:
                with zf.open(info) as member:
                    out[k] = np.lib.format.read_array(member, allow_pickle=False)
                continue
            f.seek(info.header_offset)
            local = f.read(30)
            name_len, extra_len = struct.unpack("<HH", local[26:30])
            f.seek(info.header_offset + 30 + name_len + extra_len)
            version = np.lib.format.read_magic(f)
            read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                           else np.lib.format.read_array_header_2_0)
            shape, fortran, dtype = read_header(f)
            if dtype.hasobject or fortran:
                raise ValueError(f"{path}: member {k} is not a plain C-order array")
            if mm is None:
                mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
            out[k] = np.ndarray(shape, dtype=dtype, buffer=mm, offset=f.tell())
    return out


def truncate_frames(arrays: dict[str, np.ndarray], n: int) -> dict[str, np.ndarray]:
    """The first n frames of a shard's arrays (per-frame, actors and raw sensors cut too)."""
    r = int((arrays["raw_frame"] < n).sum()) if "raw_frame" in arrays else 0   # raw frames kept
    out = {}
    for k, v in arrays.items():
        if k in SHARD_SCALARS:
            out[k] = v
        elif k == "actors":
            out[k] = v[v["frame"] < n]
        elif k in ("raw_frame", *RAW_IMAGE_KEYS):
            out[k] = v[arrays["raw_frame"] < n]
        elif k == "lidar_offsets":
            out[k] = v[: r + 1]
        elif k == "lidar_points":
            out[k] = v[: int(arrays["lidar_offsets"][r])]
        else:
            out[k] = v[:n]
    return out


def actor_records(scene: Scene, frame: int) -> np.ndarray:
    """Every actor of `scene` (not the ego) as ACTOR_DTYPE records tagged with `frame`."""
    rec = np.zeros(len(scene.actors), dtype=ACTOR_DTYPE)
    if not scene.actors:
        return rec
    ego = scene.ego
    xy = np.array([[a.x, a.y] for a in scene.actors])
    yaw = np.array([a.yaw_rad for a in scene.actors])
    ego_xy = world_to_ego(xy, ego.xy, ego.yaw_rad)
    rec["frame"] = frame
    rec["actor_id"] = [a.actor_id for a in scene.actors]
    rec["kind"] = [ACTOR_KINDS.index(a.kind) for a in scene.actors]
    rec["parked"] = [a.parked for a in scene.actors]
    rec["x"], rec["y"], rec["yaw"] = xy[:, 0], xy[:, 1], yaw
    rec["x_ego"], rec["y_ego"] = ego_xy[:, 0], ego_xy[:, 1]
    rec["yaw_ego"] = wrap_angle(yaw - ego.yaw_rad)
    rec["speed"] = [a.speed_mps for a in scene.actors]
    rec["length"] = [a.length for a in scene.actors]
    rec["width"] = [a.width for a in scene.actors]
    rec["height"] = [a.height for a in scene.actors]
    return rec


# ----------------------------------------------------------------------------- manifest
def write_manifest(path: str | Path, manifest: dict) -> None:
    """`manifest.json` atomically, in the stable layout (sorted keys, one-space indent)."""
    atomic.write_text(path, json.dumps(manifest, indent=1, sort_keys=True) + "\n")


def _fix_hint(root: Path, config: dict | None = None) -> str:
    if config:
        cmd = (f"python -m interfuser_lite generate --towns {','.join(config['towns'])} "
               f"--weathers {','.join(config['weathers'])} --frames {config['frames']} "
               f"--seed {config['seed']}{' --raw' if config.get('raw') else ''} --out {root} --resume")
    else:
        cmd = f"python -m interfuser_lite generate ... --out {root}"
    if root.name == "sample":
        cmd = f"python -m interfuser_lite sample --out {root}"
    return f"regenerate it with: {cmd}"


def _rebuild_hint(root: Path) -> str:
    if root.name == "sample":
        return f"rebuild it, keeping the shards that verify, with: python -m interfuser_lite sample --out {root}"
    return ("rebuild it, keeping the shards that verify, by running the command that made the data set again "
            f"with --resume (e.g. `make data`, or python -m interfuser_lite generate ... --out {root} --resume)")


def load_manifest(root: str | Path) -> dict:
    """The manifest of data set `root`, checked for format and fields."""
    root = Path(root)
    path = root / MANIFEST
    if not path.is_file():
        raise FileNotFoundError(
            f"no {MANIFEST} in {root}: not a generated data set (or generation never finished a "
            f"shard); {_fix_hint(root)}")
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{path} is not valid JSON ({err}); {_rebuild_hint(root)}") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT or manifest.get("version") != FORMAT_VERSION:
        got = (manifest.get("format"), manifest.get("version")) if isinstance(manifest, dict) else (None, None)
        raise ValueError(f"{path} is format {got[0]!r} version {got[1]!r}; this code reads {FORMAT!r} "
                         f"version {FORMAT_VERSION}; {_rebuild_hint(root)}")
    return manifest


def check_shard(root: Path, entry: dict, manifest: dict) -> None:
    """Raise FileNotFoundError/ValueError naming the shard when it is missing or its sha256
    differs from the manifest's (corrupt, truncated, or from another run); else return."""
    path = root / entry["file"]
    hint = _fix_hint(root, manifest.get("config"))
    if not path.is_file():
        raise FileNotFoundError(f"shard {entry['file']} listed in {root / MANIFEST} is missing; {hint}")
    digest = sha256_file(path)
    if digest != entry["sha256"]:
        raise ValueError(f"shard {path} is corrupt or truncated: its sha256 is {digest[:12]}..., the "
                         f"manifest says {entry['sha256'][:12]}...; {hint}")


def check_fields(root: Path, entry: dict, fields: dict, arrays: dict[str, np.ndarray], config: dict | None) -> None:
    """Raise ValueError naming the shard and the array when one of `fields` (manifest
    {name: {"shape", "dtype"}}) is absent from `arrays` or has another shape or dtype."""
    path = root / entry["file"]
    n = entry["frames"]
    hint = _fix_hint(root, config)
    for name, spec in fields.items():
        if name not in arrays:
            raise ValueError(f"shard {path} has no array {name!r}; {hint}")
        want = (n, *spec["shape"])
        if arrays[name].shape != want or arrays[name].dtype != np.dtype(spec["dtype"]):
            raise ValueError(f"shard {path}: {name} is {arrays[name].dtype}{list(arrays[name].shape)}, "
                             f"the manifest says {spec['dtype']}{list(want)}; {hint}")


# ----------------------------------------------------------------------------- generation
@dataclass
class GenerateConfig:
    """Everything that decides the bytes of a data set (the worker count does not)."""

    towns: list[str]                    # town names, e.g. ["town01", "town02"]
    weathers: list[str]                 # weather preset names
    frames: int                         # frames to save in total
    seed: int = 0                       # base seed; chunk k uses SeedSequence([seed, k])
    raw: bool = False                   # also keep raw 400x300 images and point clouds
    raw_points_dtype: str = "float32"   # float16 halves raw point clouds (the sample)
    raw_every: int = 1                  # keep raw sensors of every k-th frame of a route run
    route_kinds: list[str] = field(default_factory=lambda: ["short", "long"])  # world.routes sets
    preset: str = "lite"                # preprocess preset: crop sizes and BEV cells
    save_every_steps: int = SAVE_EVERY_STEPS
    max_chunk_frames: int = MAX_CHUNK_FRAMES
    split_height_m: float = 0.2         # LiDAR BEV split height [m] (bev.SPLIT_HEIGHT_M)
    recovery_noise_hz: float = 0.0      # steering perturbations per second (world.expert.NoisyExpert); 0 = clean expert
    goal_lookahead_m: float = 0.0       # the goal label skips goals nearer than this (labels.select_goal); 0 = paper
    compress_level: int = COMPRESS_LEVEL
    code: str = ""                      # fingerprint of the generating code (set by generate)
    format: str = FORMAT
    version: int = FORMAT_VERSION


# The modules whose code decides a shard's bytes: a change to any of them makes a new data set.
CODE_MODULES = ("world", "sensors", "bev.py", "preprocess.py", "labels.py", "data.py")


def code_fingerprint() -> str:
    """sha256 (first 16 hex digits) of the source of CODE_MODULES, so `--resume` never mixes
    shards made by different versions of the simulator, sensors or labels."""
    pkg = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for name in CODE_MODULES:
        for f in sorted((pkg / name).rglob("*.py")) if (pkg / name).is_dir() else [pkg / name]:
            h.update(f.relative_to(pkg).as_posix().encode() + b"\0" + f.read_bytes())
    return h.hexdigest()[:16]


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

    grid = get_preset(cfg.preset).bev_grid
    rig = SensorRig(seed=chunk.seed)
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
        for k in ("waypoints", "goal", "speed", "density_map", "traffic"):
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
    expert = NoisyExpert(cfg.recovery_noise_hz, chunk.seed) if cfg.recovery_noise_hz > 0 else ExpertAgent()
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


def _run_chunk(cfg: GenerateConfig, chunk: Chunk, out_dir: str, driver=None) -> tuple[int, str, int]:
    """Worker: drive one chunk, write it to a tmp file; (index, tmp path, frames)."""
    arrays = (driver or drive_chunk)(cfg, chunk)
    tmp = Path(out_dir) / (SHARD_PATTERN.format(chunk.index) + ".part")
    write_shard(tmp, arrays, cfg.compress_level)
    return chunk.index, str(tmp), int(len(arrays["t_s"]))


def _new_manifest(cfg: GenerateConfig) -> dict:
    fields = {k: {"shape": list(s), "dtype": d} for k, (s, d) in frame_fields(cfg.preset).items()}
    raw = {k: {"shape": list(s), "dtype": d} for k, (s, d) in raw_fields(cfg.preset).items()} if cfg.raw else {}
    return {"format": FORMAT, "version": FORMAT_VERSION, "config": asdict(cfg), "fields": fields, "raw_fields": raw,
            "actor_dtype": [list(x) for x in ACTOR_DTYPE.descr], "shards": [], "total_frames": 0,
            "complete": False}


def generate(cfg: GenerateConfig, out: str | Path, workers: int = 1, resume: bool = False,
             progress: bool = True, driver=None, stats: dict | None = None) -> dict:
    """Generate (or, with resume, finish) the data set `out`; returns its manifest.

    Chunks are consumed in index order whatever finishes first, so shard k and the
    manifest are the same for any worker count. Each shard is written to a `.part` file
    and renamed when accepted; the manifest is rewritten (atomically) after every shard,
    so a killed run leaves whole shards only, and `resume` verifies their sha256 and
    carries on (a shard that fails verification is generated again).
    `driver(cfg, chunk) -> arrays` replaces `drive_chunk` (tests; a module-level function).
    stats: if given, receives {"frames_generated": frames driven by this call} (a resumed run
    counts only what it had to make again, repaired shards included).
    """
    from interfuser_lite.world.towns import TOWNS

    for t in cfg.towns:
        if t not in TOWNS:
            raise ValueError(f"unknown town {t!r}; choose from {', '.join(TOWNS)}")
    for w in cfg.weathers:
        if w not in WEATHERS:
            raise ValueError(f"unknown weather {w!r}; choose from {', '.join(WEATHERS)} or train/test/all")
    if cfg.frames < 1:
        raise ValueError(f"--frames must be >= 1, got {cfg.frames}")
    if not cfg.code:
        cfg = replace(cfg, code=code_fingerprint())
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    lock = _lock_folder(out)
    try:
        return _generate_locked(cfg, out, workers, resume, progress, driver, {} if stats is None else stats)
    finally:
        (out / LOCK_FILE).unlink(missing_ok=True)
        lock.close()


LOCK_FILE = ".generate.lock"


def _lock_folder(out: Path):
    """An exclusive lock on `out` for this process (released by the OS if it dies), so two
    `generate` runs never write the same folder."""
    import fcntl

    f = open(out / LOCK_FILE, "a+")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        f.seek(0)
        pid = f.read().strip() or "?"
        f.close()
        raise ValueError(f"another `generate` (pid {pid}) is writing to {out}; wait for it to finish "
                         f"or stop it, then run again with --resume") from None
    f.seek(0)
    f.truncate()
    f.write(str(os.getpid()))
    f.flush()
    return f


def recover_shards(cfg: GenerateConfig, out: Path, routes: list[tuple[str, str]]) -> dict[int, dict]:
    """Manifest entries {chunk: entry} of the shards in `out` that verify without a manifest.

    A shard verifies when its zip members pass their CRC checks, it holds every per-frame
    field with this config's shapes and dtypes, and its town, route, weather, chunk and seed
    are those `chunk_plan(cfg, k)` gives for its file name: what this command would write
    there. (A shard made by another version of the code with the same plan cannot be told
    apart this way: the code fingerprint lived in the lost manifest.)
    """
    fields = {k: {"shape": list(sh), "dtype": d} for k, (sh, d) in frame_fields(cfg.preset).items()}
    found: dict[int, dict] = {}
    for path in sorted(out.glob("shard-*.npz")):
        try:
            k = int(path.stem.split("-")[1])
            with zipfile.ZipFile(path) as z:
                if z.testzip() is not None:
                    continue
            c = chunk_plan(cfg, k, routes)
            with np.load(path, allow_pickle=False) as f:
                arrays = {name: f[name] for name in f.files}
            ident = (str(arrays["town"]), str(arrays["route"]), str(arrays["weather"]), int(arrays["chunk"]),
                     int(arrays["seed"]))
            if ident != (c.town, c.route, c.weather, c.index, c.seed):
                continue
            entry = {"file": path.name, "chunk": k, "sha256": sha256_file(path), "frames": int(len(arrays["t_s"])),
                     "town": c.town, "route": c.route, "weather": c.weather, "seed": c.seed,
                     "bytes": path.stat().st_size}
            check_fields(out, entry, fields, arrays, None)
        except (ValueError, KeyError, OSError, zipfile.BadZipFile, EOFError, IndexError):
            continue
        found[k] = entry
    return found


def _generate_locked(cfg: GenerateConfig, out: Path, workers: int, resume: bool, progress: bool,
                     driver, stats: dict) -> dict:
    from tqdm import tqdm

    for stray in list(out.glob("*.part")) + list(out.glob("*.tmp")):
        stray.unlink()   # leftovers of a killed run: never part of the data set

    manifest = _new_manifest(cfg)
    done: dict[int, dict] = {}
    if (out / MANIFEST).exists():
        if not resume:
            raise ValueError(f"{out} already holds a data set; pass --resume to continue it, or "
                             f"choose another --out / delete the folder to start over")
        try:
            old = load_manifest(out)
        except ValueError:   # truncated, not JSON, or another format: rebuild it from the shards
            done = recover_shards(cfg, out, route_list(cfg))
            damaged = out / (MANIFEST + ".damaged")
            os.replace(out / MANIFEST, damaged)
            print(f"{out / MANIFEST} was unreadable (kept as {damaged.name}): rebuilt from the {len(done)} "
                  f"shard(s) that verify against this command's plan; the others are generated again",
                  flush=True)
            old = None
    else:
        old = None
    if old is not None:
        if old["config"].get("code") != cfg.code and {**old["config"], "code": cfg.code} == manifest["config"]:
            raise ValueError(f"--resume: {out} was generated by another version of the code ({CODE_MODULES} "
                             f"changed since); its shards would not match new ones. Delete {out} to "
                             f"regenerate it, or use it as it is")
        if old["config"] != manifest["config"]:
            diff = {k: (old["config"].get(k), v) for k, v in manifest["config"].items() if old["config"].get(k) != v}
            raise ValueError(f"--resume: {out} was generated with another config (old, new): {diff}; "
                             f"use the same options or another --out")
        for entry in old["shards"]:
            try:
                check_shard(out, entry, old)
                done[entry["chunk"]] = entry
            except (ValueError, FileNotFoundError):
                pass   # missing or corrupt: generated again below

    routes = route_list(cfg)
    entries: list[dict] = []
    total = 0
    stats["frames_generated"] = 0
    bar = tqdm(total=cfg.frames, unit="frame", desc=f"generate {out.name}", disable=not progress)
    # Workers are forked (they inherit the imported world); terminate() at the end stops
    # speculative chunks past the target at once instead of waiting for their routes.
    pool = multiprocessing.get_context("fork").Pool(workers) if workers > 1 else None
    pending: dict[int, multiprocessing.pool.AsyncResult] = {}
    empty_runs = 0
    next_submit = 0

    def submit_ahead(k: int) -> None:
        nonlocal next_submit
        next_submit = max(next_submit, k)
        # Keep every worker busy with the next chunks not yet on disk.
        while pool is not None and len(pending) < 2 * workers:
            if next_submit not in done and next_submit not in pending:
                pending[next_submit] = pool.apply_async(
                    _run_chunk, (cfg, chunk_plan(cfg, next_submit, routes), str(out), driver))
            next_submit += 1

    try:
        for k in count():
            if total >= cfg.frames:
                break
            submit_ahead(k)
            if k in done:
                entry = done[k]
            else:
                if pool is not None:
                    _, tmp, n = pending.pop(k).get()
                else:
                    _, tmp, n = _run_chunk(cfg, chunk_plan(cfg, k, routes), str(out), driver)
                tmp = Path(tmp)
                final = out / SHARD_PATTERN.format(k)
                if total + n > cfg.frames:   # the last shard: cut to the exact total
                    n = cfg.frames - total
                    write_shard(tmp, truncate_frames(read_shard(tmp), n), cfg.compress_level)
                os.replace(tmp, final)
                c = chunk_plan(cfg, k, routes)
                stats["frames_generated"] += n
                entry = {"file": final.name, "chunk": k, "sha256": sha256_file(final), "frames": n,
                         "town": c.town, "route": c.route, "weather": c.weather, "seed": c.seed,
                         "bytes": final.stat().st_size}
            entries.append(entry)
            total += entry["frames"]
            manifest["shards"] = entries
            manifest["total_frames"] = total
            write_manifest(out / MANIFEST, manifest)
            bar.update(entry["frames"])
            empty_runs = 0 if entry["frames"] else empty_runs + 1
            if empty_runs > 50:
                raise RuntimeError("generation is not producing frames: 50 route runs in a row came back empty")
    finally:
        bar.close()
        if pool is not None:
            pool.terminate()
            pool.join()
        for stray in list(out.glob("*.part")) + list(out.glob("*.part.tmp")):
            stray.unlink()
    manifest["complete"] = True
    write_manifest(out / MANIFEST, manifest)
    return manifest


# ----------------------------------------------------------------------------- the Dataset
try:
    import torch
    from torch.utils.data import Dataset, Sampler
except ImportError:  # pragma: no cover - torch is in environment.txt
    torch = None
    Dataset, Sampler = object, object

_ITEM_KEYS = ("front", "left", "right", "focus", "lidar_counts", "goal", "speed", "waypoints",
              "density_map", "traffic")
SCALE_RANGE = (0.9, 1.1)        # random scaling of the camera crops (docs/DESIGN.md section 5)
BRIGHTNESS, CONTRAST, SATURATION = 0.2, 0.2, 0.2   # colour jitter: factors in [1 - x, 1 + x]


class MinitownDataset(Dataset):
    """Frames of a generated data set as dicts of tensors for the model.

    root: a folder with manifest.json and shards. split: "train" turns on augmentation
    (random scaling 0.9-1.1 of each camera crop about its centre, colour jitter),
    anything else ("val", "test", "eval") leaves the images as recorded; `augment`
    overrides. Augmentation is seeded by (seed, epoch, index): call `set_epoch`.
    Shards are opened lazily and kept in an LRU of `max_open_shards`; each shard's sha256,
    shapes and dtypes are checked when it is first opened. Uncompressed shards (the
    default of `generate`) are memory-mapped, so any sampler is fast; for compressed
    ones (the sample) an open shard is decompressed into memory, and
    `ShardShuffleSampler` (shard by shard, shuffled) keeps a small LRU warm.

    Item: {"front": (3, 112, 112), "left", "right", "focus": (3, 64, 64) float32 ImageNet-
    normalised, "lidar": (3, 112, 112) float32 BEV histogram, "goal": (2,) [m] ego,
    "speed": () [m/s], "waypoints": (10, 2) [m] ego, "density": (20, 20, 7) normalised
    (labels.normalize_density), "traffic": (3,) {0, 1}}.
    """

    def __init__(self, root: str | Path, split: str = "train", augment: bool | None = None,
                 seed: int = 0, max_open_shards: int = 64, clip: float | None = None) -> None:
        self.root = Path(root)
        self.manifest = load_manifest(self.root)
        self.shards = [s for s in self.manifest["shards"] if s["frames"] > 0]
        if not self.shards:
            raise ValueError(f"{self.root} has no frames; {_fix_hint(self.root, self.manifest.get('config'))}")
        for key in _ITEM_KEYS:
            if key not in self.manifest["fields"]:
                raise ValueError(f"{self.root / MANIFEST} lists no field {key!r}; "
                                 f"{_fix_hint(self.root, self.manifest.get('config'))}")
        self.augment = (split == "train") if augment is None else augment
        self.seed, self.epoch = seed, 0
        self.max_open_shards = max_open_shards
        from interfuser_lite.bev import CLIP

        self.clip = CLIP if clip is None else clip
        self.offsets = np.concatenate([[0], np.cumsum([s["frames"] for s in self.shards])])
        self._open: OrderedDict[int, dict[str, np.ndarray]] = OrderedDict()
        self._verified: set[int] = set()

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def __getstate__(self) -> dict:
        # DataLoader workers (spawn) and DDP copies get the index, not the open memory maps.
        return {**self.__dict__, "_open": OrderedDict()}

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def locate(self, index: int) -> tuple[int, int]:
        """(shard number, frame within it) of a data-set index."""
        if not 0 <= index < len(self):
            raise IndexError(f"index {index} out of range for {len(self)} frames")
        s = int(np.searchsorted(self.offsets, index, side="right") - 1)
        return s, index - int(self.offsets[s])

    def shard_arrays(self, s: int) -> dict[str, np.ndarray]:
        """The model arrays of shard s (verified on first open, cached in the LRU)."""
        if s in self._open:
            self._open.move_to_end(s)
            return self._open[s]
        entry = self.shards[s]
        path = self.root / entry["file"]
        if s not in self._verified:   # existence and sha256, once per shard
            check_shard(self.root, entry, self.manifest)
            self._verified.add(s)
        try:
            arrays = open_shard(path, _ITEM_KEYS)
        except (zipfile.BadZipFile, KeyError, ValueError, OSError, EOFError) as err:
            raise ValueError(f"shard {path} cannot be read ({type(err).__name__}: {err}); "
                             f"{_fix_hint(self.root, self.manifest.get('config'))}") from None
        fields = {k: v for k, v in self.manifest["fields"].items() if k in _ITEM_KEYS}
        check_fields(self.root, entry, fields, arrays, self.manifest.get("config"))
        self._open[s] = arrays
        while len(self._open) > self.max_open_shards:
            self._open.popitem(last=False)
        return arrays

    def __getitem__(self, index: int) -> dict:
        from interfuser_lite.bev import counts_to_histogram
        from interfuser_lite.preprocess import to_model_input

        s, j = self.locate(int(index))
        a = self.shard_arrays(s)
        views = {v: torch.from_numpy(a[v][j].astype(np.float32)) for v in ("front", "left", "right", "focus")}
        if self.augment:
            rng = np.random.default_rng([self.seed, self.epoch, int(index)])
            views = {v: augment_image(img, rng) for v, img in views.items()}
        item = to_model_input(views)
        item["lidar"] = torch.from_numpy(counts_to_histogram(a["lidar_counts"][j], clip=self.clip))
        item["goal"] = torch.from_numpy(a["goal"][j].copy())
        item["speed"] = torch.tensor(float(a["speed"][j]), dtype=torch.float32)
        item["waypoints"] = torch.from_numpy(a["waypoints"][j].copy())
        item["density"] = torch.from_numpy(labels.normalize_density(a["density_map"][j]))
        item["traffic"] = torch.from_numpy(a["traffic"][j].copy())
        return item


def augment_image(img: "torch.Tensor", rng: np.random.Generator) -> "torch.Tensor":
    """Training augmentation of one view (3, H, W) float in [0, 255] (docs/DESIGN.md section 5).

    Random scale s in [0.9, 1.1] about the centre (resize to round(s*H), then centre crop
    or zero-pad back to H x W), then colour jitter: brightness, contrast (about the mean
    grey), saturation (about each pixel's grey), each a factor in [1 - 0.2, 1 + 0.2].
    """
    import torch.nn.functional as F

    C, H, W = img.shape
    s = rng.uniform(*SCALE_RANGE)
    h, w = max(1, round(H * s)), max(1, round(W * s))
    x = F.interpolate(img[None], size=(h, w), mode="bilinear", align_corners=False)[0]
    if h >= H:   # zoom in: centre crop
        top, left = (h - H) // 2, (w - W) // 2
        x = x[:, top:top + H, left:left + W]
    else:        # zoom out: centre pad with black
        top, left = (H - h) // 2, (W - w) // 2
        x = F.pad(x, (left, W - w - left, top, H - h - top))
    b, c, sat = (rng.uniform(1 - j, 1 + j) for j in (BRIGHTNESS, CONTRAST, SATURATION))
    grey_w = torch.tensor([0.299, 0.587, 0.114])[:, None, None]   # ITU-R 601 luma
    x = x * b
    x = (x - (x * grey_w).sum(0).mean()) * c + (x * grey_w).sum(0).mean()
    grey = (x * grey_w).sum(0, keepdim=True)
    x = grey + (x - grey) * sat
    return x.clamp(0.0, 255.0)


class ShardShuffleSampler(Sampler):
    """Indices shard by shard: shards in a random order, frames shuffled within each.

    Keeps `MinitownDataset`'s LRU warm (one shard open at a time per DataLoader worker
    stream) while still visiting the data set in a different order every epoch.
    """

    def __init__(self, dataset: MinitownDataset, seed: int = 0) -> None:
        self.offsets = dataset.offsets
        self.seed, self.epoch = seed, 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def __iter__(self):
        rng = np.random.default_rng([self.seed, self.epoch])
        for s in rng.permutation(len(self.offsets) - 1):
            lo, hi = int(self.offsets[s]), int(self.offsets[s + 1])
            yield from (lo + rng.permutation(hi - lo)).tolist()


def load_frame(root: str | Path, index: int) -> dict[str, np.ndarray]:
    """Every stored array of frame `index` of data set `root`, numpy, unnormalised: the
    per-frame fields, that frame's actor list, and the raw images and point cloud
    ("rgb_front", ..., "lidar_points" (P, 4) float32) when the set kept them for it."""
    ds = MinitownDataset(root, split="eval")
    s, j = ds.locate(index)
    path = ds.root / ds.shards[s]["file"]
    check_shard(ds.root, ds.shards[s], ds.manifest)
    a = read_shard(path)
    frame = {}
    for k, v in a.items():
        if k in SHARD_SCALARS:
            frame[k] = v.item()
        elif k == "actors":
            frame[k] = v[v["frame"] == j]
        elif k not in ("raw_frame", "lidar_points", "lidar_offsets", *RAW_IMAGE_KEYS):
            frame[k] = v[j]
    if "raw_frame" in a and j in a["raw_frame"]:
        r = int(np.flatnonzero(a["raw_frame"] == j)[0])
        for k in RAW_IMAGE_KEYS:
            frame[k] = a[k][r]
        start, end = int(a["lidar_offsets"][r]), int(a["lidar_offsets"][r + 1])
        frame["lidar_points"] = a["lidar_points"][start:end].astype(np.float32)
    return frame


def raw_indices(root: str | Path) -> list[int]:
    """Data-set indices of the frames of `root` that kept raw sensors (for `load_frame`)."""
    ds = MinitownDataset(root, split="eval")
    out = []
    for s, entry in enumerate(ds.shards):
        check_shard(ds.root, entry, ds.manifest)
        with np.load(ds.root / entry["file"], allow_pickle=False) as npz:
            if "raw_frame" in npz.files:
                out += (int(ds.offsets[s]) + npz["raw_frame"]).tolist()
    return out


def summarize(root: str | Path) -> dict:
    """Label statistics of data set `root` (for the data card): frames and bytes, frames per
    town and weather, rate of each traffic label, density-map occupancy, speed."""
    ds = MinitownDataset(root, split="eval")
    towns: dict[str, int] = {}
    weathers: dict[str, int] = {}
    traffic, occupied, speed = [], [], []
    for s, entry in enumerate(ds.shards):
        towns[entry["town"]] = towns.get(entry["town"], 0) + entry["frames"]
        weathers[entry["weather"]] = weathers.get(entry["weather"], 0) + entry["frames"]
        a = ds.shard_arrays(s)
        traffic.append(np.asarray(a["traffic"]))
        occupied.append((np.asarray(a["density_map"][..., 0]) > 0).sum(axis=(1, 2)))
        speed.append(np.asarray(a["speed"]))
    traffic, occupied, speed = np.concatenate(traffic), np.concatenate(occupied), np.concatenate(speed)
    return {
        "frames": len(ds), "shards": len(ds.shards),
        "megabytes": round(sum((ds.root / e["file"]).stat().st_size for e in ds.shards) / 1e6, 1),
        "frames_per_town": towns, "frames_per_weather": weathers,
        "traffic_positive_rate": {n: round(float(traffic[:, i].mean()), 4) for i, n in enumerate(labels.TRAFFIC_NAMES)},
        "occupied_cells_mean": round(float(occupied.mean()), 2),
        "frames_with_objects": round(float((occupied > 0).mean()), 4),
        "speed_mps_mean": round(float(speed.mean()), 2), "stationary_frames": round(float((speed < 0.1).mean()), 4),
    }


# ----------------------------------------------------------------------------- CLI
def parse_towns(text: str) -> list[str]:
    from interfuser_lite.world.towns import TOWNS

    names = [t.strip() for t in text.split(",") if t.strip()]
    bad = [t for t in names if t not in TOWNS]
    if bad or not names:
        raise ValueError(f"unknown town(s) {bad or text!r}; choose from {', '.join(TOWNS)}")
    return names


def parse_weathers(text: str) -> list[str]:
    """'train' / 'test' (the held-out presets) / 'all', or a comma list of preset names."""
    if text in WEATHER_SPLITS:
        return list(WEATHER_SPLITS[text])
    if text == "all":
        return list(WEATHERS)
    names = [w.strip() for w in text.split(",") if w.strip()]
    bad = [w for w in names if w not in WEATHERS]
    if bad or not names:
        raise ValueError(f"unknown weather(s) {bad or text!r}; choose train, test, all or from {', '.join(WEATHERS)}")
    return names


SAMPLE_FRAMES = 100
SAMPLE_CHUNK_FRAMES = 25        # 4 routes of 12.5 s: four towns, four weathers
SAMPLE_RAW_EVERY = 4            # raw sensors of 25 frames (~190 KB each, mostly the point cloud): 7 MB in all


def sample_config() -> GenerateConfig:
    """The committed sample: 100 frames over the four train towns, raw sensors kept."""
    from interfuser_lite.world.towns import TRAIN_TOWNS

    return GenerateConfig(towns=list(TRAIN_TOWNS), weathers=list(WEATHER_SPLITS["train"]),
                          frames=SAMPLE_FRAMES, seed=0, raw=True, raw_points_dtype="float16",
                          raw_every=SAMPLE_RAW_EVERY,
                          max_chunk_frames=SAMPLE_CHUNK_FRAMES, compress_level=9)


def _cmd_generate(args: argparse.Namespace) -> int:
    cfg = GenerateConfig(towns=parse_towns(args.towns), weathers=parse_weathers(args.weathers),
                         frames=args.frames, seed=args.seed, raw=args.raw,
                         recovery_noise_hz=args.recovery_noise_hz, goal_lookahead_m=args.goal_lookahead_m)
    if fast_mode():
        cfg.frames = min(cfg.frames, 40)
    stats: dict = {}
    t0 = time.perf_counter()
    m = generate(cfg, args.out, workers=args.workers, resume=args.resume, stats=stats)
    dt = time.perf_counter() - t0
    new = stats["frames_generated"]
    print(json.dumps({"out": str(args.out), "frames": m["total_frames"], "frames_generated_now": new,
                      "shards": len(m["shards"]), "seconds": round(dt, 1),
                      "frames_per_s": round(new / max(dt, 1e-9), 2)}))
    return 0


def _cmd_sample(args: argparse.Namespace) -> int:
    out = Path(args.out)
    cfg = replace(sample_config(), code=code_fingerprint())
    try:
        old_config = load_manifest(out)["config"] if (out / MANIFEST).is_file() else asdict(cfg)
    except ValueError:
        old_config = asdict(cfg)   # an unreadable manifest: `generate --resume` rebuilds it from the shards
    if old_config != asdict(cfg):
        # Made by other code or options: `sample` means "make it for this code", so start over.
        print(f"{out} was made by another version of the code: regenerating it")
        for f in [out / MANIFEST, *out.glob("shard-*.npz")]:
            f.unlink()
    m = generate(cfg, out, workers=args.workers, resume=(out / MANIFEST).exists())
    size = sum((out / s["file"]).stat().st_size for s in m["shards"])
    print(json.dumps({"out": str(out), "frames": m["total_frames"], "megabytes": round(size / 1e6, 2)}))
    return 0


def add_commands(subparsers) -> None:
    """Register `generate` and `sample` on the CLI (see interfuser_lite/__main__.py)."""
    fmt = argparse.ArgumentDefaultsHelpFormatter
    g = subparsers.add_parser("generate", help="drive the expert and write a data set of shards", formatter_class=fmt,
                              description="Drive the expert over the towns' routes and save every 10th step "
                              "(2 Hz) as shards plus manifest.json (datasets/README.md is the data card). "
                              "Example: python -m interfuser_lite generate --towns town01,town02 --frames 2000 "
                              "--out datasets/small --workers 2")
    g.add_argument("--towns", default="town01,town02,town03,town04", help="comma list of towns")
    g.add_argument("--weathers", default="train", help="train, test, all, or a comma list of presets")
    g.add_argument("--frames", type=int, default=20000, help="frames to save (2 Hz)")
    g.add_argument("--out", default="datasets/minitown", help="output folder")
    g.add_argument("--seed", type=int, default=0, help="base seed (chunk k uses SeedSequence([seed, k]))")
    g.add_argument("--workers", type=int, default=2, help="worker processes (does not change the bytes)")
    g.add_argument("--resume", action="store_true", help="continue a killed run in --out")
    g.add_argument("--raw", action="store_true", help="also keep raw 400x300 images and point clouds")
    g.add_argument("--recovery-noise-hz", type=float, default=0.0,
                   help="recovery data: steering perturbations of the expert per second (0: the clean "
                        "expert, as in the paper; the shipped checkpoint's training set uses 0.5)")
    g.add_argument("--goal-lookahead-m", type=float, default=0.0,
                   help="the goal label is the first goal point at least this far away (0: the next goal, "
                        "as in the paper); must match the model's goal_lookahead_m")
    g.set_defaults(func=_cmd_generate)
    s = subparsers.add_parser("sample", help="make the small committed sample (100 frames, raw sensors)",
                              formatter_class=fmt)
    s.add_argument("--out", default="datasets/sample", help="output folder")
    s.add_argument("--workers", type=int, default=2, help="worker processes (does not change the bytes)")
    s.set_defaults(func=_cmd_sample)


# ----------------------------------------------------------------------------- contact sheets
def contact_sheet(frame: dict[str, np.ndarray], path: str | Path | None = None, title: str | None = None):
    """Draw one frame: the three cameras, the focus view, the LiDAR BEV with the density
    map and waypoints over it. `frame`: a dict as `load_frame` returns (raw images when
    the set has them, else the model crops). Saves a PNG at `path` (atomically) when
    given; returns the matplotlib figure.
    """
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    from interfuser_lite.bev import BevGrid, counts_to_histogram

    def image(key_raw: str, key_crop: str) -> np.ndarray:
        return frame[key_raw] if key_raw in frame else np.transpose(frame[key_crop], (1, 2, 0))

    fig = plt.figure(figsize=(13, 7.2), dpi=80)
    gs = fig.add_gridspec(2, 4, height_ratios=[1, 1.35])
    for col, (raw_key, crop_key, name) in enumerate(
            [("rgb_left", "left", "left (yaw +60)"), ("rgb_front", "front", "front"),
             ("rgb_right", "right", "right (yaw -60)")]):
        ax = fig.add_subplot(gs[0, col])
        ax.imshow(image(raw_key, crop_key))
        ax.set_title(name, fontsize=9)
        ax.axis("off")
    ax = fig.add_subplot(gs[0, 3])
    ax.imshow(np.transpose(frame["focus"], (1, 2, 0)))
    ax.set_title("focus (centre 64 px of front)", fontsize=9)
    ax.axis("off")

    # BEV: below/above the split as red/green, x forward up, metres to the right across.
    grid = BevGrid(cell_m=28.0 / frame["lidar_counts"].shape[-1])
    hist = counts_to_histogram(frame["lidar_counts"])
    rgb = np.stack([hist[1], hist[0] * 0.6, np.zeros_like(hist[0])], axis=-1).clip(0, 1)
    ax = fig.add_subplot(gs[1, :2])
    ax.imshow(rgb, extent=grid.extent, interpolation="nearest")
    dm = frame["density_map"]
    half = labels.GRID_HALF_WIDTH_M
    near = labels.GRID_AHEAD_M - labels.GRID_SIZE * labels.CELL_M
    overlay = np.zeros((*dm.shape[:2], 4))
    overlay[..., :3] = (0.1, 0.75, 1.0)                 # cyan cells, opacity = probability
    overlay[..., 3] = 0.5 * dm[..., 0]
    ax.imshow(overlay, extent=(-half, half, near, labels.GRID_AHEAD_M), interpolation="nearest")
    ax.add_patch(plt.Rectangle((-half, near), 2 * half, labels.GRID_SIZE * labels.CELL_M, fill=False,
                               ec="cyan", lw=0.8, ls="--"))
    from interfuser_lite.world.geometry import box_corners
    from interfuser_lite.world.vehicle import EGO_LENGTH_M, EGO_WIDTH_M

    for o in density_objects(dm):
        c = box_corners(o["x"], o["y"], o["heading"], 2 * o["half_length"], 2 * o["half_width"])
        ax.add_patch(Polygon(np.stack([-c[:, 1], c[:, 0]], 1), closed=True, fill=False, ec="white", lw=1.2))
    ego = box_corners(0.0, 0.0, 0.0, EGO_LENGTH_M, EGO_WIDTH_M)   # the ego's own footprint (1.9 m wide)
    ax.add_patch(Polygon(np.stack([-ego[:, 1], ego[:, 0]], 1), closed=True, fc="gold", ec="k", lw=0.5))
    wp = frame["waypoints"]
    ax.plot(-wp[:, 1], wp[:, 0], "o-", color="dodgerblue", ms=3, lw=1)
    g = frame["goal"]
    if abs(g[1]) <= grid.half_width_m and -2 <= g[0] <= grid.ahead_m:
        ax.plot(-g[1], g[0], "*", color="magenta", ms=10)
    ax.set_xlim(-grid.half_width_m, grid.half_width_m)
    ax.set_ylim(-2.5, grid.ahead_m)
    ax.set_facecolor("black")
    ax.set_xlabel("metres to the right")
    ax.set_ylabel("metres ahead")
    ax.set_title("LiDAR BEV (red: above split, green: below); density map (cyan), objects, waypoints", fontsize=9)

    ax = fig.add_subplot(gs[1, 2:])
    ax.axis("off")
    t = frame["traffic"]
    lines = [title or "",
             f"town {frame.get('town', '?')}  route {frame.get('route', '?')}  weather {frame.get('weather', '?')}",
             f"t = {float(frame['t_s']):.1f} s   speed = {float(frame['speed']):.2f} m/s",
             f"goal (ego) = ({g[0]:.1f}, {g[1]:.1f}) m",
             "traffic: " + ", ".join(f"{n}={int(v)}" for n, v in zip(labels.TRAFFIC_NAMES, t)),
             f"density map: {int((dm[..., 0] > 0).sum())} occupied cells, {len(density_objects(dm))} objects",
             "objects (ego frame): x, y [m], heading [deg], speed [m/s]"]
    for o in density_objects(dm)[:10]:
        lines.append(f"   ({o['x']:5.1f}, {o['y']:5.1f})  {np.degrees(o['heading']):6.0f}  {o['speed']:4.1f}")
    ax.text(0.0, 1.0, "\n".join(lines), va="top", family="monospace", fontsize=9, transform=ax.transAxes)
    fig.tight_layout()
    if path is not None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path, keep_suffix=True) as tmp:   # savefig picks the format from the suffix
            fig.savefig(tmp, metadata={"Software": None})
        plt.close(fig)
    return fig
